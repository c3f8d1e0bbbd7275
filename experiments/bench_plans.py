"""Every planner's plan on the invariant suite's scenes, as digests: the check that a change
which claims "behaviour unchanged" (a redesign, a speed-up) plans exactly what it did.

Each registered planner plans on `tank` (reconstructed) and `vents` (the ground truth), with
the invariant suite's cheap parameters (tests/test_planner_invariants.py) and the suite's
budget of :data:`BUDGET_S` (no plan reaches it, so neither a digest nor a check depends on the
machine's speed or load: at 10 s, ``ilp+ortools+ompl+refine`` on ``vents`` did, on CI);
a plan's digest is the SHA-256 of its way points (pose, camera, claimed faces) and legs. The
committed digests are ``results/plans/digests.json``; the default run compares against them
and exits 1 on any difference, ``--write`` records the current ones with the CPU they were
planned on (:func:`cpu`).

The digests are exact, so they hold on the kind of CPU that recorded them: on 2026-12-22 every
``vents-truth`` plan of 7b1290e, the commit that recorded the digests on another machine,
differed from its digest on an AVX2-only AMD EPYC with the same packages (likely the
libraries' vector code, which they pick by the CPU's instruction sets, not traced). On another
CPU the check is ``--against REV``: the plans of the code at git revision REV, planned on this
machine in a worktree of their own, against the current code's.

Run: ``replan bench plans [--write] [--against REV] [--planners NAME ...]``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import planners
from replan.mission import MissionConfig, observe_initial
from replan.planning import Plan, PlanningProblem
from replan.terrain import load
from replan.vehicle import TRI_TON

DIGESTS = Path("results") / "plans" / "digests.json"
#: The planning budget of the digests' plans, seconds: far above what any takes (12 s at most).
BUDGET_S = 120.0
#: Scenes: name -> (terrain, plan on the ground truth), as the invariant suite's.
SCENES = {"tank": ("tank", False), "vents-truth": ("vents", True)}
_FAST = {"ordering_solution_limit": 20, "selection_time_limit_s": 5.0}
#: The invariant suite's cheap parameters.
PARAMS: dict[str, dict] = {
    "paper": {"min_cover": 6},
    "greedy+ortools": _FAST,
    "ilp+3opt": _FAST,
    "ilp+ortools": _FAST,
    "ilp+ortools+ompl": _FAST,
    "ilp+ortools+ompl+refine": _FAST,
}


def digest(plan: Plan) -> str:
    """SHA-256 of what a plan would fly: way points (pose, camera, faces) and legs, exactly."""
    h = hashlib.sha256()
    for w in plan.waypoints:
        h.update(np.asarray(w.pose, np.float64).tobytes())
        h.update(w.camera.encode())
        h.update(np.asarray(w.faces, np.int64).tobytes())
    for leg in plan.legs:
        h.update(np.asarray(leg, np.float64).tobytes())
    return h.hexdigest()


def cpu() -> str:
    """The CPU's model and the instruction sets that libraries pick their vector code by, e.g.
    ``AMD EPYC (avx2 fma sse4_2)``."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                model = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
    except OSError:
        pass
    isa = [f for f in ("avx512f", "avx2", "fma", "sse4_2", "asimd") if f in flags]
    return f"{model} ({' '.join(isa)})" if isa else model


def digests_at(rev: str, names: list[str]) -> dict[str, dict[str, str]]:
    """The digests of the code at git revision ``rev``, planned on this machine: ``--write``
    run in a temporary worktree of the revision, in a process of its own."""
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory(prefix="bench-plans-") as tmp:
        tree = Path(tmp) / "tree"
        added = subprocess.run(
            ["git", "worktree", "add", "--detach", str(tree), rev],
            cwd=repo,
            capture_output=True,
            text=True,
        )
        if added.returncode != 0:
            raise ValueError(f"--against {rev!r}: git worktree add failed: {added.stderr.strip()}")
        try:
            env = os.environ | {"PYTHONPATH": str(tree)}
            command = [sys.executable, "-m", "experiments.bench_plans", "--write"]
            subprocess.run([*command, "--planners", *names], cwd=tree, env=env, check=True)
            return json.loads((tree / DIGESTS).read_text())
        finally:
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(tree)], cwd=repo, check=False
            )


