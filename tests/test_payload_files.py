"""Step 06's file boundary: readers (RTDE recorder CSV, generic joint / F/T logs, drive table,
the excitation programme), their errors, and a real (non-virtual) cell that imports the
recorded sample session and runs notebook 06 headless against its known payload."""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calibkit.core.errors import CalibkitError, CellError, DataError
from calibkit.io import joint_log as generic
from calibkit.io import rtde
from calibkit.io.trajectory import read_trajectory_csv, trajectory_csv
from calibkit.steps.payload import read_ft, read_log, static_wrenches

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data" / "06_payload"
JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint"]


def _rtde_text(n=20, sep=" ", fields=("actual_q", "actual_current"), rate=500.0):
    t = 100.0 + np.arange(n) / rate
    cols = ["timestamp"] + [f"{f}_{i}" for f in fields for i in range(6)]
    rows = [sep.join(cols)]
    for k, tk in enumerate(t):
        vals = [tk] + [0.1 * (i + 1) + 0.01 * k if f == "actual_q" else 1.5 * (i + 1)
                       for f in fields for i in range(6)]
        rows.append(sep.join(repr(float(v)) for v in vals))
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------- RTDE
@pytest.mark.parametrize("sep", [" ", ","])
def test_rtde_reader_known_answer(tmp_path, sep):
    p = tmp_path / "robot_data.csv"
    p.write_text(_rtde_text(sep=sep))
    assert rtde.sniff_rtde(p)
    df = read_log(p, JOINTS)
    assert list(df.columns) == ["t", *JOINTS, *(f"cur_{j}" for j in JOINTS)]
    assert df.attrs["sample_rate_hz"] == pytest.approx(500.0)
    assert df["elbow_joint"].iloc[3] == pytest.approx(0.3 + 0.03)
    assert df["cur_wrist_3_joint"].iloc[0] == pytest.approx(9.0)


def test_rtde_gzip_and_current_as_torque(tmp_path):
    p = tmp_path / "r.csv.gz"
    p.write_bytes(gzip.compress(_rtde_text(fields=("actual_q", "actual_current",
                                                   "actual_current_as_torque")).encode()))
    df = read_log(p, JOINTS)
    assert "tau_elbow_joint" in df.columns and "cur_elbow_joint" not in df.columns


@pytest.mark.parametrize("edit, match", [
    (lambda s: s.replace("actual_q_0", "actual_x_0", 1), "Not an RTDE"),
    (lambda s: s.replace("0.11", "abc", 1), "text"),
    (lambda s: "\n".join(s.splitlines()[:3]) + "\n1 2\n", "missing value|malformed"),
    (lambda s: "\n".join(s.splitlines()[:2]), "only 1 rows"),
])
def test_rtde_bad_files(tmp_path, edit, match):
    p = tmp_path / "bad.csv"
    p.write_text(edit(_rtde_text()))
    with pytest.raises(DataError, match=match):
        read_log(p, JOINTS)


def test_rtde_time_not_increasing_and_wrong_joint_count(tmp_path):
    lines = _rtde_text().splitlines()
    lines[3], lines[4] = lines[4], lines[3]
    p = tmp_path / "swap.csv"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="do not increase") as e:
        read_log(p, JOINTS)
    assert "data row 4" in e.value.where
    q = tmp_path / "ok.csv"
    q.write_text(_rtde_text())
    with pytest.raises(DataError, match="6 joints, the robot model 7"):
        read_log(q, JOINTS + ["extra"])


def test_rtde_ft_needs_raw_wrench(tmp_path):
    p = tmp_path / "ft.csv"
    p.write_text(_rtde_text(fields=("actual_q", "actual_TCP_force")))
    with pytest.raises(DataError, match="compensated for the declared payload"):
        read_ft(p, JOINTS)


# ---------------------------------------------------------------------- generic logs
def test_generic_joint_log_degrees_and_currents(tmp_path):
    t = np.arange(10) * 0.01
    df = pd.DataFrame({"time": t, **{f"q{i}_deg": 10.0 * i + t for i in range(1, 7)},
                       **{f"cur{i} [mA]": 1000.0 * i + 0 * t for i in range(1, 7)}})
    p = tmp_path / "log.csv"
    df.to_csv(p, index=False)
    assert generic.sniff_joint_log(p)
    out = read_log(p, JOINTS)
    assert out["elbow_joint"].iloc[0] == pytest.approx(np.radians(30.0))
    assert out["cur_elbow_joint"].iloc[0] == pytest.approx(3.0)


