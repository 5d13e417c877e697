"""Shared fixtures: the repository root, a temporary virtual cell, the notebook runner, the real
datasets."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS_DIR = REPO_ROOT / "notebooks"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The checkout's root folder (where notebooks/, calibkit/ and README.md are)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def virtual_cell_factory(tmp_path_factory):
    """Make a fresh virtual ur10e cell folder: ``virtual_cell_factory(name="cell", seed=7)``."""
    from calibkit.cell import Cell

    def make(name: str = "cell", seed: int = 7, robot: str = "ur10e"):
        return Cell.create(tmp_path_factory.mktemp(name) / "cell", robot=robot,
                           virtual_seed=seed)

    return make


@pytest.fixture(scope="session")
def virtual_cell(virtual_cell_factory):
    """One virtual ur10e cell (seed 7) for the whole session; tests that change it
    should use ``virtual_cell_factory`` instead."""
    return virtual_cell_factory("session_cell")


class NotebookRunner:
    """Runs the ordered notebooks (``notebooks/NN_*.ipynb``) headless over one cell, in ``NN``
    order, each at most once, in smoke mode (``calibkit.workflow.demo.execute_notebook``).

    ``run_through(target)`` runs every notebook up to ``target`` (a path or a file name) not
    yet run and returns the seconds ``target`` took, or raises its own error. An earlier
    notebook's failure is kept for that notebook (``outcome``); the later ones still run.
    Executed copies go to ``out_dir``.
    """

    def __init__(self, cell_path: str | os.PathLike, out_dir: str | os.PathLike,
                 env: dict[str, str] | None = None):
        from calibkit.workflow.demo import list_notebooks

        self.notebooks = list_notebooks(NOTEBOOKS_DIR)
        self.out_dir = Path(out_dir)
        self.env = {"CALIBKIT_CELL": str(cell_path), "CALIBKIT_SMOKE": "1", **(env or {})}
        self.outcome: dict[str, float | BaseException] = {}

    def run_through(self, target: str | os.PathLike) -> float:
        from calibkit.workflow.demo import execute_notebook

        name = Path(target).name
        for path in self.notebooks:
            if path.name not in self.outcome:
                t0 = time.perf_counter()
                try:
                    execute_notebook(path, self.out_dir / path.name, env=self.env)
                    self.outcome[path.name] = time.perf_counter() - t0
                except Exception as exc:  # reported by the caller that asks for this one
                    self.outcome[path.name] = exc
            if path.name == name:
                result = self.outcome[path.name]
                if isinstance(result, BaseException):
                    raise result
                return result
        raise AssertionError(f"{target} is not one of the ordered notebooks")


@pytest.fixture(scope="session")
def notebook_runner(tmp_path_factory):
    """``notebook_runner(cell)`` is a :class:`NotebookRunner` over that cell (a Cell or a
    folder), its executed copies in a fresh temporary folder."""

    def make(cell, env: dict[str, str] | None = None) -> NotebookRunner:
        path = getattr(cell, "path", cell)
        return NotebookRunner(path, tmp_path_factory.mktemp("executed"), env=env)

    return make


@pytest.fixture(scope="session")
def public_datasets() -> Path:
    """The real measured datasets folder: ``$CALIBKIT_DATASETS`` or ``sample_data/public``
    beside the checkout. Tests using it are skipped when it is absent."""
    env = os.environ.get("CALIBKIT_DATASETS")
    path = Path(env) if env else REPO_ROOT / "sample_data" / "public"
    if not path.is_dir():
        pytest.skip(f"real datasets not available at {path} (set CALIBKIT_DATASETS)")
    return path
