"""The storage of an experiment's rows: ``results/NAME/runs.sqlite``, an SQLite database (the
standard library's ``sqlite3``, write-ahead log), the source every reader reads; ``runs.csv``
(and ``runs.parquet`` when pyarrow imports) exported from it for reading and diffs; the column
order and format version, and the git revision rows record.

The store never loses a finished run, and its cost does not grow with its size:

* a run's rows go in with one transaction (:func:`commit_runs`: its old rows deleted, its new
  ones inserted, committed at once), so a run is in the database whole or not at all, and a
  run the runner reports finished is on disk (``synchronous=FULL``) before the next one is
  reported, whatever kills the process after;
* writers of one folder take turns by SQLite's own lock; one that has to wait says so and gives
  up after :data:`LOCK_WAIT_S` with an error naming the file;
* a file that is not one of these databases (another program's SQLite file, or none at all), or
  one written by a newer schema, is refused, never written;
* the files the store writes besides the database are written whole or not at all
  (:func:`atomic_write`), tables and figures too (:func:`write_text`, :func:`save_figure`).

A folder that holds only a ``runs.csv`` (written before the database, or by hand) is read as
it was (a row cut off midway is dropped with a warning, a run missing some of its rows is
*incomplete* and left out), and is migrated into ``runs.sqlite`` (its complete runs, none
rerun) by the first commit into it or by :func:`migrate`.
"""

from __future__ import annotations

import contextlib
import csv
import io
import sqlite3
import subprocess
import sys
import time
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
    "export_runs",
    "git_revision",
    "incomplete_runs",
    "load_runs",
    "locked",
    "migrate",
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

#: The lock file :func:`locked` holds (for writers of a folder's other files).
LOCK_NAME = ".runs.lock"

#: The database of a results folder, and the CSV exported from it.
DB_NAME = "runs.sqlite"
CSV_NAME = "runs.csv"
#: SQLite's ``application_id`` of these databases ("rpln"): what tells one from any other
#: SQLite file.
APPLICATION_ID = 0x72706C6E
#: The database's schema (SQLite's ``user_version``); a database of a newer one is refused.
SCHEMA_VERSION = 1
#: How long a writer waits for another writer's transaction before it gives up, seconds.
LOCK_WAIT_S = 120.0
#: After this long waiting, the writer says that it waits (on stderr).
LOCK_SAY_S = 2.0
_SQLITE_MAGIC = b"SQLite format 3\x00"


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


# ----------------------------------------------------------------------------- the database


def _check_database_file(path: Path) -> None:
    """``ValueError`` if ``path`` is there and is not an SQLite file."""
    if not path.exists():
        return
    with open(path, "rb") as handle:
        head = handle.read(len(_SQLITE_MAGIC))
    if head and head != _SQLITE_MAGIC:
        raise ValueError(
            f"{path} is not a results database of this runner (not an SQLite file); it is "
            "left as it is: move it away or run with another experiment name"
        )


def _check_schema(con: sqlite3.Connection, path: Path, create: bool) -> bool:
    """Whether the database holds our table; a new (empty) one is made ours if ``create``.
    Another program's database or a newer schema's is refused."""
    app = con.execute("PRAGMA application_id").fetchone()[0]
    version = con.execute("PRAGMA user_version").fetchone()[0]
    tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    if app == 0 and version == 0 and not tables:
        if not create:  # a writer has just made the file: nothing in it yet
            return False
        con.execute(f"PRAGMA application_id = {APPLICATION_ID}")
        con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        con.execute(
            "CREATE TABLE rows (run_id TEXT NOT NULL, seq INTEGER NOT NULL, "
            "PRIMARY KEY (run_id, seq)) WITHOUT ROWID"
        )
        con.execute("CREATE TABLE columns (name TEXT PRIMARY KEY, kind TEXT NOT NULL)")
        return True
    if app != APPLICATION_ID:
        raise ValueError(
            f"{path} is an SQLite file of another program (application_id {app:#x}, not "
            f"replan's {APPLICATION_ID:#x}); it is left as it is: move it away or run with "
            "another experiment name"
        )
    if version > SCHEMA_VERSION:
        raise ValueError(
            f"{path} was written by a newer replan (results schema {version}; this one reads "
            f"up to {SCHEMA_VERSION}): update replan to read it"
        )
    return "rows" in tables