def test_generic_joint_log_errors(tmp_path):
    t = np.arange(10) * 0.01
    base = {"t": t, **{f"q{i}": 90.0 + t for i in range(1, 7)},
            **{f"tau{i}": 1.0 + t for i in range(1, 7)}}
    p = tmp_path / "deg_as_rad.csv"
    pd.DataFrame(base).to_csv(p, index=False)
    with pytest.raises(DataError, match="degrees"):
        read_log(p, JOINTS)
    no_tau = {k: v for k, v in base.items() if not k.startswith("tau")}
    no_tau.update({f"q{i}": 0.1 + t for i in range(1, 7)})
    pd.DataFrame(no_tau).to_csv(p, index=False)
    with pytest.raises(DataError, match="torque"):
        read_log(p, JOINTS)
    df = pd.DataFrame({**base, **{f"q{i}": 0.1 + t for i in range(1, 7)}})
    df["tau3"] = df["tau3"].astype(object)
    df.loc[4, "tau3"] = "abc"
    df.to_csv(p, index=False)
    with pytest.raises(DataError, match="not a number") as e:
        read_log(p, JOINTS)
    assert "data row 5" in e.value.where


def test_generic_ft_log_with_flange_orientations_matches_joints(tmp_path):
    from scipy.spatial.transform import Rotation

    from calibkit.core.kinematics import load_model
    from calibkit.steps.payload import ft_pose_plan, identify_payload_ft

    model = load_model("ur10e")
    q = ft_pose_plan(model, 6)
    m, c = 4.0, np.array([0.01, -0.02, 0.06])
    R = model.fk(q)[:, :3, :3]
    g = np.array([0, 0, -9.81])
    F = m * np.einsum("nji,j->ni", R, g)
    T = np.cross(c, F)
    quat = Rotation.from_matrix(R).as_quat()
    rows = [{"t": 0.1 * k, "pose": k, "qx": quat[k, 0], "qy": quat[k, 1], "qz": quat[k, 2],
             "qw": quat[k, 3], "fx": F[k, 0], "fy": F[k, 1], "fz": F[k, 2], "tx": T[k, 0],
             "ty": T[k, 1], "tz": T[k, 2] * 1e3} for k in range(6)]
    p = tmp_path / "ft.csv"
    pd.DataFrame(rows).rename(columns={"tz": "tz_Nmm"}).to_csv(p, index=False)
    assert generic.sniff_ft_log(p)
    W = static_wrenches(read_ft(p, JOINTS), JOINTS, min_samples=1)
    res = identify_payload_ft(model, W)
    assert res.params.mass == pytest.approx(m, rel=1e-9)
    assert np.allclose(res.params.com, c, atol=1e-9)


def test_drive_table_and_cell_yaml(tmp_path):
    from calibkit.cell import Cell
    from calibkit.steps.payload import torque_constants

    p = tmp_path / "drives.csv"
    p.write_text("joint,motor_torque_constant_Nm_per_A,gear_ratio\n" + "".join(
        f"{i},0.1,{100 + i}\n" for i in range(1, 7)))
    assert generic.sniff_drives(p)
    d = generic.read_drives(p, JOINTS)
    assert d["wrist_3_joint"] == pytest.approx(10.6)
    p.write_text("joint,torque_constant_Nm_per_A\nelbow_joint,5\n")
    with pytest.raises(DataError, match="no torque constant for shoulder_pan_joint"):
        generic.read_drives(p, JOINTS)
    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    assert torque_constants(cell)[0] is None
    cfg = (cell.path / "cell.yaml").read_text()
    (cell.path / "cell.yaml").write_text(cfg + "drives:\n  torque_constants_Nm_per_A: "
                                         "[1, 2, 3, 4, 5, 6]\n  source: data sheet\n")
    kt, src = torque_constants(Cell.open(cell.path))
    assert kt["wrist_1_joint"] == 4 and src == "data sheet"


