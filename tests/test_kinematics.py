"""Kinematic model: FK against pinocchio, analytic vs finite-difference Jacobians, URDF/MDH
round trips, Hayati vs plain MDH on near-parallel axes, and bad model files."""

from pathlib import Path

import numpy as np
import pytest

import calibkit
from calibkit.core import se3
from calibkit.core.kinematics import BUILTIN_ROBOTS, load_model
from calibkit.core.urdf import PinocchioChain

DATA = Path(__file__).parent / "data"
TIAGO_JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]

CUSTOM_MDH = """
name: scara_like
joints:
  - {name: j1, type: revolute, alpha: 0.0, a: 0.0, d: 0.40, theta: 0.0, lower: -2.5, upper: 2.5}
  - {name: j2, type: revolute, alpha: 0.0, a: 0.35, d: 0.0, theta: 0.1, lower: -2.5, upper: 2.5}
  - {name: j3, type: prismatic, alpha: 3.14159, a: 0.30, d: 0.05, theta: 0.0, lower: 0.0, upper: 0.2}
  - {name: j4, type: revolute, alpha: 0.3, a: 0.02, d: 0.1, theta: 0.0, lower: -3.0, upper: 3.0}
base: {xyz: [0.1, -0.2, 0.05], rpy: [0.01, -0.02, 1.0]}
tool: {xyz: [0, 0.01, 0.072], rpy: [0.2, 0, 0]}
"""


def random_q(model, n, seed=0):
    return np.random.default_rng(seed).uniform(model.lower, model.upper, size=(n, model.n_joints))


@pytest.fixture
def custom_mdh(tmp_path):
    p = tmp_path / "scara_like.yaml"
    p.write_text(CUSTOM_MDH)
    return p


def models(tmp_path_factory=None):
    return list(BUILTIN_ROBOTS)


def fd_jacobian(model, q, kind, h=1e-6):
    p0 = model.nominal_params
    cols = []
    for k in range(len(p0)):
        dp = np.zeros_like(p0)
        dp[k] = h
        Tp, Tm = model.fk(q, p0 + dp), model.fk(q, p0 - dp)
        if kind == "position":
            cols.append(((Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)).ravel())
        else:
            cols.append((se3.pose_error(Tp, Tm) / (2 * h)).ravel())
    return np.array(cols).T


def assert_jacobian_matches(model, seed=0):
    q = random_q(model, 6, seed)
    for kind in ("position", "pose"):
        J = model.identification_jacobian(q, kind=kind)
        Jn = fd_jacobian(model, q, kind)
        assert J.shape == (q.shape[0] * (3 if kind == "position" else 6), len(model.param_names))
        # relative to the column's scale; columns that are identically zero must stay zero
        scale = np.maximum(np.abs(Jn).max(axis=0), 1e-3)
        rel = np.abs(J - Jn).max(axis=0) / scale
        assert rel.max() <= 1e-6, (kind, model.param_names[int(rel.argmax())], rel.max())


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_builtin_fk_equals_pinocchio_of_its_urdf(name):
    """Each built-in's FK equals pinocchio's FK of its exported URDF (1000 configurations)."""
    m = load_model(name)
    q = random_q(m, 1000)
    ref = PinocchioChain(m.to_urdf_string(), tool_frame="tool").fk(q)
    assert np.abs(m.fk(q) - ref).max() <= 1e-9


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_builtin_jacobian_matches_central_differences(name):
    """Analytic identification Jacobian (position and pose) matches central differences."""
    assert_jacobian_matches(load_model(name))


def test_jacobian_away_from_nominal():
    """The Jacobian is also right at perturbed parameters (not only at the nominal)."""
    m = load_model("irb2600")
    p = m.nominal_params + np.random.default_rng(3).normal(0, 1e-3, len(m.param_names))
    m2 = m.with_params(p)
    assert np.abs(m2.fk(random_q(m, 20)) - m.fk(random_q(m, 20), p)).max() < 1e-12
    assert_jacobian_matches(m2, seed=4)


def test_ur10e_equals_pinocchio_of_ur_description():
    """Built-in ur10e equals pinocchio's FK of UR's own URDF (DH base to wrist_3_link)."""
    u = load_model("ur10e")
    ref = PinocchioChain(DATA / "ur10e_description.urdf", "base_link_inertia", "wrist_3_link")
    q = random_q(u, 1000, seed=1)
    assert np.abs(u.fk(q) - ref.fk(q)).max() <= 1e-9


