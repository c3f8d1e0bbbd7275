"""A mission in the browser: the arrays a 3-D view needs (:class:`Scene`), saved beside a
result, and one self-contained, turnable HTML page of them (plotly).

The page shows the believed mesh coloured by coverage (a button per layer: before or after the
re-observation, by any camera or by one), the ground-truth mesh beside it where known, the way
points with their headings and camera frusta, the survey's and the re-observation's flown paths
and the collisions. ``replan view RESULT`` draws the ``scene.npz`` that ``replan mission --out
RESULT`` wrote.
"""

from __future__ import annotations

import errno
import json
import math
import shutil
import subprocess
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from replan.atomic import atomic_write
from replan.geometry import camera_to_world

if TYPE_CHECKING:
    from replan.coverage import CoverageReport
    from replan.mission import MissionResult
    from replan.terrain import Terrain
    from replan.vehicle import Vehicle

__all__ = [
    "COLLISION_COLOUR",
    "COVERED_COLOUR",
    "PATH_COLOUR",
    "SCENE_FILE",
    "SURVEY_COLOUR",
    "UNCOVERED_COLOUR",
    "CHROMIUM_FLAGS",
    "Scene",
    "find_chromium",
    "scene_from_mission",
    "screenshot",
    "write_html",
]

#: The re-observation's flown path: a saturated magenta no other colour of the page comes near
#: (the browser test finds the path by it).
PATH_COLOUR = "#ff00ff"
#: The survey's flown path.
SURVEY_COLOUR = "#7f7f7f"
#: Faces covered, and not covered, in the shown layer.
COVERED_COLOUR = "#4a90d0"
UNCOVERED_COLOUR = "#f28e2b"
#: Faces of a mesh whose coverage in the shown layer is not known.
UNKNOWN_COLOUR = "#bdbdbd"
COLLISION_COLOUR = "#d62728"
WAYPOINT_COLOUR = "#111111"
#: Frusta per camera, in the order cameras are met; all far from PATH_COLOUR.
FRUSTUM_COLOURS = ("#1b7837", "#8c510a", "#01665e", "#543005")
#: The file :meth:`Scene.save` writes in a folder.
SCENE_FILE = "scene.npz"
#: Way points' drawing sizes, metres: the heading line, the frusta's depth.
HEADING_LENGTH_M = 0.4
FRUSTUM_DEPTH_M = 1.0
#: The most points a flown path keeps (a survey logged at the control rate has thousands).
MAX_PATH_POINTS = 4000

#: Headless Chromium's flags that render the page's WebGL without a GPU (SwiftShader, in
#: software; Chromium 120+ needs ``--enable-unsafe-swiftshader`` to allow it for WebGL).
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--hide-scrollbars",
)
#: The names a Chromium executable goes by (Debian's package installs ``chromium``).
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")

_FORMAT = "replan.view.Scene/1"
_ARRAYS = ("vertices", "faces", "waypoints", "survey_path", "path", "collisions")


def _points(name: str, value: object, width: int) -> np.ndarray:
    """``value`` as a read-only (n, width) finite float64 array; ValueError naming ``name``."""
    a = np.array(value, dtype=np.float64)
    if a.size == 0:
        a = a.reshape(0, width)
    if a.ndim != 2 or a.shape[1] != width:
        raise ValueError(f"Scene: {name} must be an (n, {width}) array; got shape {a.shape}")
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"Scene: {name} has {int(bad.sum())} rows that are not finite; first is row {i}: "
            f"{a[i].tolist()}"
        )
    a.setflags(write=False)
    return a


def _faces(name: str, value: object, n_vertices: int) -> np.ndarray:
    """``value`` as a read-only (m, 3) int64 array of indices below ``n_vertices``, m >= 1."""
    raw = np.asarray(value)
    if raw.ndim != 2 or raw.shape[1] != 3 or raw.shape[0] == 0:
        raise ValueError(f"Scene: {name} must be a non-empty (m, 3) array; got shape {raw.shape}")
    if not np.issubdtype(raw.dtype, np.integer):
        raise ValueError(f"Scene: {name} must hold integer vertex indices; got dtype {raw.dtype}")
    f = raw.astype(np.int64)
    bad = (f < 0) | (f >= n_vertices)
    if bad.any():
        value_ = int(f[bad][0])
        raise ValueError(
            f"Scene: {name} holds vertex index {value_}, out of range for {n_vertices} vertices"
        )
    f.setflags(write=False)
    return f


