"""The tutorials in docs/tutorials run end to end in a fresh kernel (nbclient), as a newcomer would
run them, and are stored without outputs."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

TUTORIALS = sorted((Path(__file__).parents[3] / "docs" / "tutorials").glob("*.ipynb"))


def test_there_are_three_tutorials():
    assert [p.stem for p in TUTORIALS] == [
        "hand_closed_loop",
        "robust_filter",
        "scenario_synthesis",
    ]


def test_the_filter_tutorial_uses_the_one_call_api():
    (path,) = [p for p in TUTORIALS if p.stem == "robust_filter"]
    code = "\n".join(
        c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"
    )
    assert "add_robust_viability_filter(" in code
    assert "RobustViabilityFilter(" not in code  # not wired by hand


@pytest.mark.parametrize("path", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs(path, tmp_path):
    notebook = nbformat.read(path, as_version=4)
    for cell in notebook.cells:
        if cell.cell_type == "code":
            assert not cell.outputs and cell.execution_count is None, f"{path.name} has outputs"
    # Each notebook asserts its own results; an exception in any cell fails the test.
    NotebookClient(
        notebook,
        timeout=120,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    ).execute()
