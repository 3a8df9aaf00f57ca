"""The walk-through notebooks run top to bottom at the small size (``JAXTELE_NB_SIZE=small``).

01 (DMP/gate fits), 03 (Monte Carlo studies, ~80 s on the C-MuJoCo path) and 04 (export + run)
run in the default suite. 02 (agent fit with restarts + hard hold-out, ~2.5 min on a 2-core CPU)
is marked ``slow`` (``pytest -m slow``). Full size:
``JAXTELE_NB_SIZE=full pytest -m slow tests/test_notebooks.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

NB_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = ["01_fit_dmp", "02_fit_agent", "03_monte_carlo", "04_export_and_run"]
FAST = ["01_fit_dmp", "03_monte_carlo", "04_export_and_run"]
MJX = ["02_fit_agent"]


def _run(name: str, tmp_path: Path, size: str) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(NB_DIR / f"{name}.ipynb", as_version=4)
    env = {"JAXTELE_NB_SIZE": size, "JAXTELE_NB_OUT": str(tmp_path / "out"), "MPLBACKEND": "Agg"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        client = nbclient.NotebookClient(nb, timeout=900, kernel_name="python3",
                                         resources={"metadata": {"path": str(tmp_path)}})
        client.execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    return nb


@pytest.mark.parametrize("name", FAST)
def test_notebook_small(name, tmp_path):
    _run(name, tmp_path, "small")
    assert any((tmp_path / "out").iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("name", MJX)
def test_notebook_small_mjx(name, tmp_path):
    _run(name, tmp_path, "small")
    assert any((tmp_path / "out").iterdir())


@pytest.mark.slow
@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_full(name, tmp_path):
    _run(name, tmp_path, os.environ.get("JAXTELE_NB_SIZE", "full"))