def _layers(name: str, value: object, n_faces: int) -> dict[str, np.ndarray]:
    """``value`` as a dict of layer name ``phase/camera`` to read-only (n_faces,) bool."""
    if not isinstance(value, dict):
        raise ValueError(f"Scene: {name} must be a dict of layer name to (m,) bool; got {value!r}")
    out = {}
    for layer, mask in value.items():
        phase, _, camera = layer.partition("/") if isinstance(layer, str) else ("", "", "")
        if not (phase and camera) or "/" in camera:
            raise ValueError(
                f"Scene: {name} layer {layer!r} must be named 'phase/camera', e.g. 'after/any'"
            )
        a = np.array(mask)
        if a.dtype != np.bool_ or a.shape != (n_faces,):
            raise ValueError(
                f"Scene: {name}[{layer!r}] must be a ({n_faces},) bool array, one per face; got "
                f"shape {a.shape}, dtype {a.dtype}"
            )
        a.setflags(write=False)
        out[str(layer)] = a
    return out


@dataclass(frozen=True, eq=False)
class Scene:
    """The arrays a 3-D view of a mission needs, independent of the simulator.

    Parameters
    ----------
    vertices : (n, 3) float64
        The believed mesh's vertices (world frame, metres, z up).
    faces : (m, 3) int64
        Its faces, indices into ``vertices``.
    coverage : dict of str to (m,) bool
        Layers named ``phase/camera`` (``before/any``, ``after/downward``, ...): the faces
        covered in that phase by that camera (``any``: by any camera). One button each.
    truth_vertices : (nt, 3) float64 or None
    truth_faces : (mt, 3) int64 or None
        The ground-truth mesh, where known; both or neither.
    truth_coverage : dict of str to (mt,) bool
        The truth's layers, named as ``coverage``'s (each one of them); may be empty.
    waypoints : (k, 4) float64
        x, y, z, yaw (radians) of the way points, in flying order.
    waypoint_cameras : (k,) str
        The camera each way point is for, a key of ``cameras``; "" if none is named (the
        frusta of every camera are drawn then).
    cameras : dict of str to (fov_h_deg, fov_v_deg, depression_deg)
        The vehicle's cameras, for the frusta.
    survey_path : (s, 3) float64
        The survey's flown path.
    path : (p, 3) float64
        The re-observation's flown path.
    collisions : (q, 3) float64
        Where the hull touched the seabed.
    title : str

    Raises
    ------
    ValueError
        Naming the field and the bad value: a wrong shape or dtype, a value not finite, a face
        index out of range, a layer misnamed or of the wrong length, an unknown camera.
    """

    vertices: np.ndarray
    faces: np.ndarray
    coverage: dict[str, np.ndarray]
    truth_vertices: np.ndarray | None = None
    truth_faces: np.ndarray | None = None
    truth_coverage: dict[str, np.ndarray] = field(default_factory=dict)
    waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    waypoint_cameras: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=str))
    cameras: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    survey_path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    collisions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    title: str = ""

    def __post_init__(self) -> None:
        put = object.__setattr__
        vertices = _points("vertices", self.vertices, 3)
        if vertices.shape[0] == 0:
            raise ValueError("Scene: vertices must not be empty")
        put(self, "vertices", vertices)
        put(self, "faces", _faces("faces", self.faces, vertices.shape[0]))
        put(self, "coverage", _layers("coverage", self.coverage, self.faces.shape[0]))
        if (self.truth_vertices is None) != (self.truth_faces is None):
            raise ValueError(
                "Scene: truth_vertices and truth_faces come together; got "
                f"truth_vertices {'None' if self.truth_vertices is None else 'given'} and "
                f"truth_faces {'None' if self.truth_faces is None else 'given'}"
            )
        if self.truth_vertices is None:
            if self.truth_coverage:
                raise ValueError(
                    f"Scene: truth_coverage has layers {list(self.truth_coverage)} but there is "
                    "no truth mesh (truth_vertices, truth_faces)"
                )
            put(self, "truth_coverage", {})
        else:
            tv = _points("truth_vertices", self.truth_vertices, 3)
            if tv.shape[0] == 0:
                raise ValueError("Scene: truth_vertices must not be empty")
            put(self, "truth_vertices", tv)
            put(self, "truth_faces", _faces("truth_faces", self.truth_faces, tv.shape[0]))
            layers = _layers("truth_coverage", self.truth_coverage, self.truth_faces.shape[0])
            extra = [name for name in layers if name not in self.coverage]
            if extra:
                raise ValueError(
                    f"Scene: truth_coverage layer {extra[0]!r} has no believed layer of that "
                    f"name; coverage's layers: {list(self.coverage)}"
                )
            put(self, "truth_coverage", layers)
        put(self, "cameras", self._checked_cameras())
        put(self, "waypoints", _points("waypoints", self.waypoints, 4))
        given = list(np.asarray(self.waypoint_cameras, dtype=object).reshape(-1))
        not_str = [c for c in given if not isinstance(c, str)]
        if not_str:
            raise ValueError(f"Scene: waypoint_cameras must be str; got {not_str[0]!r}")
        cams = np.array(given, dtype=str).reshape(-1)
        if cams.shape != (self.waypoints.shape[0],):
            raise ValueError(
                f"Scene: waypoint_cameras must hold one name per way point "
                f"({self.waypoints.shape[0]}); got shape {cams.shape}"
            )
        for i, name in enumerate(cams.tolist()):
            if name and name not in self.cameras:
                raise ValueError(
                    f"Scene: waypoint_cameras[{i}] is {name!r}, which is not in cameras "
                    f"{list(self.cameras)}"
                )
        cams.setflags(write=False)
        put(self, "waypoint_cameras", cams)
        for name in ("survey_path", "path", "collisions"):
            put(self, name, _points(name, getattr(self, name), 3))
        if not isinstance(self.title, str):
            raise ValueError(f"Scene: title must be a str; got {self.title!r}")

    def _checked_cameras(self) -> dict[str, tuple[float, float, float]]:
        if not isinstance(self.cameras, dict):
            raise ValueError(f"Scene: cameras must be a dict; got {self.cameras!r}")
        out = {}
        for name, spec in self.cameras.items():
            if not (isinstance(name, str) and name):
                raise ValueError(f"Scene: camera names must be non-empty str; got {name!r}")
            values = np.asarray(spec, dtype=np.float64)
            if values.shape != (3,):
                raise ValueError(
                    f"Scene: cameras[{name!r}] must be (fov_h_deg, fov_v_deg, depression_deg); "
                    f"got {spec!r}"
                )
            fov_h, fov_v, depression = (float(v) for v in values)
            for label, fov in (("fov_h_deg", fov_h), ("fov_v_deg", fov_v)):
                if not (math.isfinite(fov) and 0.0 < fov < 180.0):
                    raise ValueError(
                        f"Scene: cameras[{name!r}] {label}={fov} must be in (0, 180) degrees"
                    )
            if not (math.isfinite(depression) and -90.0 <= depression <= 90.0):
                raise ValueError(
                    f"Scene: cameras[{name!r}] depression_deg={depression} must be in [-90, 90]"
                )
            out[str(name)] = (fov_h, fov_v, depression)
        return out

    @property
    def has_truth(self) -> bool:
        """The ground-truth mesh is known."""
        return self.truth_vertices is not None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scene):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, dict):
                if list(a) != list(b) or not all(np.array_equal(a[k], b[k]) for k in a):
                    return False
            elif a is None or b is None:
                if a is not b:
                    return False
            elif isinstance(a, np.ndarray):
                if a.shape != b.shape or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def save(self, folder: str | Path) -> Path:
        """Write the scene to ``folder/scene.npz`` (compressed; created with its folder,
        atomically); return its path."""
        path = Path(folder) / SCENE_FILE
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        layer_names = {"coverage": list(self.coverage), "truth_coverage": list(self.truth_coverage)}
        for kind, names in layer_names.items():
            for i, name in enumerate(names):
                arrays[f"{kind}_{i}"] = getattr(self, kind)[name]
        if self.has_truth:
            arrays["truth_vertices"] = self.truth_vertices
            arrays["truth_faces"] = self.truth_faces
        meta = {
            "format": _FORMAT,
            "title": self.title,
            "layers": layer_names,
            "cameras": {k: list(v) for k, v in self.cameras.items()},
            "waypoint_cameras": self.waypoint_cameras.tolist(),
            "has_truth": self.has_truth,
        }
        arrays["meta"] = np.array(json.dumps(meta))
        with atomic_write(path) as tmp, open(tmp, "wb") as out:
            np.savez_compressed(out, **arrays)
        return path

    @classmethod
    def load(cls, folder: str | Path) -> Scene:
        """The scene :meth:`save` wrote in ``folder``.

        Raises
        ------
        FileNotFoundError
            If ``folder`` does not exist or holds no ``scene.npz`` (naming the path).
        NotADirectoryError
            If ``folder`` is a file.
        ValueError
            If ``scene.npz`` is not a scene this module wrote, or its arrays are invalid.
        """
        folder = Path(folder)
        if not folder.exists():
            raise FileNotFoundError(errno.ENOENT, "no such result folder", str(folder))
        if not folder.is_dir():
            raise NotADirectoryError(
                errno.ENOTDIR, f"not a folder (give the folder holding {SCENE_FILE})", str(folder)
            )
        path = folder / SCENE_FILE
        if not path.is_file():
            raise FileNotFoundError(
                errno.ENOENT,
                f"no {SCENE_FILE} here (`replan mission --out {folder}` writes one)",
                str(path),
            )
        if not zipfile.is_zipfile(path):
            raise ValueError(
                f"{path} is not a scene written by Scene.save: not an .npz archive (a zip file)"
            )
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
            meta = json.loads(str(arrays.pop("meta")))
        except (MemoryError, KeyboardInterrupt):
            raise
        except Exception as exc:  # noqa: BLE001 - a damaged archive fails in many ways
            why = f"{type(exc).__name__}: {exc}"
            why = f"it lacks {exc.args[0]!r}" if isinstance(exc, KeyError) else why
            raise ValueError(f"{path} is not a scene written by Scene.save: {why}") from exc
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            found = meta.get("format") if isinstance(meta, dict) else meta
            raise ValueError(f"{path} holds format {found!r}, not {_FORMAT!r}")
        try:
            layers = {
                kind: {name: arrays[f"{kind}_{i}"] for i, name in enumerate(names)}
                for kind, names in meta["layers"].items()
            }
            truth = meta["has_truth"]
            return cls(
                **{name: arrays[name] for name in _ARRAYS},
                coverage=layers["coverage"],
                truth_vertices=arrays["truth_vertices"] if truth else None,
                truth_faces=arrays["truth_faces"] if truth else None,
                truth_coverage=layers["truth_coverage"],
                waypoint_cameras=np.array(meta["waypoint_cameras"], dtype=str),
                cameras={k: tuple(v) for k, v in meta["cameras"].items()},
                title=meta["title"],
            )
        except KeyError as exc:
            raise ValueError(f"{path} lacks {exc.args[0]!r}: not a whole scene") from exc
        except (AttributeError, TypeError, ValueError) as exc:  # a field of the wrong kind
            raise ValueError(f"{path} holds a damaged scene: {exc}") from exc


