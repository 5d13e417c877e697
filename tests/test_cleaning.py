"""Cleaning of measurement sets and the frames-only registration (calibkit.core.cleaning)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import calibkit
from calibkit.core.cleaning import clean, register_frames
from calibkit.core.se3 import kabsch
from calibkit.core.errors import DataError
from calibkit.core.measurements import MeasurementSet

DATA = Path(__file__).resolve().parent / "data" / "io"


@pytest.fixture(scope="module")
def ur10():
    """The nominal UR10 (UR's published DH, as modified DH)."""
    return calibkit.load_model("ur10")


def synthetic(model, n=60, K=1, seed=0, noise=0.0, far=True, edit_q=None):
    """Poses measured by an instrument at a known pose; returns (ms, instrument2base, offsets).

    ``edit_q(q)`` may change the joint readings in place before the points are computed.
    """
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.5, 2.5, (n, model.n_joints))
    if edit_q is not None:
        edit_q(q)
    T = model.fk(q)
    i2b = np.eye(4)
    i2b[:3, :3] = Rotation.from_euler("zyx", [2.6, 0.3, -0.4]).as_matrix()
    i2b[:3, 3] = [2.5, -1.8, 0.4] if far else [0.01, 0.02, 0.0]
    offsets = rng.uniform(-0.1, 0.1, (K, 3)) + [0, 0, 0.1]
    in_base = np.einsum("nij,kj->nki", T[:, :3, :3], offsets) + T[:, None, :3, 3]
    inv = np.linalg.inv(i2b)
    pts = np.einsum("ij,nkj->nki", inv[:3, :3], in_base) + inv[:3, 3]
    pts = pts + rng.normal(0, noise, pts.shape)
    ms = MeasurementSet(list(model.joint_names), q, pts, pose_ids=np.arange(100, 100 + n),
                        source="synthetic", meta={"warnings": [], "columns": {}})
    return ms, i2b, offsets


def test_kabsch_recovers_a_rigid_transform():
    """Kabsch maps src onto dst exactly for noise-free points, with det(R) = +1."""
    rng = np.random.default_rng(1)
    src = rng.normal(size=(20, 3))
    R = Rotation.from_rotvec([0.3, -2.0, 1.0]).as_matrix()
    t = np.array([1.0, -2.0, 0.5])
    T = kabsch(src, src @ R.T + t)
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-12)


@pytest.mark.parametrize("far", [True, False])
def test_register_frames_recovers_instrument_and_offsets(ur10, far):
    """Noise-free data: instrument2base and the 2 target offsets are recovered exactly."""
    ms, i2b, offsets = synthetic(ur10, K=2, far=far)
    reg = register_frames(ms, ur10)
    assert reg["rms_mm"] < 1e-6
    np.testing.assert_allclose(reg["instrument2base"], i2b, atol=1e-9)
    np.testing.assert_allclose(reg["target2tool"], offsets, atol=1e-9)
    assert reg["residuals"].shape == (60, 2, 3)
    np.testing.assert_array_equal(reg["pose_ids"], ms.pose_ids)


def test_register_frames_rms_matches_the_noise(ur10):
    """With 0.1 mm isotropic noise per axis the RMS residual norm is close to √3 × 0.1 mm."""
    ms, _, _ = synthetic(ur10, n=400, noise=1e-4)
    reg = register_frames(ms, ur10)
    assert 0.15 < reg["rms_mm"] < 0.18


def test_register_frames_matches_joints_by_name(ur10):
    """Joint columns in another order (and an extra joint) are matched to the model by name."""
    ms, i2b, _ = synthetic(ur10)
    order = [5, 0, 3, 1, 4, 2]
    q = np.column_stack([ms.q[:, order], np.zeros(ms.n_poses)])
    names = [ms.joint_names[i] for i in order] + ["gripper"]
    shuffled = MeasurementSet(names, q, ms.points)
    np.testing.assert_allclose(register_frames(shuffled, ur10)["instrument2base"], i2b, atol=1e-9)


