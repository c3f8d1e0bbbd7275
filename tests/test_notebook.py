"""The analysis notebook runs end to end on a small results fixture, and states its findings."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

nbclient = pytest.importorskip("nbclient")
nbformat = pytest.importorskip("nbformat")

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "analysis.ipynb"
FIXTURE = ROOT / "tests" / "fixtures" / "results"


def _execute(results: Path, monkeypatch) -> nbformat.NotebookNode:
    monkeypatch.setenv("REPLAN_RESULTS", str(results))
    # a kernel that cannot find the checkout would fail on `import experiments`
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    )
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb,
        timeout=120,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOK.parent)}},
    )
    client.execute()
    return nb


def _text(cell) -> str:
    """Everything a cell showed: streams, and the plain or markdown form of displays."""
    parts = []
    for out in cell.get("outputs", []):
        if out.get("output_type") == "stream":
            parts.append(out.get("text", ""))
        data = out.get("data", {})
        parts.append(data.get("text/markdown", data.get("text/plain", "")))
    return "\n".join(parts)


def _tagged(nb, tag: str):
    cells = [c for c in nb.cells if tag in c.get("metadata", {}).get("tags", [])]
    assert len(cells) == 1, f"expected one cell tagged {tag!r}, found {len(cells)}"
    return cells[0]


def test_notebook_runs_on_the_fixture_and_states_its_findings(monkeypatch):
    nb = _execute(FIXTURE, monkeypatch)
    errors = [o for c in nb.cells for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors, errors
    compare = _text(_tagged(nb, "statement-compare"))
    assert "**tank**: the Pareto front, cheapest first, is " in compare
    assert "believed minus true coverage is" in _text(_tagged(nb, "statement-gap"))
    assert "Pareto front (cost up, truth coverage up)" in _text(_tagged(nb, "statement-threshold"))
    assert "The duration is least at the default W" in _text(_tagged(nb, "statement-turn-weight"))
    assert "Coverage evaluation grows as F^" in _text(_tagged(nb, "statement-scaling"))
    assert "reported coverages, ours differ by" in _text(_tagged(nb, "statement-paper-tank"))


def test_notebook_skips_sections_whose_results_are_missing(monkeypatch, tmp_path):
    nb = _execute(tmp_path, monkeypatch)
    shown = "\n".join(_text(c) for c in nb.cells if c.cell_type == "code")
    for name in ("compare", "sweep_threshold", "sweep_turn_weight"):
        assert f"{name}: skipped, no runs in" in shown
    for name in ("scaling", "paper_tank"):
        assert f"{name}: skipped, there is no" in shown
