"""Readers of real instrument formats (calibkit.io): real datasets, round trips, hostile files."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

import calibkit
from calibkit.core.errors import CalibkitError, DataError
from calibkit.io import (read_calibkit_csv, read_figaroh, read_generic_csv, read_ipa,
                         read_ipa_handeye, read_ipa_transform, read_measurements, sniff_format,
                         write_calibkit_csv)
from calibkit.core.measurements import MeasurementSet

DATA = Path(__file__).resolve().parent / "data" / "io"
UR = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
      "wrist_2_joint", "wrist_3_joint"]
TIAGO = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]


def _is_rotation(R, tol=1e-9):
    return (np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max() < tol
            and np.all(np.linalg.det(R) > 0))


def _write(tmp_path, name, text, encoding="utf-8"):
    p = tmp_path / name
    p.write_bytes(text.encode(encoding) if isinstance(text, str) else text)
    return p


# ---------------------------------------------------------------------------- real datasets
@pytest.mark.parametrize("name, rows", [("measurements_joint_configurations_B.csv", 1495),
                                        ("measurements_random_poses_C.csv", 2773),
                                        ("measurements_iso_cubes_D.csv", 632)])
def test_ipa_series_import_with_readme_row_counts(public_datasets, name, rows):
    """IPA series B/C/D import unedited, with the README's row counts, in SI units."""
    raw, ms = read_ipa(public_datasets / "ipa-ur10" / name)
    assert len(raw) == rows and ms.n_poses == rows and ms.n_points == 1
    assert ms.joint_names == UR
    assert np.isfinite(ms.q).all() and np.isfinite(ms.points).all()
    dist = np.linalg.norm(ms.points[:, 0], axis=1)
    assert 1.0 < np.median(dist) < 5.0  # tracker a few metres away: mm were converted to m
    assert _is_rotation(ms.rotations)
    assert ms.point_std.shape == (rows, 1) and np.all(ms.point_std < 1e-3)
    assert ms.rotation_std.shape == (rows,) and np.all(ms.rotation_std < 1e-3)
    assert 15 < np.median(ms.temperature) < 30
    # raw is as parsed: file units
    assert np.isclose(raw["measurement_x"].iloc[0] * 1e-3, ms.points[0, 0, 0])
    assert ms.meta["warnings"] == []


def test_ipa_meta_states_conventions(public_datasets):
    """The IPA reader records the Euler convention, the std rule and the ignored Timestamp."""
    _, ms = read_ipa(public_datasets / "ipa-ur10" / "measurements_random_poses_C.csv")
    conv = ms.meta["conventions"]
    assert "'XYZ'" in conv["rotations"] and "intrinsic" in conv["rotations"]
    assert "Rx(rx)·Ry(ry)·Rz(rz)" in conv["rotations"]
    assert "target2instrument" in conv["rotations"]
    assert "√3" in conv["point_std"]
    assert "column Timestamp unusable" in conv["timestamp"] and "row order" in conv["timestamp"]
    assert ms.meta["ignored_columns"]["Timestamp"] == conv["timestamp"]
    assert ms.meta["t_s"] is None
    assert ms.meta["units"]["measurement_x/y/z"] == "mm → m"


def test_ipa_euler_convention_matches_source_loader(public_datasets):
    """Rotations equal scipy from_euler('XYZ', degrees=True), the source's loader convention."""
    from scipy.spatial.transform import Rotation

    raw, ms = read_ipa(public_datasets / "ipa-ur10" / "measurements_iso_cubes_D.csv")
    row = raw.iloc[5]
    R = Rotation.from_euler("XYZ", [row["measurement_rx"], row["measurement_ry"],
                                    row["measurement_rz"]], degrees=True).as_matrix()
    np.testing.assert_allclose(ms.rotations[5], R, atol=1e-12)


@pytest.mark.parametrize("series, rows", [("B", 25), ("C", 25), ("D", 26)])
def test_ipa_handeye_files_import(public_datasets, series, rows):
    """Hand-eye files import in SI (series D: 26 rows, every line ending in a NUL byte)."""
    df = read_ipa_handeye(public_datasets / "ipa-ur10" / f"calibration_handeye_{series}.csv")
    assert len(df) == rows
    assert np.allclose(np.linalg.norm(df[["flange_qx", "flange_qy", "flange_qz",
                                          "flange_qw"]], axis=1), 1.0)
    assert 1.0 < np.median(np.linalg.norm(df[["tracker_x", "tracker_y", "tracker_z"]],
                                          axis=1)) < 5.0
    warnings = df.attrs["meta"]["warnings"]
    if series == "D":
        assert "tracker_std" in df and "temperature_c" in df
        assert any("NUL" in w for w in warnings)
    else:
        assert warnings == []


