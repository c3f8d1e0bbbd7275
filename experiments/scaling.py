"""Scaling: wall-clock time of each on-site stage against the mesh's face count, log-log.

The true surface is one rough fBm heightmap over the tank's area (the same shape at every
resolution: a fixed coarse fBm, resampled by a bicubic spline), triangulated at increasing
resolution from about 1k to 200k faces. At each size the lawn-mower survey is flown over it and

* ``evaluate``: the coverage evaluation of the survey's images on that mesh;
* ``paper`` and ``ilp+ortools``: their stages (view points, selection, ordering) planning for
  the faces the survey left uncovered, on that mesh (the planner is given the true mesh, so
  the size is exactly the one asked for);
* ``reconstruct``: the reconstruction from a cloud sampled on the surface, dense enough (and
  with thinning and triangulation cells fine enough) that the mesh it builds has about that
  many faces; it is plotted against the faces it built.

Each series gets a power law t = a F^k fitted by least squares on log t against log F (times
under :data:`MIN_FIT_TIME_S` are left out: they are timer noise), and a second one over the
larger half of the sizes, where fixed costs no longer hide the growth. A planner
whose planning time passes ``--planner-budget-s`` at one size is not run at the larger sizes
(the output says so).
Writes ``results/scaling/``: ``scaling.csv`` (one row per size, component and stage),
``scaling.png`` and ``exponents.md``.

``--field``: the field sites instead (:func:`replan.benchmark_terrains.build_field` at sides of
:data:`FIELD_SIDES`, 20-100 m, 26 k-594 k true faces), each through the mission's own
calculation phase as ``compare`` runs it on a field site: the `sea` survey at
:data:`FIELD_SURVEY_ALTITUDE_M` (simulated: ``survey``), the reconstruction (its returns
thinned as they were logged), the evaluation and every stage of ``paper`` and of
:data:`FIELD_CONTENDER`, each with the default planning budget, plotted and fitted against the
true faces; and the process's peak memory over each site's calculation phase. Writes
``results/scaling/field/``.

Run: ``replan experiment scaling [--quick] [--field]`` (``--replot``: redo the fits, figure and
``exponents.md`` from an existing ``scaling.csv``).
"""

from __future__ import annotations

import argparse
import multiprocessing
import platform
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.interpolate import RectBivariateSpline
from tqdm import tqdm

import planners
from experiments import store
from replan.benchmark_terrains import TANK_BOUNDS_XY_M, _fbm
from replan.coverage import Criteria, evaluate
from replan.planning import PlanningProblem
from replan.reconstruct import (
    NoiseParams,
    ReconstructParams,
    ThinParams,
    TriangulateParams,
    reconstruct_mesh_timed,
    sample_surface,
)
from replan.survey import lawnmower, simulate_survey
from replan.terrain import Terrain, heightmap_mesh
from replan.validation import Integer, Real, arg_type, seed_arg
from replan.vehicle import TRI_TON

OUT = Path("results") / "scaling"
#: Target face counts of the default run and of ``--quick``.
SIZES = (1_000, 2_000, 5_000, 10_000, 20_000, 50_000, 100_000, 200_000)
QUICK_SIZES = (1_000, 3_000, 10_000)
#: ``--sizes``: a heightmap of fewer faces has no interior to survey; memory and time grow with
#: the faces (the reconstruction's cloud is sampled densely enough to build that many), so
#: sizes are capped at a few times the default run's largest.
SIZE_RANGE = Integer(100, 500_000)
#: ``--planner-budget-s``: positive, at most a day.
BUDGET_RANGE_S = Real(0.0, 86_400.0, closed="right")
#: Planners timed, with their parameters. M = 6 (the paper's simulation value) rather than 15:
#: with M = 15 no view point of the coarsest meshes covers enough of the few, large uncovered
#: faces, and the plan is empty, so selection and ordering would go untimed there.
PLANNERS: dict[str, dict] = {"paper": {"min_cover": 6}, "ilp+ortools": {}}
#: Map each planner's stage names onto the stages compared across planners.
STAGE_OF = {
    "viewpoints": "viewpoints",
    "select": "selection",
    "order": "ordering",
}
#: Times under this are dominated by timer and scheduler noise and are not fitted.
MIN_FIT_TIME_S = 2e-3
#: A second fit uses only the larger half of the sizes (and at least two): at small sizes fixed
#: costs (per image, per solver call) hide the growth that matters on a big mesh.
LARGE_FRACTION = 0.5
#: Sizes up to this many faces are timed several times and the best kept (small times are noisy).
REPEAT_BELOW_FACES = 20_000
#: Laser points sampled per triangulation cell, and the fraction of faces decimation keeps
#: (1 - ReconstructParams' default target_reduction of 0.8).
POINTS_PER_CELL = 3
DECIMATE_KEEP = 0.2
#: Standard deviation of the noise added to the sampled cloud, metres (a light-section scanner's).
CLOUD_NOISE_M = 0.005


