"""Step 02_warmup at the file boundary: time stamps, the drift table, streamed logs, the IPA
logs (mangled and intact stamps), and a real-type cell that imports the sample session and runs
the notebook headless."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import calibkit
from calibkit.steps import warmup as TH
from calibkit.core.errors import DataError
from calibkit.io.drift import read_drift_table, write_drift_table
from calibkit.io.ipa import read_ipa
from calibkit.io.streams import clock_offset_long, read_rtde_log, read_tracker_stream
from calibkit.io.timestamps import parse_times

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "02_warmup"
UR10_MDH = """name: ur10
joints:
  - {name: shoulder_pan_joint, alpha: 0.0, a: 0.0, d: 0.1273, theta: 0.0, lower: -6.28, upper: 6.28}
  - {name: shoulder_lift_joint, alpha: 1.5707963267948966, a: 0.0, d: 0.0, theta: 0.0}
  - {name: elbow_joint, alpha: 0.0, a: -0.612, d: 0.0, theta: 0.0}
  - {name: wrist_1_joint, alpha: 0.0, a: -0.5723, d: 0.163941, theta: 0.0}
  - {name: wrist_2_joint, alpha: 1.5707963267948966, a: 0.0, d: 0.1157, theta: 0.0}
  - {name: wrist_3_joint, alpha: -1.5707963267948966, a: 0.0, d: 0.0922, theta: 0.0}