def test_ipa_transform_converted_to_metres(public_datasets):
    """Trafo_TM_F_init: 4×4 with the 109 mm translation returned as 0.109 m."""
    T = read_ipa_transform(public_datasets / "ipa-ur10" / "Trafo_TM_F_init_C.txt")
    assert T.shape == (4, 4)
    assert np.isclose(T[2, 3], -0.109, atol=1e-6)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    I4 = read_ipa_transform(public_datasets / "ipa-ur10" / "Trafo_TM_F_init_calib_D.txt")
    np.testing.assert_allclose(I4, np.eye(4))


@pytest.mark.parametrize("name, rows", [("qualisys_2021-11-30_static_postures.csv", 37),
                                        ("qualisys_2021-11-26_static_postures.csv", 62)])
def test_figaroh_tiago_imports(public_datasets, name, rows):
    """TIAGo files: 4 points, the 8 joints found automatically, marker_std_mm → point_std."""
    raw, ms = read_figaroh(public_datasets / "figaroh-tiago" / name)
    assert ms.n_poses == rows and ms.n_points == 4
    assert ms.joint_names == TIAGO
    np.testing.assert_allclose(ms.point_std[:, 0], raw["marker_std_mm"] * 1e-3)
    assert ms.rotations is None
    assert "t_start_robot" in ms.meta["ignored_columns"]
    if "shipped_row" in raw:
        assert "shipped_row" in ms.meta["ignored_columns"]


def test_figaroh_ur10_handeye_file(public_datasets):
    """UR10e hand-eye file: phix1.. parsed as RPY rotations, direction noted as unknown."""
    raw, ms = read_figaroh(public_datasets / "figaroh-ur10" / "calibration.csv")
    assert ms.n_poses == 23 and ms.joint_names == UR
    assert _is_rotation(ms.rotations)
    from calibkit.core.se3 import matrix_from_xyz_rpy

    T = matrix_from_xyz_rpy([0, 0, 0], raw[["phix1", "phiy1", "phiz1"]].iloc[3].to_numpy())
    np.testing.assert_allclose(ms.rotations[3], T[:3, :3], atol=1e-12)
    assert "unknown" in ms.meta["conventions"]["pose_direction"]
    assert "camera→board" in ms.meta["conventions"]["pose_direction"]


def test_read_measurements_sniffs_the_real_formats(public_datasets):
    """read_measurements picks the IPA and FIGAROH readers and refuses hand-eye/transform files."""
    d = public_datasets
    assert read_measurements(d / "ipa-ur10/measurements_iso_cubes_D.csv")[1].meta["format"] == \
        "ipa-ur10"
    assert read_measurements(d / "figaroh-tiago/qualisys_2021-11-26_static_postures.csv")[1] \
        .meta["format"] == "figaroh"
    _, ms = read_measurements(d / "ipa-ur10/measurements_iso_cubes_D.csv", joint_names=["a"])
    assert "read_ipa ignored argument(s) ['joint_names']" in ms.meta["warnings"][0]
    with pytest.raises(DataError, match="read_ipa_handeye"):
        read_measurements(d / "ipa-ur10/calibration_handeye_D.csv")
    with pytest.raises(DataError, match="read_ipa_transform"):
        read_measurements(d / "ipa-ur10/Trafo_TM_F_init_B.txt")


def test_ipa_C_frames_only_registration_on_nominal_ur10(public_datasets):
    """Series C on the nominal UR10: frames-only registration leaves about 1 mm RMS."""
    from calibkit.core.cleaning import register_frames

    model = calibkit.load_model("ur10")
    _, ms = read_ipa(public_datasets / "ipa-ur10" / "measurements_random_poses_C.csv")
    reg = register_frames(ms, model)
    print(f"\nipa C, nominal UR10, frames only: RMS {reg['rms_mm']:.3f} mm, max "
          f"{reg['residual_norm'].max() * 1e3:.2f} mm, probe offset "
          f"{np.round(reg['target2tool'][0] * 1e3, 2)} mm")
    assert 0.3 < reg["rms_mm"] < 3.0
    assert reg["residuals"].shape == (2773, 1, 3)
    assert 0.05 < np.linalg.norm(reg["target2tool"][0]) < 0.2  # probe ~0.1 m off the flange


