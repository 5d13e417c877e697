"""The notebooks: committed clean, and each runs top to bottom (smoke mode) on a virtual cell.

The executed copies go to pytest's temporary folder (``executed/``), so a failure can
be read there. Notebooks run in ``NN`` order over one shared cell, since each step uses
the results of the ones before it; selecting a single notebook with ``-k`` first runs
the notebooks before it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from calibkit.workflow.demo import NOTEBOOK_PATTERN, execute_notebook
from calibkit.workflow.notebook import notebook_problems

NOTEBOOKS_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(p for p in NOTEBOOKS_DIR.glob("*.ipynb") if NOTEBOOK_PATTERN.match(p.name))


def test_notebooks_exist():
    """The guided workflow starts at 00_start_here."""
    assert NOTEBOOKS and NOTEBOOKS[0].name == "00_start_here.ipynb"


def test_every_notebook_file_is_numbered():
    """No stray notebooks: everything in notebooks/ is NN_name.ipynb (run by the demo)."""
    stray = [p.name for p in NOTEBOOKS_DIR.glob("*.ipynb") if not NOTEBOOK_PATTERN.match(p.name)]
    assert not stray, f"not NN_name.ipynb, so never run: {stray}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_is_committed_clean(path):
    """No outputs, no execution counts, exactly one cell tagged 'parameters'
    (fix with `make clean-notebooks`)."""
    problems = notebook_problems(path)
    assert not problems, f"{path.name}: " + "; ".join(problems)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_parameters_cell_reads_the_cell_from_the_environment(path):
    """The parameters cell binds `cell` and `smoke` (CALIBKIT_CELL / CALIBKIT_SMOKE)."""
    nb = json.loads(path.read_text(encoding="utf-8"))
    cells = [c for c in nb["cells"] if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert cells, f"{path.name} has no parameters cell"
    src = "".join(cells[0]["source"])
    assert cells[0]["cell_type"] == "code"
    assert "cell = " in src and "smoke = " in src, src
    assert ("cell_path(" in src or "CALIBKIT_CELL" in src), src


@pytest.fixture(scope="session")
def notebook_run(virtual_cell, notebook_runner):
    """Runs the notebooks in order over the session's virtual cell, each at most once
    (``run_through(path)``, see ``conftest.NotebookRunner``): an earlier notebook's failure
    is reported by that notebook's test only; the later ones still run."""
    return notebook_runner(virtual_cell).run_through


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_executes(path, notebook_run, record_property, virtual_cell):
    """The notebook runs top to bottom in smoke mode (after the ones before it) and a step
    notebook leaves its step's result, readable and not stale, in the cell."""
    from calibkit.cell import STEPS

    seconds = notebook_run(path)
    record_property("seconds", round(seconds, 2))
    if path.stem in STEPS:
        result = virtual_cell.read_result(path.stem)
        assert result.summary, f"{path.stem} wrote an empty summary"
        state = {s.step: s for s in virtual_cell.status()}[path.stem]
        assert state.state == "done", (path.stem, state.state, state.reason)


def _tiny_notebook(path: Path, *sources: str) -> Path:
    import nbformat
    from nbformat.v4 import new_code_cell, new_notebook

    cells = [new_code_cell(src) for src in sources]
    cells[0].metadata["tags"] = ["parameters"]
    nbformat.write(new_notebook(cells=cells, metadata={"kernelspec": {
        "name": "python3", "display_name": "Python 3", "language": "python"}}), path)
    return path


def test_execute_notebook_passes_env_and_cwd(tmp_path):
    """The kernel sees the env vars given, runs in the notebook's folder, with this Python."""
    nb_path = _tiny_notebook(
        tmp_path / "01_probe.ipynb",
        "import os, sys",
        "print(os.environ['CALIBKIT_CELL'], os.getcwd(), sys.executable, sep='\\n')")
    nb = execute_notebook(nb_path, tmp_path / "out" / "01_probe.ipynb",
                          env={"CALIBKIT_CELL": "/somewhere/cell"})
    lines = nb.cells[1].outputs[0]["text"].splitlines()
    assert lines[0] == "/somewhere/cell"
    assert Path(lines[1]).resolve() == tmp_path.resolve()
    assert Path(lines[2]).parent == Path(sys.executable).parent
    assert (tmp_path / "out" / "01_probe.ipynb").is_file()


def test_failing_notebook_names_the_notebook_and_cell(tmp_path):
    """A failing cell gives a CalibkitError with the notebook, the cell and the error;
    the partly executed copy is still written."""
    from calibkit.core.errors import CalibkitError

    nb_path = _tiny_notebook(tmp_path / "03_broken.ipynb", "x = 1",
                             "# compute the thing\nraise ValueError('pose 17 is out of reach')",
                             "print('never')")
    out = tmp_path / "executed" / "03_broken.ipynb"
    with pytest.raises(CalibkitError) as info:
        execute_notebook(nb_path, out)
    msg = str(info.value)
    assert "03_broken.ipynb" in msg and "cell 1" in msg
    assert "# compute the thing" in msg
    assert "ValueError: pose 17 is out of reach" in msg
    assert out.is_file()


