"""Results that survive interruption, concurrency and dead workers: one test per way a finished
run used to be lost (concurrent writers, an interrupted ``--force``, a half-written row, an
incomplete run, a killed worker, a killed figure write, a Ctrl-C that hung).

Runs here do not fly missions: the worker function is replaced by a stub that returns rows of
the shape the real one does, in this process (``monkeypatch``) or, for process pools, in each
worker process (the pool's initializer, :func:`_stub_worker`, which spawned workers import
from this module)."""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from experiments import analysis, executors, runner, store, worker
from experiments.config import ExperimentConfig, PlannerSpec
from replan.atomic import atomic_write, save_figure, write_text

CONFIG = ExperimentConfig(
    name="stub",
    terrains=("tank",),
    planners=(PlannerSpec("paper", grid={"min_cover": [1, 2, 3, 4, 5, 6]}),),
    seeds=(0,),
)
TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent

# ----------------------------------------------------------------------------- the stub worker

#: Set in each process by :func:`_stub_worker`: the run (by min_cover) that kills its worker,
#: the runs that sleep, for how long, and where a run marks that it started.
_STUB: dict = {"kill": None, "sleep_from": None, "sleep_s": 0.0, "started": None}


def _min_cover(spec) -> int:
    return int(dict(spec.params)["min_cover"])


def fake_rows(spec, context, cost: float | None = None) -> list[dict]:
    """Rows as :func:`experiments.worker.execute_run` gives them, without a mission."""
    base = worker._identity(spec, context)
    meta = {
        "status": "ok",
        "error": "",
        "notes": "",
        "params_all": "",
        "wall_s": 0.01,
        "run_rows": 2,
        "format_version": store.FORMAT_VERSION,
        "git_revision": context.get("git_revision", ""),
        "started_at": f"{time.time_ns()}",
    }
    final = 100.0 + _min_cover(spec) if cost is None else cost
    return [
        base | {"phase": "initial", "coverage": 0.7, "cost": 0.0} | meta,
        base | {"phase": "reobservation", "coverage": 0.9, "cost": final} | meta,
    ]


def _stub_execute(spec, context):
    mc = _min_cover(spec)
    if _STUB["started"]:
        (Path(_STUB["started"]) / f"{mc}").write_text(str(os.getpid()))
    if mc == _STUB["kill"]:
        os.kill(os.getpid(), signal.SIGKILL)  # as the out-of-memory killer would
    if _STUB["sleep_from"] is not None and mc >= _STUB["sleep_from"]:
        time.sleep(_STUB["sleep_s"])
    return fake_rows(spec, context)


def _stub_worker(kill=None, sleep_from=None, sleep_s=0.0, started=None) -> None:
    """A pool worker's initializer: runs are :func:`_stub_execute`."""
    _STUB.update(kill=kill, sleep_from=sleep_from, sleep_s=sleep_s, started=started)
    worker.execute_run = _stub_execute


@pytest.fixture
def stub(monkeypatch):
    """Runs in this process are the stub; returns the list of runs executed."""
    executed = []

    def execute(spec, context):
        executed.append(spec)
        return fake_rows(spec, context)

    monkeypatch.setattr(worker, "execute_run", execute)
    monkeypatch.setattr(runner, "git_revision", lambda: "")  # whatever state the tree is in
    return executed


def _run(out: Path, config: ExperimentConfig = CONFIG, **kwargs) -> pd.DataFrame:
    return runner.run(config, executor="serial", out_dir=out, progress=False, **kwargs)


def _runs_on_disk(folder: Path) -> set[str]:
    stored = store.load_runs(folder, warn=False)  # no columns while nothing is stored
    return set(stored["run_id"]) if len(stored) else set()


def _only_csv(folder: Path) -> Path:
    """Leave ``folder`` as a runner before the database left it: its ``runs.csv`` only."""
    for name in (store.DB_NAME, f"{store.DB_NAME}-wal", f"{store.DB_NAME}-shm"):
        (folder / name).unlink(missing_ok=True)
    return folder / store.CSV_NAME


# ----------------------------------------------------------------------------- concurrency


