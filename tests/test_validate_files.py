"""Step 08 on the file boundary: the ISO 9283 log reader, a real-type cell validated from its
imported logs alone, and the IPA UR10 ISO cubes through notebook 08 on a real ur10 cell."""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import numpy as np
import pytest

from calibkit import inputs
from calibkit.cell import Cell
from calibkit.workflow.demo import execute_notebook
from calibkit.core.errors import DataError
from calibkit.io.iso_log import iso_log_text, read_iso_log, sniff_iso_log
from conftest import NOTEBOOKS_DIR

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "08_validate"
ENV = {"CALIBKIT_SMOKE": "1", "CALIBKIT_AUTO_ACCEPT": "1", "CALIBKIT_CONFIRM": "all",
       "CALIBKIT_OPERATOR": "test"}


#: a real cell's settings as `calibkit new --instrument ... --payload-kg ...` records them
TRACKER = {"instrument": "laser_tracker", "mpe_um": 15.0, "mpe_um_per_m": 6.0, "goal_mm": 0.2,
           "payload_kg": 10.0, "payload_com_mm": [0.0, 0.0, 50.0]}  # sample_data/03_collect

def _log(tmp_path, test="pose", run="before", **over):
    n = 10
    cols = {"point": [f"P{k % 5 + 1}" for k in range(n)], "cycle": [k // 5 + 1 for k in range(n)],
            "timestamp": np.arange(n, dtype=float), "target_q_0": np.full(n, 0.1),
            "X": np.full(n, 1500.0), "Y": np.linspace(-200.0, 200.0, n), "Z": np.full(n, 800.0)}
    cols.update(over)
    p = tmp_path / f"{test}_{run}.csv"
    p.write_text(iso_log_text(test, run, cols, "ur10e"))
    return p


def test_reader_known_answer_and_si_units(tmp_path):
    """mm in the file → m inside; the header's test and run; 2 cycles of P1..P5."""
    p = _log(tmp_path)
    assert sniff_iso_log(p) and sniff_iso_log(p, "pose") and not sniff_iso_log(p, "vap")
    log = read_iso_log(p, "pose")
    assert log.test == "pose" and log.run == "before"
    assert np.allclose(log.points[0], [1.5, -0.2, 0.8]) and log.cycle.tolist()[-1] == 2
    assert np.allclose(log.load_pct, 100.0) and log.target_q.shape == (10, 1)
    assert "10 rows" in log.describe()


@pytest.mark.parametrize("over, match", [
    ({"X": ["1500"] * 9 + ["abc"]}, "Text 'abc' in numeric column 'X'"),
    ({"X": np.full(10, 1.5), "Y": np.full(10, 0.2), "Z": np.full(10, 0.8)}, "looks like m"),
    ({"point": ["P1"] * 9 + ["P7"]}, "'P7' is not one of the cube's P1"),
    ({"target_q_0": [0.1] * 9 + [np.nan]}, "Empty or NaN joint target"),
    ({"cycle": [1] * 10}, "Only 1 cycle"),
    ({"target_q_0": np.full(10, 90.0)}, "degrees"),
])
def test_reader_bad_inputs(tmp_path, over, match):
    with pytest.raises(DataError, match=match):
        read_iso_log(_log(tmp_path, **over), "pose")


def test_reader_missing_column_wrong_test_and_not_a_log(tmp_path):
    p = _log(tmp_path, "vap")
    with pytest.raises(DataError, match="approach"):
        read_iso_log(p)
    with pytest.raises(DataError, match="not a pose log"):
        read_iso_log(_log(tmp_path, "drift"), "pose")
    q = tmp_path / "x.csv"
    q.write_text("point,cycle,X,Y,Z\nP1,1,1,2,3\n")
    with pytest.raises(DataError, match="Not a calibkit ISO 9283 log"):
        read_iso_log(q)


def _with_files(nb_name, tmp_path, files):
    nb = nbformat.read(NOTEBOOKS_DIR / nb_name, 4)
    c = next(c for c in nb.cells if c.cell_type == "code" and "files = None" in c.source)
    c.source = c.source.replace("files = None", f"files = {files!r}", 1)
    out = tmp_path / nb_name
    nbformat.write(nb, out)
    return out


def _collect_files():
    d = ROOT / "sample_data"
    for fit in (d / "03_collect" / "ur10e_seed7_fit.csv", d / "ur10e_seed7_fit.csv"):
        if fit.is_file():
            return {"train": str(fit), "validation": str(fit).replace("_fit", "_holdout")}
    raise AssertionError("no sample collect files")


def test_real_type_cell_validated_from_imported_logs(tmp_path):
    """A non-virtual ur10e cell: the sample Collect files through notebooks 03 and 04, the
    sample ISO 9283 logs imported, notebook 08 headless: AP before ≈ 2 mm and after ≈ 0.02 mm,
    each pose's AP within 10 µm of the true positions' and RP within 2.5× the true scatter
    combined with the tracker's noise (the seed's known answer)."""
    cell = Cell.create(tmp_path / "cell", robot="ur10e", settings=TRACKER)
    env = {**ENV, "CALIBKIT_CELL": str(cell.path)}
    execute_notebook(_with_files("03_collect.ipynb", tmp_path, _collect_files()),
                     tmp_path / "03.out.ipynb", env=env, cwd=NOTEBOOKS_DIR)
    execute_notebook(NOTEBOOKS_DIR / "04_identify.ipynb", tmp_path / "04.out.ipynb", env=env,
                     cwd=NOTEBOOKS_DIR)
    for p in sorted(SAMPLE.glob("*_test_*.csv")):
        kind, role = p.stem.rsplit("_", 1)
        inputs.import_file(cell, "08_validate", p, kind, role)
    assert inputs.inputs(cell, "08_validate", "pose_test", "before")
    execute_notebook(NOTEBOOKS_DIR / "08_validate.ipynb", tmp_path / "08.out.ipynb", env=env,
                     cwd=NOTEBOOKS_DIR)
    r = cell.read_result("08_validate")
    s, known = r.summary, json.loads((SAMPLE / "known_answer.json").read_text())
    assert 1.5 < s["ap_before_mm"] < 2.5 and s["ap_after_mm"] < 0.05
    assert s["verdict"] == "pass" and s["n_cycles"] == 10
    ref = [t for t in r.data["pose_tests"] if t["condition"] == known["condition"]]
    for t in ref:
        which = {"nominal": "before", "calibrated": "after"}[t["model"]]
        for k, v in known["poses"][which].items():
            assert abs(t["poses"][k]["AP_p_mm"] - v["AP_p_mm"]) < 0.010, (which, k)
            assert 0.5 * v["RP_l_mm"] < t["poses"][k]["RP_l_mm"] < 2.5 * v["RP_l_mm"] + 0.02
    assert "vAP_mm" in r.data and "drift" in r.data and len(r.data["pose_tests"]) == 8
    assert (cell.step_dir("08_validate") / "iso_test.csv").is_file()


def test_ipa_iso_cubes_through_notebook_08_on_a_real_ur10_cell(public_datasets, tmp_path):
    """The IPA UR10: series C (split 2000 / the rest into fit and hold-out exports) through
    notebooks 03 and 04 (the calibration), series D (the ISO
    cubes, another session) imported as the 08 pose test: 68 cubes, nominal AP per cube
    0.3–3 mm, the result and the report section from the file alone."""
    d = public_datasets / "ipa-ur10"
    # the IPA tool is a tracker reflector in its holder: no payload worth declaring
    cell = Cell.create(tmp_path / "ur10", robot="ur10", settings={
        **TRACKER, "goal_mm": 1.0, "payload_kg": 0.0, "payload_com_mm": [0.0, 0.0, 0.0]})
    cell = Cell.open(cell.path)  # goal 1 mm: a UR10 across sessions, tenths, not 0.2
    env = {**ENV, "CALIBKIT_CELL": str(cell.path)}
    lines = (d / "measurements_random_poses_C.csv").read_bytes().splitlines(keepends=True)
    files = {}
    for role, rows in (("train", lines[1:2001]), ("validation", lines[2001:])):
        (tmp_path / f"C_{role}.csv").write_bytes(lines[0] + b"".join(rows))
        files[role] = str(tmp_path / f"C_{role}.csv")
    execute_notebook(_with_files("03_collect.ipynb", tmp_path, files), tmp_path / "03.out.ipynb",
                     env=env, cwd=NOTEBOOKS_DIR)
    # the CV's choice: a level whose condition number the checklist refuses is not chosen
    execute_notebook(NOTEBOOKS_DIR / "04_identify.ipynb", tmp_path / "04.out.ipynb", env=env,
                     cwd=NOTEBOOKS_DIR)
    ident = cell.read_result("04_identify").summary
    assert ident["condition_number"] <= 100.0, ident
    nb = _with_files("08_validate.ipynb", tmp_path,
                     {"pose_test": [str(d / "measurements_iso_cubes_D.csv")]})
    execute_notebook(nb, tmp_path / "08.out.ipynb", env=env, cwd=NOTEBOOKS_DIR)
    r = cell.read_result("08_validate")
    rd = r.data["real_data"]
    assert rd["n_cubes"] == 68 and rd["n_runs"] == 70
    ap = [c["AP_max_mm"] for c in rd["cubes"]]
    assert 0.3 < min(ap) and max(ap) < 3.0
    assert r.summary["n_cubes"] == 68 and r.summary["ap_after_mm"] > 0
    from calibkit.report import section_for
    from calibkit.workflow.report_builder import load_section_modules

    load_section_modules()
    assert "IPA UR10 ISO cubes" in section_for("08_validate")(cell, r)
