"""Each notebook's source is notebooks/NN_name.py (py:percent); the committed NN_name.ipynb, which
papermill runs and JupyterLab users open, must say the same cell for cell."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import jupytext
import pytest

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
SOURCES = sorted(NOTEBOOKS.glob("[0-9][0-9]_*.py"))


def cells(nb: dict) -> list[tuple[str, str, bool]]:
    """(cell type, source text, tagged ``parameters``) of every cell: what papermill runs."""
    return [(c["cell_type"], "".join(c["source"]), "parameters" in c["metadata"].get("tags", []))
            for c in nb["cells"]]


def disagreements(source: Path, built: Path) -> list[str]:
    """The cells in which ``built`` (.ipynb) differs from ``source`` (.py), by index."""
    want, have = cells(jupytext.read(source)), cells(json.loads(built.read_text()))
    found = [f"cell {k}: {w[:2]} in {source.name}, {h[:2]} in {built.name}"
             for k, (w, h) in enumerate(zip(want, have)) if w != h]
    if len(want) != len(have):
        found.append(f"{len(want)} cells in {source.name}, {len(have)} in {built.name}")
    return found


def test_every_notebook_has_a_source_and_every_source_a_notebook():
    assert SOURCES
    assert [p.stem for p in SOURCES] == [p.stem for p in sorted(NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"))]


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: p.stem)
def test_committed_notebook_says_what_its_source_says(source):
    assert not disagreements(source, source.with_suffix(".ipynb"))


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: p.stem)
def test_both_files_are_paired_so_jupyterlab_edits_round_trip(source):
    nb = json.loads(source.with_suffix(".ipynb").read_text())
    assert nb["metadata"]["jupytext"]["formats"] == "ipynb,py:percent"
    assert jupytext.read(source).metadata["jupytext"]["formats"] == "ipynb,py:percent"


def test_a_hand_edited_notebook_is_caught(tmp_path):
    source = SOURCES[0]
    nb = json.loads(source.with_suffix(".ipynb").read_text())
    params = next(k for k, c in enumerate(nb["cells"]) if "parameters" in c["metadata"].get("tags", []))
    untagged = dict(nb, cells=[dict(c, metadata={}) if k == params else c for k, c in enumerate(nb["cells"])])
    edited = dict(nb, cells=[*nb["cells"][:-1], dict(nb["cells"][-1], source=["print('edited')"])])
    for name, wrong in (("untagged", untagged), ("edited", edited)):
        path = tmp_path / f"{name}.ipynb"
        path.write_text(json.dumps(wrong))
        assert disagreements(source, path), name


def test_building_an_unchanged_source_leaves_the_committed_notebook_byte_identical(tmp_path):
    """What the Makefile does before papermill runs a notebook: a clean tree stays clean."""
    source = SOURCES[0]
    for path in (source, source.with_suffix(".ipynb")):
        shutil.copy(path, tmp_path / path.name)
    subprocess.run([sys.executable, "-m", "jupytext", "--quiet", "--to", "ipynb", "--update",
                    str(tmp_path / source.name)], check=True)
    assert (tmp_path / f"{source.stem}.ipynb").read_bytes() == source.with_suffix(".ipynb").read_bytes()