def test_concurrent_commits_keep_every_writers_rows(tmp_path):
    specs = CONFIG.runs()
    context = {"experiment": "stub", "git_revision": ""}

    def write(k: int) -> None:
        for j in range(5):  # many small commits, interleaved with the other writers'
            spec = specs[k]
            rows = [r | {"run_id": f"{spec.run_id}-{j}"} for r in fake_rows(spec, context)]
            store.commit_runs(tmp_path, rows)

    threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    frame = store.load_runs(tmp_path)
    assert len(frame) == 4 * 5 * 2 and frame["run_id"].nunique() == 20
    assert not list(tmp_path.glob(".runs.*"))  # no temporary file left behind


def _run_in_process(out: str, seed: int) -> None:
    """A second process running the stub experiment with another seed into the same folder."""
    import dataclasses

    worker.execute_run = _stub_execute
    runner.run(
        dataclasses.replace(CONFIG, seeds=(seed,)), "serial", out_dir=Path(out), progress=False
    )


def test_two_processes_into_one_folder_keep_both_runs_rows(tmp_path):
    import dataclasses
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    others = [context.Process(target=_run_in_process, args=(str(tmp_path), s)) for s in (1, 2)]
    for p in others:
        p.start()
    for p in others:
        p.join(timeout=120)
        assert p.exitcode == 0
    configs = [dataclasses.replace(CONFIG, seeds=(s,)) for s in (1, 2)]
    expected = {s.run_id for c in configs for s in c.runs()}
    assert _runs_on_disk(tmp_path / "stub") == expected
    assert len(store.load_runs(tmp_path / "stub")) == 2 * len(expected)


# ----------------------------------------------------------------------------- --force, Ctrl-C


def test_an_interrupted_force_keeps_the_runs_not_redone_yet(tmp_path, stub, monkeypatch):
    _run(tmp_path)
    folder = tmp_path / "stub"
    before = store.load_runs(folder).set_index(["run_id", "phase"])
    calls = []

    def interrupted_after_one(spec, context):
        calls.append(spec)
        if len(calls) > 1:
            raise KeyboardInterrupt
        return fake_rows(spec, context, cost=7.0)

    monkeypatch.setattr(worker, "execute_run", interrupted_after_one)
    with pytest.raises(runner.Interrupted, match=r"the 1 runs finished before it are saved"):
        _run(tmp_path, force=True)
    after = store.load_runs(folder).set_index(["run_id", "phase"]).sort_index()
    before = before.sort_index()
    assert after.index.equals(before.index)  # every run is still there
    redone = calls[0].run_id
    assert after.loc[(redone, "reobservation"), "cost"] == 7.0  # the new result is in
    untouched = after.drop(index=redone, level="run_id")
    pd.testing.assert_frame_equal(untouched, before.drop(index=redone, level="run_id"))


# ----------------------------------------------------------------------------- damaged files


@pytest.mark.parametrize("where", ["in a quoted field", "at the end of the row"])
def test_a_half_written_row_is_dropped_with_a_warning_and_its_run_rerun(tmp_path, stub, where):
    """A runs.csv of a runner before the database (or cut off by hand): read as it was, and
    migrated into the database by the next commit."""
    _run(tmp_path)
    path = _only_csv(tmp_path / "stub")
    data = path.read_bytes()
    last = data.rstrip(b"\n").rfind(b"\n") + 1
    # inside the last row's params ("{""min_cover"":6}"), or just before its newline
    cut = data.index(b'min_cover""', last) if where == "in a quoted field" else len(data) - 3
    path.write_bytes(data[:cut])
    with pytest.warns(UserWarning) as caught:
        frame = store.load_runs(path.parent)
    said = [str(w.message) for w in caught]
    assert any("dropped 1 half-written row" in m for m in said), said
    assert any("1 incomplete run" in m for m in said), said  # the cut run: left out
    assert frame["run_id"].nunique() == 5
    stub.clear()
    with pytest.warns(UserWarning, match="half-written|incomplete"):
        rows = _run(tmp_path)
    assert [_min_cover(s) for s in stub] == [6]  # only the cut run is run again
    assert len(rows) == 12 and rows["run_id"].nunique() == 6
    assert rows.groupby("run_id").size().eq(2).all()
    assert (path.parent / store.DB_NAME).exists()  # migrated, and the CSV exported whole again
    assert _runs_on_disk(path.parent) == set(rows["run_id"])
    pd.testing.assert_frame_equal(store._load_csv(path.parent, True, True), rows)


