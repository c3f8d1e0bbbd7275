"""Benchmark the selection and ordering solvers on public instances against known optima.

(a) set cover on OR-Library scp41-scp45 (real and unit costs): HiGHS ILP vs greedy;
(b) TSP on TSPLIB EUC_2D instances: nearest neighbour, 2-opt/Or-opt, 2-opt/Or-opt then 3-opt
    with candidate lists, 3-opt, OR-Tools (guided local search, 5 s), PyVRP (seeds 0-4; its
    iteration budget, deterministic); then per method
    the mean and worst gap and the longest time over the instances of 76-299 nodes (the
    target: mean <= 1 %, worst <= 2 % in 5 s).

    python -m experiments.bench_solvers [--quick] [--out DIR]

The data live outside the project (``../shared/benchmarks`` from its root); without them the
script says so and exits with status 0.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

BENCHMARKS = Path(__file__).resolve().parents[2] / "shared" / "benchmarks"

#: Optimal costs of scp41-45 with their own costs, and the best known with unit costs.
SETCOVER_OPTIMA = {"scp41": 429, "scp42": 512, "scp43": 516, "scp44": 494, "scp45": 512}
SETCOVER_UNIT_BEST = {"scp41": 38, "scp42": 37, "scp43": 38, "scp44": 38, "scp45": 38}
#: Optimal tour lengths under TSPLIB's nint rounding.
TSP_OPTIMA = {
    "eil51": 426,
    "berlin52": 7542,
    "st70": 675,
    "kroA100": 21282,
    "kroC100": 20749,
    "kroD100": 21294,
    "kroE100": 22068,
    "pr107": 44303,
    "bier127": 118282,
    "pr136": 96772,
    "pr144": 58537,
    "ch150": 6528,
    "kroB150": 26130,
    "pr152": 73682,
    "d198": 15780,
    "pr264": 49135,
    "a280": 2579,
}
TSP_METHODS = ("nn", "2opt", "near3opt", "3opt", "ortools", "pyvrp")
#: Seeds of the seeded method (the others are deterministic, or time-limited).
TSP_SEEDS = (0, 1, 2, 3, 4)
#: The instance sizes the summary covers, and OR-Tools' limit there.
SUMMARY_NODES = (76, 299)
ORTOOLS_TIME_LIMIT_S = 5.0


def read_orlib_setcover(path: Path) -> tuple[sp.csr_matrix, np.ndarray]:
    """Read an OR-Library set covering file.

    Format: m (elements) n (sets); the n set costs; then per element the number of sets
    covering it followed by those sets (1-based).

    Returns
    -------
    S : (n_sets, n_elements) bool CSR
    costs : (n_sets,) float64
    """
    tokens = np.array(Path(path).read_text().split(), dtype=np.int64)
    n_elements, n_sets = int(tokens[0]), int(tokens[1])
    costs = tokens[2 : 2 + n_sets].astype(np.float64)
    p = 2 + n_sets
    sets, elements = [], []
    for e in range(n_elements):
        k = int(tokens[p])
        sets.append(tokens[p + 1 : p + 1 + k] - 1)
        elements.append(np.full(k, e))
        p += 1 + k
    rows, cols = np.concatenate(sets), np.concatenate(elements)
    S = sp.csr_matrix(  # noqa: N806
        (np.ones(rows.size, bool), (rows, cols)), shape=(n_sets, n_elements)
    )
    return S, costs


def read_tsplib(path: Path) -> np.ndarray:
    """(n, 2) float64: node coordinates of a TSPLIB EUC_2D file."""
    coords, in_section = [], False
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        if line.startswith("NODE_COORD_SECTION"):
            in_section = True
            continue
        if in_section:
            if not line or line.startswith("EOF"):
                break
            _, x, y = line.split()[:3]
            coords.append((float(x), float(y)))
        elif line.replace(" ", "").startswith("EDGE_WEIGHT_TYPE:"):
            kind = line.split(":", 1)[1].strip()
            if kind != "EUC_2D":
                raise ValueError(f"{path}: only EUC_2D is supported; got {kind}")
    return np.asarray(coords, np.float64)


def tsplib_distances(coords: np.ndarray) -> np.ndarray:
    """(n, n) float64: TSPLIB's EUC_2D distance, nint(euclidean) with nint(x) = int(x + 0.5)."""
    d = np.linalg.norm(coords[:, None] - coords[None], axis=2)
    return np.floor(d + 0.5)


def bench_setcover(folder: Path, names: list[str], time_limit_s: float):
    """One row per instance x cost kind x method."""
    import pandas as pd

    from planners.selection import set_cover

    rows = []
    for name in names:
        S, costs = read_orlib_setcover(folder / f"{name}.txt")  # noqa: N806
        for kind, c, known in (
            ("real", costs, SETCOVER_OPTIMA[name]),
            ("unit", None, SETCOVER_UNIT_BEST[name]),
        ):
            for method in ("greedy", "ilp"):
                began = time.perf_counter()
                r = set_cover(S, c, method=method, time_limit_s=time_limit_s)
                rows.append(
                    {
                        "instance": name,
                        "costs": kind,
                        "method": method,
                        "sets": r.selected.size,
                        "cost": r.cost,
                        "known": known,
                        "gap_to_known_%": round(100 * (r.cost - known) / known, 2),
                        "status": r.status,
                        "bound": round(r.bound, 2),
                        "gap_%": round(100 * r.gap, 2),
                        "time_s": round(time.perf_counter() - began, 3),
                    }
                )
    return pd.DataFrame(rows)


