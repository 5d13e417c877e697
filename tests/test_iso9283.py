"""ISO 9283 characteristics against synthetic data with known answers, and the test set-up."""

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

from calibkit.core import iso9283 as iso
from calibkit.core.errors import CalibkitError, DataError

E_L = np.sqrt(8 / np.pi)  # E[l] / σ of an isotropic 3-D Gaussian (Maxwell)
S_L = np.sqrt(3 - 8 / np.pi)  # std(l) / σ
E_R = np.sqrt(np.pi / 2)  # E[l] / σ of an isotropic 2-D Gaussian (Rayleigh)
S_R = np.sqrt(2 - np.pi / 2)


# ---------------------------------------------------------------------- test cube
def test_cube_points_sit_at_ten_percent_of_the_diagonal_on_the_measuring_plane():
    """P1 is the centre, P2..P5 are 10 % of the diagonal from C1, C2, C7, C8, all in the plane."""
    cube = iso.TestCube([0.8, -0.1, 0.6], 0.4, np.eye(3))
    P = cube.points
    assert np.allclose(P[0], cube.centre)
    assert cube.diagonal == pytest.approx(0.4 * np.sqrt(3))
    for k, c in zip(range(1, 5), ("C1", "C2", "C7", "C8")):
        assert np.linalg.norm(P[k] - cube.corner(c)) == pytest.approx(0.1 * cube.diagonal)
    assert np.allclose((P - cube.centre) @ cube.normal, 0.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(P[3] - P[1]), 0.8 * cube.diagonal)  # P2-P4 on a diagonal


def test_cube_points_agree_with_the_collect_steps_iso_points():
    """The Collect step's iso_cube_points uses the same corners and the same 10 % rule."""
    from calibkit.steps.collect.poses import iso_cube_points

    cube = iso.TestCube([0.5, 0.2, 0.7], 0.3, np.eye(3))
    assert np.allclose(cube.points, iso_cube_points(cube.centre, cube.side), atol=1e-12)


def test_pose_sequence_is_p1_p5_p4_p3_p2():
    """Every cycle visits P1, P5, P4, P3, P2 in that order."""
    seq = iso.pose_sequence(3)
    assert seq.shape == (15, 2)
    assert (seq[:5, 1] + 1).tolist() == [1, 5, 4, 3, 2]
    assert seq[:, 0].tolist() == [0] * 5 + [1] * 5 + [2] * 5


def test_paths_lie_in_the_measuring_plane_with_the_standards_sizes():
    """The line runs P2→P4 (80 % of the diagonal); circles of 80 % and 8 % of the side about P1."""
    cube = iso.TestCube([0, 0, 1], 0.5, np.eye(3))
    line, closed = cube.line_path(11)
    assert not closed and np.allclose(line[[0, -1]], cube.points[[1, 3]])
    for large, d in ((True, 0.4), (False, 0.04)):
        c, closed = cube.circle_path(large, 90)
        assert closed
        assert np.allclose(np.linalg.norm(c - cube.centre, axis=1), d / 2)
        assert np.allclose((c - cube.centre) @ cube.normal, 0.0, atol=1e-12)
    rect, corners = cube.rectangle_path(10)
    assert np.allclose(rect[corners], cube.points[[2, 3, 4]])


def test_largest_test_cube_inside_a_sphere_has_the_closed_form_side():
    """Reachable = inside a ball of radius R about the box centre: side = 2R/√3 (corners on it)."""
    R = 0.5

    def reachable(T):
        return np.linalg.norm(T[:, :3, 3] - [1.0, 0.0, 0.5], axis=1) <= R

    cube = iso.largest_test_cube(reachable, [0.0, -1.0, -0.5], [2.0, 1.0, 1.5], np.eye(3),
                                 n_grid=3, tol=1e-4)
    assert np.allclose(cube.centre, [1.0, 0.0, 0.5])
    assert cube.side == pytest.approx(2 * R / np.sqrt(3), abs=2e-4)