@pytest.mark.parametrize("legacy", [False, True])
def test_a_run_with_only_its_initial_row_is_rerun(tmp_path, stub, legacy):
    _run(tmp_path)
    folder = tmp_path / "stub"
    frame = store.load_runs(folder)
    _only_csv(folder)
    victim = frame["run_id"].iloc[4]
    frame = frame.drop(
        index=frame.index[(frame["run_id"] == victim) & (frame["phase"] != "initial")]
    )
    if legacy:  # rows of a runner from before `run_rows`: a run needs a row after `initial`
        frame = frame.drop(columns="run_rows")
    frame.to_csv(folder / "runs.csv", index=False)
    assert store.incomplete_runs(frame) == {victim}
    with pytest.warns(UserWarning, match="1 incomplete run"):
        assert victim not in set(store.load_runs(folder)["run_id"])
    stub.clear()
    with pytest.warns(UserWarning, match="incomplete"):
        rows = _run(tmp_path)
    assert [s.run_id for s in stub] == [victim]
    # the summary is of final phases only: no initial row (cost 0) counted as a result
    last = analysis.final_phase(rows)
    assert len(last) == 6 and (last["phase"] == "reobservation").all()
    assert last["cost"].mean() == pytest.approx(103.5)


def test_a_failed_run_is_complete_and_a_runs_table_of_another_kind_is_refused(tmp_path):
    failed = pd.DataFrame(
        {"run_id": ["a"], "phase": [""], "status": ["failed"], "format_version": [1]}
    )
    assert store.incomplete_runs(failed) == set()
    (tmp_path / "runs.csv").write_text("terrain,faces\ntank,10\nvents,")
    with pytest.raises(ValueError, match="incompatible runner"):
        store.load_runs(tmp_path)


# ----------------------------------------------------------------------------- dead workers


def test_a_killed_worker_is_retried_and_its_run_reported_failed(tmp_path, monkeypatch):
    pool = functools.partial(executors.make_pool, initializer=_stub_worker, initargs=(3,))
    monkeypatch.setattr(executors, "make_pool", pool)
    rows = runner.run(CONFIG, executor=2, out_dir=tmp_path, progress=False, retries=1)
    by_cover = {_min_cover(s): s.run_id for s in CONFIG.runs()}
    failed = runner.failed_runs(rows)
    assert list(failed["run_id"]) == [by_cover[3]]
    assert "worker lost" in failed["error"].item() and "died 2 times" in failed["error"].item()
    ok = rows[rows["status"] == "ok"]
    assert set(ok["run_id"]) == set(by_cover.values()) - {by_cover[3]}  # the others all ran
    assert ok.groupby("run_id").size().eq(2).all()
    on_disk = store.load_runs(tmp_path / "stub")
    assert set(on_disk["run_id"]) == set(by_cover.values())


def test_a_lost_worker_keeps_a_forced_runs_old_result(tmp_path):
    spec = CONFIG.runs()[0]
    context = {"experiment": "stub", "git_revision": ""}
    old = fake_rows(spec, context, cost=5.0)
    store.commit_runs(tmp_path, old)
    lost = worker.lost_worker_rows(spec, executors.WorkerLost("died"), context)
    store.commit_runs(tmp_path, [], if_absent=lost)
    frame = store.load_runs(tmp_path)
    assert list(frame["status"]) == ["ok", "ok"] and frame["cost"].iloc[1] == 5.0
    other = CONFIG.runs()[1]
    store.commit_runs(
        tmp_path, [], if_absent=worker.lost_worker_rows(other, RuntimeError(), context)
    )
    assert store.load_runs(tmp_path).set_index("run_id").loc[other.run_id, "status"] == "failed"


def test_an_experiment_with_a_failed_run_exits_1_and_lists_it(tmp_path, monkeypatch, capsys):
    def execute(spec, context):
        if _min_cover(spec) == 2:
            return worker.lost_worker_rows(spec, RuntimeError("boom"), context)
        return fake_rows(spec, context)

    monkeypatch.setattr(worker, "execute_run", execute)
    argv = ["--serial", "--no-progress", "--out", str(tmp_path)]
    code = runner.experiment_command(
        argv,
        name="stub",
        description="",
        quick_help="",
        config=lambda a: CONFIG,
        report=lambda *a: [],
    )
    assert code == 1
    out = capsys.readouterr().out
    assert "1 failed runs:" in out and "RuntimeError: boom" in out


# ----------------------------------------------------------------------------- atomic files