def bench_tsp(
    folder: Path,
    names: list[str],
    ortools_time_limit_s: float | None,
    methods: tuple[str, ...] = TSP_METHODS,
):
    """One row per instance x method (x seed for pyvrp); closed tours from node 0."""
    import pandas as pd

    from planners.ordering import order_views

    rows = []
    for name in names:
        c = tsplib_distances(read_tsplib(folder / f"{name}.tsp"))
        for method in methods:
            limit = ortools_time_limit_s if method == "ortools" else None
            for seed in TSP_SEEDS if method == "pyvrp" else (None,):
                began = time.perf_counter()
                r = order_views(
                    c, 0, method, return_to_start=True, time_limit_s=limit, seed=seed or 0
                )
                rows.append(
                    {
                        "instance": name,
                        "n": c.shape[0],
                        "method": method,
                        "seed": "" if seed is None else seed,
                        "cost": r.cost,
                        "optimal": TSP_OPTIMA[name],
                        "gap_%": round(100 * (r.cost - TSP_OPTIMA[name]) / TSP_OPTIMA[name], 2),
                        "status": r.status,
                        "time_s": round(time.perf_counter() - began, 3),
                    }
                )
    return pd.DataFrame(rows)


def tsp_summary(tsp):
    """Per method over the instances of :data:`SUMMARY_NODES` nodes: runs, mean and worst gap
    (%), longest time (s)."""
    lo, hi = SUMMARY_NODES
    mid = tsp[(tsp["n"] >= lo) & (tsp["n"] <= hi)]
    return (
        mid.groupby("method", sort=False)
        .agg(
            runs=("gap_%", "size"),
            mean_gap_pct=("gap_%", "mean"),
            worst_gap_pct=("gap_%", "max"),
            max_time_s=("time_s", "max"),
        )
        .round(2)
        .reset_index()
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer instances, short limits")
    parser.add_argument("--benchmarks", type=Path, default=BENCHMARKS, help="data folder")
    parser.add_argument("--out", type=Path, default=None, help="also write CSVs here")
    parser.add_argument(
        "--parts", nargs="+", choices=("setcover", "tsp"), default=["setcover", "tsp"]
    )
    parser.add_argument(
        "--methods",
        nargs="+",
        choices=TSP_METHODS,
        default=list(TSP_METHODS),
        help="the tour methods to run (default all)",
    )
    parser.add_argument(
        "--setcover-time-limit-s", type=float, default=None, help="HiGHS limit (10 s; quick 1 s)"
    )
    parser.add_argument(
        "--ortools-time-limit-s",
        type=float,
        default=None,
        help=f"guided local search limit (default {ORTOOLS_TIME_LIMIT_S:g} s; quick 1 s)",
    )
    args = parser.parse_args(argv)
    folder = args.benchmarks
    if not folder.is_dir():
        print(f"benchmark data not found at {folder}: nothing to run")
        return 0
    sc_limit = args.setcover_time_limit_s or (1.0 if args.quick else 10.0)
    or_limit = args.ortools_time_limit_s or (1.0 if args.quick else ORTOOLS_TIME_LIMIT_S)
    sc_names = ["scp41", "scp42"] if args.quick else list(SETCOVER_OPTIMA)
    sc_names = sc_names if "setcover" in args.parts else []
    tsp_names = ["eil51", "berlin52", "st70"] if args.quick else list(TSP_OPTIMA)
    sc_names = [n for n in sc_names if (folder / "setcover" / f"{n}.txt").is_file()]
    tsp_names = [n for n in tsp_names if (folder / "tsplib" / f"{n}.tsp").is_file()]
    tsp_names = tsp_names if "tsp" in args.parts else []

    from importlib.metadata import version

    print(
        f"host {platform.node()} ({platform.processor() or platform.machine()}), "
        f"python {platform.python_version()}, ortools {version('ortools')}, "
        f"highspy {version('highspy')}; set cover time limit {sc_limit} s, "
        f"pyvrp {version('pyvrp')}; OR-Tools time limit {or_limit} s"
    )
    tables = {}
    if sc_names:
        tables["setcover"] = bench_setcover(folder / "setcover", sc_names, sc_limit)
        print("\n## Set cover (OR-Library scp4x): cost vs known optimum / best known\n")
        print(tables["setcover"].to_string(index=False))
    else:
        print("no set cover instances found")
    if tsp_names:
        tables["tsp"] = bench_tsp(folder / "tsplib", tsp_names, or_limit, tuple(args.methods))
        print("\n## TSP (TSPLIB EUC_2D, closed tours): cost vs optimum\n")
        print(tables["tsp"].to_string(index=False))
        lo, hi = SUMMARY_NODES
        tables["tsp_summary"] = tsp_summary(tables["tsp"])
        print(f"\n## TSP summary over the instances of {lo}-{hi} nodes\n")
        print(tables["tsp_summary"].to_string(index=False))
    else:
        print("no TSPLIB instances found")
    if args.out is not None:
        from replan.atomic import atomic_write

        for name, table in tables.items():
            with atomic_write(args.out / f"{name}.csv") as tmp:
                table.to_csv(tmp, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