def test_ur10e_equals_figaroh_ur10e_urdf(public_datasets):
    """The UR10e of the FIGAROH dataset URDF has calibkit's ur10e kinematics (rounded rpy there)."""
    path = public_datasets / "figaroh-ur10" / "ur10_robot_nomesh.urdf"
    m = load_model(path, base_frame="base_link_inertia", tool_frame="wrist_3_link")
    u = load_model("ur10e")
    q = random_q(u, 500, seed=2)
    assert np.abs(m.fk(q) - u.fk(q)).max() <= 2e-9  # the file rounds pi/2 to 1.570796327


def test_custom_mdh_file_with_prismatic_joint(custom_mdh, tmp_path):
    """A user MDH table (not built in, with a prismatic joint): FK = pinocchio, Jacobian, round trips."""
    m = calibkit.load_model(custom_mdh)
    assert m.joint_types == ["revolute", "revolute", "prismatic", "revolute"]
    assert m.hayati_joints == ["j2", "j3"]  # axes 1, 2 parallel; 3 anti-parallel to 2
    q = random_q(m, 1000)
    ref = PinocchioChain(m.to_urdf_string(), tool_frame="tool").fk(q)
    assert np.abs(m.fk(q) - ref).max() <= 1e-9
    assert_jacobian_matches(m)
    m2 = load_model(m.to_mdh(tmp_path / "out.yaml"))
    assert np.abs(m2.fk(q) - m.fk(q)).max() <= 1e-12
    assert m2.param_names == m.param_names


def test_tiago_urdf(public_datasets, tmp_path):
    """TIAGo URDF, 8 active joints: FK = pinocchio, Jacobian matches, URDF and MDH round trips."""
    path = public_datasets / "figaroh-tiago" / "tiago_48_schunk_nomesh.urdf"
    m = load_model(path, joints=TIAGO_JOINTS, tool_frame="wrist_ft_tool_link")
    assert m.joint_names == TIAGO_JOINTS and m.joint_types[0] == "prismatic"
    q = random_q(m, 1000)
    ref = PinocchioChain(path, tool_frame="wrist_ft_tool_link", joints=TIAGO_JOINTS).fk(q)
    assert np.abs(m.fk(q) - ref).max() <= 1e-9
    assert_jacobian_matches(m)
    out = m.to_urdf(tmp_path / "tiago_calibrated.urdf", own_urdf=False)  # calibkit's chain
    back = PinocchioChain(out, tool_frame="tool").fk(q)
    assert np.abs(back - m.fk(q)).max() <= 1e-9
    again = load_model(out, tool_frame="tool")
    assert np.abs(again.fk(q) - m.fk(q)).max() <= 1e-9
    assert np.abs(load_model(m.to_mdh(tmp_path / "t.yaml")).fk(q) - m.fk(q)).max() <= 1e-9


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_calibrated_urdf_round_trip(name, tmp_path):
    """A perturbed (calibrated) model → URDF → pinocchio has the same FK to 1e-9 m."""
    m = load_model(name)
    p = m.nominal_params + np.random.default_rng(5).normal(0, 2e-3, len(m.param_names))
    q = random_q(m, 1000)
    path = m.to_urdf(tmp_path / "cal.urdf", p)
    assert np.abs(PinocchioChain(path, tool_frame="tool").fk(q) - m.fk(q, p)).max() <= 1e-9
    assert np.abs(load_model(m.to_mdh(tmp_path / "cal.yaml", p)).fk(q) - m.fk(q, p)).max() <= 1e-9


def _tilted_ur10e_urdf(tilt_rad):
    """UR10e whose elbow axis is tilted by ``tilt_rad`` about the upper arm (a real-world error)."""
    text = (DATA / "ur10e_description.urdf").read_text()
    return text.replace('<origin rpy="0 0 0" xyz="-0.6127 0 0"/>',
                        f'<origin rpy="0 {float(tilt_rad)!r} 0" xyz="-0.6127 0 0"/>')


