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

from calibkit.cli import main as cli
from calibkit.errors import CalibkitError, DataError, ModelError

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
    from calibkit.identify import identify
    from calibkit.io import read_measurements
    from calibkit.kinematics import load_model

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
    from calibkit.identify import identify
    from calibkit.io import read_measurements
    from calibkit.kinematics import load_model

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
    from calibkit.kinematics import load_model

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
    r = subprocess.run([sys.executable, "-m", "calibkit.cli", *args], capture_output=True,
                       text=True, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.startswith("error: ") and "loop_joint" in r.stderr, r.stderr


def test_class2_urdfdom_noise_silenced(public_datasets, tmp_path, capfd):
    """urdfdom's C++ lines do not precede calibkit's message; they are inside it."""
    from calibkit.kinematics import load_model

    p = _urdf_variant(public_datasets, tmp_path, "hinge", lambda t: t.replace(
        '<joint name="elbow_joint" type="revolute">', '<joint name="elbow_joint" type="hinge">'))
    with pytest.raises(ModelError) as e:
        load_model(str(p), tool_frame="tool0")
    assert "hinge" in str(e.value)
    assert "Error:" not in capfd.readouterr().err