def test_tiago_frames_only_registration_matches_figaroh(public_datasets):
    """TIAGo 11-30, point 1, base + tool frames only: FIGAROH's published 3.37 mm train RMS."""
    from calibkit.core.cleaning import register_frames

    d = public_datasets / "figaroh-tiago"
    model = calibkit.load_model(d / "tiago_48_schunk_nomesh.urdf", joints=TIAGO,
                                tool_frame="wrist_ft_tool_link")
    _, ms = read_figaroh(d / "qualisys_2021-11-30_static_postures.csv")
    reg = register_frames(ms.with_points([0]), model)
    print(f"\nTIAGo 11-30, point 1, frames only: RMS {reg['rms_mm']:.3f} mm (FIGAROH 3.37)")
    assert abs(reg["rms_mm"] - 3.37) < 0.3


def test_ur10_handeye_pose_behaves_as_tool_frame_in_fixed_frame(public_datasets):
    """UR10e hand-eye poses as given fit a frames-only registration (a few mm); inverted not."""
    from calibkit.core.cleaning import register_frames

    _, ms = read_figaroh(public_datasets / "figaroh-ur10" / "calibration.csv")
    model = calibkit.load_model("ur10e")
    as_given = register_frames(ms, model)["rms_mm"]
    inv = -np.einsum("nji,nj->ni", ms.rotations, ms.points[:, 0])
    inverted = register_frames(MeasurementSet(ms.joint_names, ms.q, inv), model)["rms_mm"]
    print(f"\nUR10e hand-eye: frames-only RMS {as_given:.2f} mm as given, {inverted:.0f} mm "
          "inverted")
    assert as_given < 10.0 < inverted


# ---------------------------------------------------------------------------- fixtures, no datasets
def test_ipa_fixture_reads_and_registers_exactly():
    """Synthetic IPA file (decimal comma, CRLF): SI conversion and a zero-residual registration."""
    from calibkit.core.cleaning import register_frames

    raw, ms = read_ipa(DATA / "ipa_small.csv")
    assert ms.n_poses == 8 and ms.meta["decimal"] == ","
    np.testing.assert_allclose(ms.point_std, 1e-5)  # 0.01 mm per axis → 0.01 mm isotropic
    reg = register_frames(ms, calibkit.load_model("ur10"))
    assert reg["rms_mm"] < 1e-6
    np.testing.assert_allclose(reg["target2tool"][0], [0, 0, 0.093], atol=1e-9)


def test_nul_line_ends_are_stripped_with_a_warning():
    """A file whose lines end in NUL bytes reads like the clean one, with a warning."""
    _, clean_ms = read_ipa(DATA / "ipa_small.csv")
    _, ms = read_ipa(DATA / "ipa_nul_line_ends.csv")
    np.testing.assert_array_equal(ms.points, clean_ms.points)
    assert any("NUL bytes at line ends" in w for w in ms.meta["warnings"])


def test_figaroh_fixture_auto_joints_and_given_joints():
    """Auto joint detection skips points and known extras; joint_names selects and orders."""
    _, ms = read_figaroh(DATA / "figaroh_small.csv")
    assert ms.joint_names == UR and ms.n_points == 2
    np.testing.assert_allclose(ms.point_std, 0.2e-3)
    _, ms2 = read_figaroh(DATA / "figaroh_small.csv", joint_names=UR[::-1])
    np.testing.assert_array_equal(ms2.q, ms.q[:, ::-1])


def test_figaroh_missing_joint_names_are_listed():
    """Asking for joints the file lacks names them and the candidate columns."""
    with pytest.raises(DataError) as e:
        read_figaroh(DATA / "figaroh_small.csv", joint_names=["torso_lift_joint"] + UR)
    msg = str(e.value)
    assert "['torso_lift_joint']" in msg and "candidate joint columns" in msg
    assert "shoulder_pan_joint" in msg