class _DyingFigure:
    """A figure whose save writes half a file and then dies."""

    def __init__(self, error: type[BaseException]):
        self.error = error

    def savefig(self, path, **kwargs):
        Path(path).write_bytes(b"\x89PNG half")
        raise self.error("killed while saving")


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_a_killed_figure_write_leaves_the_old_file_and_no_partial_one(tmp_path, error):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(2, 2))
    FigureCanvasAgg(fig)
    fig.subplots().plot([0, 1], [1, 0])
    path = save_figure(fig, tmp_path / "figure.png", dpi=50)
    before = path.read_bytes()
    assert before.startswith(b"\x89PNG") and len(before) > 100
    with pytest.raises(error):
        save_figure(_DyingFigure(error), path)
    assert path.read_bytes() == before
    write_text(tmp_path / "table.md", "old\n")
    with pytest.raises(error), atomic_write(tmp_path / "table.md") as tmp:
        tmp.write_text("half")
        raise error("killed")
    assert (tmp_path / "table.md").read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure.png", "table.md"]


@pytest.mark.parametrize("kind", ["fifo", "folder", "symlink"])
def test_a_write_refuses_a_target_that_is_not_a_regular_file(kind, tmp_path):
    """A rename over a device, a FIFO, a folder or a link would destroy what was there (run as
    root, ``--html /dev/null`` replaced the system's /dev/null with a file)."""
    target = tmp_path / "out.html"
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "folder":
        target.mkdir()
    else:
        (tmp_path / "real.html").write_text("kept\n")
        target.symlink_to(tmp_path / "real.html")
    names = {"fifo": "a FIFO", "folder": "a folder", "symlink": "a symbolic link"}
    with pytest.raises(ValueError, match=f"will not write {target}: it is {names[kind]}"):
        write_text(target, "new\n")
    assert os.path.lexists(target)
    if kind == "symlink":
        assert target.is_symlink() and (tmp_path / "real.html").read_text() == "kept\n"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp.html")]
    write_text(tmp_path / "new.html", "new\n")  # a new path is written
    write_text(tmp_path / "new.html", "newer\n")  # and a regular file replaced
    assert (tmp_path / "new.html").read_text() == "newer\n"


def test_replan_show_refuses_to_write_over_a_fifo(tmp_path, capsys):
    from experiments import cli

    fifo = tmp_path / "tank.png"
    os.mkfifo(fifo)
    assert cli.main(["show", "tank", "--out", str(fifo)]) == 2
    assert f"will not write {fifo}: it is a FIFO" in capsys.readouterr().err
    assert fifo.exists() and not fifo.is_file()


def test_replan_plot_saves_its_figures_atomically(tmp_path, monkeypatch, load_terrain):
    from replan import plot

    path = tmp_path / "tank.png"
    path.write_bytes(b"previous")

    def dying(fig, tmp, **kwargs):
        Path(tmp).write_bytes(b"half")
        raise KeyboardInterrupt

    monkeypatch.setattr("matplotlib.figure.Figure.savefig", dying)
    with pytest.raises(KeyboardInterrupt):
        plot.save_terrain_figure(load_terrain("tank"), path, dpi=20)
    assert path.read_bytes() == b"previous" and [p.name for p in tmp_path.iterdir()] == ["tank.png"]


def test_quick_outputs_have_names_of_their_own():
    assert store.quick_name("table.md", True) == "table_quick.md"
    assert store.quick_name("table.md", False) == "table.md"
    assert store.quick_folder(Path("results/scaling")) == Path("results/scaling_quick")
    assert store.quick_folder(Path("results/scaling"), False) == Path("results/scaling")
    assert store.quick_folder(Path("results/scaling_quick")) == Path("results/scaling_quick")


# ----------------------------------------------------------------------------- SIGINT


_SCRIPT = """
import functools, sys
sys.path[:0] = [{tests!r}, {root!r}]
import test_store
from experiments import executors, runner

executors.make_pool = functools.partial(
    executors.make_pool, initializer=test_store._stub_worker,
    initargs=(None, 3, 120.0, {started!r}),
)
sys.exit(runner.experiment_command(
    ["--workers", "2", "--no-progress", "--out", {out!r}],
    name="stub", description="", quick_help="", config=lambda a: test_store.CONFIG,
    report=lambda *a: [],
))
"""


