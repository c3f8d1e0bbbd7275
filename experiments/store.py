"""The storage of an experiment's rows: ``results/NAME/runs.csv`` (and ``runs.parquet`` when
pyarrow imports), its column order and format version, and the git revision rows record."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pandas as pd

__all__ = [
    "FORMAT_VERSION",
    "VERSIONED",
    "git_revision",
    "load_runs",
    "ordered_columns",
    "write_runs",
]

#: Version of the layout of ``runs.csv``; a folder written with another one is not appended to.
FORMAT_VERSION = 1

#: Packages whose versions every row records.
VERSIONED = ("replan", "numpy", "scipy", "ortools", "highspy", "ompl", "cvxpy")

#: Columns read back from CSV as text (a hex run id can look like a number).
_TEXT_COLUMNS = (
    "run_id",
    "experiment",
    "terrain",
    "planner",
    "planner_name",
    "params",
    "params_all",
    "mission_params",
    "phase",
    "status",
    "error",
    "notes",
    "git_revision",
    "host",
    "python",
    "started_at",
) + tuple(f"version_{p}" for p in VERSIONED)


def git_revision() -> str:
    """HEAD of the repository holding this file, ``-dirty`` if tracked files changed."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "diff", "--quiet", "HEAD", "--"],
            capture_output=True,
            timeout=10,
        ).returncode
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("-dirty" if dirty == 1 else "")


def load_runs(folder: Path) -> pd.DataFrame:
    """The rows in ``folder/runs.csv`` (an empty frame if there is none).

    Raises
    ------
    ValueError
        If the file was written with another :data:`FORMAT_VERSION`.
    """
    path = Path(folder) / "runs.csv"
    if not path.exists():
        return pd.DataFrame()
    try:
        header = pd.read_csv(path, nrows=0).columns
        frame = pd.read_csv(
            path,
            dtype={c: str for c in _TEXT_COLUMNS if c in header},
            keep_default_na=False,
            na_values={c: ["", "nan", "NaN"] for c in header if c not in _TEXT_COLUMNS},
        )
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not a runs table of this runner: {exc}") from exc
    versions = set(frame["format_version"]) if "format_version" in frame else {"none"}
    if versions != {FORMAT_VERSION} and len(frame):
        raise ValueError(
            f"{path} was written by an incompatible runner (format version "
            f"{', '.join(map(str, sorted(versions, key=str)))}; this runner writes "
            f"{FORMAT_VERSION}); its rows are not mixed with new ones: move the folder away "
            f"or run with another experiment name"
        )
    return frame


def write_runs(frame: pd.DataFrame, folder: Path) -> None:
    """Write ``runs.csv`` (and ``runs.parquet`` when pyarrow imports), each atomically."""
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / "runs.csv.tmp"
    frame.to_csv(tmp, index=False)
    os.replace(tmp, folder / "runs.csv")
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return
    tmp = folder / "runs.parquet.tmp"
    frame.to_parquet(tmp, index=False)
    os.replace(tmp, folder / "runs.parquet")


def ordered_columns(frame: pd.DataFrame) -> pd.DataFrame:
    """Identity first, then the mission's figures, stage times, status, metadata."""
    head = [
        "run_id",
        "experiment",
        "terrain",
        "planner",
        "planner_name",
        "params",
        "mission_params",
        "seed",
        "phase",
    ]
    tail = [
        "status",
        "error",
        "notes",
        "params_all",
        "wall_s",
        "format_version",
        "git_revision",
        "host",
        "python",
        "started_at",
    ] + [f"version_{p}" for p in VERSIONED]
    cols = list(frame.columns)
    stages = [c for c in cols if c.startswith("calc_") and c != "calc_time_s"]
    middle = [c for c in cols if c not in head and c not in tail and c not in stages]
    return frame[[c for c in head if c in cols] + middle + stages + [c for c in tail if c in cols]]
