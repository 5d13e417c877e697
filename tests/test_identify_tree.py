"""Trees: two arms on a shared torso identified in one fit (synthetic URDF, perturbed truth)."""

import re
from pathlib import Path

import numpy as np
import pytest

from calibkit.core import se3
from calibkit.core.errors import CalibkitError, ModelError
from calibkit.core.identification import identify
from calibkit.core.identification.tree import identify_tree
from calibkit.core.kinematics import load_model_from_text
from calibkit.core.measurements import MeasurementSet

TREE_URDF = Path(__file__).parent / "data" / "tree2.urdf"  # torso t1, t2; arms a_*, b_*


@pytest.fixture(scope="module")
def tree():
    """Nominal and true (every joint origin perturbed by ~1 mm / 2 mrad) branch models, one
    laser-tracker-like instrument (10 µm), 25 training and 200 hold-out poses per arm."""
    rng = np.random.default_rng(3)
    text = TREE_URDF.read_text()

    def perturb(m):
        xyz = np.array(m.group(1).split(), float) + rng.normal(0, 1e-3, 3)
        rpy = np.array(m.group(2).split(), float) + rng.normal(0, 2e-3, 3)
        return (f'<origin xyz="{" ".join(repr(float(v)) for v in xyz)}" '
                f'rpy="{" ".join(repr(float(v)) for v in rpy)}"/>')

    true_text = re.sub(r'<origin xyz="([^"]*)" rpy="([^"]*)"/>', perturb, text)
    nom = {b: load_model_from_text(text, tool_frame=f"tool_{b}") for b in "ab"}
    tru = {b: load_model_from_text(true_text, tool_frame=f"tool_{b}") for b in "ab"}
    inv = np.linalg.inv(se3.matrix_from_xyz_rpy([2.0, 0.3, 0.1], [0.05, -0.1, 2.0]))
    target = {"a": np.array([0.0, 0.0, 0.03]), "b": np.array([0.01, 0.0, 0.02])}

    def measure(b, n, noise=1e-5):
        q = rng.uniform(-1.5, 1.5, (n, 5))
        T = tru[b].fk(q)
        y = (T[:, :3, :3] @ target[b] + T[:, :3, 3]) @ inv[:3, :3].T + inv[:3, 3]
        ms = MeasurementSet(joint_names=nom[b].joint_names, q=q,
                            points=(y + rng.normal(0, noise, y.shape))[:, None],
                            point_std=np.full((n, 1), noise))
        return ms, y

    train = {b: measure(b, 25)[0] for b in "ab"}
    val = {b: measure(b, 200) for b in "ab"}
    return nom, train, val


def _err(res, ms, y_true):
    return 1e3 * np.sqrt(np.mean(np.sum((res.predict_points(ms.q)[:, 0] - y_true) ** 2, 1)))


def test_two_arms_on_a_torso_in_one_fit(tree):
    """The shared torso is estimated once from both arms; both arms reach the noise (10 µm
    per axis) on hold-out against the truth, from millimetres nominal, and no worse than
    fitting each arm alone (where the torso is fitted twice)."""
    nom, train, val = tree
    res = identify_tree(nom, train, "full")
    assert res.trunk == ["t1", "t2"] and res.condition_number < 1e3  # redundancies removed
    assert res.shared and all(nm.split(".")[0] in ("t1", "t2") for nm in res.shared)
    assert "a:t2.theta" in res.values and "b:t2.theta" in res.values  # each arm's attachment
    noise_3d = 1e3 * 1e-5 * np.sqrt(3)
    for b in "ab":
        ms, y = val[b]
        alone = identify(nom[b], train[b], "full", weighting="instrument")
        tree_err = _err(res.branches[b], ms, y)
        assert _err(identify(nom[b], train[b], "frames"), ms, y) > 1.0
        assert tree_err < noise_3d and tree_err <= 1.05 * _err(alone, ms, y)
        # the branch's calibrated model holds the shared values
        p = res.branches[b].model.params_dict()
        for nm in res.shared:
            assert p[nm] == pytest.approx(res.values[nm], abs=1e-12)
    assert set(res.evaluate({b: val[b][0] for b in "ab"})) == {"a", "b"}


def test_tree_with_priors_and_bad_input(tree):
    nom, train, _ = tree
    res = identify_tree(nom, train, "offsets", priors="default")
    assert res.data_share and all(0 <= v <= 1 for v in res.data_share.values())
    with pytest.raises(CalibkitError, match="two or more branches"):
        identify_tree({"a": nom["a"]}, {"a": train["a"]})
    with pytest.raises(CalibkitError, match="not available for trees"):
        identify_tree(nom, train, "full+compliance")
    with pytest.raises(CalibkitError, match="not available for trees"):
        identify_tree(nom, train, "full", priors="evidence")
    lone = load_model_from_text(TREE_URDF.read_text(), tool_frame="tool_a",
                                joints=["a_1", "a_2", "a_3"])
    ms = train["a"].subset(np.arange(train["a"].n_poses))
    ms2 = type(ms)(joint_names=lone.joint_names, q=ms.q[:, 2:], points=ms.points,
                   point_std=ms.point_std)
    with pytest.raises(ModelError, match="share no joint"):
        identify_tree({"a": lone, "b": nom["b"]}, {"a": ms2, "b": train["b"]})