#: ``--field``: the sides of the field sites timed, metres (``--quick``: the two smallest).
FIELD_SIDES = (20.0, 35.0, 50.0, 70.0, 100.0)
QUICK_FIELD_SIDES = (20.0, 30.0)
#: The field sites' survey altitude: at 2 m the `sea` survey holds its height over the seabed
#: it is truly over (:class:`replan.survey.AltitudeHold`) and its images are lit.
FIELD_SURVEY_ALTITUDE_M = 2.0
#: The contender timed beside ``paper`` on the field sites.
FIELD_CONTENDER = "cost-benefit"
#: A field plan's stages, as the plan names them.
FIELD_STAGES = ("start", "group", "viewpoints", "select", "order", "transit")


@dataclass(frozen=True)
class PowerFit:
    """A power law t = a F^k fitted on log-log axes.

    Attributes
    ----------
    exponent : float
        k.
    coefficient : float
        a, seconds at F = 1.
    n_points : int
        Points the fit used.
    """

    exponent: float
    coefficient: float
    n_points: int

    def predict(self, faces: np.ndarray) -> np.ndarray:
        """(n,) float64: a F^k at each face count."""
        return self.coefficient * np.asarray(faces, np.float64) ** self.exponent


def fit_power_law(
    faces: Sequence[float], times_s: Sequence[float], min_time_s: float = 0.0
) -> PowerFit:
    """Least squares fit of log t = log a + k log F.

    Parameters
    ----------
    faces, times_s : (n,) float64
        Positive face counts and times; pairs with a time under ``min_time_s`` (or not finite)
        are left out.
    min_time_s : float

    Returns
    -------
    PowerFit
        NaN exponent and coefficient when fewer than two distinct face counts remain.
    """
    f = np.asarray(faces, np.float64)
    t = np.asarray(times_s, np.float64)
    if f.shape != t.shape or f.ndim != 1:
        raise ValueError(f"faces and times_s must be 1-D of one length; got {f.shape}, {t.shape}")
    if (f <= 0).any():
        raise ValueError("face counts must be positive")
    keep = np.isfinite(t) & (t > 0) & (t >= min_time_s)
    if np.unique(f[keep]).size < 2:
        return PowerFit(float("nan"), float("nan"), int(keep.sum()))
    k, log_a = np.polyfit(np.log(f[keep]), np.log(t[keep]), 1)
    return PowerFit(float(k), float(np.exp(log_a)), int(keep.sum()))


def _base_heights(seed: int) -> RectBivariateSpline:
    """The fixed rough surface: fBm (rms 0.3 m, wavelengths down to 0.4 m) on a 0.1 m grid."""
    x0, x1, y0, y1 = TANK_BOUNDS_XY_M
    spacing_m = 0.1
    xs = np.linspace(x0, x1, int(round((x1 - x0) / spacing_m)) + 1)
    ys = np.linspace(y0, y1, int(round((y1 - y0) / spacing_m)) + 1)
    rng = np.random.default_rng(seed)
    z = -5.0 + _fbm((ys.size, xs.size), spacing_m, rng, rms_m=0.3, min_wavelength_m=0.4)
    return RectBivariateSpline(ys, xs, z, kx=3, ky=3)


