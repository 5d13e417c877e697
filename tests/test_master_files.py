"""01_master on the file boundary: the readers (known answers, bad files), the sample session
imported into a real-type cell and run through notebook 01 headless, against the truth of the
seed that made it."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

import calibkit
from calibkit import inputs
from calibkit.steps import master as M
from calibkit.cell import Cell
from calibkit.core.errors import CalibkitError, CellError, DataError
from calibkit.io import mastering as mio

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data" / "01_master"
UR = calibkit.load_model("ur10e")


def _w(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ---- readers -------------------------------------------------------------------------------
def test_read_marks_units_and_labels(tmp_path):
    """deg / rad columns, a unit column, a '# units:' line; J1… labels map onto the model."""
    a = mio.read_marks(_w(tmp_path, "a.csv", "joint,reading_deg\nJ1,0.5\nJ3,-0.25\n"))
    np.testing.assert_allclose(a["reading_rad"], np.deg2rad([0.5, -0.25]))
    np.testing.assert_allclose(a["reference_rad"], 0)
    t = M.marks_table(UR, a)
    assert list(t["joint"]) == ["shoulder_pan_joint", "elbow_joint"]
    b = mio.read_marks(_w(tmp_path, "b.csv", "joint;reading;unit\nelbow_joint;0,01;rad\n"))
    assert b["reading_rad"].iloc[0] == pytest.approx(0.01) and b.attrs["unit"] == "rad"
    c = mio.read_marks(_w(tmp_path, "c.csv", "# units: deg\njoint,reading,reference_deg\n"
                                             "A2,-90.02,-90\n"))
    assert c["reading_rad"].iloc[0] == pytest.approx(np.deg2rad(-90.02))
    chk = M.mastering_from_marks(UR, M.marks_table(UR, c))
    assert chk.table.loc["shoulder_lift_joint", "correction_deg"] == pytest.approx(0.02)
    assert inputs.kind("master", "marks").sniff(tmp_path / "c.csv")
    assert not inputs.kind("master", "sweeps").sniff(tmp_path / "c.csv")


@pytest.mark.parametrize("text,match", [
    ("joint,reading\nJ1,0.01\n", "declares no unit"),
    ("joint,reading_rad\nJ1,95.0\n", "looks like degrees"),
    ("joint,reading_deg\nJ1,abc\n", "Text 'abc'"),
    ("joint,reading_deg\nJ1,\n", "empty or NaN"),
    ("joint,reading_deg\nJ1,0.1\nJ1,0.2\n", "twice"),
    ("joint,value_deg\nJ1,0.1\n", "Missing column"),
    ("joint,reading_deg\n", "no data rows"),
])
def test_read_marks_bad_files(tmp_path, text, match):
    with pytest.raises(DataError, match=match) as info:
        mio.read_marks(_w(tmp_path, "m.csv", text))
    assert "m.csv" in str(info.value)


def test_marks_unknown_joint_names_the_file(tmp_path):
    df = mio.read_marks(_w(tmp_path, "m.csv", "joint,reading_deg\nknee,0.1\n"))
    with pytest.raises(DataError, match="Unknown joint 'knee'") as info:
        M.marks_table(UR, df)
    assert "m.csv" in str(info.value)


def test_read_sweeps_sample_and_roundtrip():
    """The sample's sweeps: mm → m, deg → rad, six sweeps of 20 points, written back exactly."""
    df = mio.read_sweeps(SAMPLE / "sweeps.csv")
    assert df.attrs["joint_unit"] == "deg" and df.attrs["tracker_unit"] == "mm"
    assert df["sweep"].value_counts().to_dict() == {j: 20 for j in UR.joint_names}
    assert 1.0 < np.abs(df[["tracker_x", "tracker_y", "tracker_z"]].to_numpy()).max() < 5.0
    text = mio.write_sweeps(df.rename(columns={"point": "index"}), UR.joint_names)
    body = (SAMPLE / "sweeps.csv").read_text().split("\n", 1)[1]
    assert text.splitlines()[0] == body.splitlines()[0]


def test_read_sweeps_one_sweep_per_file_and_dropouts(tmp_path):
    """No 'sweep' column: the joint that moves; empty X/Y/Z is a drop-out; bare joint names in
    degrees are detected."""
    df = mio.read_sweeps(SAMPLE / "sweeps.csv")
    one = df[df["sweep"] == "elbow_joint"]
    lines = ["# exported from the tracker", "point," + ",".join(UR.joint_names) + ",X,Y,Z"]
    for k, (_, r) in enumerate(one.iterrows()):
        xyz = "" if k == 3 else ",".join(f"{v * 1e3:.4f}" for v in r[["tracker_x", "tracker_y",
                                                                       "tracker_z"]])
        lines.append(f"{k}," + ",".join(f"{np.degrees(r[j]):.6f}" for j in UR.joint_names)
                     + "," + (xyz or ",,"))
    p = _w(tmp_path, "elbow.csv", "\n".join(lines) + "\n")
    got = mio.read_sweeps(p)
    assert set(got["sweep"]) == {"elbow_joint"} and got.attrs["joint_unit"] == "deg"
    assert (~got["visible"]).sum() == 1
    assert inputs.kind("master", "sweeps").sniff(p)