# -- from a mission -------------------------------------------------------------------------------


def camera_layers(report: CoverageReport, phase: str) -> dict[str, np.ndarray]:
    """``phase/any`` and ``phase/<camera>`` for each camera: the faces covered by any ``ok``
    image (of that camera), from the report's visibility."""
    layers = {f"{phase}/any": np.asarray(report.covered, bool)}
    vis = report.visibility.tocsr()
    for k, name in enumerate(report.camera_names):
        rows = np.flatnonzero(report.image_camera == k)
        seen = np.zeros(report.n_faces, bool)
        if rows.size:
            seen = np.asarray(vis[rows].sum(axis=0)).ravel() > 0
        layers[f"{phase}/{name}"] = seen
    return layers


def _thinned(points: np.ndarray, max_points: int = MAX_PATH_POINTS) -> np.ndarray:
    """At most ``max_points`` of a polyline's points, evenly strided, the last one kept."""
    if points.shape[0] <= max_points:
        return points
    stride = math.ceil(points.shape[0] / max_points)
    keep = np.r_[np.arange(0, points.shape[0] - 1, stride), points.shape[0] - 1]
    return points[keep]


def scene_from_mission(result: MissionResult, terrain: Terrain, vehicle: Vehicle) -> Scene:
    """The scene of a mission: its believed mesh and the terrain's true one, each coloured by
    coverage after the survey (``before``) and after the last round (``after``), per camera;
    every round's way points; the flown paths and the collisions.

    The survey's path is its true trajectory (at most :data:`MAX_PATH_POINTS` of its points).
    The re-observation's is the true pose of each of its images in time order (the cameras
    fire every ``vehicle.image_sample_s`` and at every way point), from the survey's end; a
    re-observation's collision is drawn where its last image was taken (the flight stopped
    within one image cycle after it), the survey's where its trajectory ends.

    Parameters
    ----------
    result : MissionResult
    terrain : Terrain
        The mission's ground truth (the one ``result`` was run on).
    vehicle : Vehicle
        The mission's vehicle (its cameras draw the frusta).

    Raises
    ------
    ValueError
        If ``terrain`` is not the mission's (name or face count), or the survey has no flight.
    """
    if terrain.name != result.terrain:
        raise ValueError(f"terrain {terrain.name!r} is not the mission's ({result.terrain!r})")
    if terrain.mesh.n_faces != result.initial_truth.n_faces:
        raise ValueError(
            f"terrain {terrain.name!r} has {terrain.mesh.n_faces} faces but the mission's truth "
            f"reports have {result.initial_truth.n_faces}: not the same terrain (seed?)"
        )
    survey = result.survey
    if survey.flight is None:
        raise ValueError("the mission's survey log has no flight (simulate_survey writes one)")
    last = result.rounds[-1]
    coverage = camera_layers(result.initial, "before") | camera_layers(last.report, "after")
    truth = camera_layers(result.initial_truth, "before") | camera_layers(last.truth, "after")

    plans = [r.plan for r in result.rounds if not r.plan.is_empty]
    waypoints = np.vstack([p.poses for p in plans]) if plans else np.zeros((0, 4))
    cameras = [w.camera for p in plans for w in p.waypoints]

    trajectory = survey.flight.trajectory[:, 1:4]
    reobserved = result.images[len(survey.images) :]
    times = np.array([im.time_s for im in reobserved])
    _, first = np.unique(times, return_index=True)  # one pose per instant, not per camera
    poses = [reobserved[i].true_pose[:3] for i in np.sort(first)]
    path = np.vstack([trajectory[-1:], *poses]) if poses else np.zeros((0, 3))

    collisions = [trajectory[-1]] if survey.collided else []
    for r in result.rounds:
        if r.collided:
            before = [im for im in reobserved if im.time_s <= r.collision_time_s]
            collisions.append(before[-1].true_pose[:3] if before else trajectory[-1])
    profile = result.config.profile.name
    return Scene(
        vertices=result.mesh.vertices,
        faces=result.mesh.faces,
        coverage=coverage,
        truth_vertices=terrain.mesh.vertices,
        truth_faces=terrain.mesh.faces,
        truth_coverage=truth,
        waypoints=waypoints,
        waypoint_cameras=np.array(cameras, dtype=str),
        cameras={c.name: (c.fov_h_deg, c.fov_v_deg, c.depression_deg) for c in vehicle.cameras},
        survey_path=_thinned(trajectory),
        path=path,
        collisions=np.array(collisions, np.float64).reshape(-1, 3),
        title=(
            f"{result.terrain}: planner {result.planner}, seed {result.seed}, profile {profile}"
            + (" (collided)" if result.collided else "")
        ),
    )