def scaling_terrain(n_faces: int, seed: int = 0) -> Terrain:
    """The rough fBm seafloor over the tank's area, triangulated into about ``n_faces`` faces.

    The surface is the same for every ``n_faces`` (given the seed); only its sampling changes.

    Parameters
    ----------
    n_faces : int
        Target face count (>= 8); the mesh has it to within a few per cent.
    seed : int
    """
    if isinstance(n_faces, bool) or int(n_faces) != n_faces or n_faces < 8:
        raise ValueError(f"n_faces must be an integer >= 8; got {n_faces!r}")
    x0, x1, y0, y1 = TANK_BOUNDS_XY_M
    spacing_m = np.sqrt(2.0 * (x1 - x0) * (y1 - y0) / n_faces)
    nx = max(2, int(round((x1 - x0) / spacing_m)) + 1)
    ny = max(2, int(round((y1 - y0) / spacing_m)) + 1)
    z = _base_heights(seed)(np.linspace(y0, y1, ny), np.linspace(x0, x1, nx))
    mesh = heightmap_mesh(z, (x1 - x0) / (nx - 1), (x0, y0))
    return Terrain(
        f"fbm-{n_faces}",
        mesh,
        TANK_BOUNDS_XY_M,
        f"rough fBm seafloor (seed {seed}), {mesh.n_faces} faces",
    )


def reconstruction_setup(
    terrain: Terrain, n_faces: int, seed: int = 0
) -> tuple[np.ndarray, ReconstructParams]:
    """A cloud on ``terrain`` and reconstruction parameters that build about ``n_faces`` faces.

    The triangulation cell h is chosen so that the decimated mesh has ``n_faces`` faces
    (2 A / h^2 triangles, of which decimation keeps :data:`DECIMATE_KEEP`); the cloud has
    :data:`POINTS_PER_CELL` points per cell; thinning, the density filter and the long-edge
    limits scale with h so that each step does the same job at every density.

    Returns
    -------
    points : (P, 3) float64
    params : ReconstructParams
    """
    x0, x1, y0, y1 = terrain.bounds_xy_m
    area_m2 = (x1 - x0) * (y1 - y0)
    cell_m = float(np.sqrt(2.0 * DECIMATE_KEEP * area_m2 / n_faces))
    rng = np.random.default_rng(seed)
    points = sample_surface(terrain.mesh, int(POINTS_PER_CELL * area_m2 / cell_m**2), rng)
    points = points + rng.normal(scale=CLOUD_NOISE_M, size=points.shape)
    params = ReconstructParams(
        thin=ThinParams(voxel_m=cell_m / 2),
        noise=NoiseParams(radius_m=3 * cell_m),
        triangulate=TriangulateParams(cell_m=cell_m, max_edge_m=max(0.3, 6 * cell_m)),
        max_edge_m=max(0.3, 4 * cell_m),
    )
    return points, params


def _best_of(repeats: int, fn):
    """(result of the fastest call, its seconds) over ``repeats`` calls of ``fn()``."""
    best, best_s = None, np.inf
    for _ in range(repeats):
        clock = time.perf_counter()
        out = fn()
        elapsed = time.perf_counter() - clock
        if elapsed < best_s:
            best, best_s = out, elapsed
    return best, best_s