@contextlib.contextmanager
def _database(folder: Path, write: bool) -> Iterator[sqlite3.Connection | None]:
    """A connection to ``folder``'s database (None when reading a folder that has none): a
    checked file, the write-ahead log, and for ``write`` an immediate transaction (the
    database's write lock, waited for as :data:`LOCK_WAIT_S` says) committed when the block
    ends, rolled back on any exception."""
    path = Path(folder) / DB_NAME
    _check_database_file(path)
    if not write and not path.exists():
        yield None
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(path, timeout=LOCK_SAY_S if write else LOCK_WAIT_S, isolation_level=None)
    try:
        if write:
            _begin(con, path)
            _check_schema(con, path, create=True)
        else:
            con.execute("BEGIN")  # one snapshot for the whole read
            if not _check_schema(con, path, create=False):
                con.execute("ROLLBACK")
                yield None
                return
        try:
            yield con
        except BaseException:
            con.execute("ROLLBACK")
            raise
        con.execute("COMMIT")
    except sqlite3.OperationalError as exc:  # a full disk, a read-only folder, ...
        raise OSError(f"{path}: {exc}") from exc
    except sqlite3.DatabaseError as exc:
        raise ValueError(f"{path} is not a results database of this runner: {exc}") from exc
    finally:
        con.close()


def _begin(con: sqlite3.Connection, path: Path) -> None:
    """Take the write lock (``BEGIN IMMEDIATE``), saying so if another writer holds it for
    longer than :data:`LOCK_SAY_S`, and giving up after :data:`LOCK_WAIT_S`."""
    con.execute("PRAGMA journal_mode = WAL")
    con.execute("PRAGMA synchronous = FULL")
    began, said = time.monotonic(), False
    while True:
        try:
            con.execute("BEGIN IMMEDIATE")
            return
        except sqlite3.OperationalError as exc:
            if "locked" not in str(exc) and "busy" not in str(exc):
                raise
        waited = time.monotonic() - began
        if waited >= LOCK_WAIT_S:
            raise TimeoutError(
                f"gave up after {waited:.0f} s waiting for {path}: another process has been "
                "writing it all that time (another experiment into the same folder?)"
            )
        if not said:
            print(
                f"waiting for {path}: another process is writing it (giving up after "
                f"{LOCK_WAIT_S:g} s)",
                file=sys.stderr,
            )
            said = True


#: How a column's values are stored and read back: SQLite keeps integers, reals and text; a
#: bool is stored as 0/1 and read back as a bool.
_KINDS = ("bool", "int", "float", "text")


def _kind(value) -> str:
    import numpy as np

    if isinstance(value, bool | np.bool_):
        return "bool"
    if isinstance(value, int | np.integer):
        return "int"
    if isinstance(value, float | np.floating):
        return "float"
    if isinstance(value, str):
        return "text"
    raise ValueError(f"a row holds {type(value).__name__} {value!r}, which a row cannot store")


def _stored(value):
    """A cell as SQLite stores it: None for no value (None, NaN), Python scalars otherwise."""
    if _na(value):
        return None
    kind = _kind(value)
    if kind == "bool":
        return int(bool(value))
    return value.item() if hasattr(value, "item") else value


def _quote(name: str) -> str:
    return '"' + str(name).replace('"', '""') + '"'


def _read_database(con: sqlite3.Connection, run_ids: Iterable[str] | None = None) -> pd.DataFrame:
    """The rows stored (of ``run_ids`` only, if given), in the order they went in."""
    kinds = dict(con.execute("SELECT name, kind FROM columns"))
    if run_ids is None:
        cursor = con.execute("SELECT * FROM rows ORDER BY seq")
    else:
        asked = sorted(set(map(str, run_ids)))
        cursor = con.execute(
            f"SELECT * FROM rows WHERE run_id IN ({', '.join('?' * len(asked))}) ORDER BY seq",
            asked,
        )
    names = [d[0] for d in cursor.description]
    records = cursor.fetchall()
    if not records:
        return pd.DataFrame()
    frame = pd.DataFrame.from_records(records, columns=names).drop(columns="seq")
    for column, kind in kinds.items():
        if kind == "bool":
            values = frame[column]
            frame[column] = values.map(lambda v: None if _na(v) else bool(v))
            if values.notna().all():
                frame[column] = frame[column].astype(bool)
    return _frame(frame)