def onsite(scene: str, time_limit_s: float = BUDGET_S):
    """(terrain, mission config, what the calculation phase knows) of a scene, seed 0."""
    terrain_name, on_truth = SCENES[scene]
    terrain = load(terrain_name, seed=0)
    config = MissionConfig.paper(plan_on_truth=on_truth, planner_time_limit_s=time_limit_s)
    return terrain, config, observe_initial(terrain, TRI_TON, config, seed=0)


def problem(scene: str, time_limit_s: float = BUDGET_S) -> PlanningProblem:
    """The scene's planning problem (the invariant suite's, and the stage checks')."""
    terrain, config, known = onsite(scene, time_limit_s)
    return PlanningProblem(
        mesh=known.mesh,
        report=known.report,
        vehicle=TRI_TON,
        start=known.start,
        criteria=config.criteria,
        limits=terrain.limits(TRI_TON),
        time_limit_s=config.planner_time_limit_s,
    )


def digests(names: list[str]) -> dict[str, dict[str, str]]:
    """scene -> planner -> digest, printing each plan's summary as it goes."""
    out: dict[str, dict[str, str]] = {}
    for scene in SCENES:
        p = problem(scene, BUDGET_S)
        out[scene] = {}
        for name in names:
            clock = time.perf_counter()
            plan = planners.make(name, **PARAMS.get(name, {})).plan(p, seed=0)
            out[scene][name] = digest(plan)
            print(
                f"{scene:12s} {name:25s} {plan.n_waypoints:3d} way points "
                f"{plan.status:10s} {time.perf_counter() - clock:6.1f} s"
            )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"record the digests in {DIGESTS}")
    parser.add_argument(
        "--against",
        metavar="REV",
        help="compare with the plans of the code at this git revision, planned on this machine",
    )
    parser.add_argument("--planners", nargs="+", default=planners.available())
    args = parser.parse_args(argv)
    unknown = sorted(set(args.planners) - set(planners.available()))
    if unknown:
        parser.error(f"unknown planners {unknown}; known: {', '.join(planners.available())}")
    if args.write and args.against:
        parser.error("--write records this code's digests; --against compares; give one")
    if not (args.write or args.against or DIGESTS.is_file()):
        print(f"no committed digests at {DIGESTS}; run with --write to record them")
        return 1
    here = cpu()
    print(f"cpu: {here}")
    reference = None
    if args.against:
        print(f"planning at {args.against} on this machine")
        reference = digests_at(args.against, args.planners)
        print("planning with the current code")
    now = digests(args.planners)
    if args.write:
        DIGESTS.parent.mkdir(parents=True, exist_ok=True)
        DIGESTS.write_text(json.dumps(now | {"cpu": here}, indent=1, sort_keys=True) + "\n")
        print(f"wrote {DIGESTS}")
        return 0
    if reference is None:
        reference = json.loads(DIGESTS.read_text())
    label = args.against or str(DIGESTS)
    changed = [
        f"{scene}/{name}"
        for scene, plans in now.items()
        for name, d in plans.items()
        if reference.get(scene, {}).get(name) != d
    ]
    if changed:
        print(f"{len(changed)} plans differ from {label}: {', '.join(changed)}")
        recorded = reference.get("cpu")
        if not args.against and recorded != here:
            print(
                f"the digests were recorded on {recorded or 'an unrecorded cpu'}, this is {here}: "
                "exact digests hold on one kind of CPU; compare with a commit on this machine "
                "(--against REV)"
            )
        return 1
    print(f"every plan equals {label}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
