"""The `replan` command: list and draw terrains, simulate a survey, run a mission, the demo."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import pandas as pd

RESULTS = Path("results")


def _terrain_table() -> pd.DataFrame:
    from replan import terrain as terrains

    rows = []
    for name in terrains.available():
        clock = time.perf_counter()
        t = terrains.load(name)
        build_s = time.perf_counter() - clock
        ext = t.extent_m
        rows.append(
            {
                "terrain": name,
                "faces": t.mesh.n_faces,
                "extent_x_m": round(float(ext[0]), 2),
                "extent_y_m": round(float(ext[1]), 2),
                "relief_m": round(float(ext[2]), 2),
                "area_m2": round(t.mesh.area, 1),
                "max_edge_m": round(float(t.mesh.edge_lengths.max()), 3),
                "build_s": round(build_s, 2),
                "description": t.description,
            }
        )
    return pd.DataFrame(rows)


def cmd_terrains(args: argparse.Namespace) -> int:
    table = _terrain_table()
    print(table.drop(columns="description").to_string(index=False))
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from replan import terrain as terrains
    from replan.plot import save_terrain_figure

    t = terrains.load(args.terrain, seed=args.seed)
    out = Path(args.out) if args.out else RESULTS / "terrains" / f"{t.name}.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    save_terrain_figure(t, out)
    print(f"wrote {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="replan", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("terrains", help="list the benchmark terrains")
    p.set_defaults(func=cmd_terrains)

    p = sub.add_parser("show", help="write a PNG of a terrain")
    p.add_argument("terrain")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="PNG path (default results/terrains/TERRAIN.png)")
    p.set_defaults(func=cmd_show)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (KeyError, ValueError) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"replan: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