def _start_stub_experiment(tmp_path: Path) -> tuple[Path, subprocess.Popen]:
    """The stub experiment (:data:`_SCRIPT`) in a process of its own session; its runs mark
    in the folder returned when they start."""
    started = tmp_path / "started"
    started.mkdir()
    script = _SCRIPT.format(
        tests=str(TESTS), root=str(ROOT), started=str(started), out=str(tmp_path)
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    return started, proc


@pytest.mark.parametrize("how", ["once", "twice"])
def test_sigint_stops_a_running_experiment_within_seconds(tmp_path, how):
    started, proc = _start_stub_experiment(tmp_path)
    try:
        deadline = time.monotonic() + 120
        by_cover = {_min_cover(s): s.run_id for s in CONFIG.runs()}
        # runs 1 and 2 finish at once (and are saved); 3 and 4 then sleep for two minutes
        while not (
            (started / "3").exists()
            and (started / "4").exists()
            and (tmp_path / "stub" / store.DB_NAME).exists()
            and {by_cover[1], by_cover[2]} <= _runs_on_disk(tmp_path / "stub")
        ):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the runs did not start"
            time.sleep(0.1)
        sleepers = [int((started / n).read_text()) for n in ("3", "4")]
        if how == "once":  # to the process group, as a Ctrl-C in a terminal
            os.killpg(proc.pid, signal.SIGINT)
        else:  # to the process only, as `timeout -s INT`, then a second Ctrl-C
            proc.send_signal(signal.SIGINT)
            time.sleep(0.05)
            proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)  # a generous bound: it used to hang for good
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    # 130: stopped by the runner; -SIGINT: the second Ctrl-C came once all was done, and ended
    # the interpreter on its way out
    assert proc.returncode == 130 or (how != "once" and proc.returncode == -signal.SIGINT), err
    assert "interrupted" in err
    if how == "once":
        assert "the 2 runs finished before it are saved" in err
        assert "4 runs are not done" in err
    assert _runs_on_disk(tmp_path / "stub") == {by_cover[1], by_cover[2]}
    for pid in sleepers:  # no worker is left running (given a loaded machine time to reap it)
        gone = time.monotonic() + 10.0
        while _alive(pid) and time.monotonic() < gone:
            time.sleep(0.05)
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting to be reaped does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state != "Z"


def test_workers_end_when_the_main_process_is_killed(tmp_path):
    """A SIGKILL of the experiment's main process alone (an out-of-memory kill, a container
    stop) left its pool workers running for good; they now end within seconds."""
    from experiments.executors import PARENT_WATCH_S

    started, proc = _start_stub_experiment(tmp_path)
    try:
        deadline = time.monotonic() + 120
        while not ((started / "3").exists() and (started / "4").exists()):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the runs did not start"
            time.sleep(0.1)
        sleepers = [int((started / n).read_text()) for n in ("3", "4")]
        proc.kill()  # the main process only, not its group
        proc.wait(timeout=30)
        for pid in sleepers:
            gone = time.monotonic() + 10.0 + 2 * PARENT_WATCH_S
            while _alive(pid) and time.monotonic() < gone:
                time.sleep(0.05)
            assert not _alive(pid), f"worker {pid} outlived its killed parent"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def test_prune_drops_only_the_runs_of_other_configurations(tmp_path):
    context = {"experiment": "stub", "git_revision": ""}
    a, b = CONFIG.runs()[:2]
    store.commit_runs(tmp_path, fake_rows(a, context) + fake_rows(b, context))
    assert store.prune_runs(tmp_path, {a.run_id}) == 1
    assert _runs_on_disk(tmp_path) == {a.run_id}
    assert store.prune_runs(tmp_path, {a.run_id}) == 0  # nothing left to drop
    assert store.prune_runs(tmp_path / "absent", {a.run_id}) == 0


def test_prune_refuses_quick_runs(capsys):
    from experiments import compare

    with pytest.raises(SystemExit):
        compare.main(["--quick", "--prune"])
    assert "with --quick it would drop the full runs" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the database


