"""Offline compensation: IK on the calibrated model, FK on the nominal; on the virtual cell the
compensated targets land within 1.2× the validation RMS."""

import numpy as np
import pytest

import calibkit
from calibkit.core.compensate import compensate_targets, inverse_kinematics
from calibkit.core.identification import identify
from calibkit.sim import SimConfig, VirtualCell


def test_inverse_kinematics_recovers_joints():
    """IK from a nearby seed returns the joints that produced the pose (1e-9)."""
    m = calibkit.load_model("irb2600")
    rng = np.random.default_rng(0)
    q = rng.uniform(m.lower * 0.8, m.upper * 0.8, size=(20, 6))
    q_sol, ok = inverse_kinematics(m, m.fk(q), q + rng.normal(0, 0.05, q.shape))
    assert ok.all() and np.abs(q_sol - q).max() < 1e-9


@pytest.mark.parametrize("compliant", [False, True])
def test_compensated_targets_land_within_validation_rms(compliant):
    """Desired SMR positions reached by the virtual robot within 1.2× the validation RMS."""
    m = calibkit.load_model("ur10e")
    cfg = SimConfig() if compliant else SimConfig().with_(compliance=False)
    cell = VirtualCell(m, seed=21, config=cfg, payload_kg=8.0, payload_com=(0, 0, 0))
    cell.warm_up()
    tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(60)))
    va = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(100)))
    level = "full+compliance" if compliant else "full"
    res = identify(m, tr, level, payload_kg=8.0)
    val_rms = res.evaluate(va)["rms_mm"]
    # desired tool poses: what a CAD program asks for (nominal FK of reachable joints)
    q_plan = cell.random_reachable_poses(60)
    desired = m.fk(q_plan)
    comp = compensate_targets(res, desired, q_plan)
    assert comp["correction_mm"].mean() > 0.3  # the nominal model alone would miss
    df = cell.measure_poses(comp["q"])  # the controller inverts the nominal model: q exactly
    ms = cell.measurement_set(df)
    want = np.einsum("nij,j->ni", desired[:, :3, :3], res.target2tool[0]) + desired[:, :3, 3]
    inst = res.instrument2base
    got = ms.points[:, 0] @ inst[:3, :3].T + inst[:3, 3]
    err = np.linalg.norm(got - want[ms.pose_ids], axis=1) * 1e3
    rms = float(np.sqrt(np.mean(err ** 2)))
    assert rms <= 1.2 * val_rms, (rms, val_rms)
    # and uncompensated (send the desired pose as is) misses by the nominal error
    ms0 = cell.measurement_set(cell.measure_poses(q_plan))
    got0 = ms0.points[:, 0] @ inst[:3, :3].T + inst[:3, 3]
    rms0 = float(np.sqrt(np.mean(np.sum((got0 - want[ms0.pose_ids]) ** 2, axis=1)))) * 1e3
    assert rms0 > 5 * rms


def test_unreachable_target_is_reported():
    """A target 5 m away gives a CalibkitError naming the target index."""
    m = calibkit.load_model("ur10e")
    cell = VirtualCell(m, seed=2, config=SimConfig().with_(compliance=False))
    tr = cell.measurement_set(cell.measure_poses(cell.random_reachable_poses(40)))
    res = identify(m, tr, "full")
    T = m.fk(np.zeros((2, 6)))
    T[1, :3, 3] = [5.0, 0, 0]
    with pytest.raises(calibkit.CalibkitError, match=r"did not converge for 1 targets \(indices \[1\]\)"):
        compensate_targets(res, T, np.zeros((2, 6)))
