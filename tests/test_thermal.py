"""Warm-up and thermal drift: fits against closed forms, the virtual cell's thermal growth
(τ, remaining drift and the warm verdict from its ground truth), bad input, real logs."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

import calibkit
from calibkit.steps import warmup as TH
from calibkit.core.errors import CalibkitError, DataError
from calibkit.sim import SimConfig, VirtualCell
from calibkit.workflow.virtual.warmup import drift_series

UR = calibkit.load_model("ur10e")


def _synthetic(t, c, A, tau, noise, rng):
    return c + A * (1 - np.exp(-(t - t[0]) / tau)) + rng.normal(0, noise, t.shape)


def test_first_order_fit_recovers_a_known_exponential():
    """Offset, amplitude and τ of a synthetic warm-up curve, inside 3 stated σ."""
    rng = np.random.default_rng(0)
    t = np.arange(0, 150 * 60, 60.0)
    y = _synthetic(t, 1e-5, 1.4e-4, 35 * 60.0, 8e-6, rng)
    f = TH.fit_first_order(t, y)
    sd = f.std
    assert abs(f.tau_s - 2100) < 3 * sd[2] and sd[2] < 0.1 * 2100
    assert abs(f.amplitude - 1.4e-4) < 3 * sd[1]
    assert abs(f.offset - 1e-5) < 3 * sd[0]
    assert math.sqrt(f.rss / f.n) == pytest.approx(8e-6, rel=0.2)


def test_shared_time_constant_over_several_series():
    """Three axes with different amplitudes (one nearly flat) share τ, better determined than
    by the best single axis."""
    rng = np.random.default_rng(1)
    t = np.arange(0, 120 * 60, 120.0)
    ys = [_synthetic(t, 0, A, 1800.0, 1e-5, rng) for A in (1.2e-4, -6e-5, 5e-6)]
    f = TH.fit_first_order_shared([t] * 3, ys)
    assert f.tau_s == pytest.approx(1800, rel=0.1)
    single = TH.fit_first_order(t, ys[0])
    assert f.tau_std_s < single.std[2]
    np.testing.assert_allclose(f.amplitudes, [1.2e-4, -6e-5, 5e-6], atol=2e-5)


def test_linear_in_temperature_wins_when_the_drift_follows_the_temperature():
    """An ambient step (not an exponential in time) that the drift follows: the linear model is
    chosen and its slope is the true 0.02 mm/K."""
    rng = np.random.default_rng(2)
    t = np.arange(0, 120 * 60, 60.0)
    T = 20 + 1.5 * (t > 40 * 60) - 1.0 * (t > 90 * 60) + rng.normal(0, 0.02, t.shape)
    k = np.array([2e-5, -1e-5, 1e-5])  # m/K
    P = np.array([1.0, 2.0, 0.5]) + np.outer(T - 20, k) + rng.normal(0, 5e-6, (len(t), 3))
    df = pd.DataFrame({"t": t, "tracker_x": P[:, 0], "tracker_y": P[:, 1], "tracker_z": P[:, 2],
                       "temperature_c": T})
    a = TH.analyse_drift(df)
    assert a.model == "linear_temperature"
    np.testing.assert_allclose(a.linear.slopes, k, atol=1.5e-6)


@pytest.fixture(scope="module")
def warm_series():
    """Two reference poses of the virtual cell from a cold start, 150 min at 2-min visits."""
    vc = VirtualCell(UR, seed=9)
    rng = np.random.default_rng(3)
    q = vc.random_reachable_poses(2, rng=rng)
    cycle = vc.random_reachable_poses(4, rng=rng)
    df = drift_series(vc, q, duration_s=150 * 60, interval_s=120, cycle=cycle)
    return vc, q, df


def _true_target(vc, q_true, t):
    """SMR position in the tracker frame from pinocchio, with the thermal state of time t."""
    r = vc.robot
    saved = r.time_s
    r.time_s = t
    try:
        T = r.true_tool2base(q_true) @ vc.tracker.target2tool
    finally:
        r.time_s = saved
    return (np.linalg.inv(vc.tracker.tracker2base) @ T)[:3, 3]


def test_virtual_warm_up_time_constant_and_verdict_match_the_truth(warm_series):
    """τ within 10 % of the simulated 35 min; remaining drift and time to warm against the
    truth (pinocchio at the end and at t → ∞); warm after 150 min, not after 20."""
    vc, q, df = warm_series
    a = TH.analyse_drift(df, drift_tol_mm=0.025, rate_tol_mm_per_min=0.002)
    tau = vc.config.thermal_tau / 60
    assert a.shared is not None and a.tau_min == pytest.approx(tau, rel=0.10)
    assert abs(a.tau_min - tau) < 4 * a.tau_std_min
    # ground truth of the worst pose: amplitude from switch-on to t -> infinity
    q_true = vc.last_truth["q_true"]
    t0, t_end = float(df["t"].min()), float(df["t"].max())
    amp, rem = [], []
    for p in range(len(q)):
        start, end, inf = (_true_target(vc, q_true[p], t) for t in (t0, t_end, 1e9))
        amp.append(np.linalg.norm(inf - start) * 1e3)
        rem.append(np.linalg.norm(inf - end) * 1e3)
    assert a.remaining_mm == pytest.approx(max(rem), abs=max(3 * a.remaining_std_mm, 0.002))
    A = max(amp)
    t_true = tau * math.log(max(A / 0.025, A / (tau * 0.002), 1))
    assert a.time_to_warm_min == pytest.approx(t_true, rel=0.15)
    assert a.warm and (max(rem) < 0.025)
    early = TH.analyse_drift(df[df["t"] <= t0 + 20 * 60])
    assert not early.warm
    assert "Not warm" in early.recommendation


def test_an_already_warm_robot_is_warm(warm_series):
    """Started after 4 h of warm-up, 30 min of samples: no significant drift, warm."""
    vc = VirtualCell(UR, seed=9)
    vc.warm_up(4 * 3600)
    q = vc.random_reachable_poses(1, rng=np.random.default_rng(4))
    a = TH.analyse_drift(drift_series(vc, q, duration_s=30 * 60, interval_s=60))
    assert a.warm
    assert a.remaining_mm < 0.01
    summary, data, arrays = TH.warmup_result(a)
    assert summary["warm"] is True and arrays["displacement_m"].shape == (len(a.data), 3)


def test_bad_drift_tables():
    """Time going backwards, °F / K declared as °C, NaN positions, too few samples."""
    t = np.arange(10) * 60.0
    base = pd.DataFrame({"t": t, "tracker_x": 1.0 + 1e-6 * t, "tracker_y": 0.5, "tracker_z": 0.2,
                         "temperature_c": 20 + 0.01 * t})
    TH.check_drift_table(base)
    back = base.copy()
    back.loc[6, "t"] = 100.0
    with pytest.raises(DataError, match="backwards") as info:
        TH.check_drift_table(back)
    assert "row 6" in str(info.value)
    with pytest.raises(DataError, match="Fahrenheit") as info:
        TH.check_drift_table(base.assign(temperature_c=base["temperature_c"] * 1.8 + 32))
    assert "row 0" in str(info.value)
    with pytest.raises(DataError, match="kelvin"):
        TH.check_drift_table(base.assign(temperature_c=base["temperature_c"] + 273.15))
    ok = TH.check_drift_table(base.assign(temperature_c=base["temperature_c"] * 1.8 + 32),
                              temperature_unit="F")
    np.testing.assert_allclose(ok["temperature_c"], base["temperature_c"])
    nan = base.copy()
    nan.loc[3, "tracker_y"] = np.nan
    with pytest.raises(DataError, match="row 3"):
        TH.check_drift_table(nan)
    TH.check_drift_table(nan.assign(visible=nan["tracker_y"].notna()))  # a drop-out is fine
    with pytest.raises(DataError, match="needs 6"):
        TH.check_drift_table(base.iloc[:4])
    with pytest.raises(CalibkitError, match="lacks"):
        TH.analyse_drift(base.drop(columns="t"))
    with pytest.raises(DataError, match="Unknown temperature unit"):
        TH.temperature_celsius([20.0], "R")


def test_uniform_expansion_found_in_a_log_without_repeated_poses():
    """A log of random poses while the virtual arm warms (geometry otherwise nominal): the
    expansion coefficient is the simulated 2.3e-5/K."""
    cfg = SimConfig.error_free().with_(thermal_dt_max=5.0, temperature_noise_c=0.05)
    vc = VirtualCell(UR, seed=6, config=cfg)
    q = vc.random_reachable_poses(150, rng=np.random.default_rng(5))
    frames = []
    for k in range(0, 150, 10):
        frames.append(vc.measure_poses(q[k:k + 10]))
        vc.wait(8 * 60)
    df = pd.concat(frames, ignore_index=True)
    ms = vc.measurement_set(df)
    res = TH.drift_from_log(ms, UR)
    assert res.found, res.message
    assert res.expansion_per_K == pytest.approx(cfg.thermal_alpha, rel=0.15)


UR10_MDH = """name: ur10
joints:
  - {name: shoulder_pan_joint, alpha: 0.0, a: 0.0, d: 0.1273, theta: 0.0, lower: -6.28, upper: 6.28}
  - {name: shoulder_lift_joint, alpha: 1.5707963267948966, a: 0.0, d: 0.0, theta: 0.0}
  - {name: elbow_joint, alpha: 0.0, a: -0.612, d: 0.0, theta: 0.0}
  - {name: wrist_1_joint, alpha: 0.0, a: -0.5723, d: 0.163941, theta: 0.0}
  - {name: wrist_2_joint, alpha: 1.5707963267948966, a: 0.0, d: 0.1157, theta: 0.0}
  - {name: wrist_3_joint, alpha: -1.5707963267948966, a: 0.0, d: 0.0922, theta: 0.0}
