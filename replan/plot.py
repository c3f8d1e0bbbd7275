"""Pictures of terrains: a shaded 3-D view, a top view coloured by depth, and a PNG of both.

Figures are built from :class:`matplotlib.figure.Figure` with the Agg canvas, never through
``pyplot``, so importing this module changes no global backend and nothing waits on a window.
Every PNG is written atomically (:func:`replan.atomic.save_figure`): a save killed midway leaves
the previous file, never a partial one.
Faces may be given explicit colours (e.g. by coverage, as the paper's Fig. 19:
:data:`COVERAGE_COLORS`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d import Axes3D
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from replan.atomic import save_figure
from replan.coverage import CoverageReport
from replan.mesh import Mesh
from replan.planning import Plan
from replan.terrain import Terrain

__all__ = [
    "COVERAGE_COLORS",
    "DEPTH_CMAP",
    "shaded_depth_colors",
    "plot_terrain_3d",
    "plot_terrain_top",
    "save_terrain_figure",
    "coverage_colors",
    "save_coverage_figure",
    "plot_plan",
    "save_plan_figure",
    "save_point_cloud_figure",
]

#: RGB colours for faces by coverage, as in the paper's Fig. 19.
COVERAGE_COLORS: dict[str, tuple[float, float, float]] = {
    "downward": (0.12, 0.35, 0.85),
    "forward": (0.15, 0.65, 0.25),
    "uncovered": (0.85, 0.15, 0.12),
}
#: Colour map for depth: shallow is bright, deep is dark.
DEPTH_CMAP = "viridis_r"
#: Direction the light comes from in the 3-D view (from above, over the -x, -y corner).
_LIGHT = np.array([-0.4, -0.6, 1.0]) / np.linalg.norm([-0.4, -0.6, 1.0])


def _mesh_of(terrain_or_mesh: Terrain | Mesh) -> Mesh:
    if isinstance(terrain_or_mesh, Terrain):
        return terrain_or_mesh.mesh
    if isinstance(terrain_or_mesh, Mesh):
        return terrain_or_mesh
    raise TypeError(f"expected a Terrain or a Mesh; got {type(terrain_or_mesh).__name__}")


def _check_colors(face_colors: np.ndarray, mesh: Mesh) -> np.ndarray:
    c = np.asarray(face_colors, np.float64)
    if c.ndim != 2 or c.shape[0] != mesh.n_faces or c.shape[1] not in (3, 4):
        raise ValueError(
            f"face_colors must have shape ({mesh.n_faces}, 3) or ({mesh.n_faces}, 4); got {c.shape}"
        )
    if not (np.isfinite(c).all() and (c >= 0).all() and (c <= 1).all()):
        raise ValueError("face_colors must be finite RGB(A) values in [0, 1]")
    return c


def _new_axes(projection: str | None = None) -> Axes:
    fig = Figure(figsize=(7, 5))
    FigureCanvasAgg(fig)
    return fig.add_subplot(projection=projection)


def shaded_depth_colors(mesh: Mesh) -> np.ndarray:
    """(F, 4) RGBA: each face coloured by depth and darkened where it faces away from the light."""
    depth = -mesh.centres[:, 2]
    rgba = colormaps[DEPTH_CMAP](Normalize(depth.min(), depth.max())(depth))
    shade = 0.35 + 0.65 * np.clip(mesh.normals @ _LIGHT, 0.0, 1.0)
    rgba[:, :3] *= shade[:, None]
    return rgba


def plot_terrain_3d(
    terrain_or_mesh: Terrain | Mesh,
    ax: Axes3D | None = None,
    face_colors: np.ndarray | None = None,
    title: str | None = None,
    vertical_exaggeration: float = 1.0,
    elev_deg: float = 35.0,
    azim_deg: float = -60.0,
) -> Axes3D:
    """A 3-D view of the surface, axes at true scale (z optionally exaggerated).

    Parameters
    ----------
    terrain_or_mesh : Terrain or Mesh
    ax : Axes3D, optional
        Drawn into when given (it must have ``projection='3d'``); a new figure otherwise.
    face_colors : (F, 3) or (F, 4) float64 in [0, 1], optional
        One colour per face (e.g. :data:`COVERAGE_COLORS` by coverage); by default each face is
        coloured by depth and shaded by its normal.
    title : str, optional
        Defaults to the terrain's name.
    vertical_exaggeration : float
        Factor on the z axis's drawn length.
    elev_deg, azim_deg : float
        View direction.

    Returns
    -------
    Axes3D
    """
    mesh = _mesh_of(terrain_or_mesh)
    colors = shaded_depth_colors(mesh) if face_colors is None else _check_colors(face_colors, mesh)
    ax = _new_axes("3d") if ax is None else ax
    ax.add_collection3d(
        # edges in the face's own colour hide the anti-aliasing seams between faces
        Poly3DCollection(mesh.triangles, facecolors=colors, edgecolors=colors, linewidths=0.3)
    )
    lo, hi = mesh.bounds
    extent = np.maximum(hi - lo, 1e-3)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect((extent[0], extent[1], extent[2] * vertical_exaggeration))
    ax.view_init(elev=elev_deg, azim=azim_deg)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]" if vertical_exaggeration == 1 else f"z [m] (x{vertical_exaggeration:g})")
    ax.zaxis.set_major_locator(MaxNLocator(3))
    if title is None and isinstance(terrain_or_mesh, Terrain):
        title = terrain_or_mesh.name
    if title:
        ax.set_title(title)
    return ax


def plot_terrain_top(
    terrain_or_mesh: Terrain | Mesh,
    ax: Axes | None = None,
    face_values: np.ndarray | None = None,
    face_colors: np.ndarray | None = None,
    value_label: str | None = None,
    cmap: str = DEPTH_CMAP,
    title: str | None = None,
    colorbar: bool = True,
) -> Axes:
    """A top view: faces seen from above, topmost drawn last, coloured by depth by default.

    Vertical faces (no extent seen from above) are left out.

    Parameters
    ----------
    terrain_or_mesh : Terrain or Mesh
    ax : Axes, optional
    face_values : (F,) float64, optional
        A value per face to colour by (with ``value_label`` on the colour bar); by default the
        depth of each face's centre.
    face_colors : (F, 3) or (F, 4) float64 in [0, 1], optional
        Explicit colours instead of values (no colour bar).
    value_label : str, optional
        Colour bar label; "depth [m]" for the default colouring, "value" for ``face_values``.
    cmap : str
    title : str, optional
        Defaults to the terrain's name.
    colorbar : bool

    Returns
    -------
    Axes
    """
    mesh = _mesh_of(terrain_or_mesh)
    if face_values is not None and face_colors is not None:
        raise ValueError("give face_values or face_colors, not both")
    ax = _new_axes() if ax is None else ax
    # painter's order from above: lower faces first, so tops hide what lies under overhangs
    order = np.argsort(mesh.centres[:, 2], kind="stable")
    order = order[np.abs(mesh.normals[order, 2]) > 1e-6]
    xy = mesh.vertices[:, :2]
    if face_colors is not None:
        colors = _check_colors(face_colors, mesh)
        polys = xy[mesh.faces[order]]
        ax.add_collection(PolyCollection(polys, facecolors=colors[order], edgecolors="none"))
        ax.autoscale_view()
    else:
        if face_values is None:
            values = -mesh.centres[:, 2]
            value_label = "depth [m]" if value_label is None else value_label
        else:
            values = np.asarray(face_values, np.float64)
            if values.shape != (mesh.n_faces,):
                raise ValueError(
                    f"face_values must have shape ({mesh.n_faces},); got {values.shape}"
                )
            value_label = "value" if value_label is None else value_label
        art = ax.tripcolor(
            xy[:, 0], xy[:, 1], mesh.faces[order], facecolors=values[order], cmap=cmap
        )
        if colorbar:
            ax.figure.colorbar(art, ax=ax, label=value_label, shrink=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title is None and isinstance(terrain_or_mesh, Terrain):
        title = terrain_or_mesh.name
    if title:
        ax.set_title(title)
    return ax


def save_terrain_figure(
    terrain: Terrain, path: str | Path, dpi: int = 110, vertical_exaggeration: float = 2.0
) -> Path:
    """Write a PNG with the 3-D view (z exaggerated) and the top view of ``terrain`` side by side.

    Returns
    -------
    Path
        The file written (parent folders are created).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(15, 5.5))
    FigureCanvasAgg(fig)
    plot_terrain_3d(
        terrain,
        ax=fig.add_subplot(1, 2, 1, projection="3d"),
        title="",
        vertical_exaggeration=vertical_exaggeration,
    )
    plot_terrain_top(terrain, ax=fig.add_subplot(1, 2, 2), title="")
    mesh = terrain.mesh
    fig.suptitle(f"{terrain.name}: {mesh.n_faces} faces, {mesh.area:.1f} m$^2$")
    save_figure(fig, path, dpi=dpi, bbox_inches="tight")
    return path