def test_register_frames_refuses_nan_and_too_few_poses(ur10):
    """NaN readings and fewer than 3 poses give DataErrors that say what to do."""
    ms, _, _ = synthetic(ur10, n=5)
    ms.points[1, 0, 2] = np.nan
    with pytest.raises(DataError, match=r"poses \[101\]\).*clean\(ms\) first"):
        register_frames(ms, ur10)
    with pytest.raises(DataError, match="at least 3 poses, got 2"):
        register_frames(ms.subset([0, 2]), ur10)


def test_register_frames_missing_model_joint(ur10):
    """A model joint without readings is named."""
    ms, _, _ = synthetic(ur10, n=5)
    partial = MeasurementSet(ms.joint_names[:5], ms.q[:, :5], ms.points)
    with pytest.raises(DataError, match=r"no reading for model joint\(s\) \['wrist_3_joint'\]"):
        register_frames(partial, ur10)


def test_clean_reasons_are_explicit_and_raw_is_untouched(ur10):
    """NaN, drop-out, duplicate, joint-limit and outlier poses get their own worded reasons."""
    def beyond_limit(q):
        q[11, 4] = ur10.upper[4] + 0.2                # pose 111 beyond wrist_2 limit

    ms, _, _ = synthetic(ur10, n=60, noise=2e-5, edit_q=beyond_limit)
    ms.meta["columns"] = {"p1_x": "measurement_x", "p1_y": "measurement_y",
                          "p1_z": "measurement_z"}
    ms.points[3, 0, 0] = np.nan                       # pose 103
    ms.points[5] = np.nan                             # pose 105: drop-out
    ms.q[7, 1] = np.inf                               # pose 107
    ms.q[9], ms.points[9] = ms.q[4], ms.points[4]     # pose 109 duplicates pose 104
    ms.points[13, 0] += [0.004, 0.0, 0.003]           # pose 113: 5 mm gross error
    before = copy.deepcopy(ms)
    cleaned, report = clean(ms, ur10)
    reasons = report.set_index("pose_id")["reason"].to_dict()
    assert reasons[103] == "NaN in p1_x (column measurement_x)"
    assert reasons[105] == "tracker drop-out (no point measured)"
    assert reasons[107] == "inf in shoulder_lift_joint"
    assert reasons[109] == "duplicate of pose 104"
    assert reasons[111] == "joint wrist_2_joint outside limits [-6.28, 6.28] by 0.2 rad"
    assert reasons[113].startswith("outlier: residual ")
    assert reasons[113].endswith(" mm after frames-only registration (> 5 × median)")
    assert set(reasons) == {103, 105, 107, 109, 111, 113}
    assert report["check"].tolist() == ["non-finite", "drop-out", "non-finite", "duplicate",
                                        "joint limit", "outlier"]
    assert cleaned.n_poses == 54 and not set(reasons) & set(cleaned.pose_ids.tolist())
    summary = cleaned.meta["cleaning"]
    assert summary["n_in"] == 60 and summary["n_excluded"] == 6
    assert summary["registration_rms_mm"] < 0.1
    # the input is never modified
    for name in ("q", "points", "pose_ids"):
        np.testing.assert_array_equal(getattr(ms, name), getattr(before, name))
    assert ms.meta == before.meta


def test_clean_without_model_skips_model_checks(ur10):
    """Without a model only the data checks run: no joint-limit or outlier rows."""
    ms, _, _ = synthetic(ur10, n=30)
    ms.q[2, 0] = 50.0
    ms.points[4, 0] += 1.0
    cleaned, report = clean(ms)
    assert len(report) == 0 and cleaned.n_poses == 30
    assert list(report.columns) == ["pose_id", "reason", "check"]


