"""Reproduce the paper's tank experiment (Table VI) with the `paper` planner on `tank`.

Rows, as in Table VI: *original* (the experiment: denoising too tight, M = 15), *denoising*
(denoising that performs well, M = 15) and *screening* (the original denoising, M = 6); phases
*initial* (after the lawn-mower survey), *re-observation* (the computed way points clipped to
the tank's limits, as the paper's "actual" way points were) and *simulation* (the computed way
points flown as computed). The paper's planner did not keep its way points inside the limits;
``enforce_limits=False`` reproduces that. Writes ``results/paper_tank/``: ``table.csv``,
``table.md``, and figures in the style of Figs. 19, 20 and 22.

The world is the ``tank`` error profile (:mod:`replan.errors`: dead-reckoning drift with a
registration error between the tracks of Table III's order, way-point acceptance, clear-water
strobe physics for criterion [a]) and the paper's three survey routes. The mesh is built at the
paper's resolution (:data:`PAPER_MESH`), inferred from section III-A: edges are split only
where a face would not fit in one image ("small enough to be captured in an image"), and the
criterion-[c] footprint of the downward camera at 2 m is 1.5 m x 1.9 m, so faces up to about
1 m; QEM decimation to about 1.5 k faces gives faces of that size on the tank's 82 m^2
(about 0.05 m^2 each, 40 per footprint). Finer meshes (0.3 m, ~8 k faces) make Algorithm 1's
threshold M meaningless (hundreds of faces per image) and fill the plan with floor strips.

Run: ``python -m experiments.paper_tank [--seed S] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import pandas as pd

import planners
from replan import terrain as terrains
from replan.mission import MissionConfig, MissionResult, observe_initial, run_mission
from replan.reconstruct import DecimateParams, NoiseParams, ReconstructParams
from replan.vehicle import TRI_TON

#: Table VI of the paper: (method, phase) -> (coverage, coverage of the forward camera).
PAPER_TABLE_VI = {
    ("original", "initial"): (0.73, 0.06),
    ("original", "re-observation"): (0.82, 0.16),
    ("original", "simulation"): (0.88, 0.20),
    ("denoising", "initial"): (0.70, 0.05),
    ("denoising", "re-observation"): (0.85, 0.20),
    ("screening", "re-observation"): (0.92, 0.24),
}

#: The experiment's denoising "was too tight" and removed parts of the walls (section VII):
#: a density filter that asks for many close neighbours drops the sparse returns on walls.
TIGHT_NOISE = NoiseParams(k_neighbours=16, std_ratio=0.5, radius_m=0.04, min_neighbours=12)

#: The paper's mesh resolution (see the module's docstring).
PAPER_MESH = {"decimate": DecimateParams(target_faces=1500), "max_edge_m": 1.0}

#: The world of the experiment.
PROFILE = "tank"

#: (method, min_cover M, noise parameters, [(phase, way point handling)])
VARIANTS = (
    ("original", 15, TIGHT_NOISE, [("re-observation", "clip"), ("simulation", "ignore_limits")]),
    ("denoising", 15, NoiseParams(), [("re-observation", "ignore_limits")]),
    ("screening", 6, TIGHT_NOISE, [("re-observation", "ignore_limits")]),
)

OUT = Path("results") / "paper_tank"


def run(seed: int = 0) -> tuple[pd.DataFrame, dict[str, MissionResult]]:
    """Run every variant; return the table and the missions by ``method/phase``."""
    tank = terrains.load("tank", seed=seed)
    rows, missions, surveys = [], {}, {}
    for method, min_cover, noise, phases in VARIANTS:
        base = MissionConfig(
            reconstruct=ReconstructParams(noise=noise, **PAPER_MESH),
            profile=PROFILE,
            survey_pattern="paper",
        )
        if noise not in surveys:  # the same survey and mesh serve variants that share them
            surveys[noise] = observe_initial(tank, TRI_TON, base, seed=seed)
            rows.append(_row(method, "initial", surveys[noise].report, surveys[noise].truth, None))
        onsite = surveys[noise]
        planner = planners.make("paper", min_cover=min_cover, enforce_limits=False)
        for phase, handling in phases:
            config = dataclasses.replace(base, waypoint_handling=handling)
            clock = time.perf_counter()
            mission = run_mission(tank, planner, TRI_TON, config, seed=seed, onsite=onsite)
            wall_s = time.perf_counter() - clock
            rows.append(
                _row(
                    method,
                    phase,
                    mission.rounds[0].report,
                    mission.rounds[0].truth,
                    mission,
                    wall_s,
                )
            )
            missions[f"{method}/{phase}"] = mission
    return pd.DataFrame(rows), missions


def _row(method, phase, report, truth, mission: MissionResult | None, wall_s: float = 0.0):
    paper = PAPER_TABLE_VI.get((method, phase), (float("nan"), float("nan")))
    row = {
        "method": method,
        "phase": phase,
        "paper_coverage": paper[0],
        "coverage": round(report.ratio, 3),
        "paper_coverage_forward": paper[1],
        "coverage_forward": round(report.ratio_by_camera["forward"], 3),
        "coverage_truth": round(truth.ratio, 3),
        "coverage_truth_forward": round(truth.ratio_by_camera["forward"], 3),
        "faces": report.n_faces,
        "profile": PROFILE,
    }
    if mission is not None:
        r = mission.rounds[0]
        row |= {
            "waypoints": r.plan.n_waypoints,
            "length_m": round(r.cost.length_m, 2),
            "turn_deg": round(float(r.cost.turn_rad * 180 / 3.141592653589793), 1),
            "duration_s": round(r.cost.duration_s, 1),
            "duration_flown_s": round(r.duration_flown_s, 1),
            "collided": r.collided,
            "forward_waypoints": sum(w.camera == "forward" for w in r.plan.waypoints),
            "calc_time_s": round(r.calc_time_s, 2),
        }
    return row


def write(table: pd.DataFrame, missions: dict[str, MissionResult], out: Path = OUT) -> None:
    from replan.plot import save_coverage_figure, save_plan_figure

    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "table.csv", index=False)
    (out / "table.md").write_text(_markdown(table))
    first = missions["original/re-observation"]
    save_coverage_figure(
        first.mesh,
        first.initial,
        out / "fig19_initial_coverage.png",
        title="after the initial survey (Fig. 19)",
    )
    save_coverage_figure(
        first.mesh,
        first.rounds[0].report,
        out / "fig22_reobservation.png",
        title="after re-observation, clipped way points (Fig. 22)",
    )
    save_plan_figure(
        first.mesh,
        first.plan,
        first.rounds[0].flown_poses,
        out / "fig20_waypoints.png",
        title="computed (blue) and clipped (red) way points (Fig. 20)",
    )


def _markdown(table: pd.DataFrame) -> str:
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in table.iterrows():
        lines.append("| " + " | ".join("" if pd.isna(v) else str(v) for v in r) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    table, missions = run(args.seed)
    write(table, missions, args.out)
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(table.to_string(index=False))
    print(f"\nwrote {args.out}/table.csv, table.md and figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