def test_run_demo_on_the_first_notebook(tmp_path, capsys):
    """run_demo makes the virtual cell, writes the executed copy and the PDF, prints paths."""
    from calibkit.workflow.demo import run_demo

    result = run_demo(tmp_path / "demo", smoke=True, notebooks=[NOTEBOOKS[0]])
    assert (result["cell"] / "cell.yaml").is_file()
    assert [p.name for p in result["executed"]] == [NOTEBOOKS[0].name]
    assert all(p.is_file() for p in result["executed"])
    assert result["report"].is_file() and result["report"].read_bytes()[:4] == b"%PDF"
    printed = capsys.readouterr().out
    assert str(result["report"]) in printed and str(tmp_path / "demo" / "executed") in printed


# ---- calibkit.workflow.notebook helpers ------------------------------------------------------------


@pytest.mark.parametrize("value, expected", [("1", True), ("0", False), ("", False),
                                             ("true", False), (None, False)])
def test_smoke_mode_reads_calibkit_smoke(monkeypatch, value, expected):
    """Only CALIBKIT_SMOKE=1 turns smoke mode on."""
    from calibkit.workflow.notebook import smoke_mode

    if value is None:
        monkeypatch.delenv("CALIBKIT_SMOKE", raising=False)
    else:
        monkeypatch.setenv("CALIBKIT_SMOKE", value)
    assert smoke_mode() is expected


def test_cell_path_prefers_the_environment(monkeypatch):
    """CALIBKIT_CELL overrides the notebook's default cell folder."""
    from calibkit.workflow.notebook import cell_path

    monkeypatch.delenv("CALIBKIT_CELL", raising=False)
    assert cell_path("../demo_out/cell") == "../demo_out/cell"
    monkeypatch.setenv("CALIBKIT_CELL", "/data/cells/line3")
    assert cell_path("../demo_out/cell") == "/data/cells/line3"


def test_open_cell_is_idempotent_and_explains_a_missing_cell(virtual_cell, tmp_path):
    """open_cell(path) opens, open_cell(cell) returns it, a missing folder says how to make one."""
    from calibkit.core.errors import CalibkitError
    from calibkit.workflow.notebook import open_cell

    cell = open_cell(str(virtual_cell.path))
    assert open_cell(cell) is cell
    with pytest.raises(CalibkitError, match="calibkit new"):
        open_cell(tmp_path / "nope")


def test_parameter_table_shows_mm_and_degrees(virtual_cell):
    """SI values with mm / deg beside them, one row per active parameter, and a change column."""
    import numpy as np

    from calibkit.workflow.notebook import parameter_table

    model = virtual_cell.model()
    table = parameter_table(model)
    assert list(table.index) == list(model.param_names)
    for _, row in table.iterrows():
        factor = 1e3 if row["unit"] == "m" else np.degrees(1.0)
        assert row["shown"] == pytest.approx(row["value"] * factor)
        assert row["shown_unit"] == {"m": "mm", "rad": "deg"}[row["unit"]]
    p = model.nominal_params.copy()
    p[0] += 1e-4
    changed = parameter_table(model, p, reference=model.nominal_params)["change"]
    assert changed.iloc[0] != 0 and (changed.iloc[1:] == 0).all()


def test_status_table_has_one_row_per_step(virtual_cell):
    """status_table lists every step in order with its state and notebook."""
    from calibkit.cell import STEPS
    from calibkit.workflow.notebook import status_table

    table = status_table(virtual_cell)
    assert list(table.index) == STEPS
    assert set(table["state"]) <= {"done", "stale", "not run"}
    assert table.loc["01_master", "notebook"] == "notebooks/01_master.ipynb"


def test_strip_outputs_makes_a_notebook_clean(tmp_path):
    """strip_outputs removes outputs and counts; notebook_problems then finds nothing."""
    import nbformat

    from calibkit.workflow.notebook import notebook_problems, strip_outputs

    src = _tiny_notebook(tmp_path / "01_x.ipynb", "x = 1", "x")
    executed = tmp_path / "executed.ipynb"
    execute_notebook(src, executed)
    assert notebook_problems(executed)
    assert strip_outputs(executed) is True
    assert notebook_problems(executed) == []
    assert strip_outputs(executed) is False
    nbformat.validate(nbformat.read(executed, as_version=4))


def test_progress_bar_is_silent_in_ci_and_smoke_mode(monkeypatch):
    """Long work shows a tqdm bar, except in CI, in smoke mode, or when disabled."""
    from calibkit.core.progress import progress_bar

    monkeypatch.delenv("CI", raising=False)
    monkeypatch.delenv("CALIBKIT_SMOKE", raising=False)
    assert not progress_bar(3, "work").disable
    assert progress_bar(3, "work", enabled=False).disable
    monkeypatch.setenv("CI", "true")
    assert progress_bar(3, "work").disable
    monkeypatch.delenv("CI")
    monkeypatch.setenv("CALIBKIT_SMOKE", "1")
    assert progress_bar(3, "work").disable
