"""Hostile inputs, classes 3 and 4 of issue 18, at the readers: every public reader of
``calibkit/io`` and every step input kind's ``read`` (:mod:`calibkit.inputs`) on hostile copies
of a file it reads correctly.

Each reader gets its own valid file (the recorded samples in ``sample_data/``, the public data
sets, or a small file written here) and 15 edits of it: empty, header only, one line, binary
garbage, wrong delimiter, text in a numeric column, a NaN row, duplicated rows, the id column
gone, UTF-16, a UTF-8 BOM, a huge value, a negative time, extra columns, a truncated last row.
Every case ends in a :class:`CalibkitError` that says where and what to do, or in a read — never
another exception type (a traceback for the user).
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import numpy as np
import pytest

from calibkit.core.errors import CalibkitError

REPO = Path(__file__).resolve().parents[1]
S = REPO / "sample_data"
P = S / "public"
UR = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
      "wrist_2_joint", "wrist_3_joint"]


# ---- valid files --------------------------------------------------------------------------
def _joint_log_text():
    from calibkit import load_model
    from calibkit.io import read_measurements

    _, ms = read_measurements(S / "03_collect/ur10e_seed7_fit.csv", joint_names=UR)
    q = ms.q[:30]
    joints = "pose," + ",".join(UR) + "\n" + "".join(
        f"{k}," + ",".join(f"{v:.9f}" for v in row) + "\n" for k, row in enumerate(q))
    p = load_model("ur10e").fk(q)[:, :3, 3] * 1e3
    inst = "point,x_mm,y_mm,z_mm\n" + "".join(
        f"P{k:03d}," + ",".join(f"{v:.5f}" for v in row) + "\n" for k, row in enumerate(p))
    return joints, inst


def _streams_text():
    t = 512.0 + np.arange(0, 120, 0.5)
    q = 0.3 + 0.2 * np.sin(np.outer(t, np.arange(1, 7)) * 0.05)
    rtde = "timestamp " + " ".join(f"actual_q_{i}" for i in range(6)) + " " + " ".join(
        f"joint_temperatures_{i}" for i in range(6)) + "\n" + "".join(
        f"{a:.4f} " + " ".join(f"{v:.7f}" for v in row) + " " + " ".join(
            f"{20 + k * 0.01:.3f}" for k in range(6)) + "\n" for a, row in zip(t, q))
    tt = np.arange(0.3, 119, 0.2)
    trk = "timestamp,x_mm,y_mm,z_mm\n" + "".join(
        f"2024-05-02T07:{int(s // 60):02d}:{s % 60:06.3f},{1000 + s:.4f},{-200 + s:.4f},500.0\n"
        for s in tt)
    return rtde, trk


def _write(tmp, name, text):
    p = tmp / name
    (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
    return p


def _gz(path):
    return gzip.decompress(path.read_bytes()).decode()


def _readers():
    """name → (read(path), make(tmp) → a valid file)."""
    from calibkit import inputs
    from calibkit.io import (read_calibkit_csv, read_figaroh, read_measurements)
    from calibkit.io import ipa, iso_log, mastering, plan_csv, points, rtde, streams
    from calibkit.io import joint_log, handeye, drift, paired

    inputs.load_all()
    k = {f"{kk.step}.{kk.name}": kk.read for s in inputs.STEPS for kk in inputs.kinds(s)}
    src = lambda p: (lambda tmp: p)  # noqa: E731
    text = lambda name, t: (lambda tmp: _write(tmp, name, t() if callable(t) else t))  # noqa
    R = {
        "01_master.marks": (k["01_master.marks"], src(S / "01_master/marks_as_found.csv")),
        "01_master.sweeps": (k["01_master.sweeps"], src(S / "01_master/sweeps.csv")),
        "io.read_sweep_plan": (mastering.read_sweep_plan, src(S / "01_master/sweep_plan.csv")),
        "02_warmup.drift": (k["02_warmup.drift"], src(S / "02_warmup/drift_table.csv")),
        "02_warmup.joint_log": (k["02_warmup.joint_log"],
                                text("rtde.txt", lambda: _streams_text()[0])),
        "02_warmup.tracker_stream": (k["02_warmup.tracker_stream"],
                                     text("trk.csv", lambda: _streams_text()[1])),
        "02_warmup.tracker_log": (k["02_warmup.tracker_log"],
                                  src(S / "03_collect/ur10e_seed7_fit.csv")),
        "03_collect.measurements": (k["03_collect.measurements"],
                                    src(S / "03_collect/ur10e_seed7_fit.csv")),
        "03_collect.joint_log": (k["03_collect.joint_log"],
                                 text("joints.csv", lambda: _joint_log_text()[0])),
        "03_collect.instrument": (k["03_collect.instrument"],
                                  text("tracker.csv", lambda: _joint_log_text()[1])),
        "io.read_ipa": (ipa.read_ipa, src(P / "ipa-ur10/measurements_iso_cubes_D.csv")),
        "io.read_ipa_handeye": (ipa.read_ipa_handeye, src(P / "ipa-ur10/calibration_handeye_D.csv")),
        "io.read_ipa_transform": (ipa.read_ipa_transform, src(P / "ipa-ur10/Trafo_TM_F_init_B.txt")),
        "io.read_figaroh": (read_figaroh, src(P / "figaroh-ur10/calibration.csv")),
        "io.read_measurements": (read_measurements, src(P / "figaroh-tiago/"
                                                      "qualisys_2021-11-30_static_postures.csv")),
        "io.read_calibkit_csv": (read_calibkit_csv, src(S / "03_collect/ur10e_seed7_holdout.csv")),
        "05_tcp_frames.touches": (k["05_tcp_frames.touches"], src(S / "05_tcp_frames/tcp_touches.csv")),
        "05_tcp_frames.orientation": (k["05_tcp_frames.orientation"],
                                      src(S / "05_tcp_frames/tcp_orientation.csv")),
        "05_tcp_frames.rotate_check": (k["05_tcp_frames.rotate_check"],
                                       src(S / "05_tcp_frames/rotate_check_fitted.csv")),
        "05_tcp_frames.frame_points": (k["05_tcp_frames.frame_points"],
                                       src(S / "05_tcp_frames/frame_points.csv")),
        "05_tcp_frames.nests_tracker": (k["05_tcp_frames.nests_tracker"],
                                        src(S / "05_tcp_frames/nests_tracker.csv")),
        "05_tcp_frames.nests_world": (k["05_tcp_frames.nests_world"],
                                      src(S / "05_tcp_frames/nests_world.csv")),
        "05_tcp_frames.base_poses": (k["05_tcp_frames.base_poses"],
                                     src(S / "05_tcp_frames/base_poses.csv")),
        "io.read_points": (points.read_points, src(S / "05_tcp_frames/nests_world.csv")),
        "06_payload.loaded_log": (k["06_payload.loaded_log"], text(
            "loaded.txt", lambda: _gz(S / "06_payload/rtde_loaded.csv.gz"))),
        "06_payload.ft_log": (k["06_payload.ft_log"], text(
            "ft.txt", lambda: _gz(S / "06_payload/rtde_ft.csv.gz"))),
        "06_payload.drives": (k["06_payload.drives"], src(S / "06_payload/drives.csv")),
        "io.read_rtde_csv": (rtde.read_rtde_csv, text(
            "unloaded.txt", lambda: _gz(S / "06_payload/rtde_unloaded.csv.gz"))),
        "io.read_drives": (lambda p: joint_log.read_drives(p, UR), src(S / "06_payload/drives.csv")),
        "07_handeye.poses": (k["07_handeye.poses"], src(S / "07_handeye/poses.csv")),
        "io.read_handeye_poses": (handeye.read_handeye_poses, src(S / "07_handeye/poses.csv")),
        "07_handeye.intrinsics": (k["07_handeye.intrinsics"], text("intrinsics.yaml", (
            "camera_matrix: [[900, 0, 640], [0, 900, 480], [0, 0, 1]]\n"
            "dist_coeffs: [0.01, -0.02, 0, 0, 0]\nimage_width: 1280\nimage_height: 960\n"))),
        "08_validate.pose_test": (k["08_validate.pose_test"],
                                  src(S / "08_validate/pose_test_before.csv")),
        "08_validate.vap_test": (k["08_validate.vap_test"], src(S / "08_validate/vap_test_before.csv")),
        "08_validate.drift_test": (k["08_validate.drift_test"],
                                   src(S / "08_validate/drift_test_after.csv")),
        "io.read_iso_log": (iso_log.read_iso_log, src(S / "08_validate/pose_test_after.csv")),
        "io.read_drift_table": (drift.read_drift_table, src(S / "02_warmup/drift_table.csv")),
        "io.read_plan_csv": (plan_csv.read_plan_csv, lambda tmp: plan_csv.write_plan_csv(
            tmp / "plan.csv", np.random.default_rng(0).uniform(-1, 1, (12, 6)), UR)),
        "io.read_paired": (lambda p: paired.read_paired(p, p.parent / "tracker.csv", UR),
                           lambda tmp: (_write(tmp, "tracker.csv", _joint_log_text()[1]),
                                        _write(tmp, "joints.csv", _joint_log_text()[0]))[1]),
        "io.read_rtde_log": (streams.read_rtde_log, text("rtde2.txt", lambda: _streams_text()[0])),
        "io.read_tracker_stream": (streams.read_tracker_stream,
                                   text("trk2.csv", lambda: _streams_text()[1])),
    }
    R["07_handeye.images"] = (k["07_handeye.images"], src(S / "07_handeye/img_000.jpg"))
    return R


READERS = _readers()


# ---- hostile edits of a valid text --------------------------------------------------------
def _split(text):
    lines = text.splitlines()
    i = next(j for j, ln in enumerate(lines) if ln.strip() and not ln.startswith("#"))
    return lines[:i], lines[i], [ln for ln in lines[i + 1:] if ln.strip()]


def _delim(header):
    return max([",", ";", "\t", " "], key=header.count)


def _fields(line, d):
    return line.split(d)


def _join(c, h, rows):
    return "\n".join([*c, h, *rows]) + "\n"


_NUM = re.compile(r"^-?\d+([.,]\d*)?([eE][-+]?\d+)?$")


def _edit_field(row, d, value, which="first"):
    f = _fields(row, d)
    idx = [j for j, v in enumerate(f) if _NUM.match(v.strip())]
    if not idx:
        return row
    j = idx[0] if which == "first" else idx[len(idx) // 2]
    f[j] = value
    return d.join(f)


def _m(fn):
    def edit(text):
        c, h, rows = _split(text)
        return fn(c, h, rows, _delim(h))
    return edit


EDITS = {
    "empty": lambda t: "",
    "header_only": _m(lambda c, h, r, d: _join(c, h, [])),
    "one_line": lambda t: t.splitlines()[0] + "\n",
    "binary_garbage": lambda t: bytes(np.random.default_rng(5).integers(0, 256, 3000,
                                                                       dtype=np.uint8)),
    "wrong_delimiter": _m(lambda c, h, r, d: _join(c, h.replace(d, "|"),
                                                   [x.replace(d, "|") for x in r])),
    "text_in_number": _m(lambda c, h, r, d: _join(c, h, [r[0], _edit_field(r[1], d, "abc",
                                                                            "mid"), *r[2:]])),
    "nan_row": _m(lambda c, h, r, d: _join(c, h, [r[0], d.join(
        "nan" if _NUM.match(v.strip()) else v for v in _fields(r[1], d)), *r[2:]])),
    "duplicated_rows": _m(lambda c, h, r, d: _join(c, h, r + r)),
    "id_column_gone": _m(lambda c, h, r, d: _join(c, d.join(_fields(h, d)[1:]),
                                                  [d.join(_fields(x, d)[1:]) for x in r])),
    "utf16": lambda t: t.encode("utf-16"),
    "bom": lambda t: b"\xef\xbb\xbf" + t.encode(),
    "huge_value": _m(lambda c, h, r, d: _join(c, h, [r[0], _edit_field(r[1], d, "1e300",
                                                                        "mid"), *r[2:]])),
    "negative_time": _m(lambda c, h, r, d: _join(c, h, [r[0], _edit_field(r[1], d, "-5"),
                                                         *r[2:]])),
    "extra_columns": _m(lambda c, h, r, d: _join(c, h + d + "extra_a" + d + "extra_b",
                                                 [x + d + "1" + d + "zz" for x in r])),
    "truncated_row": _m(lambda c, h, r, d: _join(c, h, [*r[:-1], r[-1][: len(r[-1]) // 2]])),
}
BINARY_EDITS = {"empty": lambda b: b"", "truncated": lambda b: b[: len(b) // 3],
                "garbage": lambda b: EDITS["binary_garbage"]("")}


def _outcome(read, path):
    """'ok', or 'error' for a clear CalibkitError; anything else fails the test."""
    try:
        read(path)
    except CalibkitError as e:
        assert e.where and e.fix, f"no where / what to do: {e}"
        assert "Traceback" not in str(e)
        return "error"
    return "ok"


@pytest.mark.parametrize("name", sorted(READERS))
def test_valid_file_reads(tmp_path, name):
    read, make = READERS[name]
    assert _outcome(read, make(tmp_path)) == "ok"


CASES = [(n, e) for n in sorted(READERS) if n != "07_handeye.images" for e in EDITS]


@pytest.mark.parametrize("name,edit", CASES)
def test_hostile_copy(tmp_path, name, edit):
    read, make = READERS[name]
    good = make(tmp_path)
    bad = EDITS[edit](good.read_text(encoding="utf-8"))
    path = tmp_path / ("hostile_" + good.name)
    (path.write_bytes if isinstance(bad, bytes) else path.write_text)(bad)
    if name == "io.read_paired":
        path = path.rename(tmp_path / "joints.csv")
    _outcome(read, path)


@pytest.mark.parametrize("edit", sorted(BINARY_EDITS))
def test_hostile_image(tmp_path, edit):
    read, make = READERS["07_handeye.images"]
    path = tmp_path / "img_000.jpg"
    path.write_bytes(BINARY_EDITS[edit](make(tmp_path).read_bytes()))
    assert _outcome(read, path) == "error"
