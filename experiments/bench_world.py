"""What the honest world costs, side by side in one process on ``tank``: the coverage evaluator
with criterion [a]'s physics on against off (and the share of pairs it removes), and the hull's
exact clearance (python-fcl) against the reference point's.

Run: ``python -m experiments.bench_world [--repeats N]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from replan import terrain as terrains
from replan.clearance import ClearanceField
from replan.coverage import Criteria, evaluate
from replan.imaging import CLEAR_TANK, DEEP_SEA
from replan.survey import lawnmower, simulate_survey
from replan.vehicle import TRI_TON


def _best_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        clock = time.perf_counter()
        fn()
        times.append(time.perf_counter() - clock)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    tank = terrains.load("tank")
    log = simulate_survey(tank, TRI_TON, lawnmower(tank, TRI_TON), seed=0)
    plain = Criteria()
    off_s = _best_s(lambda: evaluate(tank.mesh, log.images, TRI_TON, plain), args.repeats)
    pairs = evaluate(tank.mesh, log.images, TRI_TON, plain).visibility.nnz
    for name, imaging in (("clear tank", CLEAR_TANK), ("deep sea", DEEP_SEA)):
        lit = dataclasses.replace(plain, imaging=imaging)
        on_s = _best_s(lambda c=lit: evaluate(tank.mesh, log.images, TRI_TON, c), args.repeats)
        kept = evaluate(tank.mesh, log.images, TRI_TON, lit).visibility.nnz
        print(
            f"evaluate, {name} physics: {on_s * 1e3:.1f} ms against {off_s * 1e3:.1f} ms off "
            f"({on_s / off_s:.2f}x); removes {1 - kept / pairs:.1%} of {pairs} (image, face) pairs"
        )
    rng = np.random.default_rng(0)
    n = 2000
    poses = np.column_stack(
        [
            rng.uniform(0.5, 11.5, n),
            rng.uniform(-3.0, 3.0, n),
            rng.uniform(-4.5, -3.5, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    field = ClearanceField(tank.mesh)
    field.hull_clearance(TRI_TON.hull, poses[:1])  # build the hierarchy outside the timing
    field.distance(poses[:1, :3])
    hull_s = _best_s(lambda: field.hull_clearance(TRI_TON.hull, poses), args.repeats)
    point_s = _best_s(lambda: field.distance(poses[:, :3]), args.repeats)
    print(
        f"clearance of {n} poses 0.5-1.5 m above the floor: hull (exact) {hull_s:.2f} s, "
        f"reference point {point_s:.2f} s ({hull_s / point_s:.1f}x)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