"""


def test_ipa_series_drift_is_reported(public_datasets, tmp_path):
    """The real IPA UR10 series D (0.12 °C of temperature span): the analysis runs, finds no
    expansion it could tell from the registration scatter, and says why."""
    from calibkit.io.ipa import read_ipa

    path = public_datasets / "ipa-ur10" / "measurements_iso_cubes_D.csv"
    if not path.exists():
        pytest.skip("IPA series D not available")
    (tmp_path / "ur10.yaml").write_text(UR10_MDH)
    _, ms = read_ipa(path)
    res = TH.drift_from_log(ms, calibkit.load_model(tmp_path / "ur10.yaml"))
    assert 0.1 < res.registration_rms_mm < 3.0
    assert not res.found and "temperature spans only" in res.message
    assert res.temperature_span_C == pytest.approx(np.ptp(ms.temperature), abs=1e-9)


def test_warmup_result_and_report_section(warm_series, tmp_path):
    """The stored numbers are the analysis's and the report section shows them."""
    from calibkit.cell import Cell
    from calibkit.report import escape, fmt
    from calibkit.steps.warmup.report import warmup_section

    _, _, df = warm_series
    a = TH.analyse_drift(df)
    cell = Cell.create(tmp_path / "c", robot="ur10e", virtual_seed=9)
    s, d, arr = TH.warmup_result(a)
    cell.write_result("02_warmup", s, d, arr)
    res = cell.read_result("02_warmup")
    assert res.summary["time_constant_min"] == pytest.approx(a.tau_min)
    assert res.summary["warm"] == a.warm
    text = warmup_section(cell, res)
    assert escape(fmt(res.summary["time_constant_min"], "min")) in text
    assert escape(fmt(res.summary["time_to_warm_min"], "min")) in text
    assert escape(fmt(res.summary["remaining_drift_mm"], "mm")) in text