"""


# ------------------------------------------------------------------ time stamps
@pytest.mark.parametrize("values,kind,t", [
    (["2020-11-04T15:30:12", "2020-11-04T15:31:12.5"], "iso", [0.0, 60.5]),
    ([20201104153012, 20201104153112, 20201104180012], "digits", [0.0, 60.0, 9000.0]),
    (["20201104153012250", "20201104153013000"], "digits", [0.0, 0.75]),
    ([12.5, 13.0, 20.0], "seconds", [0.0, 0.5, 7.5]),
])
def test_intact_stamps_are_parsed(values, kind, t):
    r = parse_times(values)
    assert r.kind == kind and r.usable
    np.testing.assert_allclose(r.t_s, t)


@pytest.mark.parametrize("values,why", [
    (["2,02011E+13"] * 3, "E-notation"),
    ([20201100000000.0] * 3, "no date"),
    (["tuesday", "wednesday"], "not a time"),
    (["2020-11-04T15:30:12"] * 3, "one distinct"),
])
def test_mangled_stamps_are_unusable(values, why):
    r = parse_times(values)
    assert not r.usable and why in r.note and "row order" in r.note


def test_public_ipa_stamps_stay_unusable(public_datasets):
    _, ms = read_ipa(public_datasets / "ipa-ur10" / "measurements_joint_configurations_B.csv")
    assert ms.meta["t_s"] is None
    assert "unusable" in ms.meta["conventions"]["timestamp"]
    assert "Timestamp" in ms.meta["ignored_columns"]


def _ipa_with_stamps(public_datasets, tmp_path, gaps=True):
    """Series B rewritten with intact full-digit stamps: 100 h, uneven steps, two gaps."""
    src = public_datasets / "ipa-ur10" / "measurements_joint_configurations_B.csv"
    lines = src.read_text().splitlines()
    n = len(lines) - 1
    rng = np.random.default_rng(0)
    dt = rng.uniform(120, 360, n)  # uneven: 2–6 min a pose
    if gaps:
        dt[400] += 6 * 3600.0  # the tracker stood still over night
        dt[1100] += 2 * 3600.0
    t = np.concatenate([[0.0], np.cumsum(dt[1:])])
    start = pd.Timestamp("2020-11-04 15:30:12")
    stamps = (start + pd.to_timedelta(np.round(t), unit="s")).strftime("%Y%m%d%H%M%S")
    out = [lines[0]] + [f"{s};{ln.split(';', 1)[1]}" for s, ln in zip(stamps, lines[1:])]
    path = tmp_path / "measurements_long_B.csv"
    path.write_text("\n".join(out) + "\n")
    return path, np.round(t)


def test_read_ipa_keeps_intact_full_digit_stamps(public_datasets, tmp_path):
    """A long IPA log with YYYYmmddHHMMSS stamps, uneven spacing and gaps: kept to the second,
    and drift_from_log / analyse_log use them (τ in minutes, the gap reported)."""
    path, t = _ipa_with_stamps(public_datasets, tmp_path)
    _, ms = read_ipa(path)
    np.testing.assert_allclose(ms.meta["t_s"], t)
    assert ms.meta["t_start"] == "2020-11-04T15:30:12"
    assert "Timestamp" not in ms.meta["ignored_columns"]
    assert t[-1] / 3600 > 90  # a 100-hour log
    model = calibkit.load_model(_mdh(tmp_path))
    res = TH.drift_from_log(ms, model)
    assert np.isfinite(res.table["t_s"]).all() and res.table["t_s"].iloc[-1] == t[-1]
    a = TH.analyse_log(ms, model)
    assert a.time_unit == "min" and a.method == "frames-only registration residual"
    gap = np.diff(t).max() / 60
    assert any(f"longest gap {gap:.0f} min" in s for s in a.assumptions), a.assumptions
    assert a.summary()["series_length_min"] == pytest.approx(t[-1] / 60)
    assert np.isfinite(a.remaining_mm) and a.remaining_mm < 1.0


def _mdh(tmp_path):
    p = tmp_path / "ur10.yaml"
    p.write_text(UR10_MDH)
    return p


def test_ipa_series_b_gets_a_verdict_in_row_order(public_datasets, tmp_path):
    """Real series B (mangled stamps, no configuration repeated over the log): a verdict from
    the trend of the registration residual in row order, saying what it assumed."""
    _, ms = read_ipa(public_datasets / "ipa-ur10" / "measurements_joint_configurations_B.csv")
    a = TH.analyse_log(ms, calibkit.load_model(_mdh(tmp_path)), drift_tol_mm=0.05)
    assert a.time_unit == "row" and a.method == "frames-only registration residual"
    assert any("row order is the time order" in s for s in a.assumptions)
    assert any("frames-only registration" in s for s in a.assumptions)
    s = a.summary()
    assert np.isnan(s["time_to_warm_min"]) and s["series_length_rows"] == len(a.data) - 1
    # the residual settles in the first few hundred rows: warm at the end, nothing absurd
    assert a.warm and a.remaining_mm < 0.01 and a.total_drift_mm < 2.0
    assert any("temperature is not a model" in s for s in a.assumptions)
    assert "assumed:" in a.text()
    # the verdict is stored and reported like any other
    TH.warmup_result(a)


def test_repeated_configurations_of_a_log_are_reference_poses():
    """Rows whose joints repeat ≥ 6 times are grouped (others −1)."""
    q = np.zeros((20, 6))
    q[::2] = 0.5
    q[1::2] = np.arange(10)[:, None] * 0.1 + 1.0
    lab = TH.repeated_poses(q + np.random.default_rng(0).normal(0, 2e-4, q.shape))
    assert (lab[::2] == 0).all() and (lab[1::2] == -1).all()


# ------------------------------------------------------------------ the drift table
def _table(n=20, **cols):
    t = np.arange(n) * 60.0
    df = pd.DataFrame({"t": t, "pose": 0, "tracker_x": 1.0 + 1e-7 * t, "tracker_y": 0.5,
                       "tracker_z": 0.2, "temperature_c": 20 + 0.01 * t})
    return df.assign(**cols)


def test_drift_table_round_trip_and_units(tmp_path):
    """Write, read: positions to 1e-10 m, times to the ms, temperatures of several sensors (one
    in °F) in °C, temperature_c their mean when absent."""
    df = _table().drop(columns="temperature_c")
    df["temperature_j1_c"] = 20.0 + np.arange(len(df)) * 0.1
    df["temperature_j2_f"] = (21.0 + np.arange(len(df)) * 0.1) * 1.8 + 32
    p = tmp_path / "d.csv"
    write_drift_table(df, p, robot="ur10e", t_start="2024-05-02T07:00:00")
    r = read_drift_table(p)
    np.testing.assert_allclose(r["tracker_x"], df["tracker_x"], atol=1e-10)
    np.testing.assert_allclose(r["t"], df["t"], atol=1e-3)
    np.testing.assert_allclose(r["temperature_j2_c"], 21.0 + np.arange(len(df)) * 0.1)
    np.testing.assert_allclose(r["temperature_c"], 20.5 + np.arange(len(df)) * 0.1)
    assert r.attrs["meta"]["t_start"] == "2024-05-02T07:00:00"


@pytest.mark.parametrize("edit,msg", [
    (lambda s: s.replace("x_mm", "xx"), "Missing column"),
    (lambda s: s.replace("timestamp", "when"), "timestamp"),
    (lambda s: _line(s, 5, 3, "abc"), "Text 'abc'"),
    (lambda s: _line(s, 5, 3, ""), "not marked as a drop-out"),
    (lambda s: _line(s, 7, 0, "2024-05-02T06:00:00.000"), "backwards"),
    (lambda s: _line(s, 4, 0, "2.02405E+13"), "cannot be read"),
    (lambda s: _line(s, 6, 6, "75"), "Fahrenheit"),
])
def test_bad_drift_tables(tmp_path, edit, msg):
    p = tmp_path / "d.csv"
    text = write_drift_table(_table(), robot="ur10e", t_start="2024-05-02T07:00:00")
    p.write_text(edit(text))
    with pytest.raises(DataError, match=msg) as info:
        read_drift_table(p)
    assert str(p) in str(info.value)


def _line(text, data_row, field, value):
    lines = text.splitlines()
    k = [i for i, ln in enumerate(lines) if not ln.startswith("#")][0] + 1 + data_row
    f = lines[k].split(",")
    f[field] = value
    if field == 3 and value == "":
        f[5] = "1"  # visible
    lines[k] = ",".join(f)
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ streamed logs
def _streams(tmp_path, tau_s=1800.0, offset=7322.4):
    """A UR RTDE recording (2 Hz, seconds since boot) and a tracker stream (5 Hz, ISO wall
    clock), 150 min: the reference pose held 20 s every 5 min, continuous motion in between,
    a 10-min gap in the tracker log, a first-order drift of the reference point."""
    rng = np.random.default_rng(1)
    m = calibkit.load_model("ur10e")
    q_ref = np.array([0.3, -1.2, 1.4, -1.6, -1.5, 0.2])
    boot = 512.0
    tr = boot + np.arange(0, 150 * 60, 0.5)
    rel = tr - boot
    phase = rel % 300.0
    w = np.array([0.021, 0.017, 0.013, 0.029, 0.023, 0.031])
    motion = 0.4 * np.sin(np.outer(rel, w) * 2 * np.pi / 2.0) * (phase >= 20)[:, None]
    q = q_ref + motion + rng.normal(0, 1e-5, (tr.size, 6))
    temp = 20 + 5 * (1 - np.exp(-rel / tau_s))
    rtde = pd.DataFrame({"timestamp": tr, **{f"actual_q_{i}": q[:, i] for i in range(6)},
                         **{f"joint_temperatures_{i}": temp + i * 0.3 for i in range(6)}})
    (tmp_path / "rtde.txt").write_text(rtde.to_csv(sep=" ", index=False, float_format="%.7f"))
    tt = np.arange(0.3, 150 * 60 - 1, 0.2)
    tt = tt[(tt < 3000) | (tt > 3600)]  # beam broken for 10 min
    qt = np.stack([np.interp(tt, rel, q[:, j]) for j in range(6)], 1)
    drift = np.array([8e-5, -5e-5, 1.2e-4])[None, :] * (1 - np.exp(-tt / tau_s))[:, None]
    p = m.fk(qt)[:, :3, 3] + drift + rng.normal(0, 5e-6, (tt.size, 3))
    wall = pd.Timestamp("2024-05-02 07:00:00") + pd.to_timedelta(tt + boot + offset, unit="s")
    trk = pd.DataFrame({"timestamp": wall.strftime("%Y-%m-%dT%H:%M:%S.%f").str[:-3],
                        "x_mm": p[:, 0] * 1e3, "y_mm": p[:, 1] * 1e3, "z_mm": p[:, 2] * 1e3})
    trk.to_csv(tmp_path / "tracker.csv", index=False, float_format="%.5f")
    return tmp_path / "rtde.txt", tmp_path / "tracker.csv", np.linalg.norm(
        [8e-5, -5e-5, 1.2e-4]) * 1e3


def test_streamed_logs_give_the_drift_of_the_reference_pose(tmp_path):
    """Clocks aligned on the motion (any offset), plateaus cut, the reference pose's visits
    found; τ of the drift within 10 %, its amplitude within 10 µm; gaps survive."""
    jp, tp, amp = _streams(tmp_path)
    joints, trk = read_rtde_log(jp), read_tracker_stream(tp)
    assert joints["temperature_c"].iloc[-1] == pytest.approx(20.75 + 5 * (1 - np.exp(-5)),
                                                             abs=0.01)
    off = clock_offset_long(joints["t"], joints[[f"q{i}" for i in range(6)]].to_numpy(),
                            trk["t"], trk[["x", "y", "z"]].to_numpy())
    # tracker t = 0 at its first sample, 0.3 s after boot + 512: robot = tracker + 512.3
    assert off == pytest.approx(512.3, abs=0.1)
    table, assumptions = TH.drift_table_from_streams(joints, trk)
    assert 25 <= len(table) <= 30 and (table["pose"] == 0).all()  # 30 visits, 2 in the gap
    a = TH.analyse_drift(table)
    # the drift follows the joint temperature exactly: either model explains it, τ is shared
    assert a.model in ("first_order", "linear_temperature") and a.warm
    assert a.shared is not None and a.tau_min == pytest.approx(30, rel=0.1)
    assert np.linalg.norm(a.shared.amplitudes) * 1e3 == pytest.approx(amp, abs=0.01)
    assert any("aligned on the motion" in s for s in assumptions)


def test_bad_rtde_log(tmp_path):
    p = tmp_path / "r.txt"
    p.write_text("timestamp actual_q_0 actual_q_1\n0.0 0.1 0.2\n")
    with pytest.raises(DataError, match="actual_q_2"):
        read_rtde_log(p)
    p.write_text("timestamp " + " ".join(f"actual_q_{i}" for i in range(6)) + "\n"
                 + "0.0 0 0 0 0 0 0\n0.5 0 0 0 0 0 0\n0.5 0 0 0 0 0 0\n")
    with pytest.raises(DataError, match="do not increase"):
        read_rtde_log(p)


# ------------------------------------------------------------------ the real-type cell
def test_sample_session_is_regenerated_bit_for_bit(tmp_path):
    from calibkit.workflow.virtual.warmup import write_sample

    (new,) = write_sample(tmp_path, seed=7)
    assert new.read_bytes() == (SAMPLE / "drift_table.csv").read_bytes()


def test_real_cell_imports_the_sample_and_runs_the_notebook(tmp_path):
    """A non-virtual ur10e cell: the sample drift table is imported (kind detected), notebook
    02 runs headless on it, and the stored τ / verdict are the seed's truth."""
    from calibkit import inputs
    from calibkit.cell import Cell
    from calibkit.workflow.demo import execute_notebook
    from calibkit.workflow.virtual.warmup import sample_truth

    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    name, summary = inputs.import_file(cell, "02_warmup", SAMPLE / "drift_table.csv")
    assert name == "02_warmup/drift/drift_table.csv" and "3 reference pose(s)" in summary
    execute_notebook(ROOT / "notebooks" / "02_warmup.ipynb", tmp_path / "02.ipynb",
                     env={"CALIBKIT_CELL": str(cell.path), "CALIBKIT_SMOKE": "1",
                          "CALIBKIT_AUTO_ACCEPT": "1", "CALIBKIT_CONFIRM": "all",
                          "CALIBKIT_OPERATOR": "test"})
    res = Cell.open(cell.path).read_result("02_warmup")
    truth = sample_truth(7)
    s = res.summary
    assert s["time_constant_min"] == pytest.approx(truth["tau_min"], rel=0.10)
    assert abs(s["time_constant_min"] - truth["tau_min"]) < 4 * s["time_constant_std_min"]
    assert s["warm"] is True and s["model"] == "first_order"
    assert s["series_length_min"] == pytest.approx(150, abs=1)
    # the truth's time to warm: A (≈ α ΔT_max |p|) decays below 25 µm / 2 µm/min
    assert 45 < s["time_to_warm_min"] < 90
    assert list(res.provenance["inputs"]) == ["02_warmup/drift/drift_table.csv"]


def test_real_cell_without_files_says_how_to_import(tmp_path):
    from calibkit.cell import Cell
    from calibkit.core.errors import CellError
    from calibkit.workflow.acquire import acquire

    cell = Cell.create(tmp_path / "cell", robot="ur10e")
    with pytest.raises(CellError, match="calibkit import"):
        acquire(cell, "02_warmup")