def _ms(n=5, K=2, rng=None, rotations=True):
    rng = rng or np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    q = rng.uniform(-2, 2, (n, 3))
    pts = rng.uniform(-2, 2, (n, K, 3))
    R = Rotation.random(n, random_state=1).as_matrix() if rotations else None
    return MeasurementSet(["j1", "j2", "j3"], q, pts, R, rng.uniform(1e-6, 1e-5, (n, K)),
                          rng.uniform(1e-5, 1e-4, n), rng.uniform(19, 23, n),
                          np.arange(10, 10 + n), source="test")


def test_calibkit_csv_round_trip_is_exact(tmp_path):
    """write_calibkit_csv → read_calibkit_csv gives bit-identical arrays, NaN included."""
    ms = _ms()
    ms.points[2, 1, 0] = np.nan
    p = write_calibkit_csv(ms, tmp_path / "m.csv")
    assert p.read_text().splitlines()[0] == "# calibkit measurements v1; units: m, rad"
    _, back = read_calibkit_csv(p)
    assert back.joint_names == ms.joint_names
    np.testing.assert_array_equal(back.pose_ids, ms.pose_ids)
    for name in ("q", "points", "rotations", "point_std", "rotation_std", "temperature"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ms, name), err_msg=name)
    assert back.meta["non_finite"] == {"p2_x": [12]}
    _, sniffed = read_measurements(p)
    assert sniffed.meta["format"] == "calibkit-v1"
    _, picked = read_calibkit_csv(p, joint_names=["j3", "j1"])
    np.testing.assert_array_equal(picked.q, ms.q[:, [2, 0]])
    with pytest.raises(DataError, match=r"Missing column\(s\) \['j9'\]"):
        read_calibkit_csv(p, joint_names=["j1", "j9"])


def test_calibkit_csv_minimal_columns(tmp_path):
    """A calibkit CSV with only pose, joints and p1 reads, with no optional arrays."""
    p = _write(tmp_path, "m.csv", "# calibkit measurements v1; units: m, rad\n"
                                  "pose,a,b,p1_x,p1_y,p1_z\n0,0.1,0.2,1.0,2.0,3.0\n"
                                  "1,0.3,0.4,1.5,2.5,3.5\n")
    _, ms = read_calibkit_csv(p)
    assert ms.joint_names == ["a", "b"] and ms.points.shape == (2, 1, 3)
    assert ms.rotations is None and ms.point_std is None and ms.temperature is None


def test_calibkit_csv_refuses_other_units_and_duplicate_pose_ids(tmp_path):
    """Declared mm in the calibkit header, and a repeated pose id, are refused clearly."""
    p = _write(tmp_path, "mm.csv", "# calibkit measurements v1; units: mm, deg\n"
                                   "pose,a,p1_x,p1_y,p1_z\n0,1,2,3,4\n")
    with pytest.raises(DataError, match="declares units 'mm, deg'"):
        read_calibkit_csv(p)
    p = _write(tmp_path, "dup.csv", "# calibkit measurements v1; units: m, rad\n"
                                    "pose,a,p1_x,p1_y,p1_z\n3,1,2,3,4\n3,1,2,3,5\n")
    with pytest.raises(DataError, match="Pose id 3 appears 2 times"):
        read_calibkit_csv(p)
    p = _write(tmp_path, "nomagic.csv", "pose,a,p1_x,p1_y,p1_z\n3,1,2,3,4\n")
    with pytest.raises(DataError, match="Not a calibkit measurement file"):
        read_calibkit_csv(p)


def test_reads_the_virtual_cell_export(tmp_path):
    """The virtual cell's CSV export reads through read_measurements, drop-outs flagged."""
    sim = pytest.importorskip("calibkit.sim")
    cell = sim.VirtualCell(calibkit.load_model("ur10e"), seed=3)
    q = cell.random_reachable_poses(6)
    df = cell.measure_poses(q)
    df.loc[2, ["tracker_x", "tracker_y", "tracker_z"]] = np.nan
    df.loc[2, ["visible", "reason"]] = [False, "occluded:elbow_joint"]
    path = cell.to_csv(df, tmp_path / "sim.csv")
    _, ms = read_measurements(path)
    assert ms.joint_names == cell.joint_names and ms.n_poses == 6
    np.testing.assert_allclose(ms.points[:, 0, 0], df["tracker_x"], rtol=1e-9)
    assert ms.meta["pose_flags"] == {2: "tracker drop-out (occluded:elbow_joint)"}
    from calibkit.core.cleaning import clean

    _, report = clean(ms)
    assert report.to_dict("records") == [{"pose_id": 2, "check": "drop-out",
                                          "reason": "tracker drop-out (occluded:elbow_joint)"}]


