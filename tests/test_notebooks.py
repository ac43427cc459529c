"""Every notebook in notebooks/ executes top to bottom on small data, so none of them rots."""

from __future__ import annotations

from pathlib import Path

import pytest

from .conftest import SHARED_DATA

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))


def execute(notebook: Path) -> None:
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(notebook, as_version=4)
    # Raises CellExecutionError, with the failing cell and its traceback, on any error.
    NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        resources={"metadata": {"path": str(notebook.parent)}},
    ).execute()
    errors = [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    assert not errors


@pytest.mark.parametrize("data", ["default", "synthetic"])
def test_data_notebook_executes(data, tmp_path, monkeypatch):
    """``default`` uses ../shared/data when present; ``synthetic`` forces the offline corpus."""
    if data == "default" and not (SHARED_DATA / "beat2_mini").is_dir():
        pytest.skip("no ../shared/data here: the default case would run the synthetic one again")
    monkeypatch.setenv("GLOBALDIFF_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("GLOBALDIFF_NOTEBOOK_FAST", "1")
    monkeypatch.delenv("GLOBALDIFF_CKPT", raising=False)
    if data == "synthetic":
        monkeypatch.setenv("GLOBALDIFF_SHARED_DATA", "")
    execute(NOTEBOOK_DIR / "data_and_representation.ipynb")
    assert (tmp_path / "side_by_side.mp4").is_file() and (tmp_path / "fingertip.png").is_file()


def test_results_notebook_executes_on_a_tiny_multirun(tiny_multirun, monkeypatch):
    monkeypatch.setenv("GLOBALDIFF_MULTIRUN", str(tiny_multirun))
    execute(NOTEBOOK_DIR / "ablation_results.ipynb")
    assert (tiny_multirun / "ablation.md").is_file()


def test_every_notebook_is_tested():
    assert [n.stem for n in NOTEBOOKS] == ["ablation_results", "data_and_representation"]