# -- the page -------------------------------------------------------------------------------------


def _area_ratio(vertices: np.ndarray, faces: np.ndarray, mask: np.ndarray) -> float:
    """Covered area over total area of a mesh (the coverage ratio of the layer)."""
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return float(areas[mask].sum() / areas.sum())


def _lines(segments: list[np.ndarray]) -> tuple[list, list, list]:
    """x, y, z lists of polylines separated by None (one Scatter3d trace for many lines)."""
    xs: list = []
    ys: list = []
    zs: list = []
    for seg in segments:
        xs += [*seg[:, 0].tolist(), None]
        ys += [*seg[:, 1].tolist(), None]
        zs += [*seg[:, 2].tolist(), None]
    return xs, ys, zs


def _frusta(
    poses: np.ndarray, spec: tuple[float, float, float], depth_m: float
) -> list[np.ndarray]:
    """Each pose's camera frustum as polylines: the four edges from the camera out to
    ``depth_m`` along the optical axis, and the rectangle that closes them."""
    fov_h, fov_v, depression = spec
    th, tv = math.tan(math.radians(fov_h) / 2), math.tan(math.radians(fov_v) / 2)
    # camera frame: x the optical axis, y the image horizontal, z the image vertical
    corners = depth_m * np.array([[1.0, th, tv], [1.0, -th, tv], [1.0, -th, -tv], [1.0, th, -tv]])
    out = []
    for pose in poses:
        world = camera_to_world(corners, np.repeat(pose[None, :], 4, axis=0), depression)
        apex = pose[:3]
        out += [np.stack([apex, corner]) for corner in world]
        out.append(np.vstack([world, world[:1]]))
    return out