def test_plain_mdh_d_runs_away_on_near_parallel_axes_hayati_stays_bounded():
    """0.01° between parallel axes: plain MDH needs a d of kilometres, Hayati's β stays 1.7e-4 rad."""
    tilt = np.deg2rad(0.01)
    urdf = _tilted_ur10e_urdf(tilt)
    kw = dict(base_frame="base_link_inertia", tool_frame="wrist_3_link")
    ref = PinocchioChain(urdf, **kw)
    q = random_q(load_model("ur10e"), 200)
    plain = calibkit.core.kinematics.load_model_from_text(urdf, hayati={"elbow_joint": False}, **kw)
    hay = calibkit.core.kinematics.load_model_from_text(urdf, **kw)
    # both reproduce the true FK ...
    assert np.abs(plain.fk(q) - ref.fk(q)).max() < 1e-6
    assert np.abs(hay.fk(q) - ref.fk(q)).max() < 1e-9
    # ... but plain MDH puts the elbow's common normal kilometres away
    d_plain = plain.params_dict()["shoulder_lift_joint.d"]
    assert abs(d_plain) > 1000.0
    hp = hay.params_dict()
    assert "shoulder_lift_joint.d" not in hp  # fixed: replaced by the elbow row's beta
    assert abs(abs(hp["elbow_joint.beta"]) - tilt) < 1e-9
    assert max(abs(v) for k, v in hp.items() if k.endswith((".a", ".d"))) < 1.0


def test_param_dict_round_trip_and_with_params_does_not_mutate():
    """params_from_dict/params_dict agree; with_params returns a new model, leaves the old one."""
    m = load_model("ur10e")
    p = m.params_from_dict({"elbow_joint.a": -0.6130, "base.z": 0.001})
    assert m.params_dict(p)["elbow_joint.a"] == -0.6130
    m2 = m.with_params(p)
    assert m.params_dict()["elbow_joint.a"] == -0.6127
    q = random_q(m, 10)
    assert np.abs(m2.fk(q) - m.fk(q, p)).max() < 1e-12
    with pytest.raises(calibkit.ModelError, match="Unknown parameter"):
        m.params_from_dict({"elbow.a": 1.0})


# ------------------------------------------------------------------ bad input
BAD_MDH = {
    "missing field": ("joints:\n  - {name: j1, alpha: 0, a: 0, theta: 0}\n", "has no 'd'"),
    "nan": ("joints:\n  - {name: j1, alpha: .nan, a: 0, d: 0.1, theta: 0}\n", "not finite"),
    "degrees": ("joints:\n  - {name: j1, alpha: 0, a: 0, d: 0.1, theta: 0}\n"
                "  - {name: j2, alpha: 90, a: 0, d: 0, theta: 0}\n", "looks like degrees"),
    "millimetres": ("joints:\n  - {name: j1, alpha: 0, a: 0, d: 290, theta: 0}\n", "millimetres"),
    "not yaml mapping": ("- just\n- a list\n", "not a YAML mapping"),
    "broken yaml": ("joints: [ {name: j1, alpha: 0\n", "not valid YAML.*line 2"),
    "text number": ("joints:\n  - {name: j1, alpha: zero, a: 0, d: 0.1, theta: 0}\n", "not a number"),
}


@pytest.mark.parametrize("case", sorted(BAD_MDH))
def test_bad_mdh_files_give_clear_errors(case, tmp_path):
    """Malformed MDH tables raise ModelError naming the file and the problem."""
    text, expected = BAD_MDH[case]
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(calibkit.ModelError, match=expected) as e:
        load_model(p)
    assert "bad.yaml" in str(e.value)


def test_non_orthonormal_rotation_in_frames_table(tmp_path):
    """The Gen3 table as printed (frame 5 with det −1) is refused with a clear message."""
    p = tmp_path / "gen3_printed.yaml"
    p.write_text("robot: x\nframes:\n  - {R0: [[1,0,0],[0,1,0],[0,0,1]], p: [0,0,0.1]}\n"
                 "  - {R0: [[1,0,0],[0,0,-1],[0,-1,0]], p: [0,0,0.1]}\n")
    with pytest.raises(calibkit.ModelError, match="not a rotation matrix.*det = -1"):
        load_model(p)


