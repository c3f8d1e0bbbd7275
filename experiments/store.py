"""The storage of an experiment's rows: ``results/NAME/runs.csv`` (and ``runs.parquet`` when
pyarrow imports), its column order and format version, and the git revision rows record.

The store never loses a finished run:

* every file is written whole or not at all (:func:`atomic_write`: a uniquely named temporary
  file renamed over the target), tables and figures too (:func:`write_text`,
  :func:`save_figure`);
* writers of one folder take turns (:func:`locked`: an ``fcntl`` lock on ``.runs.lock``) and
  each merges its rows into the file as it is then (:func:`commit_runs`), so that concurrent
  runs into one folder keep each other's rows, and a run's old rows go only when its new ones
  come in;
* a row cut off midway (a file truncated by a crash or a full disk) is dropped with a warning,
  and a run missing some of its rows (``run_rows`` says how many it wrote) is *incomplete*:
  :func:`load_runs` leaves it out, so the runner runs it again.
"""

from __future__ import annotations

import contextlib
import csv
import io
import subprocess
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path

import pandas as pd

from replan.atomic import atomic_write, save_figure, write_text

__all__ = [
    "FORMAT_VERSION",
    "VERSIONED",
    "atomic_write",
    "commit_runs",
    "git_revision",
    "incomplete_runs",
    "load_runs",
    "locked",
    "ordered_columns",
    "quick_folder",
    "quick_name",
    "save_figure",
    "write_runs",
    "write_text",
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

#: The lock file writers of a results folder hold while they merge their rows in.
LOCK_NAME = ".runs.lock"


def quick_name(name: str, quick: bool = True) -> str:
    """``name`` with ``_quick`` before its suffix when ``quick`` (``table.md`` ->
    ``table_quick.md``): a quick run's outputs never replace the full run's."""
    if not quick:
        return name
    path = Path(name)
    return str(path.with_name(f"{path.stem}_quick{path.suffix}"))


def quick_folder(folder: Path, quick: bool = True) -> Path:
    """``folder`` with ``_quick`` appended to its name when ``quick`` (``results/scaling`` ->
    ``results/scaling_quick``), for outputs that have no quick names of their own."""
    folder = Path(folder)
    if not quick or folder.name.endswith("_quick"):
        return folder
    return folder.with_name(f"{folder.name}_quick")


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


@contextlib.contextmanager
def locked(folder: Path) -> Iterator[None]:
    """Hold the folder's write lock (``folder/.runs.lock``, created; ``fcntl.flock``, released
    when the block ends or the process dies). Without ``fcntl`` (Windows) there is no lock."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        yield
        return
    with open(folder / LOCK_NAME, "a+b") as handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


def _read_table(path: Path, warn: bool) -> pd.DataFrame:
    """The rows of a runs table, without the records cut off or of the wrong width."""
    text = path.read_bytes().decode("utf-8", errors="replace")
    if not text.strip():
        if warn:
            warnings.warn(f"{path} is empty; it is read as no runs", stacklevel=3)
        return pd.DataFrame()
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    records: list[list[str]] = []
    cut = False
    try:
        for record in reader:
            records.append(record)
    except csv.Error as exc:
        if reader.line_num < text.count("\n") + 1 - int(text.endswith("\n")):
            raise ValueError(f"{path} is not a runs table of this runner: {exc}") from exc
        cut = True  # the file ends inside a quoted field: its last record is cut off
    if not cut and not text.endswith("\n") and len(records) > 1:
        records.pop()  # the writer ends every record with a newline: the last one is cut off
        cut = True
    header, body = records[0], [r for r in records[1:] if r]
    if body and not {"run_id", "format_version"} <= set(header):
        raise ValueError(
            f"{path} was written by an incompatible runner (no run_id and format_version "
            "columns); its rows are not mixed with new ones: move the folder away or run with "
            "another experiment name"
        )
    good = [r for r in body if len(r) == len(header)]
    dropped = len(body) - len(good) + int(cut)
    if dropped and warn:
        warnings.warn(
            f"{path}: dropped {dropped} half-written row{'s' * (dropped > 1)} (the file was "
            "cut off while being written); their runs are run again",
            stacklevel=3,
        )
    if dropped:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerows([header] + good)
        text = buffer.getvalue()
    try:
        return pd.read_csv(
            io.StringIO(text),
            dtype={c: str for c in _TEXT_COLUMNS if c in header},
            keep_default_na=False,
            na_values={c: ["", "nan", "NaN"] for c in header if c not in _TEXT_COLUMNS},
        )
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"{path} is not a runs table of this runner: {exc}") from exc


def incomplete_runs(frame: pd.DataFrame) -> set[str]:
    """The runs of ``frame`` missing some of their rows.

    A run's rows say how many it wrote (``run_rows``); a failed run has one row and is
    complete. Rows of an older runner without ``run_rows``: a run is complete when it has a
    row after its ``initial`` one (or failed).
    """
    if not len(frame) or "run_id" not in frame:
        return set()
    runs = frame["run_id"]
    n_rows = runs.value_counts()
    index = n_rows.index
    status = frame["status"] if "status" in frame else pd.Series("", index=frame.index)
    phase = frame["phase"].fillna("") if "phase" in frame else pd.Series("", index=frame.index)
    failed = (status == "failed").groupby(runs).any().reindex(index)
    later = (phase != "initial").groupby(runs).any().reindex(index)
    if "run_rows" in frame:
        expected = pd.to_numeric(frame["run_rows"], errors="coerce").groupby(runs).max()
        expected = expected.reindex(index)
    else:
        expected = pd.Series(float("nan"), index=index)
    complete = failed | (expected.notna() & (n_rows >= expected)) | (expected.isna() & later)
    return set(index[~complete.to_numpy(dtype=bool)])


def load_runs(folder: Path, complete: bool = True, warn: bool = True) -> pd.DataFrame:
    """The rows in ``folder/runs.csv`` (an empty frame if there is none).

    A row cut off midway is dropped (with a warning). With ``complete``, the rows of
    incomplete runs (:func:`incomplete_runs`) are left out too (with a warning): they are not
    done, and the runner runs them again.

    Raises
    ------
    ValueError
        If the file was written with another :data:`FORMAT_VERSION` or is no runs table.
    """
    path = Path(folder) / "runs.csv"
    if not path.exists():
        return pd.DataFrame()
    frame = _read_table(path, warn)
    versions = set(frame["format_version"]) if "format_version" in frame else {"none"}
    if versions != {FORMAT_VERSION} and len(frame):
        raise ValueError(
            f"{path} was written by an incompatible runner (format version "
            f"{', '.join(map(str, sorted(versions, key=str)))}; this runner writes "
            f"{FORMAT_VERSION}); its rows are not mixed with new ones: move the folder away "
            f"or run with another experiment name"
        )
    if complete:
        partial = incomplete_runs(frame)
        if partial:
            if warn:
                warnings.warn(
                    f"{path}: {len(partial)} incomplete run{'s' * (len(partial) > 1)} (rows "
                    "missing) left out; they are run again",
                    stacklevel=2,
                )
            frame = frame[~frame["run_id"].isin(partial)].reset_index(drop=True)
    return frame


def write_runs(frame: pd.DataFrame, folder: Path) -> None:
    """Write ``runs.csv`` (and ``runs.parquet`` when pyarrow imports), each atomically.

    This replaces the file: to add rows to a folder others may write too, use
    :func:`commit_runs`."""
    folder = Path(folder)
    with atomic_write(folder / "runs.csv") as tmp:
        frame.to_csv(tmp, index=False)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return
    with atomic_write(folder / "runs.parquet") as tmp:
        frame.to_parquet(tmp, index=False)


def _finished_ok(frame: pd.DataFrame) -> set[str]:
    if not len(frame):
        return set()
    done = set(frame["run_id"]) - incomplete_runs(frame)
    failed = set(frame.loc[frame["status"] == "failed", "run_id"])
    return done - failed


def commit_runs(
    folder: Path, rows: Iterable[dict] | pd.DataFrame, if_absent: Iterable[dict] = ()
) -> None:
    """Merge rows into ``folder/runs.csv`` under the folder's lock.

    The file is read as it is now (other writers' rows included), the old rows of each run in
    ``rows`` are replaced by its new ones, the rest is kept, and the whole is written
    atomically. ``if_absent`` rows (a lost worker's ``failed`` rows) go in only for runs that
    have no complete, not failed rows in the file: a run that could not be run again keeps its
    old result.
    """
    new = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))
    fallback = pd.DataFrame(list(if_absent))
    if not len(new) and not len(fallback):
        return
    folder = Path(folder)
    with locked(folder):
        current = load_runs(folder, complete=False, warn=False)
        if len(fallback):
            fallback = fallback[~fallback["run_id"].isin(_finished_ok(current))]
            if len(new):
                fallback = fallback[~fallback["run_id"].isin(set(new["run_id"]))]
        replaced = set()
        for part in (new, fallback):
            if len(part):
                replaced |= set(part["run_id"])
        if len(current):
            current = current[~current["run_id"].isin(replaced)]
        parts = [f for f in (current, new, fallback) if len(f)]
        if not parts:
            return
        frame = pd.concat(parts, ignore_index=True) if len(parts) > 1 else parts[0]
        write_runs(ordered_columns(frame), folder)


def prune_runs(folder: Path, keep: Iterable[str]) -> int:
    """Drop from ``folder/runs.csv``, under the folder's lock, the rows of every run whose id
    is not in ``keep`` (e.g. the runs of an earlier configuration, whose ids differ from this
    one's); return how many runs were dropped."""
    keep = set(keep)
    folder = Path(folder)
    with locked(folder):
        current = load_runs(folder, complete=False, warn=False)
        if not len(current):
            return 0
        stale = set(current["run_id"]) - keep
        if stale:
            write_runs(current[current["run_id"].isin(keep)].reset_index(drop=True), folder)
        return len(stale)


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
        "run_rows",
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