def _frame(frame: pd.DataFrame) -> pd.DataFrame:
    """Rows with the types a CSV reader gives them: the text columns as text ("" for no
    value), no value (None) as NaN elsewhere."""
    if not len(frame):
        return pd.DataFrame()
    for column in frame.columns:
        if column in _TEXT_COLUMNS:
            frame[column] = frame[column].map(lambda v: "" if _na(v) else str(v))
        elif not pd.api.types.is_numeric_dtype(frame[column]):
            values = frame[column].map(lambda v: float("nan") if _na(v) or v in _NO_TEXT else v)
            numeric = pd.to_numeric(values, errors="coerce")
            if numeric.notna().sum() == values.notna().sum():  # numbers and no values
                values = numeric
            frame[column] = values
    return ordered_columns(frame.reset_index(drop=True))


#: Text a CSV reader reads as no value outside the text columns.
_NO_TEXT = ("", "nan", "NaN")


def _insert(con: sqlite3.Connection, frame: pd.DataFrame) -> None:
    """Insert ``frame``'s rows (each run's in order) after the rows there, adding a column
    for each field the database has not seen."""
    if not len(frame):
        return
    kinds = dict(con.execute("SELECT name, kind FROM columns"))
    for column in frame.columns:
        if column in kinds or column in ("run_id", "seq"):
            continue
        values = [v for v in frame[column] if not _na(v)]
        kind = _kind(values[0]) if values else "float"
        con.execute(f"ALTER TABLE rows ADD COLUMN {_quote(column)}")
        con.execute("INSERT INTO columns (name, kind) VALUES (?, ?)", (column, kind))
    start = con.execute("SELECT COALESCE(MAX(seq), -1) + 1 FROM rows").fetchone()[0]
    names = ["run_id", "seq", *(c for c in frame.columns if c not in ("run_id", "seq"))]
    cells = [
        [str(r["run_id"]), start + k, *(_stored(r[c]) for c in names[2:])]
        for k, r in enumerate(frame.to_dict(orient="records"))
    ]
    con.executemany(
        f"INSERT INTO rows ({', '.join(map(_quote, names))}) "
        f"VALUES ({', '.join('?' * len(names))})",
        cells,
    )


def _na(value) -> bool:
    """No value: None, or a float NaN (pandas' missing value)."""
    try:
        return value is None or bool(pd.isna(value))
    except (TypeError, ValueError):  # a list or other container: not missing
        return False


def _delete(con: sqlite3.Connection, run_ids: Iterable[str]) -> None:
    con.executemany("DELETE FROM rows WHERE run_id = ?", [(str(r),) for r in set(run_ids)])


def load_runs(folder: Path, complete: bool = True, warn: bool = True) -> pd.DataFrame:
    """The rows stored in ``folder`` (an empty frame if there are none): ``runs.sqlite``'s,
    or, in a folder without one, ``runs.csv``'s.

    A ``runs.csv`` is read as before the database: a row cut off midway is dropped (with a
    warning), and with ``complete`` the rows of incomplete runs (:func:`incomplete_runs`) are
    left out too (with a warning): they are not done, and the runner runs them again. A
    database holds whole runs only.

    Raises
    ------
    ValueError
        If ``runs.sqlite`` is not a database of this runner or of a newer schema, or the CSV
        was written with another :data:`FORMAT_VERSION` or is no runs table.
    TimeoutError
        Never for a read (readers do not wait for writers).
    """
    folder = Path(folder)
    with _database(folder, write=False) as con:
        if con is not None:
            return _read_database(con)
    return _load_csv(folder, complete, warn)


def _load_csv(folder: Path, complete: bool, warn: bool) -> pd.DataFrame:
    path = folder / CSV_NAME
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
                    stacklevel=3,
                )
            frame = frame[~frame["run_id"].isin(partial)].reset_index(drop=True)
    return frame