def test_currents_without_constants_name_both_ways(tmp_path):
    from calibkit.cell import Cell
    from calibkit.inputs import import_file
    from calibkit.steps.payload import model_for_step, run
    from calibkit.workflow.acquire import acquire

    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    import_file(cell, "payload", SAMPLE / "rtde_loaded.csv.gz", "loaded_log")
    with pytest.raises(CellError, match="no torque constants") as e:
        run(cell, acquire(cell, "06_payload"), model_for_step(cell))
    assert "--kind drives" in e.value.fix and "cell.yaml" in e.value.fix


# ---------------------------------------------------------------------- programme
def test_excitation_csv_round_trip():
    from calibkit.steps.payload.excitation import design_excitation
    from calibkit.core.kinematics import load_model

    model = load_model("ur10e")
    tr = design_excitation(model, "short", harmonics=3, periods=1, max_iter=2, n_eval=30).trajectory
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "excitation.csv"
        p.write_text(trajectory_csv(tr, model.joint_names, "ur10e", 125.0))
        st = read_trajectory_csv(p)
    t = np.linspace(0, tr.duration_s, 333)
    for a, b, tol in zip(st.evaluate(t), tr.evaluate(t), (1e-8, 1e-5, 2e-3)):
        assert np.max(np.abs(a - b)) < tol
    assert st.joint_names == list(model.joint_names) and st.period_s == tr.period_s


def test_step_package_never_imports_the_simulator_or_excitation():
    import subprocess
    import sys

    for f in (ROOT / "calibkit" / "payload").glob("*.py"):
        assert not re.search(r"^\s*(from|import) calibkit\.sim", f.read_text(), re.M), f
    code = ("import sys, calibkit.steps.payload; bad = [m for m in sys.modules if m.startswith("
            "('calibkit.sim', 'calibkit.steps.payload.excitation', 'calibkit.steps.identify.step'))]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


# ---------------------------------------------------------------------- a real cell
def test_real_cell_imports_the_sample_and_runs_notebook_06(tmp_path):
    """A non-virtual ur10e cell imports sample_data/06_payload and runs notebook 06 headless;
    the result matches the payload that made the sample (seed 7)."""
    from calibkit.cell import Cell
    from calibkit.workflow.demo import execute_notebook
    from calibkit.inputs import import_file
    from calibkit.workflow.virtual.payload import truth

    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    for f, k in (("rtde_loaded.csv.gz", "loaded_log"), ("rtde_unloaded.csv.gz", "unloaded_log"),
                 ("rtde_ft.csv.gz", "ft_log"), ("drives.csv", "drives")):
        name, summary = import_file(cell, "payload", SAMPLE / f, k)
        assert name.startswith(f"06_payload/{k}/")
    with pytest.raises(CalibkitError, match="could be any of"):
        import_file(cell, "payload", SAMPLE / "rtde_loaded.csv.gz")
    execute_notebook(ROOT / "notebooks" / "06_payload.ipynb", tmp_path / "06.ipynb",
                     env={"CALIBKIT_CELL": str(cell.path), "CALIBKIT_SMOKE": "1",
                          "CALIBKIT_AUTO_ACCEPT": "1", "CALIBKIT_CONFIRM": "all",
                          "CALIBKIT_OPERATOR": "test"}, cwd=ROOT / "notebooks")
    res = cell.read_result("06_payload")
    tr = truth(7)
    s = res.summary
    assert s["method"] == "difference" and s["physically_consistent"]
    assert s["mass_kg"] == pytest.approx(tr["mass_kg"], rel=5e-3)
    assert np.max(np.abs(np.array(s["com_mm"]) - tr["com"] * 1e3)) < 2.0
    assert s["ft_mass_kg"] == pytest.approx(tr["mass_kg"], rel=5e-3)
    assert np.max(np.abs(np.array(s["ft_com_mm"]) - tr["com"] * 1e3)) < 2.0
    # the logs came from elsewhere: nothing was designed, the logged trajectory is reported
    assert not (cell.step_dir("06_payload") / "excitation.csv").exists()
    assert res.data["trajectory_summary"]["format"] == "ur_rtde"
    assert "drives.csv" in res.data["torque_constants_source"]
    assert set(res.provenance["inputs"]) == set(cell.raw_names()) - {
        n for n in cell.raw_names() if not n.startswith("06_payload/")}
    text = (tmp_path / "06.ipynb").read_text()
    assert not re.search(r"virtual cell", text.split('"outputs"')[0])
