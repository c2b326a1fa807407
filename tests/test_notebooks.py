"""The notebooks: each runs top to bottom in a fresh kernel, and is committed stripped.

Execution uses nbclient with the ``python3`` kernel that ipykernel provides from the
running interpreter's environment, and the small-size switch ``SWARM_ENVS_SMALL=1``
that every notebook reads (fewer swarms, shorter training). Any cell error fails the
test with the cell's traceback.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
EXPECTED = [
    "01_coverage",
    "02_strategies",
    "03_field_estimation",
    "04_analytic_vs_learned",
    "05_graph_coverage",
    "06_domains",
    "07_kinematics",
    "08_sensing",
]
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))


def test_every_notebook_is_there():
    assert [p.stem for p in NOTEBOOKS] == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_is_committed_without_outputs(path):
    nb = json.loads(path.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code, "a notebook without code"
    for i, cell in enumerate(code):
        assert cell["outputs"] == [], f"code cell {i} of {path.name} has outputs"
        assert cell["execution_count"] is None, f"code cell {i} was executed"
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    assert path.stat().st_size < 60_000, f"{path.name} is {path.stat().st_size} bytes"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, monkeypatch):
    monkeypatch.setenv("SWARM_ENVS_SMALL", "1")
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb,
        kernel_name="python3",
        timeout=300,
        resources={"metadata": {"path": str(NOTEBOOK_DIR)}},
    )
    t0 = time.perf_counter()
    client.execute()  # raises CellExecutionError, with the traceback, on any error
    wall = time.perf_counter() - t0
    errors = [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.get("output_type") == "error"
    ]
    assert not errors
    # Every notebook plots something (figures come back as image/png outputs).
    images = sum(
        "image/png" in out.get("data", {})
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
    )
    assert images >= 1, f"{path.name} produced no figure"
    assert wall < 240, f"{path.name} took {wall:.0f} s in small mode"