def test_urdf_without_named_frame_or_joint():
    """A URDF frame or joint that does not exist is named in the error with alternatives."""
    urdf = DATA / "ur10e_description.urdf"
    with pytest.raises(calibkit.ModelError, match="tool_frame 'tcp' is not a frame"):
        load_model(urdf, tool_frame="tcp")
    with pytest.raises(calibkit.ModelError, match="Joint 'elbow' is not in the URDF"):
        load_model(urdf, joints=["shoulder_pan_joint", "elbow"], tool_frame="wrist_3_link")
    with pytest.raises(calibkit.ModelError, match="not in base-to-tip order"):
        load_model(urdf, joints=["elbow_joint", "shoulder_pan_joint"], tool_frame="wrist_3_link")


def test_unknown_source_and_garbage_urdf(tmp_path):
    """A missing file or a non-URDF file gives a ModelError, not a pinocchio traceback."""
    with pytest.raises(calibkit.ModelError, match="neither a built-in robot"):
        load_model("ur11")
    p = tmp_path / "x.urdf"
    p.write_text("<robot><link></robot>")
    with pytest.raises(calibkit.ModelError, match="not well-formed XML"):
        load_model(p)


def test_bad_joint_array_shape():
    """q with the wrong number of columns is refused with the expected shape in the message."""
    with pytest.raises(calibkit.ModelError, match=r"expected \(N, 6\)"):
        load_model("ur10e").fk(np.zeros((3, 5)))


def test_calibrated_values_written_back_into_the_users_urdf(public_datasets, tmp_path):
    """TIAGo: to_urdf of a calibrated model loaded from the URDF is the user's URDF with only
    the active joint origins (and the tool mount) changed: same names, branches, inertials;
    same forward kinematics to 1e-9 through the same tool frame; the corrections as YAML."""
    import pinocchio as pin
    import yaml

    path = public_datasets / "figaroh-tiago" / "tiago_48_schunk_nomesh.urdf"
    m = load_model(path, joints=TIAGO_JOINTS, tool_frame="wrist_ft_tool_link")
    p = m.nominal_params + np.random.default_rng(3).normal(0, 2e-3, len(m.param_names))
    cal = m.with_params(p)
    out = cal.to_urdf(tmp_path / "tiago_calibrated.urdf", target2tool=[0.01, 0.0, 0.02])
    q = random_q(m, 500)
    back = load_model(out, joints=TIAGO_JOINTS, tool_frame="wrist_ft_tool_link")
    assert np.abs(back.fk(q) - cal.fk(q)).max() <= 1e-9
    ref = PinocchioChain(out, tool_frame="wrist_ft_tool_link", joints=TIAGO_JOINTS).fk(q)
    assert np.abs(ref - cal.fk(q)).max() <= 1e-9
    a, b = pin.buildModelFromUrdf(str(path)), pin.buildModelFromUrdf(str(out))
    names_a, names_b = {f.name for f in a.frames}, {f.name for f in b.frames}
    assert names_a <= names_b and names_b - names_a == {
        "wrist_ft_tool_link_calibrated", "wrist_ft_tool_link_calibration",
        "calibkit_target", "calibkit_target_joint"}
    assert a.nq == b.nq and list(a.names) == list(b.names)
    assert sum(i.mass for i in a.inertias) == pytest.approx(sum(i.mass for i in b.inertias))
    # the target frame sits at the fitted point on the tool
    tgt = PinocchioChain(out, tool_frame="calibkit_target", joints=TIAGO_JOINTS).fk(q[:3])
    assert np.abs(tgt[:, :3, 3] - (cal.fk(q[:3]) @ [0.01, 0, 0.02, 1])[:, :3]).max() <= 1e-9
    # a joint off the chain keeps its origin; the nominal model written back is the original
    import xml.etree.ElementTree as ET
    orig, new = ET.parse(path).getroot(), ET.parse(out).getroot()
    head = "head_1_joint"
    assert orig.find(f"joint[@name='{head}']/origin").attrib == \
        new.find(f"joint[@name='{head}']/origin").attrib
    nominal_back = load_model(m.to_urdf(tmp_path / "nominal.urdf"), joints=TIAGO_JOINTS,
                              tool_frame="wrist_ft_tool_link")
    assert np.abs(nominal_back.fk(q) - m.fk(q)).max() <= 1e-9
    corr = yaml.safe_load(cal.to_corrections_yaml(tmp_path / "corr.yaml").read_text())
    assert set(TIAGO_JOINTS) <= set(corr["joints"])
    assert len(corr["joints"]["arm_1_joint"]["change_xyz_mm"]) == 3
