"""Execute every notebook in notebooks/ (nbclient), failing on any cell error.

Notebooks are found by globbing, so new ones are picked up automatically.
The kernel is named explicitly ("python3") and its spec is written here,
into a private JUPYTER_PATH folder, with ``argv[0] = sys.executable``: the
kernel runs the Python that runs the tests (the venv's), whatever
``python`` on PATH or other installed kernelspecs say. Each notebook runs in
its own temporary working directory.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
KERNEL = "python3"
#: per-cell timeout (s); the notebooks are meant to run in well under a minute each
CELL_TIMEOUT = 300


@pytest.fixture(scope="module")
def kernel(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A kernelspec named python3 that starts this interpreter, found first on JUPYTER_PATH."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(
        json.dumps(
            {
                "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
                "display_name": f"Python 3 ({sys.executable})",
                "language": "python",
            }
        )
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JUPYTER_PATH", str(root))
        mp.setenv("MPLBACKEND", "Agg")
        yield KERNEL


def _run(nb: nbformat.NotebookNode, cwd: Path, kernel: str) -> nbformat.NotebookNode:
    client = NotebookClient(
        nb, timeout=CELL_TIMEOUT, kernel_name=kernel, allow_errors=False, resources={"metadata": {"path": str(cwd)}}
    )
    return client.execute()


def test_kernel_is_this_interpreter(kernel: str, tmp_path: Path) -> None:
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("import sys; print(sys.executable)")])
    out = _run(nb, tmp_path, kernel)
    assert out.cells[0].outputs[0]["text"].strip() == sys.executable


def test_notebooks_found() -> None:
    assert any(p.name == "fmu_cosimulation.ipynb" for p in NOTEBOOKS)


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path: Path, kernel: str, tmp_path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    t0 = time.perf_counter()
    _run(nb, tmp_path, kernel)  # raises CellExecutionError naming the cell on any error
    print(f"\n{path.name}: {time.perf_counter() - t0:.1f} s")
