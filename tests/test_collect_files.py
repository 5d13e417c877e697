"""Collect's readers: paired files (joint log + instrument export) against the combined file,
bad input, the seeded hold-out split."""

from pathlib import Path

import numpy as np
import pytest

from calibkit import load_model
from calibkit.steps.collect.step import split_ids
from calibkit.core.errors import DataError
from calibkit.io import read_measurements
from calibkit.io.paired import read_instrument_points, read_joint_log, read_paired

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "03_collect" / "ur10e_seed7_fit.csv"


def _split_sample(tmp_path, by="pose", drop=()):
    model = load_model("ur10e")
    _, ms = read_measurements(SAMPLE, joint_names=model.joint_names)
    key = "pose" if by == "pose" else "timestamp"
    keys = ms.pose_ids if by == "pose" else 10.0 + 3.0 * np.arange(ms.n_poses)
    jl = tmp_path / "joints.csv"
    jl.write_text(",".join([key, *model.joint_names]) + "\n" + "\n".join(
        ",".join([repr(float(k)), *(repr(float(v)) for v in q)]) for k, q in zip(keys, ms.q)) + "\n")
    rows = [(k, p) for i, (k, p) in enumerate(zip(keys, ms.points[:, 0])) if i not in drop]
    name = "point" if by == "pose" else "time"
    tr = tmp_path / "tracker.csv"
    tr.write_text(f"{name},x_mm,y_mm,z_mm\n" + "\n".join(
        (f"P{int(k):03d}" if by == "pose" else repr(float(k) + 0.1)) + "," + ",".join(
            repr(float(1e3 * v)) for v in p) for k, p in rows) + "\n")
    return model, ms, jl, tr


@pytest.mark.parametrize("by", ["pose", "time"])
def test_paired_matches_the_combined_file(tmp_path, by):
    model, ms, jl, tr = _split_sample(tmp_path, by)
    got = read_paired(jl, tr, joint_names=model.joint_names)
    finite = np.isfinite(ms.points[:, 0]).all(axis=1)
    np.testing.assert_allclose(got.q, ms.q, atol=1e-12)
    np.testing.assert_allclose(got.points[finite, 0], ms.points[finite, 0], atol=1e-9)
    assert got.meta["pairing"] == ("pose index" if by == "pose" else "timestamp")


def test_a_missing_instrument_row_is_a_drop_out(tmp_path):
    model, ms, jl, tr = _split_sample(tmp_path, "pose", drop=(3,))
    got = read_paired(jl, tr, joint_names=model.joint_names)
    assert np.isnan(got.points[3]).all() and got.n_poses == ms.n_poses
    assert any("no instrument reading" in w for w in got.meta["warnings"])


def test_bad_inputs(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("point,x,y,z\nP1,1,2,3\n")
    with pytest.raises(DataError, match="unit of the coordinates"):
        read_instrument_points(f)
    f.write_text("point,x_mm,y_mm,z_mm\nP1,1,abc,3\n")
    with pytest.raises(DataError, match="Text 'abc'.*row 0"):
        read_instrument_points(f)
    f.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(DataError, match="no pose column and no time column"):
        read_joint_log(f)
    f.write_text("pose,j1\n1,0.1\n1,0.2\n")
    with pytest.raises(DataError, match="appears twice"):
        read_joint_log(f)


def test_split_is_seeded_and_a_quarter():
    ids = np.arange(100, 180)
    a, b = split_ids(ids), split_ids(ids)
    assert len(a) == 20 and np.array_equal(a, b) and set(a) <= set(ids)
