"""Every notebook in notebooks/ runs top to bottom without a cell error."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")
from jupyter_client.kernelspec import KernelSpecManager  # noqa: E402  (comes with nbclient)

NOTEBOOKS_DIR = Path(__file__).resolve().parents[2] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOKS_DIR.glob("*.ipynb"))
KERNEL = "python3"


def _registered_kernels() -> dict[str, str]:
    # Only kernels installed on disk: not jupyter_client's built-in fallback.
    return KernelSpecManager(ensure_native_kernel=False).find_kernel_specs()


@pytest.fixture(scope="module")
def python3_kernel() -> str:
    """The `python3` kernel, registered into this environment if missing (as `make` does)."""
    if KERNEL not in _registered_kernels():
        result = subprocess.run(
            [sys.executable, "-m", "ipykernel", "install", "--sys-prefix", "--name", KERNEL],
            capture_output=True, text=True)
        # If registering fails (read-only prefix), jupyter_client still falls back
        # to the ipykernel of this interpreter; only fail when that is gone too.
        if KERNEL not in _registered_kernels() and KERNEL not in KernelSpecManager().find_kernel_specs():
            pytest.fail(f"no '{KERNEL}' Jupyter kernel, and registering one failed:\n"
                        f"{result.stdout}{result.stderr}")
    return KERNEL


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path: Path, python3_kernel: str) -> None:
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name=python3_kernel,
        resources={"metadata": {"path": str(NOTEBOOKS_DIR)}})
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{path.name}: a cell failed:\n{exc}", pytrace=False)