@pytest.mark.parametrize("edit,match", [
    (lambda s: s.replace(",X,Y,Z", ",A,B,C"), "Missing column"),
    (lambda s: s.replace("-2722.494842", ""), "only partly given"),
    (lambda s: s.replace("9.031105", "nine", 1), "Text 'nine'"),
    (lambda s: s.replace("-157.353058", "", 1), "empty or NaN"),
    (lambda s: s.replace("_deg", "_rad"), "looks like degrees"),
])
def test_read_sweeps_bad_files(tmp_path, edit, match):
    p = _w(tmp_path, "s.csv", edit((SAMPLE / "sweeps.csv").read_text()))
    with pytest.raises(DataError, match=match):
        mio.read_sweeps(p)


def test_sweeps_in_metres_declared_mm_are_refused(tmp_path):
    df = mio.read_sweeps(SAMPLE / "sweeps.csv")
    text = (SAMPLE / "sweeps.csv").read_text()
    head, body = text.split("\n", 2)[1], text.split("\n", 2)[2]
    rows = [r.split(",") for r in body.strip().splitlines()]
    for r in rows:
        r[-3:] = [f"{float(v) / 1e3:.6f}" for v in r[-3:]]
    p = _w(tmp_path, "m.csv", head + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    with pytest.raises(DataError, match="looks like metres"):
        mio.read_sweeps(p)
    assert len(df) == 120


def test_plan_file_roundtrip(tmp_path):
    plan = mio.read_sweep_plan(SAMPLE / "sweep_plan.csv")
    assert list(plan.columns) == ["sweep", "index", *UR.joint_names]
    mio.write_sweep_plan(plan, UR.joint_names, tmp_path / "p.csv")
    again = mio.read_sweep_plan(tmp_path / "p.csv")
    np.testing.assert_allclose(again[UR.joint_names], plan[UR.joint_names], atol=1e-12)
    with pytest.raises(DataError, match="Not a calibkit sweep plan"):
        mio.read_sweep_plan(SAMPLE / "sweeps.csv")


# ---- a real-type cell ---------------------------------------------------------------------
def _import_sample(cell):
    inputs.import_file(cell, "master", SAMPLE / "marks_as_found.csv", role="as_found")
    inputs.import_file(cell, "master", SAMPLE / "marks_after_correction.csv",
                       role="after_correction")
    name, summary = inputs.import_file(cell, "master", SAMPLE / "sweeps.csv")
    assert name == "01_master/sweeps/sweeps.csv" and "6 sweep(s)" in summary


def test_real_cell_without_files_names_the_import_command(tmp_path):
    from calibkit.workflow.acquire import acquire

    cell = Cell.create(tmp_path / "c", robot="ur10e")
    with pytest.raises(CellError, match="reference-mark joint readings") as info:
        acquire(cell, "01_master", **M.virtual_options(cell))
    assert "calibkit import" in str(info.value) and "master" in str(info.value)


def test_sample_on_a_real_cell_through_notebook_01(tmp_path):
    """The sample imported into a non-virtual cell; notebook 01 headless finds the true
    encoder-zero errors of seed 7 at the marks and accepts the mastering."""
    from calibkit.workflow.demo import execute_notebook
    from calibkit.sim import VirtualCell

    cell = Cell.create(tmp_path / "real", robot="ur10e")
    _import_sample(cell)
    execute_notebook(ROOT / "notebooks" / "01_master.ipynb", tmp_path / "out" / "01.ipynb",
                     env={"CALIBKIT_CELL": str(cell.path), "CALIBKIT_SMOKE": "1",
                          "CALIBKIT_AUTO_ACCEPT": "1", "CALIBKIT_CONFIRM": "all",
                          "CALIBKIT_OPERATOR": "test"})
    res = Cell.open(cell.path).read_result("01_master")
    truth = VirtualCell(UR, seed=7).robot.zero_offsets
    corr = np.array([r["correction_rad"] for r in res.data["marks"]])
    assert np.degrees(np.abs(corr - truth)).max() < 0.01
    assert res.summary["mastered"] and res.summary["n_sweeps"] == 6
    assert res.summary["circle_rms_mm"] < 0.05
    assert set(res.provenance["inputs"]) == set(inputs.inputs(cell, "master"))
    assert (cell.step_dir("01_master") / "circles.png").is_file()


def test_after_service_files_on_a_real_cell(tmp_path):
    """A later mastering imported as its own files (made on a virtual twin after a motor
    swap) is compared with the stored baseline of the real cell's first mastering."""
    from calibkit.workflow.virtual import master as V

    twin = Cell.create(tmp_path / "twin", robot="ur10e", virtual_seed=7)
    from calibkit.steps.master.session import plan_path

    shutil.copyfile(SAMPLE / "sweep_plan.csv", plan_path(twin))
    V.produce(twin, n_points=20)  # the same first mastering as the sample
    new = V.produce(twin, service_joint="wrist_2_joint", service_shift_deg=0.25)
    cell = Cell.create(tmp_path / "real", robot="ur10e")
    _import_sample(cell)
    M.write(cell, M.run(cell))
    assert M.has_sweeps(cell.read_result("01_master"))
    for n in new:
        inputs.import_file(cell, "master", twin.path / "raw" / n,
                           role=twin.raw_info(n)["role"])
    run = M.run(cell, service_joint="wrist_2_joint")
    assert run.check.failing == ["wrist_2_joint"] and run.final.ok
    assert run.shifts.changed == ["wrist_2_joint"]
    assert run.shifts.table.loc["wrist_2_joint", "shift_deg"] == pytest.approx(0.25, abs=0.01)
    with pytest.raises(CalibkitError):
        inputs.import_file(cell, "master", SAMPLE / "sweep_plan.csv")