def time_size(
    n_faces: int,
    planner_names: Sequence[str],
    seed: int = 0,
    repeats: int = 1,
    time_limit_s: float = 30.0,
) -> list[dict]:
    """Tidy rows (component, stage, time_s, ...) of every stage at one size."""
    terrain = scaling_terrain(n_faces, seed)
    faces = terrain.mesh.n_faces
    log = simulate_survey(terrain, TRI_TON, lawnmower(terrain, TRI_TON), seed=seed)
    base = {"target_faces": n_faces, "faces": faces, "seed": seed, "status": "ok", "note": ""}
    rows = []

    def row(component: str, stage: str, time_s: float, **extra) -> None:
        rows.append(base | {"component": component, "stage": stage, "time_s": time_s} | extra)

    report, evaluate_s = _best_of(repeats, lambda: evaluate(terrain.mesh, log.images, TRI_TON))
    row("evaluate", "evaluate", evaluate_s, n_images=len(log.images))
    uncovered = int(report.uncovered.size)

    problem = PlanningProblem(
        terrain.mesh,
        report,
        TRI_TON,
        log.trajectory[-1, 1:5],
        Criteria(),
        limits=terrain.limits(TRI_TON),
        time_limit_s=time_limit_s,
    )
    for name in planner_names:
        planner = planners.make(name, **PLANNERS.get(name, {}))
        plan, plan_s = _best_of(repeats, lambda p=planner: p.plan(problem, seed=seed))
        stages: dict[str, float] = {}
        for stage, t in plan.stage_times_s.items():
            if stage in STAGE_OF:
                stages[STAGE_OF[stage]] = stages.get(STAGE_OF[stage], 0.0) + t
        extra = {"uncovered": uncovered, "waypoints": plan.n_waypoints}
        for stage, t in stages.items():
            row(name, stage, t, **extra)
        row(name, "plan", plan_s, **extra)
        rows[-1]["status"] = plan.status

    points, params = reconstruction_setup(terrain, n_faces, seed)
    rec, _ = _best_of(repeats, lambda: reconstruct_mesh_timed(points, params))
    rec_base = {"points": int(points.shape[0]), "mesh_faces": rec.mesh.n_faces}
    row("reconstruct", "reconstruct", rec.total_s, **rec_base)
    for stage, t in rec.step_s.items():
        row("reconstruct", stage, t, **rec_base)
    return rows


def run(
    sizes: Sequence[int] = SIZES,
    planner_names: Sequence[str] = tuple(PLANNERS),
    seed: int = 0,
    planner_budget_s: float = 120.0,
    time_limit_s: float = 30.0,
    progress: bool = True,
) -> pd.DataFrame:
    """Time every stage at every size; a planner over ``planner_budget_s`` stops growing.

    Returns
    -------
    DataFrame
        One row per (size, component, stage): ``target_faces``, ``faces`` (of the true mesh),
        ``component``, ``stage``, ``time_s``, ``status``, ``note``, and per component
        ``n_images``, ``uncovered``, ``waypoints``, ``points``, ``mesh_faces`` (the
        reconstruction's). A planner skipped at a size is a row with status ``skipped``.
    """
    active = list(planner_names)
    rows: list[dict] = []
    for n in sorted(sizes):
        clock = time.perf_counter()
        skipped = [p for p in planner_names if p not in active]
        out = time_size(n, active, seed, 3 if n <= REPEAT_BELOW_FACES else 1, time_limit_s)
        for name in skipped:
            out.append(
                {
                    "target_faces": n,
                    "faces": out[0]["faces"],
                    "seed": seed,
                    "component": name,
                    "stage": "plan",
                    "time_s": float("nan"),
                    "status": "skipped",
                    "note": f"planning took over {planner_budget_s:g} s at a smaller size",
                }
            )
        rows += out
        for r in out:
            if r["stage"] == "plan" and r["component"] in active and r["time_s"] > planner_budget_s:
                active.remove(r["component"])
                print(
                    f"  {r['component']} planned for {r['time_s']:.0f} s at {r['faces']} faces "
                    f"(> {planner_budget_s:g} s): not run at larger sizes"
                )
        if progress:
            plan = ", ".join(
                f"{r['component']} {r['time_s']:.2f} s" for r in out if r["stage"] == "plan"
            )
            print(
                f"  {out[0]['faces']:>7} faces: {plan}; all in {time.perf_counter() - clock:.1f} s"
            )
    return pd.DataFrame(rows)