def test_largest_test_cube_says_when_nothing_is_reachable():
    """No reachable pose in the box: a CalibkitError naming the box."""
    with pytest.raises(CalibkitError, match="No test cube"):
        iso.largest_test_cube(lambda T: np.zeros(len(T), bool), [0, 0, 0], [1, 1, 1], np.eye(3))


@pytest.mark.parametrize("kw, match", [({"side": -0.1}, "positive"),
                                       ({"rotation": np.ones((3, 3))}, "rotation matrix"),
                                       ({"fraction": 0.7}, "fraction")])
def test_bad_test_cube_is_refused(kw, match):
    """A negative side, a non-rotation or a silly fraction give a CalibkitError."""
    args = {"centre": [0, 0, 1], "side": 0.3, "rotation": np.eye(3), **kw}
    with pytest.raises(CalibkitError, match=match):
        iso.TestCube(**args)


# ---------------------------------------------------------------------- programme export
def _cube_table():
    R = Rotation.from_euler("xyz", [3.0, 0.2, -0.4]).as_matrix()
    cube = iso.TestCube([0.6, 0.1, 0.5], 0.3, R)
    seq = iso.pose_sequence(2)
    q = np.arange(30, dtype=float).reshape(5, 6) * 0.01
    tab = iso.program_table(cube.poses()[seq[:, 1]], q[seq[:, 1]], [f"j{k}" for k in range(6)],
                            [f"P{k + 1}" for k in seq[:, 1]], seq[:, 0], 0.5, 12.5)
    return cube, seq, q, tab


def test_program_csv_round_trips_the_poses():
    """The CSV's x, y, z and rotation vector give back the command poses (1e-9)."""
    import io

    cube, seq, q, tab = _cube_table()
    df = pd.read_csv(io.StringIO(iso.program_csv(tab)), comment="#")
    assert len(df) == 10 and df["point"].tolist()[:5] == ["P1", "P5", "P4", "P3", "P2"]
    R = Rotation.from_rotvec(df[["rx", "ry", "rz"]].to_numpy()).as_matrix()
    assert np.allclose(R, cube.rotation, atol=1e-9)
    assert np.allclose(df[["x", "y", "z"]].to_numpy(), cube.points[seq[:, 1]], atol=1e-9)
    assert np.allclose(df[[f"j{k}" for k in range(6)]].to_numpy(), q[seq[:, 1]])


def test_urscript_programme_is_well_formed():
    """One def/end pair, a movej with 6 joint values per row, speed scaled by the fraction."""
    import re

    _, seq, q, tab = _cube_table()
    text = iso.program_urscript(tab, [f"j{k}" for k in range(6)], "iso_test", joint_speed=2.0,
                                joint_accel=8.0, dwell_s=2.0)
    lines = [ln.strip() for ln in text.splitlines()
             if ln.strip() and not ln.strip().startswith("#")]
    assert lines[0] == "def iso_test():" and lines[-2] == "end" and lines[-1] == "iso_test()"
    moves = [ln for ln in lines if ln.startswith("movej(")]
    assert len(moves) == len(tab)
    pat = re.compile(r"movej\(\[([^\]]*)\], a=([0-9.eE+-]+), v=([0-9.eE+-]+)\)$")
    for ln, row in zip(moves, q[seq[:, 1]]):
        m = pat.match(ln)
        assert m, ln
        assert np.allclose([float(x) for x in m.group(1).split(",")], row)
        assert float(m.group(2)) == pytest.approx(8.0 * 0.25) and float(m.group(3)) == 1.0
    assert sum(ln.startswith("sleep(") for ln in lines) == len(tab)
    with pytest.raises(CalibkitError, match="identifier"):
        iso.program_urscript(tab, [f"j{k}" for k in range(6)], "9 bad name")
    with pytest.raises(CalibkitError, match="joint columns"):
        iso.program_urscript(tab, ["nope"])


