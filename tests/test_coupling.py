"""Coupled joints (URDF mimic, MDH linear coupling): forward kinematics against pinocchio, the
chained Jacobian, identification of an injected error on a chain with a mimic joint, exports."""

from pathlib import Path

import numpy as np
import pytest

import calibkit
from calibkit.core import se3
from calibkit.core.errors import ModelError
from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model_from_text
from calibkit.core.measurements import MeasurementSet

MIMIC_URDF = Path(__file__).parent / "data" / "mimic4.urdf"  # j3 = -0.5·j2 + 0.2


@pytest.fixture(scope="module")
def mimic():
    return calibkit.load_model(MIMIC_URDF, tool_frame="tool")


def test_mimic_joint_is_coupled_and_fk_matches_pinocchio(mimic):
    """The mimic joint leaves the measured joints; FK = pinocchio's with j3 expanded; the
    joint Jacobian (independent joints) equals finite differences."""
    import pinocchio as pin

    assert mimic.joint_names == ["j1", "j2", "j4"]
    assert mimic.chain_joint_names == ["j1", "j2", "j3", "j4"]
    assert mimic.coupling == {"j3": {"joints": {"j2": -0.5}, "offset": 0.2}}
    pm = pin.buildModelFromUrdf(str(MIMIC_URDF))
    d = pm.createData()
    q = np.random.default_rng(0).uniform(-1.5, 1.5, (6, 3))
    T = mimic.fk(q)
    for k in range(len(q)):
        pin.framesForwardKinematics(pm, d, np.array([q[k, 0], q[k, 1], -0.5 * q[k, 1] + 0.2,
                                                     q[k, 2]]))
        assert np.abs(d.oMf[pm.getFrameId("tool")].homogeneous - T[k]).max() < 1e-12
    J = mimic.joint_jacobian(q[:2])
    assert J.shape == (2, 6, 3)
    eps = 1e-6
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = eps
        fd = (mimic.fk(q[:2] + dq)[:, :3, 3] - mimic.fk(q[:2] - dq)[:, :3, 3]) / (2 * eps)
        assert np.abs(fd - J[:, :3, i]).max() < 1e-8


def _simulated(model, truth, n, rng, noise=1e-5):
    inst = se3.matrix_from_xyz_rpy([1.0, 0.5, 0.2], [0.1, -0.2, 0.3])
    inv = np.linalg.inv(inst)
    t = np.array([0.01, 0.0, 0.03])
    q = rng.uniform(-2, 2, (n, model.n_joints))
    T = truth.fk(q)
    y = (T[:, :3, :3] @ t + T[:, :3, 3]) @ inv[:3, :3].T + inv[:3, 3]
    ms = MeasurementSet(joint_names=model.joint_names, q=q,
                        points=(y + rng.normal(0, noise, y.shape))[:, None],
                        point_std=np.full((n, 1), noise))
    return ms, y


def test_identification_with_a_mimic_joint_recovers_an_injected_error(mimic):
    """Errors of 1 mm / 2 mrad injected into every row (the mimic joint's too): ``full``
    brings the hold-out error against the noise-free truth to the noise level (10 µm per
    axis), from ~1 mm nominal."""
    rng = np.random.default_rng(1)
    p = mimic.nominal_params.copy()
    for k, nm in enumerate(mimic.param_names):
        if not nm.startswith(("base.", "tool.")):
            angle = nm.rsplit(".", 1)[1] in ("alpha", "beta", "theta")
            p[k] += rng.normal(0, 2e-3 if angle else 1e-3)
    truth = mimic.with_params(p)
    tr, _ = _simulated(mimic, truth, 60, rng)
    va, y_true = _simulated(mimic, truth, 200, rng)

    def err(res):
        return 1e3 * np.sqrt(np.mean(np.sum((res.predict_points(va.q)[:, 0] - y_true) ** 2, 1)))

    nominal = err(identify(mimic, tr, "frames"))
    res = identify(mimic, tr, "full")
    assert "j3.theta" in res.estimated  # the mimic joint's own zero is identified
    noise_3d = 1e3 * 1e-5 * np.sqrt(3)
    assert nominal > 0.5 and err(res) < noise_3d
    assert res.train["rms_mm"] < 1.2 * noise_3d
    # the calibrated model keeps the coupling, and the chain URDF carries the mimic tag
    assert res.model.coupling == mimic.coupling
    text = res.model.to_urdf_string()
    assert '<mimic joint="j2" multiplier="-0.5" offset="0.2"/>' in text
    back = load_model_from_text(text, tool_frame="tool")
    assert back.joint_names == mimic.joint_names and back.coupling == mimic.coupling
    assert np.abs(back.fk(va.q[:5]) - res.model.fk(va.q[:5])).max() < 1e-9
    comp = identify(mimic, tr, "full+compliance", check=False)  # one per independent joint
    assert comp.compliance.shape == (3,) and err(comp) < 2 * noise_3d