def test_a_file_that_is_not_one_of_our_databases_is_refused_and_left_alone(tmp_path):
    import sqlite3

    path = tmp_path / store.DB_NAME
    path.write_bytes(b"terrain,faces\ntank,10\n")
    with pytest.raises(ValueError, match="is not a results database of this runner"):
        store.load_runs(tmp_path)
    with pytest.raises(ValueError, match="is not a results database of this runner"):
        store.commit_runs(tmp_path, [{"run_id": "a", "status": "ok"}])
    assert path.read_bytes() == b"terrain,faces\ntank,10\n"
    path.unlink()
    con = sqlite3.connect(path)  # another program's SQLite file
    con.execute("CREATE TABLE notes (x)")
    con.commit()
    con.close()
    with pytest.raises(ValueError, match=r"an SQLite file of another program \(application_id 0x0"):
        store.commit_runs(tmp_path, [{"run_id": "a", "status": "ok"}])


def test_a_database_of_a_newer_schema_is_refused(tmp_path):
    import sqlite3

    store.commit_runs(tmp_path, [{"run_id": "a", "status": "ok"}])
    con = sqlite3.connect(tmp_path / store.DB_NAME)
    con.execute(f"PRAGMA user_version = {store.SCHEMA_VERSION + 1}")
    con.close()
    message = rf"newer replan \(results schema {store.SCHEMA_VERSION + 1}; this one reads up to"
    with pytest.raises(ValueError, match=message):
        store.load_runs(tmp_path)
    with pytest.raises(ValueError, match=message):
        store.commit_runs(tmp_path, [{"run_id": "b", "status": "ok"}])


def test_a_writer_that_waits_for_the_lock_says_so_and_gives_up_in_time(
    tmp_path, monkeypatch, capsys
):
    import sqlite3

    store.commit_runs(tmp_path, [{"run_id": "a", "status": "ok"}])
    monkeypatch.setattr(store, "LOCK_SAY_S", 0.05)
    monkeypatch.setattr(store, "LOCK_WAIT_S", 0.5)
    holder = sqlite3.connect(tmp_path / store.DB_NAME, isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # another writer, in the middle of its transaction
    try:
        with pytest.raises(TimeoutError, match=r"gave up after \d+ s waiting for .*runs.sqlite"):
            store.commit_runs(tmp_path, [{"run_id": "b", "status": "ok"}])
        assert "another process is writing it (giving up after 0.5 s)" in capsys.readouterr().err
        assert _runs_on_disk(tmp_path) == {"a"}  # readers do not wait for writers
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    store.commit_runs(tmp_path, [{"run_id": "b", "status": "ok"}])
    assert _runs_on_disk(tmp_path) == {"a", "b"}


def test_every_run_is_in_the_database_before_the_next_one_is_reported(tmp_path, monkeypatch):
    """A run waits in no buffer: with a large store (before, a SIGKILL lost 3 of 4 finished
    runs waiting while a 34 MB runs.csv was rewritten), it is committed as it finishes."""
    folder = tmp_path / "stub"
    big = pd.DataFrame({"run_id": [f"old{i // 2}" for i in range(20_000)], "status": "ok"})
    store.write_runs(big.assign(phase="x", format_version=store.FORMAT_VERSION), folder)
    seen = []

    def execute(executor, specs, context, retries):
        for k, spec in enumerate(specs):
            # every run yielded before this one is in the database already
            seen.append(_runs_on_disk(folder) >= {s.run_id for s in specs[:k]})
            yield spec, fake_rows(spec, context)

    monkeypatch.setattr(runner, "execute", execute)
    _run(tmp_path)
    assert seen == [True] * len(CONFIG.runs())
    assert _runs_on_disk(folder) >= {s.run_id for s in CONFIG.runs()}


def test_a_csv_is_migrated_into_the_database_whole_and_the_export_matches_it(tmp_path, stub):
    _run(tmp_path)
    folder = tmp_path / "stub"
    rows = store.load_runs(folder)
    _only_csv(folder)
    assert store.migrate(folder) == rows["run_id"].nunique()
    pd.testing.assert_frame_equal(store.load_runs(folder), rows)
    pd.testing.assert_frame_equal(store._load_csv(folder, True, True), rows)
    assert store.migrate(folder) == rows["run_id"].nunique()  # once only: nothing doubled
    assert len(store.load_runs(folder)) == len(rows)


@pytest.mark.parametrize(
    "name", sorted(p.parent.name for p in (ROOT / "results").glob(f"*/{store.DB_NAME}"))
)
def test_each_committed_runs_csv_is_its_databases_export(name):
    folder = ROOT / "results" / name
    pd.testing.assert_frame_equal(
        store._load_csv(folder, complete=False, warn=True), store.load_runs(folder)
    )
