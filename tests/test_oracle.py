"""Tests of calibkit.core.oracle (Kana et al. 2022 re-calibration against a controller "oracle")."""

from __future__ import annotations

import numpy as np
import pytest

from calibkit.core.errors import CalibkitError, DataError, ModelError
from calibkit.core.kinematics import load_model
from calibkit.core.oracle import identify_from_oracle, link_offset_parameters, virtual_oracle
from calibkit.sim import SimConfig, TrueRobot


@pytest.fixture(scope="module")
def gen3():
    return load_model("kinova_gen3")


def sweeps(model, samples=7):
    """The paper's Fig. 2: each joint alone, odd joints over ±π, even joints over ±π/2."""
    out = []
    for i in range(model.n_joints):
        amp = np.pi if i % 2 == 0 else np.pi / 2
        for v in np.linspace(max(-amp, model.lower[i]), min(amp, model.upper[i]), samples):
            q = np.zeros(model.n_joints)
            q[i] = v
            out.append(q)
    return np.array(out)


def random_poses(model, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.8 * model.lower, 0.8 * model.upper, (n, model.n_joints))


def true_robot(model, seed=1, **errors):
    return TrueRobot(model, np.random.default_rng(seed), SimConfig.error_free().with_(**errors))


@pytest.fixture(scope="module")
def offsets_only(gen3):
    """A Gen3 whose only error is encoder zeros (σ 0.5°), with oracle training and test data."""
    robot = true_robot(gen3, zero_offset_sigma=np.deg2rad(0.5))
    q, qt = sweeps(gen3), random_poses(gen3, 30, 5)
    return robot, q, virtual_oracle(robot, q), qt, virtual_oracle(robot, qt)


def test_link_offset_parameters_are_the_translations(gen3):
    """Stage 2's unknowns are every a, d and the base/tool translations (20 on the Gen3)."""
    names = link_offset_parameters(gen3)
    assert len(names) == 20
    assert all(n.endswith((".a", ".d", ".x", ".y", ".z")) for n in names)
    assert {"base.x", "base.y", "base.z", "tool.x", "tool.y", "tool.z"} <= set(names)


def test_stage1_recovers_joint_offsets(gen3, offsets_only):
    """Joint-offset errors only, noise-free: one pass recovers them to < 1e-6 rad."""
    robot, q, T, qt, Tt = offsets_only
    cal = identify_from_oracle(gen3, q, T)
    assert np.abs(cal.angular_offsets - robot.zero_offsets).max() < 1e-6
    assert cal.evaluate(qt, Tt, "nominal")["mean_mm"] > 2.0
    assert cal.evaluate(qt, Tt, "angular")["max_mm"] < 1e-3
    assert cal.evaluate(qt, Tt)["max_mm"] < 1e-3
    assert cal.angular_offsets_dict()["joint_3"] == pytest.approx(robot.zero_offsets[2], abs=1e-6)


def test_iterating_reaches_the_exact_solution(gen3, offsets_only):
    """A second pass removes stage 1's linearisation error (to round-off)."""
    robot, q, T, qt, Tt = offsets_only
    cal = identify_from_oracle(gen3, q, T, iterations=2)
    assert np.abs(cal.angular_offsets - robot.zero_offsets).max() < 1e-12
    assert cal.evaluate(qt, Tt)["max_mm"] < 1e-8
    assert [s["stage"] for s in cal.stages] == ["angular", "linear"] * 2
    assert cal.stages[2]["rot_rms_after_mrad"] < 1e-8
    assert cal.stages[0]["rot_rms_before_mrad"] > 5.0


def test_stage2_removes_link_offsets(gen3):
    """Zero and link (translation) errors: stage 2 brings the test error to ~0."""
    robot = true_robot(gen3, seed=3, zero_offset_sigma=np.deg2rad(0.5),
                       placement_translation_sigma=2e-3)
    q = np.vstack([sweeps(gen3), random_poses(gen3, 20, 8)])
    qt = random_poses(gen3, 30, 9)
    T, Tt = virtual_oracle(robot, q), virtual_oracle(robot, qt)
    cal = identify_from_oracle(gen3, q, T, iterations=2)
    before = cal.evaluate(qt, Tt, "nominal")["mean_mm"]
    angular = cal.evaluate(qt, Tt, "angular")["mean_mm"]
    after = cal.evaluate(qt, Tt)["mean_mm"]
    assert before > 5.0 and angular > 2.0
    assert after < 1e-6
    assert np.abs(cal.angular_offsets - robot.zero_offsets).max() < 1e-9
    assert cal.link_rank == 17  # 3 redundant translations (e.g. joint_1.d vs base.z)
    lin = cal.stages[1]
    assert lin["pos_rms_after_mm"] < 1e-3 * lin["pos_rms_before_mm"]