def test_gravity_torques_of_a_coupled_chain_are_the_potentials_gradient(mimic):
    """τ on the independent joints = −∂V/∂q (V the lumped masses' potential, gravity −z):
    RNEA on every chain joint mapped by the coupling's transpose."""
    from calibkit.core.identification.compliance import gravity_torques, lumped_inertials

    masses = lumped_inertials(mimic)

    def potential(q):
        F = mimic.joint_frames(q[None])[0]
        return sum(li.mass * 9.81 * (F[i + 1][:3, :3] @ li.com + F[i + 1][:3, 3])[2]
                   for i, li in enumerate(masses))

    q = np.array([0.3, -0.7, 1.1])
    tau = gravity_torques(mimic, q[None])[0]
    h = 1e-6
    fd = [-(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(3)]
    assert tau == pytest.approx(fd, abs=1e-6)


MDH = """
name: coupled_torso
joints:
  - {name: j1, alpha: 0.0, a: 0.0, d: 0.3, theta: 0.0}
  - {name: j2, alpha: 1.5707963267948966, a: 0.05, d: 0.0, theta: 0.0}
  - {name: j3, alpha: 0.0, a: 0.4, d: 0.0, theta: 0.0}
  - {name: j4, alpha: 0.0, a: 0.35, d: 0.0, theta: 0.0}
  - {name: j5, alpha: 1.5707963267948966, a: 0.0, d: 0.1, theta: 0.0}
coupling:
  j4: {joints: {j2: -1.0, j3: -1.0}, offset: 0.0}
"""


def test_mdh_linear_coupling_fk_roundtrip_and_errors(tmp_path):
    """q4 = −(q2 + q3) in the MDH table: FK equals the uncoupled table at the expanded
    configuration; the MDH export keeps the coupling; bad couplings are refused."""
    f = tmp_path / "coupled.yaml"
    f.write_text(MDH)
    m = calibkit.load_model(f)
    assert m.joint_names == ["j1", "j2", "j3", "j5"] and m.n_joints == 4
    g = tmp_path / "free.yaml"
    g.write_text(MDH.split("coupling:")[0])
    free = calibkit.load_model(g)
    q = np.random.default_rng(2).uniform(-1, 1, (5, 4))
    q_all = np.column_stack([q[:, 0], q[:, 1], q[:, 2], -(q[:, 1] + q[:, 2]), q[:, 3]])
    assert np.abs(m.fk(q) - free.fk(q_all)).max() < 1e-12
    assert np.allclose(m.chain_q(q), q_all)
    Jf = free.joint_jacobian(q_all)
    assert np.allclose(m.joint_jacobian(q)[:, :, 1], Jf[:, :, 1] - Jf[:, :, 3])
    out = m.to_mdh(tmp_path / "out.yaml")
    back = calibkit.load_model(out)
    assert back.coupling == m.coupling and np.abs(back.fk(q) - m.fk(q)).max() < 1e-12
    with pytest.raises(ModelError, match="several joints"):
        m.to_urdf_string()
    for bad, msg in (("{j4: {joints: {jx: 1.0}}}", "not another joint"),
                     ("{j9: {joints: {j2: 1.0}}}", "not a joint of the chain"),
                     ("{j4: {joints: {j2: 1.0}}, j2: {joints: {j1: 1.0}}}", "also drive"),
                     ("{j4: {joints: {j2: .nan}}}", "finite")):
        h = tmp_path / "bad.yaml"
        h.write_text(MDH.split("coupling:")[0] + "coupling: " + bad + "\n")
        with pytest.raises(ModelError, match=msg):
            calibkit.load_model(h)


def test_mimic_of_a_joint_off_the_chain_is_refused(tmp_path):
    text = MIMIC_URDF.read_text().replace('<mimic joint="j2"', '<mimic joint="elsewhere"')
    f = tmp_path / "off.urdf"
    f.write_text(text)
    with pytest.raises(ModelError, match="not on the calibrated chain"):
        calibkit.load_model(f, tool_frame="tool")


def test_write_back_into_the_users_urdf_keeps_the_mimic(mimic, tmp_path):
    """A calibrated coupled chain written back into a copy of the user's URDF (mimic offset
    0.2 rad): it reloads with the calibrated forward kinematics and the same coupling."""
    rng = np.random.default_rng(4)
    p = mimic.nominal_params.copy()
    p[:-12] += rng.normal(0, 1e-3, p.size - 12)
    cal = mimic.with_params(p)
    out = cal.to_urdf(tmp_path / "cal.urdf")
    back = calibkit.load_model(out, tool_frame="tool")
    assert back.joint_names == mimic.joint_names and back.coupling == mimic.coupling
    q = rng.uniform(-1.5, 1.5, (8, 3))
    assert np.abs(back.fk(q) - cal.fk(q)).max() < 1e-9


def test_a_mimic_joint_left_out_of_the_chain_is_refused():
    """Leaving the mimic joint out of --joints would hold it at zero: refused, with the fix."""
    with pytest.raises(ModelError, match="mimics 'j2' and moves the tool"):
        calibkit.load_model(MIMIC_URDF, tool_frame="tool", joints=["j1", "j2", "j4"])