def coverage_colors(report: CoverageReport) -> np.ndarray:
    """(F, 3) RGB per face by the camera that covered it first (Fig. 19): blue downward, green
    forward, red uncovered; a camera of another name is grey."""
    table = np.array(
        [COVERAGE_COLORS.get(name, (0.5, 0.5, 0.5)) for name in report.camera_names]
        + [COVERAGE_COLORS["uncovered"]]
    )
    return table[report.camera]  # camera is -1 where uncovered: the last row


def save_coverage_figure(
    mesh: Mesh, report: CoverageReport, path: str | Path, title: str = "", dpi: int = 110
) -> Path:
    """Write a PNG of the mesh in 3-D and from above, faces coloured by coverage (Figs. 19, 22)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(15, 5.5))
    FigureCanvasAgg(fig)
    colors = coverage_colors(report)
    plot_terrain_3d(
        mesh,
        ax=fig.add_subplot(1, 2, 1, projection="3d"),
        face_colors=colors,
        title="",
        vertical_exaggeration=2.0,
    )
    plot_terrain_top(mesh, ax=fig.add_subplot(1, 2, 2), face_colors=colors, title="")
    by_camera = ", ".join(f"{k} {v:.2f}" for k, v in report.ratio_by_camera.items())
    fig.suptitle(
        f"{title}  coverage {report.ratio:.2f} ({by_camera}); "
        "blue downward, green forward, red uncovered"
    )
    save_figure(fig, path, dpi=dpi, bbox_inches="tight")
    return path


def plot_plan(
    mesh: Mesh, plan: Plan, ax: Axes | None = None, flown_poses: np.ndarray | None = None
) -> Axes:
    """Top view of a plan over the mesh's depth: the transit path, and each way point as an
    arrow along its heading (blue); ``flown_poses`` (n, 4), e.g. clipped way points, in red."""
    ax = plot_terrain_top(mesh, ax=ax, title="", colorbar=False)
    path = np.vstack([plan.start[None, :3]] + [leg[1:] for leg in plan.legs])
    ax.plot(path[:, 0], path[:, 1], color="magenta", lw=1.0, label="computed path")
    ax.plot(*plan.start[:2], "o", color="red", ms=6, label="start")
    for poses, color, label in ((plan.poses, "blue", "computed"), (flown_poses, "red", "flown")):
        if poses is None or len(poses) == 0:
            continue
        ax.quiver(
            poses[:, 0],
            poses[:, 1],
            np.cos(poses[:, 3]),
            np.sin(poses[:, 3]),
            color=color,
            angles="xy",
            scale_units="xy",
            scale=2.5,
            width=0.004,
            label=f"{label} way points",
        )
    for i, w in enumerate(plan.waypoints, start=1):
        ax.annotate(str(i), (w.x, w.y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.legend(loc="upper right", fontsize=7)
    return ax


def save_plan_figure(
    mesh: Mesh,
    plan: Plan,
    flown_poses: np.ndarray | None,
    path: str | Path,
    title: str = "",
    dpi: int = 110,
) -> Path:
    """Write a PNG of :func:`plot_plan` (Fig. 20)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ax = plot_plan(mesh, plan, flown_poses=flown_poses)
    ax.set_title(f"{title}\n{plan.summary()}", fontsize=9)
    ax.figure.set_size_inches(10, 6)
    save_figure(ax.figure, path, dpi=dpi, bbox_inches="tight")
    return path


