"""Every notebook in notebooks/ executes top to bottom on small data, so none of them rots."""

from __future__ import annotations

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=[n.stem for n in NOTEBOOKS])
def test_notebook_executes(notebook, tmp_path, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("GLOBALDIFF_NOTEBOOK_OUT", str(tmp_path))
    monkeypatch.setenv("GLOBALDIFF_NOTEBOOK_FAST", "1")
    monkeypatch.delenv("GLOBALDIFF_CKPT", raising=False)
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
    assert (tmp_path / "side_by_side.mp4").is_file() and (tmp_path / "fingertip.png").is_file()


def test_there_is_a_data_notebook():
    assert "data_and_representation" in [n.stem for n in NOTEBOOKS]