# ---------------------------------------------------------------------- pose characteristics
def test_pose_accuracy_is_the_barycentre_offset():
    """A symmetric scatter about c + d: AP_p = |d| and AP_x/y/z = d exactly."""
    rng = np.random.default_rng(0)
    c, d = np.array([1.0, 0.2, 0.5]), np.array([3e-4, -4e-4, 1.2e-3])
    noise = rng.normal(0, 2e-5, (15, 3))
    att = c + d + np.vstack([noise, -noise])
    ap = iso.pose_accuracy_ap(att, c)
    assert ap["AP_p"] == pytest.approx(np.linalg.norm(d), rel=1e-12)
    assert [ap["AP_x"], ap["AP_y"], ap["AP_z"]] == pytest.approx(d.tolist(), rel=1e-9)
    assert ap["AP_a"] is None and ap["n"] == 30


def test_pose_accuracy_orientation_is_the_mean_rotation_about_the_base_axes():
    """Attained = Rx(1e-3)·Ry(−2e-3)·R_c with symmetric noise: AP_a, AP_b ≈ 1e-3, −2e-3 rad."""
    rng = np.random.default_rng(1)
    Rc = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix()
    off = Rotation.from_rotvec([1e-3, -2e-3, 0.0])
    n = rng.normal(0, 1e-5, (20, 3))
    T = np.tile(np.eye(4), (40, 1, 1))
    T[:, :3, :3] = (Rotation.from_rotvec(np.vstack([n, -n])) * off).as_matrix() @ Rc
    C = np.eye(4)
    C[:3, :3] = Rc
    ap = iso.pose_accuracy_ap(T, C)
    assert ap["AP_a"] == pytest.approx(1e-3, abs=2e-9)
    assert ap["AP_b"] == pytest.approx(-2e-3, abs=2e-9)
    assert ap["AP_c"] == pytest.approx(0.0, abs=3e-9)


def test_pose_repeatability_of_an_isotropic_gaussian_is_the_maxwell_value():
    """σ per axis: l̄ → σ√(8/π), S_l → σ√(3 − 8/π), RP_l → σ(√(8/π) + 3√(3 − 8/π)) (0.5 %)."""
    rng = np.random.default_rng(2)
    sigma = 2e-5
    att = rng.normal(0, sigma, (200_000, 3)) + [0.5, 0.5, 0.5]
    rp = iso.pose_repeatability_rp(att)
    assert rp["l_mean"] == pytest.approx(sigma * E_L, rel=5e-3)
    assert rp["S_l"] == pytest.approx(sigma * S_L, rel=5e-3)
    assert rp["RP_l"] == pytest.approx(sigma * (E_L + 3 * S_L), rel=5e-3)


def test_pose_repeatability_of_orientation_is_three_sigma_per_axis():
    """Rotation noise of σ_a, σ_b, σ_c about the base axes: RP_a/b/c → 3σ (2 %)."""
    rng = np.random.default_rng(3)
    s = np.array([1e-4, 2e-4, 5e-5])
    T = np.tile(np.eye(4), (20_000, 1, 1))
    T[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 1, (20_000, 3)) * s).as_matrix() @ \
        Rotation.from_euler("z", 0.7).as_matrix()
    rp = iso.pose_repeatability_rp(T)
    assert [rp["RP_a"], rp["RP_b"], rp["RP_c"]] == pytest.approx((3 * s).tolist(), rel=0.02)


def test_dropouts_are_left_out_and_too_few_poses_are_an_error():
    """NaN rows do not count; RP of a single pose is a DataError that says what to do."""
    att = np.array([[0, 0, 0], [np.nan, 0, 0], [1e-5, 0, 0]], float)
    assert iso.pose_accuracy_ap(att, [0, 0, 0])["n"] == 2
    with pytest.raises(DataError, match="at least 2"):
        iso.pose_repeatability_rp(att[:2])
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        iso.pose_accuracy_ap(np.zeros((4, 2)), [0, 0, 0])


def test_vap_is_the_largest_distance_between_direction_barycentres():
    """Three clusters at known barycentres: vAP_p is the largest pairwise distance."""
    rng = np.random.default_rng(4)
    centres = np.array([[0, 0, 0], [1e-4, 0, 0], [0, 3e-4, 4e-4]])
    groups = []
    for c in centres:
        n = rng.normal(0, 1e-5, (10, 3))
        groups.append(c + np.vstack([n, -n]))
    v = iso.multidirectional_pose_accuracy_variation_vap(groups)
    d = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    assert v["vAP_p"] == pytest.approx(d.max(), rel=1e-9)
    assert set(v["pair"]) == {1, 2}


