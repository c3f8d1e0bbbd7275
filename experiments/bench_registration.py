"""Benchmark the survey's track-to-track registration: how close its corrections come to the
drift the truth had, and what it does to believed and truth coverage.

Per terrain and seed, the `sea` survey (tracks spaced by criterion [c], the depth filter on)
is flown twice from the same seed, without and with ``register_survey``. The truth scores it
only here: the ideal correction of a window ending at t is -(e(t) - e(0)), e the estimate's
horizontal error (the survey's start is the map's frame). Printed: that ideal correction's
RMS (what applying nothing leaves), the RMS of the applied correction less it, the windows
fixed, the registration's time, and the coverage of the survey's images, believed and true,
without and with it.

Run: ``replan bench registration [--terrains tank rough vents] [--seeds 0 1]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np
import pandas as pd

from replan.validation import seed_arg


def measure(terrain_name: str, seed: int) -> dict:
    from replan import terrain as terrains
    from replan.mission import MissionConfig, observe_initial
    from replan.navigation import NavigationParams, register_survey
    from replan.survey import _travelled_m
    from replan.vehicle import TRI_TON

    terrain = terrains.load(terrain_name, seed)
    base = MissionConfig(profile="sea", survey_pattern="credited")
    plain = observe_initial(
        terrain, TRI_TON, base.replace(navigation=NavigationParams.aided()), seed
    )
    on = base.replace(navigation=NavigationParams.aided(register_survey=True))
    registered = observe_initial(terrain, TRI_TON, on, seed)
    # the same survey's log registered again, timed, and scored against the truth
    s, f = plain.survey, plain.survey.flight
    error = f.estimate[:, 1:3] - f.trajectory[:, 1:3]
    travelled = np.interp(s.point_time_s, f.estimate[:, 0], _travelled_m(f.estimate[:, 1:3]))
    clock = time.perf_counter()
    reg = register_survey(
        s.points, s.point_time_s, travelled, on.profile, on.navigation, seed, s.point_track
    )
    seconds = time.perf_counter() - clock
    at = np.column_stack(
        [np.interp(reg.window_time_s, f.estimate[:, 0], error[:, k]) for k in range(2)]
    )
    ideal = -(at - error[0])
    return {
        "terrain": terrain_name,
        "seed": seed,
        "nothing applied (m)": float(np.sqrt((ideal**2).sum(axis=1).mean())),
        "applied - ideal (m)": float(np.sqrt(((reg.offsets[:, :2] - ideal) ** 2).sum(1).mean())),
        "windows fixed": f"{reg.n_ok}/{len(reg.fixes)}",
        "registration (s)": seconds,
        "believed": plain.report.ratio,
        "believed, registered": registered.report.ratio,
        "truth": plain.truth.ratio,
        "truth, registered": registered.truth.ratio,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="replan bench registration", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--terrains", nargs="+", default=["tank", "rough", "vents"])
    parser.add_argument("--seeds", nargs="+", type=seed_arg("seeds"), default=[0, 1])
    args = parser.parse_args(argv)
    rows = [measure(t, s) for t in args.terrains for s in args.seeds]
    with pd.option_context("display.width", 220, "display.max_columns", 20):
        print(pd.DataFrame(rows).round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
