"""Every notebook in notebooks/ runs top to bottom without an error, writes nothing into the
checkout, and is committed without outputs.

The notebooks are executed with nbclient on a kernel of *this* interpreter (a kernelspec written
to a temporary directory), so they import the same `bmvsa_ocp` as the tests (PYTHONPATH and the
environment are inherited), whatever kernels the machine has installed. The working directory is
notebooks/, as when a user opens them in Jupyter. A new notebook is picked up by the glob.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import nbformat
import pytest
from jupyter_client.kernelspec import KernelSpecManager
from jupyter_client.manager import KernelManager
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
KERNEL_NAME = "bmvsa-ocp-test"
#: Longest a single cell may run [s]; a whole notebook is meant to take well under a minute.
CELL_TIMEOUT = 240
#: Folders whose contents running a notebook may legitimately change.
IGNORED = {".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", ".ipynb_checkpoints"}


@pytest.fixture(scope="module")
def kernel_dir(tmp_path_factory) -> Path:
    """A kernelspec that starts ipykernel with the interpreter running the tests."""
    root = tmp_path_factory.mktemp("kernels")
    spec = root / KERNEL_NAME
    spec.mkdir()
    kernel = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": f"Python ({sys.executable})",
        "language": "python",
    }
    (spec / "kernel.json").write_text(json.dumps(kernel), encoding="utf-8")
    return root


def _checkout_files() -> dict[str, int]:
    """Every file of the checkout with its modification time (ignored folders left out)."""
    files = {}
    for folder, dirs, names in os.walk(ROOT):
        dirs[:] = [d for d in dirs if d not in IGNORED and not d.endswith(".egg-info")]
        for name in names:
            path = Path(folder) / name
            files[str(path.relative_to(ROOT))] = path.stat().st_mtime_ns
    return files


def test_the_four_uses_have_notebooks():
    expected = {
        "01_model.ipynb",
        "02_offline_ocps.ipynb",
        "03_paper_vs_nmpc.ipynb",
        "04_hpa_sizing.ipynb",
    }
    assert expected <= {p.name for p in NOTEBOOKS}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_committed_without_outputs(path: Path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    dirty = [
        i
        for i, cell in enumerate(nb.cells)
        if cell.cell_type == "code" and (cell.outputs or cell.execution_count is not None)
    ]
    assert not dirty, f"{path.name}: clear the outputs of cells {dirty} before committing"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_runs_top_to_bottom(path: Path, kernel_dir: Path, tmp_path: Path):
    nb = nbformat.read(path, as_version=4)
    manager = KernelManager(
        kernel_name=KERNEL_NAME,
        kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(kernel_dir)]),
    )
    client = NotebookClient(
        nb,
        km=manager,
        timeout=CELL_TIMEOUT,
        kernel_name=KERNEL_NAME,
        resources={"metadata": {"path": str(path.parent)}},
    )
    before = _checkout_files()
    # the notebooks' temporary directories land in tmp_path (pytest prunes old ones)
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    client.execute(env=env)  # raises CellExecutionError, naming the cell and its traceback
    after = _checkout_files()
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, f"{path.name} wrote into the checkout: {changed}"
