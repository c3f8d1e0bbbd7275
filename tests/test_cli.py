"""The `replan` command's registries: `replan bench` reaches every benchmark script, an unknown
name is an error naming the known ones, and the experiments' shared command line (none of the
benchmarks or experiments is run)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pandas as pd
import pytest

from experiments import cli, compare, runner, sweep_threshold, sweep_turn_weight
from experiments.config import ExperimentConfig

EXPERIMENTS_DIR = Path(__file__).resolve().parents[1] / "experiments"
BENCH_FILES = sorted(EXPERIMENTS_DIR.glob("bench_*.py"))


def test_every_bench_script_on_disk_is_registered_with_its_main():
    on_disk = {path.stem.removeprefix("bench_") for path in BENCH_FILES}
    assert on_disk, "no experiments/bench_*.py found"
    assert set(cli.BENCHES) == on_disk
    for name, target in cli.BENCHES.items():
        assert target == f"experiments.bench_{name}:main"
        tree = ast.parse((EXPERIMENTS_DIR / f"bench_{name}.py").read_text())
        mains = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main"]
        assert len(mains) == 1 and [a.arg for a in mains[0].args.args] == ["argv"], name


def test_replan_bench_without_a_name_lists_every_benchmark(capsys):
    assert cli.main(["bench"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()[1:]]
    assert listed == list(cli.BENCHES)


def test_replan_bench_help_names_every_benchmark(capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main(["bench", "--help"])
    assert stop.value.code == 0
    help_text = " ".join(capsys.readouterr().out.split())
    assert ", ".join(cli.BENCHES) in help_text


def test_an_unknown_benchmark_is_an_error_naming_the_known_ones(capsys):
    known = "unknown benchmark 'nope'; known benchmarks: budget, contenders"
    with pytest.raises(KeyError, match=known):
        cli.bench_main("nope")
    assert cli.main(["bench", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown benchmark 'nope'" in err and ", ".join(cli.BENCHES) in err


def test_replan_bench_passes_the_remaining_arguments_to_the_script(monkeypatch):
    seen = []

    def fake_main(argv):
        seen.append((list(argv), sys.argv[0]))
        return 3

    monkeypatch.setattr(cli, "bench_main", lambda name: fake_main)
    argv0 = sys.argv[0]
    assert cli.main(["bench", "world", "--repeats", "2", "--help"]) == 3
    assert seen == [(["--repeats", "2", "--help"], "replan bench world")]
    assert sys.argv[0] == argv0


@pytest.mark.parametrize(
    "module, with_seeds", [(compare, False), (sweep_threshold, True), (sweep_turn_weight, True)]
)
def test_the_runner_experiments_keep_their_options(module, with_seeds, capsys):
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"])
    assert stop.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: replan experiment {module.NAME} ")
    options = ["--quick", "--profile", "--force", "--retry-failed", "--out", "--workers"]
    options += ["--serial", "--dask-local", "--scheduler", "--no-progress"]
    for option in options + (["--seeds"] if with_seeds else []):
        assert option in text, option
    assert ("--seeds" in text) == with_seeds


def test_experiment_command_runs_reports_failures_and_says_what_it_wrote(
    monkeypatch, tmp_path, capsys
):
    config = ExperimentConfig(name="tiny", terrains=("tank",), planners=("paper",), seeds=(0, 1))
    rows = pd.DataFrame(
        {"terrain": ["tank", "tank"], "status": ["ok", "failed"], "error": ["", "Boom: x"]}
    )
    calls = {}

    def fake_run_from_args(cfg, args):
        calls["run"] = (cfg, args.serial, args.seeds, args.profile, args.out)
        return rows, 12.0

    def report(got_rows, folder, quick, wall_s):
        calls["report"] = (got_rows, folder, quick, wall_s)
        print("findings")
        return ["table_quick.md", "figure_quick.png"]

    monkeypatch.setattr(runner, "run_from_args", fake_run_from_args)
    argv = ["--quick", "--seeds", "0", "1", "--profile", "tank", "--serial", "--out", str(tmp_path)]
    code = runner.experiment_command(
        argv,
        name="tiny",
        description="a tiny experiment",
        quick_help="quick",
        config=lambda args: config,
        report=report,
        seeds=(0,),
        failed_columns=("terrain", "error"),
    )
    assert code == 1  # a run failed
    assert calls["run"] == (config, True, [0, 1], "tank", tmp_path)
    assert calls["report"][1:] == (tmp_path / "tiny", True, 12.0)
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "findings"
    assert out[2] == "1 failed runs:" and "Boom: x" in out[4]
    assert out[-1] == (
        f"2 runs in 12 s; wrote {tmp_path / 'tiny'}/runs.csv, table_quick.md, figure_quick.png"
    )


def test_replan_terrains_lists_the_tank_family_and_names_the_field_sites(capsys):
    assert cli.main(["terrains"]) == 0
    out = capsys.readouterr().out
    rows = [line.split()[0] for line in out.splitlines()[1:-1]]
    assert rows == ["tank", "rough", "vents", "canyon", "topobathy"]
    assert out.splitlines()[-1].startswith("field family: field20, field50, field100, field200")


def test_compare_reports_memory_only_when_every_run_measured_it():
    rows = pd.DataFrame({"peak_rss_gb": [1.0, 2.0]})
    assert "peak_rss_gb" in compare.metrics_of(rows)
    assert "peak_rss_gb" not in compare.metrics_of(rows.assign(peak_rss_gb=[1.0, None]))
    assert compare.metrics_of(pd.DataFrame({"x": [1]})) == compare.METRICS