def test_generic_csv_converts_declared_units(tmp_path):
    """read_generic_csv: mm and deg, ';' and decimal comma, mapped names → SI."""
    p = _write(tmp_path, "g.csv", "A1;A2;X;Y;Z;T\n10,0;-20,0;1000,0;2000,0;500,0;21,0\n"
                                  "30,0;40,0;1500,0;2500,0;600,0;21,5\n")
    mapping = {"joints": {"j1": "A1", "j2": "A2"}, "points": [["X", "Y", "Z"]],
               "units": {"length": "mm", "angle": "deg"}, "sep": ";", "decimal": ",",
               "temperature": "T"}
    raw, ms = read_generic_csv(p, mapping)
    np.testing.assert_allclose(ms.q[0], np.deg2rad([10, -20]))
    np.testing.assert_allclose(ms.points[1, 0], [1.5, 2.5, 0.6])
    np.testing.assert_allclose(ms.temperature, [21.0, 21.5])
    assert ms.meta["units"] == {"length": "mm → m", "angle": "deg → rad"}
    assert ms.meta["columns"]["p1_x"] == "X" and raw["X"].iloc[0] == 1000.0


def test_generic_mapping_errors_name_the_problem(tmp_path):
    """Unknown mapping keys and missing mapped columns are reported by name."""
    p = _write(tmp_path, "g.csv", "a,axis_2,X,Y,Z\n1,2,3,4,5\n")
    with pytest.raises(DataError, match=r"Unknown mapping key\(s\) \['point'\]"):
        read_generic_csv(p, {"joints": ["a"], "point": [["X", "Y", "Z"]]})
    with pytest.raises(DataError) as e:
        read_generic_csv(p, {"joints": ["a", "axis2"], "points": [["X", "Y", "Z"]]})
    msg = str(e.value)
    assert "['axis2'] required by the column mapping" in msg and "'axis2' → 'axis_2'?" in msg
    assert "Correct the column mapping" in msg


# ---------------------------------------------------------------------------- unit checks
def test_metres_declared_but_millimetres_in_the_file(tmp_path):
    """Points declared m whose values are mm: DataError naming the column, 'declare units: mm'."""
    p = _write(tmp_path, "f.csv", "x1,y1,z1,j1\n812.0,-340.5,1020.0,0.1\n790.0,-300.0,998.0,0.2\n"
                                  "700.0,-310.0,950.0,0.3\n")
    with pytest.raises(DataError) as e:
        read_figaroh(p)
    assert "'x1'" in str(e.value) and "declare units: mm" in str(e.value)
    assert str(p) in str(e.value)


def test_radians_declared_but_degrees_in_the_file(tmp_path):
    """Joint angles beyond 2π·1.1 declared rad: DataError 'declare units: deg' with the column."""
    p = _write(tmp_path, "f.csv", "x1,y1,z1,j1,j2\n0.8,0.3,1.0,45.0,-90.0\n0.7,0.3,1.0,30.0,"
                                  "120.0\n0.6,0.2,0.9,10.0,170.0\n")
    with pytest.raises(DataError) as e:
        read_figaroh(p)
    assert "'j1'" in str(e.value) and "declare units: deg" in str(e.value)