def save_point_cloud_figure(
    points: np.ndarray,
    track: np.ndarray,
    path: str | Path,
    title: str = "",
    max_points: int = 60_000,
    dpi: int = 110,
) -> Path:
    """Write a PNG of a laser point cloud in 3-D and from above, coloured by survey track (as
    the paper's Fig. 15). At most ``max_points`` points are drawn (an even subsample)."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    track = np.asarray(track).reshape(-1)
    if track.shape[0] != p.shape[0]:
        raise ValueError(f"track has {track.shape[0]} entries for {p.shape[0]} points")
    step = max(1, int(np.ceil(p.shape[0] / max_points)))
    p, track = p[::step], track[::step]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(15, 5.5))
    FigureCanvasAgg(fig)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    cmap = colormaps["tab10"]
    for k in np.unique(track):
        sel = track == k
        color = cmap(int(k) % 10)
        ax3.scatter(p[sel, 0], p[sel, 1], p[sel, 2], s=0.3, color=color, label=f"track {k + 1}")
        ax2.scatter(p[sel, 0], p[sel, 1], s=0.3, color=color)
    if p.shape[0]:
        extent = np.maximum(np.ptp(p, axis=0), 1e-3)
        ax3.set_box_aspect((extent[0], extent[1], extent[2] * 2.0))
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m] (x2)")
    ax3.legend(markerscale=20, fontsize=7)
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]")
    ax2.set_ylabel("y [m]")
    fig.suptitle(title)
    save_figure(fig, path, dpi=dpi, bbox_inches="tight")
    return path
