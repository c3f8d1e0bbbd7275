"""The README's 3-D view: the tank mission of the paper's planner (profile ``tank``, the paper's
three-route survey, seed 0) drawn by :func:`replan.view.write_html`, and a screenshot of it in
headless Chromium.

Writes ``results/view/tank_paper.png``; with ``--page``, also ``results/view/tank_paper.html``
(plotly.js inlined, so it opens offline; about 6.5 MB, so it is not committed). Run::

    .venv/bin/python -m experiments.view_example

The same page by hand: ``replan mission --terrain tank --planner paper --profile tank
--survey paper --out DIR`` then ``replan view DIR``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from replan.validation import seed_arg

OUT = Path("results") / "view"
NAME = "tank_paper"
WINDOW_PX = (1600, 800)


def main(argv: list[str] | None = None) -> int:
    import planners
    from replan import terrain as terrains
    from replan.atomic import atomic_write
    from replan.mission import MissionConfig, run_mission
    from replan.vehicle import TRI_TON
    from replan.view import scene_from_mission, screenshot, write_html

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=seed_arg(), default=0)
    parser.add_argument("--out", default=str(OUT), help=f"folder (default {OUT})")
    parser.add_argument("--page", action="store_true", help="keep the page beside its screenshot")
    args = parser.parse_args(argv)
    out = Path(args.out)

    tank = terrains.load("tank", seed=args.seed)
    config = MissionConfig.paper(profile="tank")
    result = run_mission(tank, planners.make("paper"), TRI_TON, config, seed=args.seed)
    scene = scene_from_mission(result, tank, TRI_TON)
    with tempfile.TemporaryDirectory() as scratch:
        page = write_html(scene, Path(scratch) / f"{NAME}.html")
        png = screenshot(page, out / f"{NAME}.png", window_px=WINDOW_PX)
        size_mb = page.stat().st_size / 1e6
        print(f"wrote {png} ({scene.faces.shape[0]} believed faces, page {size_mb:.1f} MB)")
        if args.page:
            kept = out / f"{NAME}.html"
            with atomic_write(kept) as tmp:
                shutil.copyfile(page, tmp)
            print(f"wrote {kept}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