def _migrate_into(con: sqlite3.Connection, folder: Path, warn: bool = True) -> int:
    """Within a write transaction on a database that has no rows yet: insert the complete
    runs of ``folder/runs.csv``, if there is one; return how many runs came in."""
    if con.execute("SELECT 1 FROM rows LIMIT 1").fetchone() is not None:
        return 0
    legacy = _load_csv(folder, complete=True, warn=warn)
    _insert(con, legacy)
    return legacy["run_id"].nunique() if len(legacy) else 0


def migrate(folder: Path) -> int:
    """Move ``folder/runs.csv``'s complete runs into ``folder/runs.sqlite`` (none rerun) and
    export the CSV again from it; return how many runs it holds. A folder whose database
    holds rows already is left as it is."""
    folder = Path(folder)
    with _database(folder, write=True) as con:
        _migrate_into(con, folder)
    export_runs(folder)
    return load_runs(folder)["run_id"].nunique() if (folder / DB_NAME).exists() else 0


def export_runs(folder: Path) -> None:
    """Write ``runs.csv`` (and ``runs.parquet`` when pyarrow imports), each atomically, from
    the database: what people and diffs read (the database stays the source)."""
    folder = Path(folder)
    frame = load_runs(folder, warn=False)
    if (folder / DB_NAME).exists():
        _write_exports(frame, folder)


def _write_exports(frame: pd.DataFrame, folder: Path) -> None:
    with atomic_write(folder / CSV_NAME) as tmp:
        frame.to_csv(tmp, index=False)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return
    with atomic_write(folder / "runs.parquet") as tmp:
        frame.to_parquet(tmp, index=False)


def write_runs(frame: pd.DataFrame, folder: Path) -> None:
    """Make ``frame`` the folder's rows (the database's, in one transaction) and export them.

    This replaces every row: to add rows to a folder others may write too, use
    :func:`commit_runs`."""
    folder = Path(folder)
    with _database(folder, write=True) as con:
        con.execute("DELETE FROM rows")
        _insert(con, ordered_columns(frame) if len(frame) else frame)
    _write_exports(load_runs(folder), folder)


def _finished_ok(frame: pd.DataFrame) -> set[str]:
    if not len(frame):
        return set()
    done = set(frame["run_id"]) - incomplete_runs(frame)
    failed = set(frame.loc[frame["status"] == "failed", "run_id"])
    return done - failed


def commit_runs(
    folder: Path, rows: Iterable[dict] | pd.DataFrame, if_absent: Iterable[dict] = ()
) -> None:
    """Put rows into ``folder/runs.sqlite`` in one transaction.

    The old rows of each run in ``rows`` are replaced by its new ones, the rest is kept (other
    writers' rows too). ``if_absent`` rows (a lost worker's ``failed`` rows) go in only for
    runs that have no complete, not failed rows stored: a run that could not be run again
    keeps its old result. A folder with only a ``runs.csv`` is migrated first, in the same
    transaction. The time this takes grows with the rows committed, not with the database.
    """
    new = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))
    fallback = pd.DataFrame(list(if_absent))
    if not len(new) and not len(fallback):
        return
    folder = Path(folder)
    with _database(folder, write=True) as con:
        _migrate_into(con, folder)
        if len(fallback):
            stored = _read_database(con, fallback["run_id"])
            fallback = fallback[~fallback["run_id"].isin(_finished_ok(stored))]
            if len(new):
                fallback = fallback[~fallback["run_id"].isin(set(new["run_id"]))]
        for part in (new, fallback):
            if len(part):
                _delete(con, part["run_id"])
                _insert(con, part)


def prune_runs(folder: Path, keep: Iterable[str]) -> int:
    """Drop from the folder's database, in one transaction, the rows of every run whose id is
    not in ``keep`` (e.g. the runs of an earlier configuration, whose ids differ from this
    one's), export the rest, and return how many runs were dropped."""
    keep = set(keep)
    folder = Path(folder)
    if not (folder / DB_NAME).exists() and not (folder / CSV_NAME).exists():
        return 0
    with _database(folder, write=True) as con:
        _migrate_into(con, folder)
        stored = {r for (r,) in con.execute("SELECT DISTINCT run_id FROM rows")}
        stale = stored - keep
        _delete(con, stale)
    export_runs(folder)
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