def time_site(side_m: float, planner_names: Sequence[str], seed: int = 0) -> list[dict]:
    """Tidy rows of one field site's calculation phase (see the module docstring)."""
    from experiments import compare
    from experiments.worker import _peak_rss_gb, _reset_peak_rss
    from replan.benchmark_terrains import build_field
    from replan.mission import MissionConfig, observe_initial, planning_problem

    site = build_field(side_m, seed)
    # the committed field timings fly the mission without the loop-closing parts (dead
    # reckoning, the fixed clearance): MissionConfig's default is not yet timed at field scale
    config = MissionConfig.paper(
        profile="sea", survey_altitude_m=FIELD_SURVEY_ALTITUDE_M, **compare.SURVEY
    )
    _reset_peak_rss()
    clock = time.perf_counter()
    onsite = observe_initial(site, TRI_TON, config, seed)
    observed_s = time.perf_counter() - clock
    steps = onsite.stage_times_s
    base = {
        "target_faces": int(side_m),
        "side_m": side_m,
        "faces": site.mesh.n_faces,
        "mesh_faces": onsite.mesh.n_faces,
        "seed": seed,
        "status": "ok",
        "note": "",
        "points": onsite.survey.n_points,
        "n_images": len(onsite.survey.images),
        "uncovered": int(onsite.report.uncovered.size),
    }
    rows = []

    def row(component: str, stage: str, time_s: float, **extra) -> None:
        rows.append(base | {"component": component, "stage": stage, "time_s": time_s} | extra)

    row("survey", "survey", observed_s - sum(steps.values()))
    row("reconstruct", "reconstruct", steps["reconstruct"])
    row("evaluate", "evaluate", steps["evaluate"])
    problem = planning_problem(site, TRI_TON, config, onsite)
    for name in planner_names:
        plan, plan_s = _best_of(1, lambda n=name: planners.make(n).plan(problem, seed=seed))
        extra = {"waypoints": plan.n_waypoints}
        for stage in FIELD_STAGES:
            if stage in plan.stage_times_s:
                row(name, STAGE_OF.get(stage, stage), plan.stage_times_s[stage], **extra)
        row(name, "plan", plan_s, **extra)
        rows[-1]["status"] = plan.status
        calc = steps["reconstruct"] + steps["evaluate"] + plan_s
        row(name, "calculation", calc, **extra, peak_rss_gb=_peak_rss_gb())
        rows[-1]["status"] = plan.status
    return rows


def run_field(
    sides: Sequence[float] = FIELD_SIDES,
    planner_names: Sequence[str] = ("paper", FIELD_CONTENDER),
    seed: int = 0,
    progress: bool = True,
) -> pd.DataFrame:
    """:func:`time_site` at every side for each planner, each in a new process, as a mission
    runs: a planner's time is not shortened by the indexes an earlier planner built on the
    same mesh (in one process, cost-benefit's start took 0.003 s after paper's 5.7 s), and a
    peak memory is its own, not the heap earlier sites left (field100's read 5.0 GB). The
    survey, reconstruction and evaluation rows are the first planner's (the same seed gives
    every planner the same mesh)."""
    rows: list[dict] = []
    spawn = multiprocessing.get_context("spawn")
    for side in tqdm(sorted(sides), desc="field sites", unit="site", disable=not progress):
        clock = time.perf_counter()
        out = []
        for i, name in enumerate(planner_names):
            with ProcessPoolExecutor(1, mp_context=spawn) as pool:
                mine = pool.submit(time_site, side, (name,), seed).result()
            out += [r for r in mine if i == 0 or r["component"] == name]
        rows += out
        calc = ", ".join(
            f"{r['component']} {r['time_s']:.1f} s ({r['status']}, {r['peak_rss_gb']:.2f} GB)"
            for r in out
            if r["stage"] == "calculation"
        )
        tqdm.write(
            f"  {side:g} m, {out[0]['faces']} faces: calculation phase {calc}; "
            f"all in {time.perf_counter() - clock:.0f} s"
        )
    return pd.DataFrame(rows)