def _mesh_trace(go, vertices, faces, intensity, name: str, scene: str):
    return go.Mesh3d(
        x=vertices[:, 0],
        y=vertices[:, 1],
        z=vertices[:, 2],
        i=faces[:, 0],
        j=faces[:, 1],
        k=faces[:, 2],
        intensity=intensity,
        intensitymode="cell",
        colorscale=[[0.0, UNCOVERED_COLOUR], [0.5, UNKNOWN_COLOUR], [1.0, COVERED_COLOUR]],
        cmin=0.0,
        cmax=1.0,
        showscale=False,
        # smooth normals: flat shading's diffuse term comes out 0 under SwiftShader (headless)
        flatshading=False,
        lighting={"ambient": 0.5, "diffuse": 0.6, "specular": 0.0, "roughness": 1.0},
        lightposition={"x": -5e4, "y": -5e4, "z": 1e5},
        name=name,
        showlegend=True,
        hoverinfo="name",
        scene=scene,
    )


def _overlay_traces(go, scene: Scene, scene_id: str, first: bool) -> list:
    """The way points, headings, frusta, paths and collisions for one 3-D subplot; in the
    second subplot they share the first's legend entries."""
    traces = []

    def add(trace, group: str) -> None:
        trace.update(legendgroup=group, showlegend=first, scene=scene_id)
        traces.append(trace)

    for p, colour, width, name, group in (
        (scene.survey_path, SURVEY_COLOUR, 3, "survey path", "survey"),
        (scene.path, PATH_COLOUR, 7, "re-observation path", "path"),
    ):
        if p.shape[0]:
            line = {"color": colour, "width": width}
            add(
                go.Scatter3d(
                    x=p[:, 0],
                    y=p[:, 1],
                    z=p[:, 2],
                    mode="lines",
                    line=line,
                    name=name,
                    hoverinfo="name",
                ),
                group,
            )
    w = scene.waypoints
    if w.shape[0]:
        hover = [
            f"way point {i + 1}: yaw {math.degrees(p[3]):.0f}°, camera {cam or '-'}"
            for i, (p, cam) in enumerate(zip(w, scene.waypoint_cameras, strict=True))
        ]
        add(
            go.Scatter3d(
                x=w[:, 0],
                y=w[:, 1],
                z=w[:, 2],
                mode="markers+text",
                marker={"color": WAYPOINT_COLOUR, "size": 4},
                text=[str(i + 1) for i in range(w.shape[0])],
                textposition="top center",
                hovertext=hover,
                hoverinfo="text",
                name="way points",
            ),
            "waypoints",
        )
        ahead = np.column_stack([np.cos(w[:, 3]), np.sin(w[:, 3]), np.zeros(w.shape[0])])
        heads = list(np.stack([w[:, :3], w[:, :3] + HEADING_LENGTH_M * ahead], axis=1))
        add(
            go.Scatter3d(
                **dict(zip("xyz", _lines(heads), strict=True)),
                mode="lines",
                line={"color": WAYPOINT_COLOUR, "width": 5},
                name="headings",
                hoverinfo="skip",
            ),
            "waypoints",
        )
        for k, (name, spec) in enumerate(scene.cameras.items()):
            mine = (scene.waypoint_cameras == name) | (scene.waypoint_cameras == "")
            if not mine.any():
                continue
            segments = _frusta(w[mine], spec, FRUSTUM_DEPTH_M)
            add(
                go.Scatter3d(
                    **dict(zip("xyz", _lines(segments), strict=True)),
                    mode="lines",
                    line={"color": FRUSTUM_COLOURS[k % len(FRUSTUM_COLOURS)], "width": 2},
                    name=f"frusta: {name}",
                    hoverinfo="skip",
                ),
                f"frusta {name}",
            )
    if scene.collisions.shape[0]:
        c = scene.collisions
        add(
            go.Scatter3d(
                x=c[:, 0],
                y=c[:, 1],
                z=c[:, 2],
                mode="markers",
                marker={"color": COLLISION_COLOUR, "size": 14, "symbol": "x"},
                name="collision",
                hoverinfo="name",
            ),
            "collisions",
        )
    return traces


