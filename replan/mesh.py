"""An immutable triangle mesh with cached geometry and an embree ray-casting scene."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from functools import cached_property

import numpy as np
import trimesh

__all__ = ["Mesh", "EmbreeUnavailableError", "DEGENERATE_AREA_M2"]

#: Faces with less area than this are degenerate (a 1 mm x 1 mm right triangle is 5e-7 m^2).
DEGENERATE_AREA_M2 = 1e-9


class EmbreeUnavailableError(RuntimeError):
    """Raised when the embree ray caster (package ``embreex``) cannot be imported."""


def _embree():
    try:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except ImportError as exc:  # pragma: no cover - exercised only on a broken install
        raise EmbreeUnavailableError(
            "replan needs embree ray casting (pip install embreex); the pure-Python caster "
            "is about 100x slower and is deliberately not used as a fallback"
        ) from exc
    return rtcore_scene, TriangleMesh


class Mesh:
    """Immutable triangle mesh.

    Parameters
    ----------
    vertices : (V, 3) float64
        Vertex positions, metres, world frame (z up).
    faces : (F, 3) int64
        Vertex indices per face, counter-clockwise seen from the side the normal points to.

    Raises
    ------
    ValueError
        On an empty mesh, non-finite vertices, faces that are not (F, 3) or index out of range.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        v = np.array(vertices, dtype=np.float64)
        f = np.array(faces)
        if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
            raise ValueError(f"vertices must be a non-empty (V, 3) array; got shape {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise ValueError(f"faces must be a non-empty (F, 3) array; got shape {f.shape}")
        if not np.issubdtype(f.dtype, np.integer):
            if not np.all(np.mod(f, 1) == 0):
                raise ValueError("faces must hold integer vertex indices")
        f = f.astype(np.int64)
        bad_v = ~np.isfinite(v).all(axis=1)
        if bad_v.any():
            i = int(np.flatnonzero(bad_v)[0])
            raise ValueError(
                f"{int(bad_v.sum())} vertices are not finite; first is vertex {i}: {v[i].tolist()}"
            )
        if f.min() < 0 or f.max() >= v.shape[0]:
            bad = int(f.min()) if f.min() < 0 else int(f.max())
            raise ValueError(f"face index {bad} is out of range for {v.shape[0]} vertices")
        v.setflags(write=False)
        f.setflags(write=False)
        self._vertices = v
        self._faces = f

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_trimesh(cls, tm: trimesh.Trimesh) -> Mesh:
        """Wrap a :class:`trimesh.Trimesh` (its vertices and faces are copied)."""
        return cls(np.asarray(tm.vertices), np.asarray(tm.faces))

    def to_trimesh(self) -> trimesh.Trimesh:
        """A :class:`trimesh.Trimesh` with the same vertices and faces (no processing)."""
        return trimesh.Trimesh(self._vertices.copy(), self._faces.copy(), process=False)

    # -- data ---------------------------------------------------------------------------------
    @property
    def vertices(self) -> np.ndarray:
        """(V, 3) float64, read-only."""
        return self._vertices

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) int64, read-only."""
        return self._faces

    @property
    def n_faces(self) -> int:
        return int(self._faces.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self._vertices.shape[0])

    def __reduce__(self):
        """Pickled as its vertices and faces: the caches (an embree scene among them, which
        does not pickle) are rebuilt where the mesh is used, e.g. in another process."""
        return (Mesh, (self._vertices, self._faces))

    def __repr__(self) -> str:
        return f"Mesh({self.n_vertices} vertices, {self.n_faces} faces, area {self.area:.2f} m^2)"

    @cached_property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) float64: the three vertex positions of each face."""
        return _readonly(self._vertices[self._faces])

    @cached_property
    def centres(self) -> np.ndarray:
        """(F, 3) float64: face centroids."""
        return _readonly(self.triangles.mean(axis=1))

    @cached_property
    def _cross(self) -> np.ndarray:
        t = self.triangles
        return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])

    @cached_property
    def areas(self) -> np.ndarray:
        """(F,) float64: face areas, m^2."""
        return _readonly(0.5 * np.linalg.norm(self._cross, axis=1))

    @cached_property
    def area(self) -> float:
        """Total surface area, m^2."""
        return float(self.areas.sum())

    @cached_property
    def normals(self) -> np.ndarray:
        """(F, 3) float64: unit face normals from the winding (zero for degenerate faces)."""
        norm = np.linalg.norm(self._cross, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            n = np.where(norm > 0, self._cross / np.where(norm > 0, norm, 1.0), 0.0)
        return _readonly(n)

    @cached_property
    def degenerate(self) -> np.ndarray:
        """(F,) bool: faces with area under :data:`DEGENERATE_AREA_M2`."""
        return _readonly(self.areas < DEGENERATE_AREA_M2)

    @cached_property
    def edges(self) -> np.ndarray:
        """(E, 2) int64: unique undirected edges, each sorted (low, high)."""
        e = np.sort(self._faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        return _readonly(np.unique(e, axis=0))

    @cached_property
    def edge_lengths(self) -> np.ndarray:
        """(E,) float64: lengths of :attr:`edges`, m."""
        e = self.edges
        return _readonly(np.linalg.norm(self._vertices[e[:, 0]] - self._vertices[e[:, 1]], axis=1))

    @property
    def max_edge_m(self) -> float:
        """Length of the longest edge, m (from the faces' edges: no :attr:`edges` needed, whose
        de-duplication takes seconds on a field site's mesh)."""
        t = self.triangles
        return float(np.linalg.norm(t - np.roll(t, 1, axis=1), axis=2).max())

    @cached_property
    def face_adjacency(self) -> np.ndarray:
        """(A, 2) int64: pairs of faces that share an edge."""
        return _readonly(np.asarray(self.to_trimesh().face_adjacency, dtype=np.int64))

    @cached_property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: axis-aligned minimum and maximum corner."""
        return _readonly(np.stack([self._vertices.min(axis=0), self._vertices.max(axis=0)]))

    # -- derived meshes -----------------------------------------------------------------------
    def subdivided(self, max_edge_m: float) -> Mesh:
        """A mesh covering the same surface with no edge longer than ``max_edge_m``."""
        if not np.isfinite(max_edge_m) or max_edge_m <= 0:
            raise ValueError(f"max_edge_m must be a positive finite length; got {max_edge_m}")
        v, f = trimesh.remesh.subdivide_to_size(self._vertices, self._faces, max_edge=max_edge_m)
        return Mesh(v, f)

    def without_faces(self, drop: np.ndarray) -> Mesh:
        """A mesh without the faces where ``drop`` (F,) bool is true; unused vertices removed."""
        keep = ~np.asarray(drop, dtype=bool)
        if not keep.any():
            raise ValueError("dropping every face would leave an empty mesh")
        used, inverse = np.unique(self._faces[keep], return_inverse=True)
        return Mesh(self._vertices[used], inverse.reshape(-1, 3))

    # -- ray casting --------------------------------------------------------------------------
    @cached_property
    def _scene(self):
        rtcore_scene, triangle_mesh = _embree()
        scene = rtcore_scene.EmbreeScene()
        # embree works in float32: shift to the mesh's centre so precision is spent on the
        # terrain's extent, not on its distance from the origin.
        tri = (self.triangles - self._origin).astype(np.float32)
        triangle_mesh(scene, tri)
        return scene

    @cached_property
    def _origin(self) -> np.ndarray:
        return self.bounds.mean(axis=0)

    def below(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The first face straight below each point and its distance, the altitude a DVL
        measures: ``first_hit`` of rays cast along -z (face -1 and inf where nothing lies
        beneath)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        return self.first_hit(p, np.broadcast_to(np.array([0.0, 0.0, -1.0]), p.shape))

    def beneath_surface(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: each point lies under the surface, inside the terrain: the first face
        straight above it is seen from its back (its normal points up, away from the point).
        Under an overhang the roof is seen from its front, so a cave is not "beneath"."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        face, _ = self.first_hit(p, np.broadcast_to(np.array([0.0, 0.0, 1.0]), p.shape))
        inside = face >= 0
        inside[inside] = self.normals[face[inside], 2] > 0
        return inside

    def first_hit(
        self, origins: np.ndarray, directions: np.ndarray, max_dist_m: np.ndarray | float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays and return the first face each one hits.

        Parameters
        ----------
        origins, directions : (n, 3) float64
            Directions need not be unit; distances are along the unit direction.
        max_dist_m : float or (n,) float64
            Hits farther than this are ignored.

        Returns
        -------
        face : (n,) int64, -1 where the ray hits nothing.
        dist_m : (n,) float64, inf where the ray hits nothing.

        Rays are cast in parts (:meth:`_in_parts`; each ray's answer is its own).
        """
        origins = np.asarray(origins, np.float64).reshape(-1, 3)
        directions = np.asarray(directions, np.float64).reshape(-1, 3)
        if origins.shape != directions.shape:
            raise ValueError(
                f"origins {origins.shape} and directions {directions.shape} differ in shape"
            )
        n = origins.shape[0]
        limit = np.broadcast_to(np.asarray(max_dist_m, np.float64), (n,))
        face = np.empty(n, np.int64)
        dist = np.empty(n)

        def cast(part: slice) -> None:
            face[part], dist[part] = self._first_hit(
                origins[part], directions[part], limit[part], part.start
            )

        self._in_parts(n, cast)
        return face, dist

    def _in_parts(self, n: int, cast) -> None:
        """Call ``cast(part)`` for slices ``part`` covering rays 0..n-1: parts of at most
        :data:`RAY_CHUNK` rays, so the working memory stays bounded however many there are,
        and as many as :data:`RAY_THREADS` at once when there are at least
        :data:`RAYS_PER_THREAD` per thread (embree and numpy's array work release the GIL: 4 M
        rays on field20 took 1.71 s on one thread, 1.04 s on two). A part's error is raised."""
        size = min(RAY_CHUNK, max(RAYS_PER_THREAD, -(-n // RAY_THREADS)))
        parts = [slice(lo, min(lo + size, n)) for lo in range(0, n, size)]
        if len(parts) > 1 and RAY_THREADS > 1:
            _ = self._scene, self._cross, self.triangles  # built before the threads share them
            with ThreadPoolExecutor(min(RAY_THREADS, len(parts))) as pool:
                list(pool.map(cast, parts))
        else:
            for part in parts:
                cast(part)

    def _first_hit(
        self, origins: np.ndarray, directions: np.ndarray, max_dist_m: np.ndarray, first: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`first_hit` on one part of the rays, the first being ray ``first``."""
        o, d = self._rays(origins, directions, first)
        if o.shape[0] == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        dists = np.minimum(max_dist_m, 1e30).astype(np.float32)
        out = self._scene.run(o, d, dists=dists, output=1)
        face = out["primID"].astype(np.int64)
        dist = np.full(face.shape, np.inf)
        hit = face >= 0
        # embree's float32 distance is refined in float64 on the plane of the face it hit
        struck = face[hit]
        n = self._cross[struck]
        o64 = origins[hit]
        d64 = d[hit].astype(np.float64)
        d64 /= np.linalg.norm(d64, axis=1, keepdims=True)
        num = np.einsum("ij,ij->i", n, self.triangles[struck, 0] - o64)
        den = np.einsum("ij,ij->i", n, d64)
        with np.errstate(divide="ignore", invalid="ignore"):
            exact = num / den
        dist[hit] = np.where(np.isfinite(exact), exact, out["tfar"][hit])
        return face, dist

    def segments_blocked(
        self, starts: np.ndarray, ends: np.ndarray, tolerance_m: float = 1e-3
    ) -> np.ndarray:
        """Whether each segment start -> end meets a face before ``tolerance_m`` short of its end.

        Parameters
        ----------
        starts, ends : (n, 3) float64

        Returns
        -------
        (n,) bool
        """
        starts = np.asarray(starts, np.float64).reshape(-1, 3)
        ends = np.asarray(ends, np.float64).reshape(-1, 3)
        if starts.shape != ends.shape:
            raise ValueError(f"starts {starts.shape} and ends {ends.shape} differ in shape")
        out = np.zeros(starts.shape[0], bool)

        def cast(part: slice) -> None:
            vec = ends[part] - starts[part]
            length = np.linalg.norm(vec, axis=1)
            o, d = self._rays(starts[part], vec, part.start)
            tfar = np.maximum(length - tolerance_m, 0.0).astype(np.float32)
            hit = self._scene.run(o, d, dists=tfar, query="OCCLUDED")
            out[part] = (np.asarray(hit) != -1) & (length > tolerance_m)

        self._in_parts(starts.shape[0], cast)
        return out

    def _rays(
        self, origins: np.ndarray, directions: np.ndarray, first: int = 0
    ) -> tuple[np.ndarray, np.ndarray]:
        """float32 rays relative to the scene's origin, unit directions; ``first``: the index of
        the first ray among all, for the errors."""
        o = np.asarray(origins, np.float64).reshape(-1, 3)
        d = np.asarray(directions, np.float64).reshape(-1, 3)
        if o.shape != d.shape:
            raise ValueError(f"origins {o.shape} and directions {d.shape} differ in shape")
        if not (np.isfinite(o).all() and np.isfinite(d).all()):
            bad = ~(np.isfinite(o).all(axis=1) & np.isfinite(d).all(axis=1))
            raise ValueError(
                f"ray origins and directions must be finite; ray {first + int(np.argmax(bad))} "
                "is not"
            )
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        if (norm == 0).any():
            raise ValueError(f"ray {first + int(np.argmax(norm[:, 0] == 0))} has a zero direction")
        return (o - self._origin).astype(np.float32), (d / norm).astype(np.float32)


#: Rays cast per call of the ray caster by :meth:`Mesh.first_hit` (2^20: about 60 MB of
#: working arrays).
RAY_CHUNK = 1 << 20
#: Threads rays are cast on at once (:meth:`Mesh._in_parts`): the cores this process may use.
RAY_THREADS = (
    len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
)
#: Rays per thread below which a second thread costs more than it saves.
RAYS_PER_THREAD = 200_000


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