#: The series plotted and fitted: (panel, component, stage, x column).
SERIES = (
    ("calculation phase", "evaluate", "evaluate", "faces"),
    ("calculation phase", "reconstruct", "reconstruct", "mesh_faces"),
    ("calculation phase", "paper", "plan", "faces"),
    ("calculation phase", "ilp+ortools", "plan", "faces"),
    ("paper", "paper", "viewpoints", "faces"),
    ("paper", "paper", "selection", "faces"),
    ("paper", "paper", "ordering", "faces"),
    ("ilp+ortools", "ilp+ortools", "viewpoints", "faces"),
    ("ilp+ortools", "ilp+ortools", "selection", "faces"),
    ("ilp+ortools", "ilp+ortools", "ordering", "faces"),
)


#: ``--field``'s series: the calculation phase (and the simulated survey), and each planner's
#: stages, against the true faces.
FIELD_SERIES = (
    ("calculation phase", "survey", "survey", "faces"),
    ("calculation phase", "reconstruct", "reconstruct", "faces"),
    ("calculation phase", "evaluate", "evaluate", "faces"),
    ("calculation phase", "paper", "calculation", "faces"),
    ("calculation phase", FIELD_CONTENDER, "calculation", "faces"),
    *(
        (name, name, STAGE_OF.get(stage, stage), "faces")
        for name in ("paper", FIELD_CONTENDER)
        for stage in FIELD_STAGES
    ),
)


def exponents(table: pd.DataFrame, series: Sequence[tuple] = SERIES) -> pd.DataFrame:
    """The fitted power law of every series in ``series`` present in ``table``: over all
    sizes (``exponent``, ``coefficient_s``) and over the larger half of them (``exponent_large``,
    from ``faces_large_min`` up; see :data:`LARGE_FRACTION`)."""
    rows = []
    for _, component, stage, x in series:
        sel = table[(table["component"] == component) & (table["stage"] == stage)]
        sel = sel[sel["status"] != "skipped"].dropna(subset=["time_s", x])
        if sel.empty:
            continue
        fit = fit_power_law(sel[x].to_numpy(), sel["time_s"].to_numpy(), MIN_FIT_TIME_S)
        sizes = np.sort(sel[x].unique())
        n_large = max(2, int(np.ceil(LARGE_FRACTION * sizes.size)))
        large = sel[sel[x] >= sizes[-min(n_large, sizes.size)]]
        tail = fit_power_law(large[x].to_numpy(), large["time_s"].to_numpy(), MIN_FIT_TIME_S)
        rows.append(
            {
                "component": component,
                "stage": stage,
                "x": x,
                "exponent": fit.exponent,
                "coefficient_s": fit.coefficient,
                "points_fitted": fit.n_points,
                "exponent_large": tail.exponent,
                "points_fitted_large": tail.n_points,
                "faces_large_min": int(large[x].min()),
                "faces_min": int(sel[x].min()),
                "faces_max": int(sel[x].max()),
                "time_max_s": float(sel["time_s"].max()),
            }
        )
    return pd.DataFrame(rows)


