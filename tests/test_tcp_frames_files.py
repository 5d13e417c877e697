"""Step 05_tcp_frames on files: the readers, the input kinds, and a real-type cell that imports
the recorded session ``sample_data/05_tcp_frames`` and runs the notebook headless."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from calibkit.core.errors import DataError
from calibkit.io.joint_readings import read_joint_readings
from calibkit.io.points import read_points

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data" / "05_tcp_frames"
J = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
     "wrist_2_joint", "wrist_3_joint"]
ROLES = {"rotate_check_fitted.csv": ("rotate_check", "fitted"),
         "rotate_check_wrong.csv": ("rotate_check", "wrong"),
         "nests_tracker.csv": ("nests_tracker", None), "nests_world.csv": ("nests_world", None)}


def _w(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ----------------------------------------------------------------------------------- readers
def test_joint_readings_units_declared_detected_and_rtde_names(tmp_path):
    p = _w(tmp_path, "a.csv", "label,q1 [deg],q2 [deg],q3 [deg],q4 [deg],q5 [deg],q6 [deg]\n"
           "T1,90,0,-45,0,10,180\n")
    r = read_joint_readings(p, J)
    assert r.unit == "deg" and np.allclose(r.q[0], np.radians([90, 0, -45, 0, 10, 180]))
    assert r.labels == ["T1"]
    p = _w(tmp_path, "b.csv", "# units: rad\nactual_q_0;actual_q_1;actual_q_2;actual_q_3;"
           "actual_q_4;actual_q_5\n0.1;0.2;0.3;0.4;0.5;0.6\n")
    r = read_joint_readings(p, J)
    assert r.unit == "rad" and np.allclose(r.q[0], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    p = _w(tmp_path, "c.csv", ",".join(J) + "\n" + "90,-100,100,-90,-90,0\n")
    r = read_joint_readings(p, J)
    assert r.unit == "deg" and "degrees" in r.notes[0]
    assert np.allclose(r.q[0], np.radians([90, -100, 100, -90, -90, 0]))


@pytest.mark.parametrize("text, words", [
    ("label,q1,q2,q3,q4,q5\nT1,1,2,3,4,5\n", "joint columns are missing"),
    ("q1,q2,q3,q4,q5,q6\n0.1,0.2,abc,0.4,0.5,0.6\n", "'abc' in column 'q3' is not a number"),
    ("q1,q2,q3,q4,q5,q6\n0.1,0.2,,0.4,0.5,0.6\n", "missing or non-finite"),
    ("q1,q2,q3,q4,q5,q6\n0.1,0.2,nan,0.4,0.5,0.6\n", "missing or non-finite"),
    ("q1 [deg],q2 [rad],q3,q4,q5,q6\n1,2,3,4,5,6\n", "different units"),
    ("q1 [rad],q2 [rad],q3 [rad],q4 [rad],q5 [rad],q6 [rad]\n1,2,300,4,5,6\n", "degrees"),
    ("", "empty"),
])
def test_joint_readings_bad_files_say_what_and_where(tmp_path, text, words):
    p = _w(tmp_path, "bad.csv", text)
    with pytest.raises(DataError) as e:
        read_joint_readings(p, J)
    assert words in str(e.value), str(e.value)
    assert "bad.csv" in str(e.value)


def test_too_few_touches_are_refused(tmp_path):
    from calibkit.steps.tcp_frames.inputs import read_touches

    p = _w(tmp_path, "t.csv", "q1,q2,q3,q4,q5,q6\n" + "0.1,0.2,0.3,0.4,0.5,0.6\n" * 3)
    with pytest.raises(DataError, match="at least 4"):
        read_touches(p)


def test_points_mm_by_default_m_declared_and_bad_files(tmp_path):
    p = _w(tmp_path, "p.csv", "Collection,Group,Point Name,X,Y,Z\nA,B,N1,1000,2000,-500\n"
           "A,B,N2,1500,0,0\nA,B,N3,0,0,750\n")
    pts = read_points(p)
    assert pts.names == ["N1", "N2", "N3"] and np.allclose(pts.xyz[0], [1.0, 2.0, -0.5])
    assert pts.text["Collection"] == ["A", "A", "A"]
    p = _w(tmp_path, "m.csv", "Name,X [m],Y [m],Z [m]\nN1,1.0,2.0,-0.5\nN2,1.5,0,0\nN3,0,0,0.75\n")
    assert np.allclose(read_points(p).xyz, pts.xyz)
    for text, words in [("Name,X,Y\nN1,1,2\n", "X, Y, Z"),
                        ("Name,X,Y,Z\nN1,1,2,x\n", "'x' is not a number"),
                        ("Name,X,Y,Z\nN1,1,2,3\nN1,4,5,6\n", "more than once"),
                        ("Name,X,Y,Z\nN1,1.2,2.1,0.4\nN2,1.5,0.3,0.2\nN3,0.2,0.7,1.5\n",
                         "m")]:
        with pytest.raises(DataError) as e:
            read_points(_w(tmp_path, "bad.csv", text), min_points=1)
        assert words in str(e.value), str(e.value)


def test_kinds_are_detected_from_the_header_and_nests_need_a_kind(tmp_path):
    from calibkit.cell import Cell
    from calibkit.inputs import import_file

    cell = Cell.create(tmp_path / "c", robot="ur10e")
    for f, kind in [("tcp_touches.csv", "touches"), ("tcp_orientation.csv", "orientation"),
                    ("frame_points.csv", "frame_points")]:
        name, _ = import_file(cell, "tcp_frames", SAMPLE / f)
        assert name == f"05_tcp_frames/{kind}/{f}"
    with pytest.raises(DataError, match="could be any of"):
        import_file(cell, "tcp_frames", SAMPLE / "nests_world.csv")


def test_step_code_never_imports_the_simulator():
    for pkg in ("tcp", "frames"):
        for p in (ROOT / "calibkit" / pkg).glob("*.py"):
            assert not re.search(r"^\s*(from calibkit\.sim\b|import calibkit\.sim\b|"
                                 r"from calibkit import .*\bsim\b)", p.read_text(), re.M), p
    text = (ROOT / "calibkit" / "sim" / "touch.py").read_text()
    assert not re.search(r"^\s*(from calibkit\.(tcp|frames)\b|from calibkit import .*\b(tcp|"
                         r"frames)\b)", text, re.M)


def test_sample_regenerates_bit_identically(tmp_path):
    from calibkit.workflow.virtual.tcp_frames import write_sample

    for p in write_sample(tmp_path):
        assert p.read_bytes() == (SAMPLE / p.name).read_bytes(), p.name


# ----------------------------------------------------------------------------------- real cell
def test_real_cell_imports_the_sample_and_runs_the_notebook(tmp_path):
    from calibkit.cell import Cell
    from calibkit.workflow.demo import execute_notebook
    from calibkit.inputs import import_file
    from calibkit.sim.tool import declared_tool
    from calibkit.workflow.virtual.tcp_frames import effective_truth

    cell = Cell.create(tmp_path / "real", robot="ur10e")
    cfg = yaml.safe_load((cell.path / "cell.yaml").read_text())
    decl = declared_tool(7)  # what the engineer copies from the tool drawing into cell.yaml
    cfg["tool"] = {k: decl[k] for k in ("tcp_xyz_mm", "tcp_rpy_deg", "mass_kg", "com_mm")}
    # the nominal model (no 04_identify here): its frames are as good as the robot, ~1 mm
    cfg["tolerances"] = {**(cfg.get("tolerances") or {}), "tcp_tol_mm": 0.3,
                         "frame_tol_mm": 2.0}
    # the tracker's data sheet (a real cell's cell.yaml starts with these blank)
    cfg["instruments"] = {"tracker": {"kind": "laser_tracker", "mpe_um": 15.0,
                                      "mpe_um_per_m": 6.0}}
    (cell.path / "cell.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    for f in sorted(SAMPLE.glob("*.csv")):
        if f.name == "touch_plan.csv":
            continue
        kind, role = ROLES.get(f.name, (None, None))
        if f.name == "base_poses.csv":
            kind = "base_poses"
        import_file(cell, "tcp_frames", f, kind_name=kind, role=role)
    out = tmp_path / "executed.ipynb"
    execute_notebook(ROOT / "notebooks" / "05_tcp_frames.ipynb", out, env={
        "CALIBKIT_CELL": str(cell.path), "CALIBKIT_SMOKE": "1", "CALIBKIT_AUTO_ACCEPT": "1",
        "CALIBKIT_CONFIRM": "all", "CALIBKIT_OPERATOR": "test", "PYTHONPATH": str(ROOT)})
    res = Cell.open(cell.path).read_result("05_tcp_frames")
    s, d = res.summary, res.data
    # the known answer: the seed-7 virtual cell's true tool as the nominal model sees it
    vcell = Cell.create(tmp_path / "virtual", robot="ur10e", virtual_seed=7)
    truth = effective_truth(vcell)
    err = np.linalg.norm(np.asarray(s["tcp_mm"]) - truth["tcp2flange"][:3, 3] * 1e3)
    assert err < 3 * s["tcp_std_mm"] and err < 0.3, (err, s["tcp_std_mm"])
    assert s["sweep_mm"] < 0.3 < s["sweep_wrong_tcp_mm"]
    assert s["reteached_max_mm"] < 1.0 and s["not_reteached_max_mm"] > 5.0
    b2w = np.asarray(d["frames"]["base2world"]["xyz_m"])
    assert np.linalg.norm(b2w - [1.5, 0.8, 0.75]) < 3e-3  # the drawing's robot position
    assert s["verdict"] == "pass" and s["model"] == "nominal"
    assert (cell.step_dir("05_tcp_frames") / "rotate_about_tcp.csv").is_file()