def test_unmodelled_rotations_leave_a_small_residual(gen3):
    """With placement rotation errors (outside the paper's model) stage 2 still cuts the test
    error by a large factor, and each stage lowers its own training residual."""
    robot = true_robot(gen3, seed=4, zero_offset_sigma=np.deg2rad(0.5),
                       placement_translation_sigma=1.5e-3, placement_rotation_sigma=1e-3)
    q = np.vstack([sweeps(gen3), random_poses(gen3, 40, 10)])
    qt = random_poses(gen3, 30, 11)
    T, Tt = virtual_oracle(robot, q), virtual_oracle(robot, qt)
    cal = identify_from_oracle(gen3, q, T)
    before = cal.evaluate(qt, Tt, "nominal")["mean_mm"]
    angular = cal.evaluate(qt, Tt, "angular")["mean_mm"]
    after = cal.evaluate(qt, Tt)["mean_mm"]
    assert after < 0.1 * before
    assert after < 0.15 * angular
    ang, lin = cal.stages
    assert ang["rot_rms_after_mrad"] < 0.5 * ang["rot_rms_before_mrad"]
    assert lin["pos_rms_after_mm"] < 0.3 * lin["pos_rms_before_mm"]


def test_result_models_are_consistent(gen3, offsets_only):
    """The calibrated model is nominal.with_params(params); the input model is untouched."""
    _, q, T, _, _ = offsets_only
    nominal_before = gen3.nominal_params.copy()
    cal = identify_from_oracle(gen3, q, T)
    np.testing.assert_array_equal(gen3.nominal_params, nominal_before)
    np.testing.assert_allclose(cal.model.fk(q), gen3.fk(q, cal.params), atol=1e-12)
    assert set(cal.link_offsets_dict()) == set(link_offset_parameters(gen3))
    s = cal.summary()
    assert s["link_rank"] == cal.link_rank and len(s["stages"]) == 2


# ---------------------------------------------------------------------- bad input
def test_mismatched_shapes_raise(gen3, offsets_only):
    """Wrong joint count, pose count or pose shape → DataError naming the shapes."""
    _, q, T, _, _ = offsets_only
    with pytest.raises(DataError, match="expected"):
        identify_from_oracle(gen3, q[:, :6], T)
    with pytest.raises(DataError, match="oracle poses"):
        identify_from_oracle(gen3, q[:-1], T)
    with pytest.raises(DataError, match=r"\(N, 4, 4\)"):
        identify_from_oracle(gen3, q, T[:, :3, :])


def test_nan_raises(gen3, offsets_only):
    """NaN in the joints or the oracle poses → DataError naming the pose index."""
    _, q, T, _, _ = offsets_only
    qb = q.copy()
    qb[4, 2] = np.nan
    with pytest.raises(DataError, match=r"\[4\]"):
        identify_from_oracle(gen3, qb, T)
    Tb = T.copy()
    Tb[7, 0, 3] = np.inf
    with pytest.raises(CalibkitError, match=r"\[7\]"):
        identify_from_oracle(gen3, q, Tb)


def test_non_rigid_and_millimetres_raise(gen3, offsets_only):
    """A scaled rotation or positions in mm → DataError with the fix."""
    _, q, T, _, _ = offsets_only
    Tb = T.copy()
    Tb[3, :3, :3] *= 1.01
    with pytest.raises(DataError, match="not rigid"):
        identify_from_oracle(gen3, q, Tb)
    Tm = T.copy()
    Tm[:, :3, 3] *= 1000
    with pytest.raises(DataError, match="millimetres"):
        identify_from_oracle(gen3, q, Tm)


def test_unobservable_offsets_raise(gen3, offsets_only):
    """Poses sweeping only joint 1 cannot separate the joint offsets → DataError."""
    robot = offsets_only[0]
    q = np.zeros((7, 7))
    q[:, 0] = np.linspace(-2, 2, 7)
    with pytest.raises(DataError, match="cannot separate"):
        identify_from_oracle(gen3, q, virtual_oracle(robot, q))


def test_bad_arguments_raise(gen3, offsets_only):
    """iterations < 1, a non-translation link parameter, or not a model → CalibkitError."""
    _, q, T, _, _ = offsets_only
    with pytest.raises(DataError):
        identify_from_oracle(gen3, q, T, iterations=0)
    with pytest.raises(ModelError, match="joint_2.alpha"):
        identify_from_oracle(gen3, q, T, link_params=["joint_2.alpha"])
    with pytest.raises(ModelError):
        identify_from_oracle("kinova_gen3", q, T)
    cal = identify_from_oracle(gen3, q, T)
    with pytest.raises(DataError):
        cal.evaluate(q, T, which="truth")
