"""Benchmark of the coverage evaluator: fast against the paper's brute force, then at scale.

Run ``python -m experiments.bench_coverage`` (or ``python experiments/bench_coverage.py``);
``--quick`` shrinks both parts to a few seconds. The scene is a bumpy heightmap of 12 m x 7 m
at about 5 m depth with a few steep mounds, imaged by both of Tri-TON's cameras from a
lawn-mower survey at 2 m altitude.
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import sys
import time
from pathlib import Path

import numpy as np

from replan.coverage import (
    Criteria,
    _candidate_cells,
    _face_grid,
    _pairs_passing_angles,
    evaluate,
    visibility,
)
from replan.geometry import camera_axes
from replan.images import Image
from replan.mesh import Mesh
from replan.terrain import Terrain, from_heightmap
from replan.vehicle import TRI_TON

SIZE_X_M, SIZE_Y_M = 12.0, 7.0
#: Runs of the fast evaluator in part 1, of which the best time counts.
REPEATS = 5


def bumpy_terrain(n_faces: int, seed: int = 0) -> Terrain:
    """A 12 m x 7 m heightmap around z = -5 m with about ``n_faces`` faces.

    Broad bumps, plus flat-topped rocks with near-vertical sides that occlude the floor and
    give the forward camera walls to see; the same shape at every resolution for a given seed.
    """
    rng = np.random.default_rng(seed)
    bumps = [
        (
            rng.uniform(0, SIZE_X_M),
            rng.uniform(0, SIZE_Y_M),
            rng.uniform(0.6, 1.5),
            rng.uniform(-0.3, 0.3),
        )
        for _ in range(25)
    ]
    rocks = [
        (
            rng.uniform(1, SIZE_X_M - 1),
            rng.uniform(1, SIZE_Y_M - 1),
            rng.uniform(0.3, 0.7),
            rng.uniform(0.8, 1.6),
        )
        for _ in range(16)
    ]
    spacing_m = np.sqrt(2.0 * SIZE_X_M * SIZE_Y_M / n_faces)
    nx = int(round(SIZE_X_M / spacing_m)) + 1
    ny = int(round(SIZE_Y_M / spacing_m)) + 1
    gx, gy = np.meshgrid(np.linspace(0, SIZE_X_M, nx), np.linspace(0, SIZE_Y_M, ny))
    z = np.full(gx.shape, -5.0)
    for cx, cy, sigma, height in bumps:
        z += height * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * sigma**2))
    for cx, cy, radius, height in rocks:
        z += height * np.exp(-((((gx - cx) ** 2 + (gy - cy) ** 2) / radius**2) ** 3))
    return from_heightmap(z, SIZE_X_M / (nx - 1), (0.0, 0.0), name=f"bumpy-{n_faces}")


def lawn_mower_poses(terrain: Terrain, n_poses: int, altitude_m: float = 2.0) -> np.ndarray:
    """(n_poses, 4) poses along 5 legs in x, alternating heading, at ``altitude_m``."""
    legs = 5
    per_leg = int(np.ceil(n_poses / legs))
    rows = []
    for j, y in enumerate(np.linspace(0.7, SIZE_Y_M - 0.7, legs)):
        x = np.linspace(0.5, SIZE_X_M - 0.5, per_leg)
        yaw = 0.0 if j % 2 == 0 else np.pi
        rows.append(
            np.column_stack(
                [
                    x if j % 2 == 0 else x[::-1],
                    np.full(per_leg, y),
                    np.zeros(per_leg),
                    np.full(per_leg, yaw),
                ]
            )
        )
    poses = np.vstack(rows)[:n_poses]
    poses[:, 2] = terrain.surface_z(poses[:, :2]) + altitude_m
    return poses


def _reference():
    path = Path(__file__).resolve().parents[1] / "tests" / "reference_coverage.py"
    spec = importlib.util.spec_from_file_location("reference_coverage", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def compare_with_brute_force(n_faces: int, n_poses: int) -> list[dict]:
    """Part 1: identical matrices, and the speed-up, per camera."""
    reference = _reference()
    terrain = bumpy_terrain(n_faces)
    poses = lawn_mower_poses(terrain, n_poses)
    rows = []
    for camera in TRI_TON.cameras:
        # best of a few runs: the fast times are milliseconds, easily blurred by other load
        cold_s = warm_s = np.inf
        for _ in range(REPEATS):
            fresh = Mesh(terrain.mesh.vertices, terrain.mesh.faces)
            t0 = time.perf_counter()
            fast = visibility(fresh, poses, camera)
            cold_s = min(cold_s, time.perf_counter() - t0)
            t0 = time.perf_counter()
            visibility(fresh, poses, camera)
            warm_s = min(warm_s, time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = reference.reference_visibility(terrain.mesh, poses, camera, margins=False)
        brute_s = time.perf_counter() - t0
        ambiguous = reference.reference_visibility(terrain.mesh, poses, camera).ambiguous
        differ = int((fast.toarray() != ref.visible).sum())
        assert differ == 0, f"{camera.name}: fast and brute force differ on {differ} pairs"
        rows.append(
            dict(
                camera=camera.name,
                faces=fresh.n_faces,
                poses=n_poses,
                visible=fast.nnz,
                occluded=int(ref.occluded.sum()),
                ambiguous=int(ambiguous.sum()),
                brute_s=brute_s,
                cold_s=cold_s,
                warm_s=warm_s,
            )
        )
    return rows


def profile_at_scale(n_faces: int, n_poses: int) -> tuple[list[dict], Terrain, np.ndarray]:
    """Part 2: time of each stage per camera on a fresh mesh (first call builds everything)."""
    terrain = bumpy_terrain(n_faces)
    poses = lawn_mower_poses(terrain, n_poses)
    mesh = Mesh(terrain.mesh.vertices, terrain.mesh.faces)
    criteria = Criteria()
    t0 = time.perf_counter()
    mesh.segments_blocked(np.zeros((1, 3)), np.ones((1, 3)))
    scene_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    grid = _face_grid(mesh, criteria.d_max_m)
    grid_s = time.perf_counter() - t0
    rows = [dict(stage="setup", camera="-", embree_scene_s=scene_s, face_grid_s=grid_s)]
    for camera in TRI_TON.cameras:
        axes = camera_axes(poses[:, 3], camera.depression_deg)
        _, cells = _candidate_cells(grid, poses, axes, criteria)
        t0 = time.perf_counter()
        r, f = _pairs_passing_angles(mesh, poses, axes, criteria)
        cull_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        blocked = mesh.segments_blocked(poses[r, :3], mesh.centres[f], 1e-3)
        cast_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        vis = visibility(mesh, poses, camera, criteria)
        total_s = time.perf_counter() - t0
        assert vis.nnz == int((~blocked).sum())
        rows.append(
            dict(
                stage="visibility",
                camera=camera.name,
                candidate_pairs=int(grid.counts[cells].sum()),
                rays=int(r.shape[0]),
                visible=vis.nnz,
                cull_s=cull_s,
                cast_s=cast_s,
                total_s=total_s,
            )
        )
    return rows, terrain, poses


def incremental(terrain: Terrain, poses: np.ndarray) -> dict:
    """evaluate() of a survey, then of survey + re-observation: from scratch or extending."""
    images = [
        Image(camera.name, pose, time_s=10.0 * i)
        for i, pose in enumerate(poses)
        for camera in TRI_TON.cameras
    ]
    k = int(0.8 * len(images))
    t0 = time.perf_counter()
    initial = evaluate(terrain.mesh, images[:k], TRI_TON)
    initial_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    scratch = evaluate(terrain.mesh, images, TRI_TON)
    scratch_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    extended = evaluate(terrain.mesh, images, TRI_TON, previous=initial)
    extended_s = time.perf_counter() - t0
    assert np.array_equal(scratch.first_image, extended.first_image)
    return dict(
        images=len(images),
        initial_images=k,
        initial_s=initial_s,
        all_from_scratch_s=scratch_s,
        all_extending_s=extended_s,
        ratio=scratch.ratio,
        **{f"ratio_{name}": v for name, v in scratch.ratio_by_camera.items()},
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, a few seconds")
    args = parser.parse_args(argv)
    small = (500, 20) if args.quick else (2000, 50)
    large = (20_000, 100) if args.quick else (200_000, 500)
    print(
        f"host {platform.node()} {platform.processor() or platform.machine()}, "
        f"python {sys.version.split()[0]}, numpy {np.__version__}"
    )

    print(f"\n1) fast vs brute force, ~{small[0]} faces x {small[1]} poses")
    print(
        f"{'camera':9} {'faces':>6} {'visible':>8} {'occluded':>8} {'ambig.':>6} "
        f"{'brute s':>8} {'fast cold s':>11} {'fast warm s':>11} {'speed-up':>12}"
    )
    compared = compare_with_brute_force(*small)
    both = {key: sum(r[key] for r in compared) for key in compared[0] if key != "camera"}
    both.update(camera="both", faces=compared[0]["faces"])
    for r in [*compared, both]:
        print(
            f"{r['camera']:9} {r['faces']:6d} {r['visible']:8d} {r['occluded']:8d} "
            f"{r['ambiguous']:6d} {r['brute_s']:8.2f} {r['cold_s']:11.4f} {r['warm_s']:11.4f} "
            f"{r['brute_s'] / r['cold_s']:6.0f}x/{r['brute_s'] / r['warm_s']:4.0f}x"
        )
    print("   matrices identical; speed-up cold/warm (cold: a fresh mesh, so the embree scene and")
    print("   the face grid are built in the timed call; warm: built already); fast times are the")
    print(f"   best of {REPEATS} runs, the brute force runs once")

    print(f"\n2) ~{large[0]} faces x {large[1]} poses, each pose with both cameras")
    rows, terrain, poses = profile_at_scale(*large)
    setup = rows[0]
    print(
        f"   setup: embree scene {setup['embree_scene_s']:.2f} s, "
        f"face grid {setup['face_grid_s']:.2f} s ({terrain.mesh.n_faces} faces)"
    )
    print(
        f"{'camera':9} {'candidates':>11} {'rays':>9} {'visible':>9} {'cull s':>7} "
        f"{'cast s':>7} {'total s':>8} {'cand./s':>9} {'cull %':>6} {'cast %':>6}"
    )
    total = setup["embree_scene_s"] + setup["face_grid_s"]
    for r in rows[1:]:
        share = r["cull_s"] + r["cast_s"]
        total += r["total_s"]
        print(
            f"{r['camera']:9} {r['candidate_pairs']:11d} {r['rays']:9d} {r['visible']:9d} "
            f"{r['cull_s']:7.2f} {r['cast_s']:7.2f} {r['total_s']:8.2f} "
            f"{r['candidate_pairs'] / r['total_s'] / 1e6:7.1f} M "
            f"{100 * r['cull_s'] / share:6.0f} {100 * r['cast_s'] / share:6.0f}"
        )
    print(f"   total, both cameras, setup included: {total:.2f} s")

    inc = incremental(terrain, poses)
    print(
        f"\n3) evaluate() {inc['initial_images']} images: {inc['initial_s']:.2f} s; all "
        f"{inc['images']}: {inc['all_from_scratch_s']:.2f} s from scratch, "
        f"{inc['all_extending_s']:.2f} s extending the first report (previous=...)"
    )
    print(
        f"   coverage {inc['ratio']:.3f} (forward {inc['ratio_forward']:.3f}, "
        f"downward {inc['ratio_downward']:.3f})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