def _layer_title(scene: Scene, layer: str) -> str:
    ratio = _area_ratio(scene.vertices, scene.faces, scene.coverage[layer])
    text = f"{scene.title}<br><sup>{layer}: {100 * ratio:.1f} % of the believed area covered"
    if layer in scene.truth_coverage:
        truth = _area_ratio(scene.truth_vertices, scene.truth_faces, scene.truth_coverage[layer])
        text += f", {100 * truth:.1f} % of the true area"
    colours = (
        f"<span style='color:{COVERED_COLOUR}'>■</span> covered, "
        f"<span style='color:{UNCOVERED_COLOUR}'>■</span> not covered"
    )
    return f"{text} ({colours})</sup>"


def write_html(scene: Scene, path: str | Path) -> Path:
    """Write the scene as one self-contained HTML page (plotly.js inlined: works offline);
    return its path.

    The believed mesh is on the left, the truth (where known) on the right, each turnable and
    zoomable; the buttons switch the coverage layer both meshes are coloured by (the last
    ``after/any`` layer first, if there is one). Faces not covered are orange, covered blue; a
    truth face whose layer is unknown is grey. The re-observation's path is
    :data:`PATH_COLOUR`.

    Raises
    ------
    IsADirectoryError
        If ``path`` is a folder.
    ValueError
        If the scene has no coverage layer.
    """
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(
            errno.EISDIR, "is a folder; give the page's file name (e.g. view.html)", str(path)
        )
    layers = list(scene.coverage)
    if not layers:
        raise ValueError("Scene has no coverage layer to colour its mesh by")
    shown = "after/any" if "after/any" in layers else layers[0]
    truth = scene.has_truth

    def truth_intensity(layer: str) -> np.ndarray:
        if layer in scene.truth_coverage:
            return scene.truth_coverage[layer].astype(np.float32)
        return np.full(scene.truth_faces.shape[0], 0.5, np.float32)

    if truth:
        fig = make_subplots(
            rows=1,
            cols=2,
            specs=[[{"type": "scene"}, {"type": "scene"}]],
            subplot_titles=("believed mesh (reconstructed on site)", "ground truth"),
            horizontal_spacing=0.01,
        )
    else:
        fig = go.Figure()
    fig.add_trace(
        _mesh_trace(
            go,
            scene.vertices,
            scene.faces,
            scene.coverage[shown].astype(np.float32),
            "believed mesh",
            "scene",
        )
    )
    mesh_traces = [0]
    if truth:
        fig.add_trace(
            _mesh_trace(
                go,
                scene.truth_vertices,
                scene.truth_faces,
                truth_intensity(shown),
                "true mesh",
                "scene2",
            )
        )
        mesh_traces.append(1)
    for trace in _overlay_traces(go, scene, "scene", first=True):
        fig.add_trace(trace)
    if truth:
        for trace in _overlay_traces(go, scene, "scene2", first=False):
            fig.add_trace(trace)

    buttons = []
    for layer in layers:
        intensity = [scene.coverage[layer].astype(np.uint8).tolist()]
        if truth:
            known = layer in scene.truth_coverage
            intensity.append(
                scene.truth_coverage[layer].astype(np.uint8).tolist()
                if known
                else truth_intensity(layer).tolist()
            )
        buttons.append(
            {
                "label": layer.replace("/", " · "),
                "method": "update",
                "args": [{"intensity": intensity}, {"title.text": _layer_title(scene, layer)}]
                + [mesh_traces],
            }
        )
    view = {
        "aspectmode": "data",
        "camera": {"eye": {"x": -0.9, "y": -1.5, "z": 1.1}},
        "xaxis_title": "x (m)",
        "yaxis_title": "y (m)",
        "zaxis_title": "z (m)",
    }
    fig.update_layout(
        title={"text": _layer_title(scene, shown), "x": 0.01, "xanchor": "left"},
        scene=view,
        margin={"l": 0, "r": 0, "t": 130, "b": 0},
        legend={"orientation": "h", "x": 0.0, "y": 0.0, "yanchor": "top"},
        updatemenus=[
            {
                "type": "buttons",
                "direction": "right",
                "buttons": buttons,
                "active": layers.index(shown),
                "x": 1.0,
                "xanchor": "right",
                "y": 1.08,
                "yanchor": "bottom",
                "pad": {"r": 4, "t": 4},
                "showactive": True,
            }
        ],
    )
    if truth:
        fig.update_layout(scene2=view)
    with atomic_write(path) as tmp:
        fig.write_html(tmp, include_plotlyjs=True, full_html=True)
    return path