def save_figure(
    table: pd.DataFrame, fits: pd.DataFrame, path: Path, series: Sequence[tuple] = SERIES
) -> Path:
    """Log-log time against faces, one panel per group of ``series``, fits dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    panels = list(dict.fromkeys(s[0] for s in series))
    fig = Figure(figsize=(5.2 * len(panels), 4.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(panels), sharey=True)
    for ax, panel in zip(np.atleast_1d(axes), panels, strict=True):
        for k, (_, component, stage, x) in enumerate(s for s in series if s[0] == panel):
            sel = table[(table["component"] == component) & (table["stage"] == stage)]
            sel = sel[sel["status"] != "skipped"].dropna(subset=["time_s", x]).sort_values(x)
            if sel.empty:
                continue
            fit = fits[(fits["component"] == component) & (fits["stage"] == stage)].iloc[0]
            name = {
                component: component,
                "plan": f"{component} (all stages)",
                "calculation": f"{component} (mesh + evaluate + plan)",
            }.get(stage, stage)
            label = f"{name}: k = {fit['exponent']:.2f}"
            if np.isfinite(fit["exponent_large"]):
                label += f" (large F: {fit['exponent_large']:.2f})"
            color = f"C{k}"
            ax.loglog(sel[x], sel["time_s"], "o-", color=color, ms=4, lw=1.2, label=label)
            if np.isfinite(fit["exponent"]):
                xs = np.geomspace(sel[x].min(), sel[x].max(), 20)
                ys = fit["coefficient_s"] * xs ** fit["exponent"]
                ax.loglog(xs, ys, "--", color=color, lw=0.8, alpha=0.7)
        ax.set_title(panel)
        built = any(s[0] == panel and s[3] == "mesh_faces" for s in series)
        ax.set_xlabel("faces (reconstruct: of the mesh it built)" if built else "faces")
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7.5, loc="upper left")
    np.atleast_1d(axes)[0].set_ylabel("wall-clock time, s")
    fig.suptitle("time per stage against mesh size (dashed: least-squares power law)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    store.save_figure(fig, path, dpi=110)
    return path


def exponents_markdown(fits: pd.DataFrame, table: pd.DataFrame, header: str) -> str:
    """``exponents.md``: the fits as a table, and the sizes any planner was skipped at."""
    lines = [
        "# Scaling exponents",
        "",
        header,
        "",
        "t = a F^k, least squares on log t against log F; times under "
        f"{MIN_FIT_TIME_S * 1e3:g} ms left out. k is fitted over every size, k (large F) over "
        "the larger half of the sizes (fixed costs flatten the small sizes). The "
        "reconstruction's F is the face count of the mesh it built.",
        "",
        "| component | stage | k | k (large F) | large F from | a (s) | points | faces | max s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for _, f in fits.iterrows():
        lines.append(
            f"| {f['component']} | {f['stage']} | {f['exponent']:.2f} | "
            f"{f['exponent_large']:.2f} | {f['faces_large_min']} | "
            f"{f['coefficient_s']:.3g} | {f['points_fitted']} | "
            f"{f['faces_min']}-{f['faces_max']} | {f['time_max_s']:.2f} |"
        )
    skipped = table[table["status"] == "skipped"]
    if not skipped.empty:
        lines += ["", "Skipped (over the planning budget at a smaller size):", ""]
        for component, sel in skipped.groupby("component"):
            lines.append(f"- {component}: {', '.join(map(str, sorted(sel['faces'])))} faces")
    return "\n".join(lines) + "\n"


def field_markdown(table: pd.DataFrame) -> str:
    """Per field site: its faces, the survey's time and the calculation phase of each planner
    (time, status, way points, peak memory), as a table."""
    lines = [
        "",
        "## Per site",
        "",
        "Calculation phase = reconstruction + evaluation + plan, each planner with the "
        "default planning budget, in a process of its own (its own survey and mesh; the "
        "survey, reconstruct and evaluate columns are the first planner's). Peak memory: the "
        "process's, over the survey simulation and the calculation phase.",
        "",
        "| side (m) | true faces | believed faces | uncovered | survey (s) | reconstruct (s) "
        "| evaluate (s) | planner | plan (s) | calculation (s) | status | way points "
        "| peak memory (GB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for side, site in table.groupby("side_m", sort=True):
        t = {(r.component, r.stage): r.time_s for r in site.itertuples()}
        for r in site[site["stage"] == "calculation"].itertuples():
            lines.append(
                f"| {side:g} | {r.faces} | {r.mesh_faces} | {r.uncovered} | "
                f"{t[('survey', 'survey')]:.1f} | {t[('reconstruct', 'reconstruct')]:.1f} | "
                f"{t[('evaluate', 'evaluate')]:.1f} | {r.component} | "
                f"{t[(r.component, 'plan')]:.1f} | {r.time_s:.1f} | {r.status} | "
                f"{int(r.waypoints)} | {r.peak_rss_gb:.2f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three small sizes (under a minute)")
    parser.add_argument(
        "--sizes",
        type=arg_type(SIZE_RANGE, "sizes"),
        nargs="+",
        help=f"target face counts, each {SIZE_RANGE.describe()}",
    )
    parser.add_argument(
        "--field",
        action="store_true",
        help=f"the field sites ({', '.join(f'{s:g}' for s in FIELD_SIDES)} m) through the "
        "mission's calculation phase, into OUT/field/",
    )
    parser.add_argument("--seed", type=seed_arg(), default=0)
    parser.add_argument(
        "--planner-budget-s",
        type=arg_type(BUDGET_RANGE_S, "planner_budget_s"),
        default=120.0,
        help="a planner slower than this at one size is not run at larger sizes",
    )
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument(
        "--replot", action="store_true", help="fit and plot OUT/scaling.csv again, run nothing"
    )
    args = parser.parse_args(argv)
    if args.field and args.sizes:
        parser.error("--sizes are face counts of the fBm series; --field runs FIELD_SIDES")
    if args.field:
        args.out = args.out / "field"
    args.out = store.quick_folder(args.out, args.quick)  # a quick run never over the full one
    series = FIELD_SERIES if args.field else SERIES
    if args.field:
        sizes = QUICK_FIELD_SIDES if args.quick else FIELD_SIDES
    else:
        sizes = args.sizes or (QUICK_SIZES if args.quick else SIZES)
    host = f"{platform.node()} ({platform.machine()}, python {platform.python_version()})"
    clock = time.perf_counter()
    if args.replot:
        table = pd.read_csv(args.out / "scaling.csv", keep_default_na=False, na_values=[""])
        sizes = sorted(table["target_faces"].unique())
    elif args.field:
        print(f"field scaling on {host}: sides {', '.join(f'{s:g}' for s in sizes)} m")
        table = run_field(sizes, seed=args.seed)
    else:
        print(f"scaling on {host}: sizes {', '.join(map(str, sizes))} faces")
        table = run(sizes, seed=args.seed, planner_budget_s=args.planner_budget_s)
    wall_s = time.perf_counter() - clock
    fits = exponents(table, series)
    args.out.mkdir(parents=True, exist_ok=True)
    if not args.replot:
        with store.atomic_write(args.out / "scaling.csv") as tmp:
            table.to_csv(tmp, index=False)
    save_figure(table, fits, args.out / "scaling.png", series)
    previous = args.out / "exponents.md"
    ran = f"run in {wall_s:.0f} s"
    if args.replot and previous.exists():
        # keep the original run's host and wall time: the replot did not time anything
        ran = next(
            (line for line in previous.read_text().splitlines() if line.startswith("Host ")), ran
        )
    if ran.startswith("Host "):
        header = ran
    elif args.field:
        header = (
            f"Host {host}; seed {args.seed}; field sites of {', '.join(f'{s:g}' for s in sizes)}"
            f" m (`sea`, {FIELD_SURVEY_ALTITUDE_M:g} m survey); planners paper, "
            f"{FIELD_CONTENDER} at their defaults; {ran}."
        )
    else:
        header = (
            f"Host {host}; seed {args.seed}; sizes {', '.join(map(str, sizes))} (target faces); "
            f"planners {', '.join(f'{k} {v}' for k, v in PLANNERS.items())}; {ran}."
        )
    markdown = exponents_markdown(fits, table, header)
    if args.field:
        markdown += field_markdown(table)
    store.write_text(args.out / "exponents.md", markdown)
    print("\nfitted exponents, t = a F^k:")
    print(
        fits[["component", "stage", "exponent", "exponent_large", "points_fitted", "time_max_s"]]
        .round(3)
        .to_string(index=False)
    )
    skipped = table[table["status"] == "skipped"]
    for component, sel in skipped.groupby("component"):
        print(
            f"{component} skipped at {', '.join(map(str, sorted(sel['faces'])))} faces "
            "(over the planning budget)"
        )
    print(f"\nwrote {args.out}/scaling.csv, scaling.png, exponents.md in {wall_s:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