def test_distance_accuracy_and_repeatability_of_a_known_scatter():
    """D_j = D_c + bias + ε_j along the line, ε ~ N(0, s): AD = bias, RD → 3s (2 %)."""
    rng = np.random.default_rng(5)
    c1, c2 = np.array([0.4, 0.0, 0.5]), np.array([0.4, 0.3, 0.9])
    u = (c2 - c1) / np.linalg.norm(c2 - c1)
    n, s, bias = 20_000, 3e-5, 2e-4
    eps = rng.normal(0, s, n)
    eps -= eps.mean()
    a1 = np.tile(c1, (n, 1))
    a2 = c2 + (bias + eps)[:, None] * u
    ad = iso.distance_accuracy_ad(a1, a2, c1, c2)
    assert ad["AD_p"] == pytest.approx(bias, rel=1e-9)
    assert ad["D_c"] == pytest.approx(0.5)
    assert ad["AD_y"] == pytest.approx(bias * u[1], rel=1e-6)
    rd = iso.distance_repeatability_rd(a1, a2)
    assert rd["RD_p"] == pytest.approx(3 * s, rel=0.02)
    with pytest.raises(DataError, match="one pair per cycle"):
        iso.distance_accuracy_ad(a1[:-1], a2, c1, c2)


def _second_order(t, A, zeta, w):
    """Step response of a second-order system from 0 to A (position along x)."""
    wd = w * np.sqrt(1 - zeta ** 2)
    return A * (1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta * w / wd * np.sin(wd * t)))


def test_overshoot_of_a_second_order_response_is_the_closed_form():
    """OV = A·exp(−πζ/√(1 − ζ²)) for a step of A (sampled at 10 kHz, 0.5 %)."""
    A, zeta, w = 2e-3, 0.1, 2 * np.pi * 8
    t = np.arange(0, 3.0, 1e-4)
    p = np.zeros((t.size, 3))
    p[:, 0] = _second_order(t, A, zeta, w)
    ov = iso.pose_overshoot(t, p, band=5e-5, final=[A, 0, 0])
    assert ov["OV"] == pytest.approx(A * np.exp(-np.pi * zeta / np.sqrt(1 - zeta ** 2)), rel=5e-3)
    assert ov["t_peak_s"] == pytest.approx(np.pi / (w * np.sqrt(1 - zeta ** 2)), abs=2e-4)


def test_a_noisy_approach_without_overshoot_has_none():
    """An exponential approach with tracker-like noise: OV = 0 (noise at the band edge ignored)."""
    rng = np.random.default_rng(6)
    t = np.arange(0, 2.0, 1e-3)
    p = np.zeros((t.size, 3))
    p[:, 0] = 1e-3 * (1 - np.exp(-t / 0.05))
    p += rng.normal(0, 8e-6, p.shape)
    assert iso.pose_overshoot(t, p, band=5e-5)["OV"] == 0.0


def test_stabilisation_time_of_a_decaying_oscillation_is_its_last_band_exit():
    """x = A e^{−t/τ} cos(ωt): the last exit from the band, found independently on the
    continuous signal with brentq, within one sample."""
    A, tau, w, band = 5e-4, 0.08, 2 * np.pi * 12, 2e-5
    f = lambda t: A * np.exp(-t / tau) * np.cos(w * t)  # noqa: E731
    t = np.arange(0, 1.5, 1e-3)
    p = np.zeros((t.size, 3))
    p[:, 1] = f(t)
    st = iso.pose_stabilization_time(t, p, band, t_attained=0.0, final=[0, 0, 0])
    # the last peak of |x| above the band, then the crossing of |x| = band after it
    fine = np.arange(0, 1.5, 1e-6)
    above = np.abs(f(fine)) > band
    k = np.flatnonzero(above)[-1]
    t_exit = brentq(lambda s: abs(f(s)) - band, fine[k], fine[k] + 1e-5)
    assert st["time_s"] == pytest.approx(t_exit, abs=1e-3)
    # from the first entry when no attained-pose signal is given
    st2 = iso.pose_stabilization_time(t, p, band, final=[0, 0, 0])
    assert st2["t_start_s"] == pytest.approx(brentq(lambda s: f(s) - band, 0.0, 1 / 48), abs=1e-3)