# -- a picture of the page ------------------------------------------------------------------------


def find_chromium() -> str | None:
    """The path of a Chromium on PATH (:data:`CHROMIUM_NAMES`), or None."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def screenshot(
    page: str | Path,
    png: str | Path,
    window_px: tuple[int, int] = (1600, 800),
    budget_ms: int = 15_000,
    timeout_s: float = 120.0,
) -> Path:
    """Render ``page`` in headless Chromium (:data:`CHROMIUM_FLAGS`) and write a PNG of it.

    Parameters
    ----------
    page : path
        An HTML file (:func:`write_html`'s).
    png : path
        Where the screenshot goes (its folder is created).
    window_px : (width, height)
    budget_ms : int
        Virtual time the page gets to load and draw before the picture.
    timeout_s : float
        Wall-clock bound on Chromium.

    Raises
    ------
    FileNotFoundError
        If ``page`` does not exist or no Chromium is on PATH.
    RuntimeError
        If Chromium fails or writes no picture (its error output is in the message).
    """
    page, png = Path(page).resolve(), Path(png)
    if not page.is_file():
        raise FileNotFoundError(errno.ENOENT, "no such page", str(page))
    chromium = find_chromium()
    if chromium is None:
        raise FileNotFoundError(
            errno.ENOENT,
            "no Chromium on PATH (Debian: apt-get install chromium)",
            " or ".join(CHROMIUM_NAMES),
        )
    png.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(png) as tmp:
        profile = tmp.with_suffix(".profile")
        try:
            run = subprocess.run(
                [
                    chromium,
                    *CHROMIUM_FLAGS,
                    f"--user-data-dir={profile}",
                    f"--window-size={window_px[0]},{window_px[1]}",
                    f"--virtual-time-budget={budget_ms}",
                    f"--screenshot={tmp.resolve()}",
                    page.as_uri(),
                ],
                capture_output=True,
                text=True,
                timeout=timeout_s,
                check=False,
            )
        finally:
            shutil.rmtree(profile, ignore_errors=True)
        if run.returncode != 0 or not tmp.is_file():
            raise RuntimeError(
                f"{chromium} did not screenshot {page} (exit {run.returncode}): "
                + run.stderr.strip()[-2000:]
            )
    return png
