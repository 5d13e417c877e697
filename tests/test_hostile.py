"""Hostile inputs, by the classes of issue 18: each ends in a CalibkitError whose message says
what, where and what to do, or in a flagged result — never a wrong calibration with exit 0, a
traceback or a crash.

1. plausible mistakes (units, swapped columns, mixed rows) → a DataError naming the cause
2. crashes (URDF loops, zero axes, lengths in mm) → a ModelError before pinocchio sees it
3. tracebacks / 4. silent acceptance on the CLI and the cell → CalibkitError
5. tamper evidence: an edited raw file, result or export is named by status and the report
6. atomicity: a step's outputs are committed together; an interrupted ``new`` is recoverable
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calibkit.workflow.cli import main as cli
from calibkit.core.errors import CalibkitError, DataError, ModelError

REPO = Path(__file__).resolve().parents[1]
IPA_D = "ipa-ur10/measurements_iso_cubes_D.csv"
UR10_URDF = "figaroh-ur10/ur10_robot_nomesh.urdf"
TIAGO = "figaroh-tiago/qualisys_2021-11-30_static_postures.csv"
TIAGO_URDF = "figaroh-tiago/tiago_48_schunk_nomesh.urdf"
TIAGO_JOINTS = ",".join(["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)])


def _assert_clear(err: CalibkitError, *words):
    """A message with what, where and what to do, naming each of ``words``."""
    text = str(err)
    assert "Where:" in text and "What to do:" in text, text
    for w in words:
        assert w.lower() in text.lower(), (w, text)


# ---- helpers: hostile copies of the real public files ------------------------------------
def _ipa(public_datasets) -> pd.DataFrame:
    return pd.read_csv(public_datasets / IPA_D, sep=";", decimal=",", dtype=str)


def _num(df, c):
    return df[c].str.replace(",", ".").astype(float).to_numpy().copy()


def _put(df, c, v):
    df[c] = [f"{x:.9g}".replace(".", ",") for x in v]


def _write_ipa(df, path) -> Path:
    df.to_csv(path, sep=";", index=False)
    return path


def _identify_file(path, model="ur10", **kw):
    from calibkit.core.identification import identify
    from calibkit.io import read_measurements
    from calibkit.core.kinematics import load_model

    m = load_model(model, **kw)
    _, ms = read_measurements(path, joint_names=m.joint_names)
    return identify(m, ms.with_points([0]), "full")


# ---- 1. plausible mistakes ----------------------------------------------------------------
def test_class1_clean_files_pass(public_datasets):
    """The real files themselves pass the gates (no false alarm)."""
    r = _identify_file(public_datasets / IPA_D)
    assert r.train["rms_mm"] < 1.0
    assert not [w for w in r.warnings if w.startswith("implausible")]


def test_class1_ipa_orientations_in_rad(public_datasets, tmp_path):
    """IPA orientations given in rad (113 mm before): refused at the reader."""
    from calibkit.io.ipa import read_ipa

    df = _ipa(public_datasets)
    for c in ("measurement_rx", "measurement_ry", "measurement_rz"):
        _put(df, c, np.deg2rad(_num(df, c)))
    with pytest.raises(DataError) as e:
        read_ipa(_write_ipa(df, tmp_path / "rad.csv"))
    _assert_clear(e.value, "radians", "degrees", "measurement_rx", "rad.csv")


def test_class1_swapped_joint_columns(public_datasets, tmp_path):
    """Two joint columns swapped in the header (543 mm before): the message names them."""
    df = _ipa(public_datasets)
    cols = list(df.columns)
    i, j = cols.index("shoulder_lift_joint"), cols.index("elbow_joint")
    cols[i], cols[j] = cols[j], cols[i]
    df.columns = cols
    with pytest.raises(DataError) as e:
        _identify_file(_write_ipa(df, tmp_path / "swap.csv"))
    _assert_clear(e.value, "swapped", "shoulder_lift_joint", "elbow_joint", "swap.csv")


def test_class1_rows_in_m_inside_mm_column(public_datasets, tmp_path):
    """Three rows in m inside an mm column (652 mm before): the rows and the factor named."""
    df = _ipa(public_datasets)
    for c in ("measurement_x", "measurement_y", "measurement_z"):
        v = _num(df, c)
        v[[10, 200, 400]] /= 1000
        _put(df, c, v)
    with pytest.raises(DataError) as e:
        _identify_file(_write_ipa(df, tmp_path / "mixed.csv"))
    _assert_clear(e.value, "pose 10", "pose 200", "pose 400", "×1000", "mixed units")


def test_class1_positions_in_cm(public_datasets, tmp_path):
    """Positions (and their σ) in cm where mm is expected (0.003 mm 'better than clean')."""
    df = _ipa(public_datasets)
    for c in ("measurement_x", "measurement_y", "measurement_z", "measurement_std_x",
              "measurement_std_y", "measurement_std_z"):
        _put(df, c, _num(df, c) / 10)
    with pytest.raises(DataError) as e:
        _identify_file(_write_ipa(df, tmp_path / "cm.csv"))
    _assert_clear(e.value, "centimetres read as millimetres", "cm.csv")


def test_class1_tiago_in_mm_and_swapped(public_datasets, tmp_path):
    """FIGAROH mocap points scaled (mm where m) or joints swapped: caught on another robot."""
    from calibkit.core.identification import identify
    from calibkit.io import read_measurements
    from calibkit.core.kinematics import load_model

    m = load_model(str(public_datasets / TIAGO_URDF), tool_frame="wrist_ft_tool_link",
                   joints=TIAGO_JOINTS.split(","))
    _, ms = read_measurements(public_datasets / TIAGO, joint_names=m.joint_names)
    ms = ms.with_points([0])
    clean = identify(m, ms, "full")
    assert not [w for w in clean.warnings if w.startswith("implausible")]
    import dataclasses

    q = ms.q.copy()
    q[:, [3, 4]] = q[:, [4, 3]]
    with pytest.raises(DataError) as e:
        identify(m, dataclasses.replace(ms, q=q), "full")
    _assert_clear(e.value, "arm_3_joint", "arm_4_joint", "swapped")
    small = dataclasses.replace(ms, points=ms.points / 25.4)
    with pytest.raises(DataError) as e:
        identify(m, small, "full")
    _assert_clear(e.value, "inches")
    r = identify(m, small, "full", check=False)  # check=False: a warning instead
    assert any("implausible fit" in w for w in r.warnings)


def test_class1_outliers_named_in_cli_output(public_datasets, tmp_path, capsys):
    """Per-pose outliers are printed by `calibkit identify`, not only written to the JSON."""
    df = _ipa(public_datasets)
    v = _num(df, "measurement_z")
    v[[5]] += 3.0  # 3 mm on one pose: an outlier, not implausible
    _put(df, "measurement_z", v)
    rc = cli(["identify", "--model", "ur10", "--data", str(_write_ipa(df, tmp_path / "o.csv"))])
    out = capsys.readouterr().out
    assert rc == 0 and "outliers" in out and "5:" in out, out


# ---- 2. crashes ---------------------------------------------------------------------------
def _urdf_variant(public_datasets, tmp_path, name, edit) -> Path:
    text = (public_datasets / UR10_URDF).read_text()
    p = tmp_path / f"{name}.urdf"
    p.write_text(edit(text))
    return p


def _replace_in_joint(text, joint, tag, new):
    i = text.index(f'<joint name="{joint}" type="revolute">')
    j = text.index(f"<{tag}", i)
    k = text.index("/>", j)
    return text[:j] + new + text[k:]


_LOOP = '<joint name="loop_joint" type="fixed"><parent link="wrist_3_link"/>' \
        '<child link="{child}"/></joint>\n</robot>'
URDF_CASES = {
    "loop_to_base": (lambda t: t.replace("</robot>", _LOOP.format(child="base_link")),
                     ["two parent joints", "loop_joint", "base_link"]),
    "loop_in_chain": (lambda t: t.replace("</robot>", _LOOP.format(child="shoulder_link")),
                      ["two parent joints", "shoulder_link"]),
    "pure_cycle": (lambda t: t.replace("</robot>", '<link name="a"/><link name="b"/>'
                   '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>'
                   '<joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>'
                   "</robot>"), ["loop"]),
    "axis_zero": (lambda t: _replace_in_joint(t, "shoulder_lift_joint", "axis",
                                              '<axis xyz="0 0 0" '), ["axis", "0 0 0"]),
    "origin_mm": (lambda t: _replace_in_joint(t, "elbow_joint", "origin",
                                              '<origin rpy="0 0 0" xyz="-65.9 0 0" '),
                  ["65.9", "millimetres", "elbow_joint"]),
    "missing_child": (lambda t: t.replace("</robot>", '<joint name="x" type="fixed"><parent '
                      'link="tool0"/><child link="nowhere"/></joint></robot>'), ["nowhere"]),
    "origin_nan": (lambda t: _replace_in_joint(t, "elbow_joint", "origin",
                                               '<origin rpy="0 0 0" xyz="nan 0 0" '),
                   ["finite", "elbow_joint"]),
    "not_xml": (lambda t: t[:500], ["well-formed"]),
}


@pytest.mark.parametrize("case", sorted(URDF_CASES))
def test_class2_bad_urdf_is_a_model_error(public_datasets, tmp_path, case):
    """Checked before pinocchio: a ModelError naming the joint/link (was signal 11 for loops,
    LinAlgError for a zero axis, accepted for a 65.9 m origin)."""
    from calibkit.core.kinematics import load_model

    edit, words = URDF_CASES[case]
    p = _urdf_variant(public_datasets, tmp_path, case, edit)
    with pytest.raises(ModelError) as e:
        load_model(str(p), tool_frame="tool0")
    _assert_clear(e.value, *words)


@pytest.mark.parametrize("cmd", ["new", "identify"])
def test_class2_loop_urdf_cli_no_segfault(public_datasets, tmp_path, cmd):
    """`calibkit new --urdf` / `calibkit identify` on a loop: exit 2 with one clear line."""
    p = _urdf_variant(public_datasets, tmp_path, "loop", URDF_CASES["loop_to_base"][0])
    args = (["new", str(tmp_path / "cell"), "--urdf", str(p), "--tool-frame", "tool0"]
            if cmd == "new" else ["identify", "--model", str(p), "--tool-frame", "tool0",
                                  "--data", str(public_datasets / IPA_D)])
    r = subprocess.run([sys.executable, "-m", "calibkit.workflow.cli", *args], capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.startswith("error: ") and "loop_joint" in r.stderr, r.stderr


def test_class2_urdfdom_noise_silenced(public_datasets, tmp_path, capfd):
    """urdfdom's C++ lines do not precede calibkit's message; they are inside it."""
    from calibkit.core.kinematics import load_model

    p = _urdf_variant(public_datasets, tmp_path, "hinge", lambda t: t.replace(
        '<joint name="elbow_joint" type="revolute">', '<joint name="elbow_joint" type="hinge">'))
    with pytest.raises(ModelError) as e:
        load_model(str(p), tool_frame="tool0")
    assert "hinge" in str(e.value)
    assert "Error:" not in capfd.readouterr().err


# ---- 3. tracebacks and 4. silent acceptance on the CLI and the cell -----------------------
def _cli_error(capsys, argv, *words):
    rc = cli(argv)
    err = capsys.readouterr().err
    assert rc == 2, (rc, err)
    assert err.startswith("error: ") and "Traceback" not in err, err
    for w in words:
        assert w.lower() in err.lower(), (w, err)
    return err


@pytest.mark.parametrize("where", ["folder", "under_file", "read_only"])
def test_class3_json_output_unwritable(public_datasets, tmp_path, capsys, monkeypatch, where):
    """--json onto a folder / under a file / into a read-only folder: a CellError, exit 2."""
    (tmp_path / "afile").write_text("x")
    target = {"folder": tmp_path, "under_file": tmp_path / "afile" / "out.json",
              "read_only": tmp_path / "ro" / "out.json"}[where]
    if where == "read_only":
        (tmp_path / "ro").mkdir()
        import tempfile

        def denied(*a, **k):  # root ignores chmod: refuse like a read-only folder does
            raise PermissionError(13, "Permission denied")
        monkeypatch.setattr(tempfile, "mkstemp", denied)
    word = {"folder": "is a folder", "under_file": "in the way", "read_only": "read-only"}[where]
    _cli_error(capsys, ["identify", "--model", "ur10", "--data", str(public_datasets / IPA_D),
                        "--level", "frames", "--json", str(target)], word, "What to do")


@pytest.mark.parametrize("argv,words", [
    (["--level", ","], ["--level", "names no identification level"]),
    (["--payload-kg", "nan"], ["--payload-kg", "not a payload"]),
    (["--payload-kg", "-50"], ["--payload-kg", "not a payload"]),
])
def test_class4_identify_options_refused(public_datasets, capsys, argv, words):
    """`--level ,` exited 0 with nothing fitted; nan / negative payloads were accepted."""
    _cli_error(capsys, ["identify", "--model", "ur10", "--data", str(public_datasets / IPA_D),
                        *argv], *words)


def test_class4_payload_refused_by_the_api():
    from calibkit.core.identification import identify
    from calibkit.core.kinematics import load_model
    from calibkit.core.measurements import MeasurementSet

    m = load_model("ur10e")
    q = np.random.default_rng(0).uniform(-1, 1, (30, 6))
    ms = MeasurementSet(m.joint_names, q, m.fk(q)[:, :3, 3])
    for bad in (float("nan"), -50.0):
        with pytest.raises(DataError) as e:
            identify(m, ms, "frames", payload_kg=bad)
        _assert_clear(e.value, "payload")


def test_class3_new_force_on_read_only_cell(tmp_path, capsys, monkeypatch):
    """`new --force` on a cell that cannot be deleted: a CellError, the cell untouched."""
    from calibkit.cell import Cell

    Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=1)
    import shutil

    def denied(path, *a, **k):
        raise PermissionError(13, "Permission denied", str(path))
    monkeypatch.setattr(shutil, "rmtree", denied)
    _cli_error(capsys, ["new", str(tmp_path / "c"), "--robot", "ur10e", "--force"],
               "Cannot replace the cell", "writable")
    assert Cell.open(tmp_path / "c").virtual_seed == 1


def _cell(tmp_path, **kw):
    from calibkit.cell import Cell

    return Cell.create(tmp_path / "cell", **({"robot": "ur10e"} | kw))


@pytest.mark.parametrize("text,words", [
    ("seed", ["seed must be a whole number", "virtual.seed"]),
    ("yaml", ["cell.yaml", "line", "column"]),
    ("robot", ["no robot model"]),
])
def test_class3_broken_cell_yaml(tmp_path, capsys, text, words):
    """seed: abc (was a ValueError traceback); YAML errors name the file and line (not
    <unicode string>); the fix on a real cell never suggests `calibkit new`."""
    c = _cell(tmp_path)
    c.store_raw("collect/train.csv", b"x\n")
    y = c.path / "cell.yaml"
    body = y.read_text()
    y.write_text({"seed": body.replace("virtual: null", "virtual:\n  seed: abc"),
                  "yaml": body + "\n  : : [\n", "robot": "name: x\n"}[text])
    err = _cli_error(capsys, ["status", str(c.path)], *words)
    assert "<unicode string>" not in err and "new --virtual" not in err and "--force" in err
    assert "delete" in err  # says why not to recreate the cell
    assert len(err.strip().splitlines()) == 1


def test_class4_status_says_model_file_is_gone(public_datasets, tmp_path):
    """`calibkit status` names the missing model file (before: nothing)."""
    from calibkit.workflow.cli import format_status

    c = _cell(tmp_path, robot=None, model_file=public_datasets / "kinova-gen3/gen3_nominal.yaml")
    c.write_result("03_collect", {"n_poses": 3})
    (c.path / c.robot["source"]).unlink()
    text = format_status(c)
    assert "gen3_nominal.yaml" in text and "missing" in text, text
    row = {r.step: r for r in c.status()}["03_collect"]
    assert row.state == "stale" and "missing" in row.reason


# ---- 5. tamper evidence -------------------------------------------------------------------
EXPORTS = {"calibrated.urdf": b"<robot name='x'/>\n", "calibrated_mdh.yaml": b"joints: []\n"}


def _chain(c):
    import stat

    raw = c.store_raw("03_collect/poses/train.csv", b"q1,x\n0.1,2.0\n")
    c.write_result("03_collect", {"n_poses": 1}, inputs=["03_collect/poses/train.csv"])
    c.write_result("04_identify", {"validation_rms_mm": 0.1, "meets_goal": True},
                   arrays={"r": np.zeros(3)}, exports=EXPORTS)
    os.chmod(raw, stat.S_IWUSR | stat.S_IRUSR)
    return raw


def test_class5_clean_chain_is_done(tmp_path):
    c = _cell(tmp_path)
    _chain(c)
    states = {r.step: r.state for r in c.status()}
    assert states["03_collect"] == "done" and states["04_identify"] == "done"
    seal = json.loads((c.path / "steps/04_identify/seal.json").read_text())
    assert set(seal["files"]) >= {"result.json", "calibrated.urdf", "calibrated_mdh.yaml"}


def test_class5_raw_file_edited_in_place(tmp_path, capsys):
    """A raw file edited in place kept its steps 'done': now stale, naming the file."""
    c = _cell(tmp_path)
    raw = _chain(c)
    raw.write_bytes(b"q1,x\n0.1,2.5\n")
    row = {r.step: r for r in c.status()}
    assert row["03_collect"].state == "stale"
    assert "raw/03_collect/poses/train.csv was edited" in row["03_collect"].reason
    assert row["04_identify"].state == "stale"  # downstream follows
    assert cli(["status", str(c.path)]) == 0
    assert "was edited" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["result.json", "calibrated_mdh.yaml", "calibrated.urdf"])
def test_class5_step_output_edited(tmp_path, name):
    """A hand-edited result.json / export: read_result refuses naming the file; status says
    tampered; the report does not show it as a result (no PASS)."""
    from calibkit.cell import CellError

    c = _cell(tmp_path)
    _chain(c)
    p = c.path / "steps/04_identify" / name
    if name == "result.json":
        rec = json.loads(p.read_text())
        rec["summary"]["validation_rms_mm"] = 0.01
        p.write_text(json.dumps(rec))
    else:
        p.write_bytes(p.read_bytes() + b"# edited\n")
    with pytest.raises(CellError) as e:
        c.read_result("04_identify")
    _assert_clear(e.value, f"steps/04_identify/{name} was changed", "re-run")
    row = {r.step: r for r in c.status()}["04_identify"]
    assert row.state == "stale" and row.reason.startswith("Tampered") and name in row.reason


def test_class5_tampered_result_in_report(tmp_path):
    from calibkit.workflow.report_builder import build_report

    c = _cell(tmp_path)
    _chain(c)
    p = c.path / "steps/04_identify/result.json"
    p.write_text(p.read_text().replace('"meets_goal": true', '"meets_goal": false'))
    pdf = build_report(c, date="2025-01-01")
    text = subprocess.run(["pdftotext", str(pdf), "-"], capture_output=True, text=True).stdout \
        if Path("/usr/bin/pdftotext").exists() else None
    if text is not None:
        assert "Tampered" in " ".join(text.split())


# ---- 6. atomicity: kill -9 during write_result with exports and during new ---------------
_SLOW = """
import os, sys, time
import calibkit.cell as cm
_aw, _rep = cm.atomic_write_bytes, os.replace
def slow_aw(*a, **k):
    time.sleep(0.01); r = _aw(*a, **k); time.sleep(0.01); return r
