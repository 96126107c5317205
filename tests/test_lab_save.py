"""Saving a notebook in JupyterLab (jupytext's contents manager: read, the kernel adds metadata, write)
gives back the tracked source byte for byte, so it never dirties the work tree."""

import jupytext
import pytest
from jupytext.config import load_jupytext_config

from uarl.notebook import NOTEBOOKS, notebook_names


@pytest.mark.parametrize("name", notebook_names())
def test_a_lab_save_leaves_the_source_unchanged(name, tmp_path):
    source = NOTEBOOKS / f"{name}.py"
    cfg = load_jupytext_config(str(NOTEBOOKS))
    assert cfg is not None, "notebooks/ sees no jupytext.toml"
    nb = jupytext.read(source, config=cfg)
    nb.metadata["language_info"] = {"name": "python", "version": "3.11.7"}  # what a running kernel adds
    for cell in nb.cells:
        cell.metadata["execution"] = {"iopub.status.idle": "2026-12-16T00:00:00Z"}
    out = tmp_path / source.name
    jupytext.write(nb, out, fmt="py:percent", config=cfg)
    assert out.read_text() == source.read_text()