def test_a_record_that_has_not_settled_is_refused():
    """The record ends outside the band: DataError telling to record longer."""
    t = np.linspace(0, 1, 100)
    p = np.zeros((100, 3))
    p[:, 0] = 1e-3 * np.sin(40 * t)
    p[-1, 0] = 1e-3
    with pytest.raises(DataError, match="Record longer"):
        iso.pose_stabilization_time(t, p, 1e-5, final=[0, 0, 0])


def test_drift_is_the_change_between_first_and_last_group():
    """AP grows linearly 0 → 0.1 mm and the scatter doubles: dAP = 0.1 mm, dRP = RP(2σ) − RP(σ)."""
    rng = np.random.default_rng(7)
    c = np.array([0.5, 0.0, 0.5])
    n = rng.normal(0, 1, (25, 3))
    base = np.vstack([n, -n])
    groups = [c + [1e-4 * k / 4, 0, 0] + base * 1e-5 * (1 + k / 4) for k in range(5)]
    d = iso.drift_of_pose_characteristics(np.arange(5) * 600.0, groups, c)
    assert d["dAP_p"] == pytest.approx(1e-4, rel=1e-9)
    rp0 = iso.pose_repeatability_rp(groups[0])["RP_l"]
    assert d["dRP_l"] == pytest.approx(rp0, rel=1e-9)  # RP scales with the scatter: doubles
    assert d["AP_p"].shape == (5,)


# ---------------------------------------------------------------------- path characteristics
def test_path_accuracy_of_an_offset_circle_is_the_radial_offset():
    """A circle of radius r + δ about the command circle of radius r: AT = δ (1e-3 relative)."""
    r, delta = 0.2, 3e-4
    a = np.linspace(0, 2 * np.pi, 240, endpoint=False)
    cmd = np.c_[r * np.cos(a), r * np.sin(a), np.zeros_like(a)]
    b = np.linspace(0, 2 * np.pi, 2000, endpoint=False) + 0.001
    att = [np.c_[(r + delta) * np.cos(b), (r + delta) * np.sin(b), np.zeros_like(b)]] * 3
    at = iso.path_accuracy_at(att, cmd, closed=True)
    assert at["AT_p"] == pytest.approx(delta, rel=1e-3)
    assert np.all(np.isfinite(at["deviation"]))


def test_path_repeatability_of_a_gaussian_scatter_in_the_normal_plane_is_rayleigh():
    """Lines shifted by a 2-D Gaussian of σ in the normal plane (4,000 cycles): each plane's
    l̄ + 3 S_l → σ(√(π/2) + 3√(2 − π/2)) (3 %), and AT is the mean shift."""
    rng = np.random.default_rng(8)
    sigma, n = 3e-5, 4_000
    cmd = np.c_[np.linspace(0, 0.4, 5), np.zeros(5), np.zeros(5)]
    shift = np.c_[np.zeros(n), rng.normal(0, sigma, (n, 2))]
    att = [cmd + s for s in shift]
    rt = iso.path_repeatability_rt(att, cmd)
    assert rt["per_plane"] == pytest.approx([sigma * (E_R + 3 * S_R)] * 5, rel=0.03)
    at = iso.path_accuracy_at(att, cmd)
    assert at["AT_p"] == pytest.approx(np.linalg.norm(shift.mean(axis=0)), rel=1e-9)


def test_normal_planes_take_the_nearest_crossing():
    """A circle crosses each normal plane twice: the crossing near the command point is used."""
    a = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    circ = np.c_[np.cos(a), np.sin(a), np.zeros_like(a)]
    X = iso.normal_plane_intersections(circ, circ[:3], iso.path._tangents(circ, True)[:3],
                                       closed=True)
    assert np.allclose(X, circ[:3], atol=1e-12)