def slow_rep(*a, **k):
    time.sleep(0.01); return _rep(*a, **k)
cm.atomic_write_bytes, os.replace = slow_aw, slow_rep
"""
_WRITER = _SLOW + """
import numpy as np
c = cm.Cell.open(sys.argv[1])
print("ready", flush=True)
for v in range(1, 10000):
    c.write_result("04_identify", {"v": v}, arrays={"r": np.full(50, v)},
                   exports={"calibrated.urdf": f"<robot v='{v}'/>".encode(),
                            "calibrated_mdh.yaml": f"v: {v}\\n".encode()})
"""
_NEW = _SLOW + """
print("ready", flush=True)
cm.Cell.create(sys.argv[1], robot=None, model_file=sys.argv[2], overwrite=True)
"""


def _kill_at(script, args, delay):
    p = subprocess.Popen([sys.executable, "-c", script, *args], stdout=subprocess.PIPE,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.stdout.readline().strip() == b"ready"
    time.sleep(delay)
    p.send_signal(signal.SIGKILL)
    p.wait()


def test_class6_kill9_during_write_result_with_exports(tmp_path):
    """Killed at random points: result, arrays and both exports always belong together."""
    from calibkit.seal import verify

    c = _cell(tmp_path)
    c.write_result("03_collect", {"n_poses": 1})
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(12):
        _kill_at(_WRITER, [str(c.path)], float(rng.uniform(0.0, 0.4)))
        if not c.has_result("04_identify"):
            continue
        res = c.read_result("04_identify")  # rolls an interrupted commit forward
        v = res.summary["v"]
        d = c.path / "steps/04_identify"
        assert (d / "calibrated.urdf").read_text() == f"<robot v='{v}'/>"
        assert (d / "calibrated_mdh.yaml").read_text() == f"v: {v}\n"
        assert float(res.arrays["r"][0]) == v
        assert verify(d) == []
        seen.add(v)
    assert seen, "never killed after a first commit"
    c.write_result("04_identify", {"v": 0}, exports=EXPORTS)  # the next write cleans up
    left = [p.name for p in (c.path / "steps/04_identify").iterdir() if p.name.startswith(".")]
    assert left == [], left


def test_class6_kill9_during_new_is_recoverable(public_datasets, tmp_path):
    """`calibkit new` killed at random points: the folder is a cell or a partial one that
    `new --force` replaces."""
    from calibkit.cell import Cell

    model = public_datasets / "kinova-gen3/gen3_nominal.yaml"
    rng = np.random.default_rng(2)
    for k in range(8):
        path = tmp_path / f"c{k}"
        _kill_at(_NEW, [str(path), str(model)], float(rng.uniform(0.0, 0.12)))
        if (path / "cell.yaml").exists():
            Cell.open(path)
        c = Cell.create(path, robot=None, model_file=model, overwrite=True)
        assert Cell.open(c.path).robot["source"] == "config/gen3_nominal.yaml"
        assert not [p for p in path.rglob(".*")], "temporary files left"


# ---- 8. the demo stall: a watchdog names an idle kernel and restarts it once -------------
def _notebook(path, sources):
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(s) for s in sources]
    nbformat.write(nb, path)
    return path


def test_class8_idle_kernel_restarted_once(tmp_path, monkeypatch):
    """A kernel idle on a cell (no message, no CPU) is killed within seconds and the notebook
    re-run once; the run goes on."""
    import calibkit.workflow.watchdog as wd
    from calibkit.workflow.demo import execute_notebook

    monkeypatch.setattr(wd, "IDLE_S", 3.0)
    marker = tmp_path / "stalled-once"
    nb = _notebook(tmp_path / "01_x.ipynb", [
        "import pathlib, time\nm = pathlib.Path(%r)" % str(marker),
        "if not m.exists():\n    m.touch()\n    time.sleep(120)",
        "x = 1"])
    t0 = time.monotonic()
    out = execute_notebook(nb, tmp_path / "out.ipynb")
    assert time.monotonic() - t0 < 60
    assert out.cells[2].get("execution_count") is not None


def test_class8_stall_twice_fails_naming_cell(tmp_path, monkeypatch):
    import calibkit.workflow.watchdog as wd
    from calibkit.workflow.demo import execute_notebook

    monkeypatch.setattr(wd, "IDLE_S", 3.0)
    nb = _notebook(tmp_path / "02_y.ipynb", ["x = 1", "import time\ntime.sleep(120)"])
    t0 = time.monotonic()
    with pytest.raises(CalibkitError) as e:
        execute_notebook(nb, tmp_path / "out.ipynb")
    assert time.monotonic() - t0 < 90
    _assert_clear(e.value, "02_y.ipynb", "stalled twice", "cell 1", "idle")