def test_clean_absolute_threshold(ur10):
    """registration_residual_mm sets an absolute outlier threshold, quoted in the reason."""
    ms, _, _ = synthetic(ur10, n=40, noise=1e-5)
    ms.points[6, 0] += [0.0, 0.002, 0.0]
    ms.points[8, 0] += [0.0005, 0.0, 0.0]
    _, report = clean(ms, ur10, registration_residual_mm=1.0)
    assert report["pose_id"].tolist() == [106]
    assert report["reason"].iloc[0].endswith("(> 1 mm)")
    _, strict = clean(ms, ur10, registration_residual_mm=0.3)
    assert strict["pose_id"].tolist() == [106, 108]


def test_clean_names_the_point_of_a_multi_point_outlier(ur10):
    """With several targets the reason says which point is off."""
    ms, _, _ = synthetic(ur10, n=40, K=3, noise=1e-5)
    ms.points[10, 2] += [0.0, 0.0, 0.01]
    _, report = clean(ms, ur10)
    assert report["pose_id"].tolist() == [110]
    assert report["reason"].iloc[0].startswith("outlier: point 3 residual 10 mm")


def test_clean_limit_tolerance(ur10):
    """A reading 0.5 mrad past a limit is inside the default 1 mrad tolerance; 5 mrad is not."""
    def near_limits(q):
        q[1, 2] = ur10.upper[2] + 5e-4
        q[2, 2] = ur10.lower[2] - 5e-3

    ms, _, _ = synthetic(ur10, n=20, edit_q=near_limits)
    _, report = clean(ms, ur10)
    assert report["pose_id"].tolist() == [102]
    assert report["reason"].iloc[0] == ("joint elbow_joint outside limits [-6.28, 6.28] by "
                                        "0.005 rad")


def test_clean_fills_bad_point_std_in_the_cleaned_copy(ur10):
    """Missing point_std of kept poses become the median, with a warning; raw stays NaN."""
    ms, _, _ = synthetic(ur10, n=12)
    ms.point_std = np.full((12, 1), 2e-5)
    ms.point_std[3, 0] = np.nan
    cleaned, _ = clean(ms)
    assert cleaned.point_std[3, 0] == 2e-5 and np.isnan(ms.point_std[3, 0])
    assert any("point_std" in w for w in cleaned.meta["warnings"])
    assert ms.meta["warnings"] == []


def test_clean_ipa_series_on_nominal_ur10(public_datasets, ur10):
    """Real IPA series C on the nominal UR10: few or no poses excluded, every reason worded."""
    from calibkit.io import read_ipa

    _, ms = read_ipa(public_datasets / "ipa-ur10" / "measurements_random_poses_C.csv")
    cleaned, report = clean(ms, ur10)
    s = cleaned.meta["cleaning"]
    print(f"\nipa C cleaning: {s['n_excluded']} excluded {s['excluded_by_check']}, frames-only "
          f"RMS {s['registration_rms_mm']:.3f} mm, threshold {s['outlier_threshold_mm']:.2f} mm")
    assert s["n_excluded"] < 0.01 * ms.n_poses
    assert s["registration_rms_mm"] < 3.0
    assert all(r for r in report["reason"])


def test_clean_tiago_keeps_the_torso_at_its_stop(public_datasets):
    """TIAGo: the torso 0.18 mm past its 0.35 m limit is within tolerance; nothing excluded."""
    from calibkit.io import read_figaroh

    d = public_datasets / "figaroh-tiago"
    joints = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]
    model = calibkit.load_model(d / "tiago_48_schunk_nomesh.urdf", joints=joints,
                                tool_frame="wrist_ft_tool_link")
    _, ms = read_figaroh(d / "qualisys_2021-11-30_static_postures.csv")
    cleaned, report = clean(ms.with_points([0]), model)
    assert len(report) == 0 and cleaned.n_poses == 37
    _, strict = clean(ms.with_points([0]), model, limit_tol=0.0)
    assert strict["reason"].str.startswith("joint torso_lift_joint outside limits [0.00, 0.35]"
                                           " by 0.00018 m").any()