def test_corner_rounding_of_a_fillet_is_r_times_root2_minus_1_without_overshoot():
    """A right-angle corner rounded by a tangent fillet of radius r: CR = r(√2 − 1), CO = 0."""
    r = 0.01
    inc = np.c_[np.linspace(-0.1, -r, 50), np.zeros(50), np.zeros(50)]
    th = np.linspace(-np.pi / 2, 0, 400)
    arc = np.c_[-r + r * np.cos(th), r + r * np.sin(th), np.zeros_like(th)]
    out = np.c_[np.zeros(50), np.linspace(r, 0.1, 50), np.zeros(50)]
    path = np.vstack([inc, arc, out])
    cc = iso.corner_deviations_cr_co(path, [0, 0, 0], [1, 0, 0], [0, 1, 0])
    assert cc["CR"] == pytest.approx(r * (np.sqrt(2) - 1), rel=1e-4)
    assert cc["CO"] == 0.0


def test_corner_overshoot_is_the_excursion_beyond_the_outgoing_segment():
    """The path runs δ past the corner before turning: CO = δ, CR = 0 (it passes the corner)."""
    delta = 2e-3
    inc = np.c_[np.linspace(-0.1, delta, 60), np.zeros(60), np.zeros(60)]
    back = np.c_[np.linspace(delta, 0, 20), np.linspace(0, 0.01, 20), np.zeros(20)]
    out = np.c_[np.zeros(40), np.linspace(0.01, 0.1, 40), np.zeros(40)]
    cc = iso.corner_deviations_cr_co(np.vstack([inc, back, out]), [0, 0, 0], [1, 0, 0], [0, 1, 0])
    assert cc["CO"] == pytest.approx(delta, rel=1e-9)
    assert cc["CR"] == pytest.approx(0.0, abs=1e-12)


def test_path_velocity_characteristics_of_a_known_profile():
    """v_ij = v_c(1 + b) + cycle offset + ripple A·sin: AV = 100 b %, RV → 300 s/v_c %, FV = 2A."""
    rng = np.random.default_rng(9)
    vc, b, s, A = 0.25, 0.02, 1e-3, 4e-3
    i = np.arange(400)
    offsets = rng.normal(0, s, 5000)
    offsets -= offsets.mean()
    cycles = [vc * (1 + b) + o + A * np.sin(2 * np.pi * i / 40) for o in offsets]
    v = iso.path_velocity_characteristics(cycles, vc)
    assert v["AV_pct"] == pytest.approx(100 * b, rel=1e-6)
    assert v["RV_pct"] == pytest.approx(300 * s / vc, rel=0.03)
    assert v["FV"] == pytest.approx(2 * A, rel=1e-9)
    t = np.linspace(0, 1, 11)
    assert np.allclose(iso.path_speeds(t, np.c_[0.3 * t, np.zeros(11), np.zeros(11)]), 0.3)


def test_pose_characteristics_table_is_in_mm_and_degrees():
    """The table shows AP and RP in mm, orientation in degrees, one row per pose."""
    rng = np.random.default_rng(10)
    cmd = np.tile(np.eye(4), (5, 1, 1))
    cmd[:, :3, 3] = rng.uniform(0, 1, (5, 3))
    att = []
    for C in cmd:
        T = np.repeat(C[None], 8, axis=0)
        T[:, :3, 3] += 1e-3 * np.array([1.0, 0, 0]) + rng.normal(0, 1e-5, (8, 3))
        T[:, :3, :3] = Rotation.from_rotvec([0, 0, np.radians(0.1)]).as_matrix() @ C[:3, :3]
        att.append(T)
    tab = iso.pose_characteristics_table(att, cmd)
    assert list(tab.index) == ["P1", "P2", "P3", "P4", "P5"]
    assert tab["AP_x"].to_numpy() == pytest.approx([1.0] * 5, abs=2e-2)
    assert tab["AP_c"].to_numpy() == pytest.approx([0.1] * 5, rel=1e-6)