def test_mixed_units_in_one_column_list_the_rows(tmp_path):
    """A column mostly in m with a few rows in mm: 'mixes units' with those rows."""
    rows = ["0.8,0.3,1.0,0.1"] * 6 + ["812.0,0.3,1.0,0.1"] + ["0.7,0.3,1.0,0.2"] * 3
    p = _write(tmp_path, "f.csv", "x1,y1,z1,j1\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError) as e:
        read_figaroh(p)
    assert "'x1' mixes units: rows 6 are over 20 m" in str(e.value)


def test_degrees_declared_on_radian_values_warns(tmp_path):
    """Angles declared deg that all look like radians: a warning in meta, not an error."""
    p = _write(tmp_path, "g.csv", "a,X,Y,Z\n" + "\n".join(
        f"{v},1000,2000,300" for v in (-2.5, -1.0, 0.3, 1.2, 2.9)) + "\n")
    _, ms = read_generic_csv(p, {"joints": ["a"], "points": [["X", "Y", "Z"]],
                                 "units": {"length": "mm", "angle": "deg"}})
    assert any("if these are radians, declare units: rad" in w for w in ms.meta["warnings"])


def test_millimetres_declared_on_metre_values(tmp_path):
    """Points declared mm with values of a few tenths: DataError 'declare units: m'."""
    p = _write(tmp_path, "g.csv", "a,X,Y,Z\n0.1,0.8,0.4,0.9\n0.2,0.7,0.3,1.0\n0.3,0.5,0.2,1.1\n")
    with pytest.raises(DataError, match=r"looks like metres.*declare units: m \(length\)"):
        read_generic_csv(p, {"joints": ["a"], "points": [["X", "Y", "Z"]],
                             "units": {"length": "mm"}})


# ---------------------------------------------------------------------------- hostile files
def test_missing_file(tmp_path):
    """A path that does not exist: DataError naming it."""
    with pytest.raises(DataError, match="does not exist") as e:
        read_measurements(tmp_path / "nope.csv")
    assert "nope.csv" in str(e.value)


def test_empty_file(tmp_path):
    """A zero-byte file: 'is empty', naming the file."""
    p = _write(tmp_path, "empty.csv", "")
    for reader in (read_ipa, read_figaroh, read_calibkit_csv, read_measurements):
        with pytest.raises(DataError, match="is empty") as e:
            reader(p)
        assert "empty.csv" in str(e.value)


def test_whitespace_only_file(tmp_path):
    """Blank lines only count as empty too."""
    with pytest.raises(DataError, match="is empty"):
        read_figaroh(_write(tmp_path, "blank.csv", "\n  \r\n\n"))


def test_header_only(tmp_path):
    """A header without data rows: 'has a header but no data rows'."""
    p = _write(tmp_path, "h.csv", "x1,y1,z1,j1\n")
    with pytest.raises(DataError, match="has a header but no data rows") as e:
        read_figaroh(p)
    assert "h.csv" in str(e.value)


def test_semicolon_file_read_as_comma_separated(tmp_path):
    """A ';' IPA file given to read_figaroh: 'looks like ';'-separated'."""
    p = tmp_path / "ipa.csv"
    p.write_bytes((DATA / "ipa_small.csv").read_bytes())
    with pytest.raises(DataError) as e:
        read_figaroh(p)
    assert "looks like ';'-separated" in str(e.value) and "line 1" in str(e.value)


def test_comma_file_read_as_ipa(tmp_path):
    """A ',' FIGAROH file given to read_ipa: 'looks like ','-separated'."""
    with pytest.raises(DataError, match="looks like ','-separated"):
        read_ipa(DATA / "figaroh_small.csv")


def test_text_in_numeric_column_names_row_and_column(tmp_path):
    """A text cell: the value, column, data row and file line are named."""
    p = _write(tmp_path, "t.csv", "x1,y1,z1,j1,j2\n0.8,0.3,1.0,0.1,0.2\n0.7,0.3,1.0,0.1,0.2\n"
                                  "0.6,n/a?,1.0,0.1,0.2\n")
    with pytest.raises(DataError) as e:
        read_figaroh(p)
    msg = str(e.value)
    assert "Text 'n/a?' in numeric column 'y1'" in msg
    assert "row 2 (line 4)" in msg and "t.csv" in msg


def test_decimal_comma_in_a_point_file_hints(tmp_path):
    """'0,5'-style cells in a '.'-decimal mapping get a decimal-comma hint."""
    p = _write(tmp_path, "g.csv", "a;X;Y;Z\n0,1;812,5;0,3;1,0\n")
    with pytest.raises(DataError, match="looks like a decimal comma"):
        read_generic_csv(p, {"joints": ["a"], "points": [["X", "Y", "Z"]], "sep": ";",
                             "decimal": "."})


def test_nan_and_inf_rows_are_kept_and_reported(tmp_path):
    """NaN/inf/empty cells: rows kept as read, listed in meta, excluded later by clean()."""
    from calibkit.core.cleaning import clean

    p = _write(tmp_path, "n.csv", "x1,y1,z1,j1,j2\n0.8,0.3,1.0,0.1,0.2\n0.7,,1.0,0.1,0.2\n"
                                  "0.6,0.3,1.0,inf,0.2\n,,,0.1,0.3\n0.5,0.3,1.0,0.1,0.4\n")
    _, ms = read_figaroh(p)
    assert ms.n_poses == 5
    assert ms.meta["non_finite"] == {"j1": [2], "x1": [3], "y1": [1, 3], "z1": [3]}
    assert any("clean() excludes them" in w for w in ms.meta["warnings"])
    cleaned, report = clean(ms)
    assert report.set_index("pose_id")["reason"].to_dict() == {
        1: "NaN in p1_y (column y1)", 2: "inf in j1",
        3: "tracker drop-out (no point measured)"}
    assert cleaned.pose_ids.tolist() == [0, 4]


def test_row_with_too_many_fields(tmp_path):
    """A row longer than the header: the file line and both field counts."""
    p = _write(tmp_path, "long.csv", "x1,y1,z1,j1\n0.8,0.3,1.0,0.1\n0.7,0.3,1.0,0.1,9\n")
    with pytest.raises(DataError) as e:
        read_figaroh(p)
    assert "Line 3 has 5 fields but the header has 4 columns" in str(e.value)
    # a long *first* row would silently become pandas' index: refused too
    p = _write(tmp_path, "long1.csv", "x1,y1,z1,j1\n0.8,0.3,1.0,0.1,9\n0.7,0.3,1.0,0.1\n")
    with pytest.raises(DataError, match="Line 2 has 5 fields but the header has 4 columns"):
        read_figaroh(p)


def test_row_with_too_few_fields(tmp_path):
    """A truncated row: 'has 3 fields but the header has 4 columns', row and line named."""
    p = _write(tmp_path, "short.csv", "x1,y1,z1,j1\n0.8,0.3,1.0,0.1\n\n0.7,0.3,1.0\n"
                                      "0.6,0.3,1.0,0.1\n")
    with pytest.raises(DataError) as e:
        read_figaroh(p)
    msg = str(e.value)
    assert "Row 1 (line 4) has 3 fields but the header has 4 columns" in msg
    assert "truncated" in msg


def test_empty_trailing_cell_is_nan_not_short(tmp_path):
    """A row with its separators but an empty last cell is a NaN, not a short row."""
    p = _write(tmp_path, "e.csv", "x1,y1,z1,j1\n0.8,0.3,1.0,0.1\n0.7,0.3,1.0,\n")
    _, ms = read_figaroh(p)
    assert ms.meta["non_finite"] == {"j1": [1]}


def test_duplicated_column_names(tmp_path):
    """A header naming a column twice: DataError naming the column and both positions."""
    p = _write(tmp_path, "d.csv", "x1,y1,z1,j1,j1\n0.8,0.3,1.0,0.1,0.2\n")
    with pytest.raises(DataError, match=r"Column 'j1' appears twice in the header \(columns 4 "
                                        r"and 5\)"):
        read_figaroh(p)


def test_duplicated_rows_are_kept_by_the_reader_and_cleaned(tmp_path):
    """Identical rows are kept as read; clean() excludes the repeat as 'duplicate of pose 0'."""
    from calibkit.core.cleaning import clean

    p = _write(tmp_path, "d.csv", "x1,y1,z1,j1\n0.8,0.3,1.0,0.1\n0.7,0.3,1.0,0.2\n"
                                  "0.8,0.3,1.0,0.1\n")
    _, ms = read_figaroh(p)
    assert ms.n_poses == 3
    _, report = clean(ms)
    assert report.to_dict("records") == [{"pose_id": 2, "reason": "duplicate of pose 0",
                                          "check": "duplicate"}]


def test_binary_garbage(tmp_path):
    """Binary content: 'not a text table', naming the file, suggesting a CSV export."""
    for reader in (read_ipa, read_figaroh, read_measurements):
        with pytest.raises(DataError) as e:
            reader(DATA / "binary_garbage.csv")
        assert "not a text table" in str(e.value) and "binary_garbage.csv" in str(e.value)
        assert "CSV" in str(e.value)


def test_non_utf8_file(tmp_path):
    """A latin-1 file: byte, line and column named, and encoding='cp1252' reads it."""
    with pytest.raises(DataError) as e:
        read_ipa(DATA / "ipa_latin1.csv")
    msg = str(e.value)
    assert "is not UTF-8 text: byte 0xB0 at line 2" in msg and "encoding='cp1252'" in msg
    _, ms = read_ipa(DATA / "ipa_latin1.csv", encoding="cp1252")
    assert ms.n_poses == 8 and ms.meta["ignored_columns"]["Bemerkung"] == "unknown column"


def test_utf8_bom_is_accepted(tmp_path):
    """A UTF-8 byte-order mark (Excel 'CSV UTF-8') does not spoil the first column name."""
    p = _write(tmp_path, "bom.csv", b"\xef\xbb\xbfx1,y1,z1,j1\n0.8,0.3,1.0,0.1\n")
    _, ms = read_figaroh(p)
    assert ms.joint_names == ["j1"] and "byte-order mark" in ms.meta["warnings"][0]


def test_unknown_format(tmp_path):
    """read_measurements on an unknown layout shows the header and points to read_generic_csv."""
    p = _write(tmp_path, "u.csv", "A1,A2,X,Y,Z\n1,2,3,4,5\n")
    with pytest.raises(DataError) as e:
        read_measurements(p)
    assert "Unknown measurement format" in str(e.value) and "read_generic_csv" in str(e.value)
    assert "'A1,A2,X,Y,Z'" in str(e.value)
    _, ms = read_measurements(p, mapping={"joints": ["A1", "A2"], "points": [["X", "Y", "Z"]]})
    assert ms.n_poses == 1
    assert sniff_format(p) == "unknown"


def test_ipa_missing_columns_listed_with_near_matches(tmp_path):
    """An IPA-like file with a misspelt column: missing names and near matches listed."""
    text = (DATA / "ipa_small.csv").read_text().replace("measurement_y;", "measurment_y;", 1)
    p = _write(tmp_path, "m.csv", text)
    with pytest.raises(DataError) as e:
        read_ipa(p)
    assert "['measurement_y']" in str(e.value) and "'measurment_y'?" in str(e.value)


def test_transform_file_errors(tmp_path):
    """A 3-row or non-rotation 4×4 file: DataError naming the problem."""
    with pytest.raises(DataError, match="has 3 rows, expected 4"):
        read_ipa_transform(_write(tmp_path, "t3.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n"))
    with pytest.raises(DataError, match="not a rotation"):
        read_ipa_transform(_write(tmp_path, "t.txt", "2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"))
    with pytest.raises(DataError, match=r"Text 'x' in a 4×4 transform.*line 2"):
        read_ipa_transform(_write(tmp_path, "tx.txt", "1 0 0 0\n0 x 0 0\n0 0 1 0\n0 0 0 1\n"))


def test_errors_are_calibkit_errors_not_tracebacks(tmp_path):
    """Every hostile case above raises a CalibkitError (never a pandas/numpy exception)."""
    cases = ["", "x1,y1,z1\n", "x1;y1;z1;j\n1;2;3;4\n", "x1,y1,z1,j\n1,2,3\n",
             "x1,y1,z1,j\n1,2,3,4,5\n", "x1,y1,z1,j\na,b,c,d\n", "\x00\x01\x02" * 100,
             "x1,x1,z1,j\n1,2,3,4\n", "x1,y1,j\n1,2,3\n", "x1,y1,z1\n0.1,0.2,0.3\n"]
    for k, text in enumerate(cases):
        p = _write(tmp_path, f"c{k}.csv", text)
        for reader in (read_figaroh, read_measurements, read_calibkit_csv, read_ipa):
            with pytest.raises(CalibkitError):
                reader(p)


def test_million_row_file_parses_fast(tmp_path):
    """A 10⁶-row FIGAROH-style file parses in a few seconds, with bounded memory."""
    import tracemalloc

    n, block = 1_000_000, 1000
    rng = np.random.default_rng(5)
    values = np.round(rng.uniform(-1, 1, (block, 9)), 6)
    lines = "".join(",".join(f"{v:.6f}" for v in row) + "\n" for row in values)
    p = tmp_path / "big.csv"
    with open(p, "w") as f:  # a 1000-row block written 1000 times: fast to make
        f.write("x1,y1,z1," + ",".join(f"j{i}" for i in range(1, 7)) + "\n")
        for _ in range(n // block):
            f.write(lines)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        raw, ms = read_figaroh(p)
        dt = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    print(f"\n10^6 rows ({p.stat().st_size / 1e6:.0f} MB): read_figaroh {dt:.2f} s, peak "
          f"{peak / 1e6:.0f} MB traced")
    assert ms.n_poses == n and ms.q.shape == (n, 6)
    np.testing.assert_array_equal(ms.points[:, 0, 0], np.tile(values[:, 0], n // block))
    assert dt < 8.0
    assert peak < 400e6  # the arrays themselves are 2 × 72 MB
