"""The validation from the ISO 9283 logs in ``raw/08_validate/`` alone.

:func:`validation_run` reads every stored log (:mod:`calibkit.io.iso_log`; the IPA ISO-cube
series, :mod:`calibkit.steps.validate.ipa_cubes`), registers the tracker positions into the robot
base with the calibration's tracker frame (04_identify: same tracker set-up, so before and
after differ by the model alone), and fills a :class:`~calibkit.steps.validate.result.ValidationRun`:
pose tests per condition, vAP, stabilisation and overshoot, paths, drift. The test cube is
rebuilt from the logged "before" pose test (:func:`plan_from_log`), so a real cell's
validation needs nothing but its logs and its 04 result.

Units: SI inside (m, rad, s).
"""

from __future__ import annotations

import numpy as np

from calibkit.core import iso9283
from calibkit.core.errors import DataError
from calibkit.io.iso_log import IsoLog, read_iso_log, sniff_iso_log
from calibkit.core.iso9283.conditions import RATED_LOAD_KG, Condition
from calibkit.steps.validate.cube import CubePlan
from calibkit.steps.validate.measured import PathTest, PoseTest

POINTS = [f"P{k + 1}" for k in range(5)]
SETTLING_BAND_M = 50e-6


def _base(log: IsoLog, inst2base) -> np.ndarray:
    Y = np.asarray(inst2base, float)
    return log.points @ Y[:3, :3].T + Y[:3, 3]


def _rows(log: IsoLog, mask=None):
    return np.ones(len(log.point), bool) if mask is None else mask


def point_commands(log: IsoLog, model, t_smr) -> tuple[np.ndarray, np.ndarray | None]:
    """Commanded target positions of P1..P5 (5, 3) m and their joint targets (5, n) or None,
    from a pose log: its ``command_*`` columns, else the nominal FK of its joint targets with the
    target offset ``t_smr`` (m, tool frame)."""
    cmd, q = np.full((5, 3), np.nan), None
    if log.target_q is not None:
        q = np.full((5, log.target_q.shape[1]), np.nan)
    for k, p in enumerate(POINTS):
        m = log.point == p
        if not m.any():
            raise DataError(f"The pose log has no row of {p}.", where=log.source,
                            fix="Log the five test poses P1 … P5 of every cycle.")
        if q is not None:
            q[k] = log.target_q[np.flatnonzero(m)[0]]
        if log.command is not None:
            cmd[k] = log.command[m].mean(axis=0)
        elif q is not None:
            T = model.fk(q[k][None])[0]
            cmd[k] = T[:3, :3] @ t_smr + T[:3, 3]
        else:
            raise DataError("The pose log has neither commanded positions nor joint targets.",
                            where=log.source, fix="Add command_x/y/z (mm) or target_q_* (rad).")
    return cmd, q


def plan_from_log(log: IsoLog, model, t_smr) -> CubePlan:
    """The test cube as run, rebuilt from a "before" pose log (nominal joint targets).

    The tool poses of P1..P5 are the nominal FK of the joint targets (their command poses);
    P1 is the centre and P2..P5 sit at 10 % of the diagonal from C1, C2, C7, C8, which fixes
    the corners, the side and the cube's axes. Without joint targets the cube is built on the
    commanded target positions (orientation unknown: identity).
    """
    cmd, q = point_commands(log, model, t_smr)
    if q is not None and np.isfinite(q).all():
        T = model.fk(q)
    else:
        T = np.tile(np.eye(4), (5, 1, 1))
        T[:, :3, 3] = cmd
        q = np.zeros((5, model.n_joints))
    P = T[:, :3, 3]
    c = P[0]
    C1, C2, C7, C8 = ((P[k] - 0.2 * c) / 0.8 for k in (1, 2, 3, 4))
    side = float(np.linalg.norm(C2 - C1))
    x = (C2 - C1) / side
    d = (C8 - C1) / side
    n = np.cross(x, d)
    n /= np.linalg.norm(n)
    for s in (1.0, -1.0):
        y, z = (d + s * np.sqrt(2) * n) / 2, (d - s * np.sqrt(2) * n) / 2
        A = np.column_stack([x, y, z])
        if np.linalg.det(A) > 0:
            break
    U, _, Vt = np.linalg.svd(A)
    A = U @ Vt
    R = T[0, :3, :3]
    U, _, Vt = np.linalg.svd(R)
    cube = iso9283.TestCube(c, side, U @ Vt, A)
    lo, hi = cube.corners.min(axis=0), cube.corners.max(axis=0)
    return CubePlan(cube, cube.poses(), q, None, np.array([lo, hi]))


def _attained(log: IsoLog, pts, mask) -> np.ndarray:
    cyc = np.unique(log.cycle[mask])
    att = np.full((len(cyc), 5, 3), np.nan)
    for i in np.flatnonzero(mask):
        att[np.searchsorted(cyc, log.cycle[i]), POINTS.index(log.point[i])] = pts[i]
    return att


def pose_tests(before: IsoLog, after: IsoLog, inst2base, model, t_smr,
               rated_load_kg: float) -> list:
    """(PoseTest before, PoseTest after) per test condition, in the order logged (the first
    is the reference)."""
    cmd, q_b = point_commands(before, model, t_smr)
    _, q_a = point_commands(after, model, t_smr) if after.target_q is not None else (None, None)
    out = []
    conds = []
    for lp, sp in zip(before.load_pct, before.speed_pct):
        if (lp, sp) not in conds:
            conds.append((lp, sp))
    for lp, sp in conds:
        tests = []
        for which, log, q in (("before", before, q_b), ("after", after, q_a)):
            m = (log.load_pct == lp) & (log.speed_pct == sp)
            if not m.any():
                raise DataError(f"The {which} pose log has no rows at {lp:g} % load, "
                                f"{sp:g} % speed.", where=log.source,
                                fix="Run the same test conditions before and after.")
            load = (float(np.nanmean(log.load_kg[m])) if log.load_kg is not None
                    else rated_load_kg * lp / 100.0)
            tests.append(PoseTest(which, Condition(lp / 100.0, sp / 100.0), load,
                                  _attained(log, _base(log, inst2base), m), cmd,
                                  np.zeros((5, 0)) if q is None else q))
        out.append(tuple(tests))
    return out


def vap(log: IsoLog, inst2base) -> dict:
    """vAP_p (§7.3) per point of a vAP log: ``{point: {"vAP_p", "barycentres"}}``."""
    pts = _base(log, inst2base)
    out = {}
    for p in dict.fromkeys(log.point):
        groups = [pts[(log.point == p) & (log.approach == a)] for a in "xyz"]
        v = iso9283.multidirectional_pose_accuracy_variation_vap(groups)
        out[p] = {"vAP_p": v["vAP_p"], "barycentres": v["barycentres"]}
    return out


def settling(log: IsoLog, inst2base, band: float = SETTLING_BAND_M) -> dict:
    """Stabilisation time (§7.5) and overshoot (§7.6) per speed of a settling log (one move
    into P1 per cycle, streamed at the tracker's rate): ``{condition label: {...}}``."""
    pts = _base(log, inst2base)
    out = {}
    for sp in dict.fromkeys(log.speed_pct.tolist()):
        rows, records = [], []
        for c in np.unique(log.cycle[log.speed_pct == sp]):
            m = (log.speed_pct == sp) & (log.cycle == c)
            t, p, inpos = log.time[m], pts[m], log.in_position[m]
            if not inpos.any():
                raise DataError(f"Settling cycle {c} has no in-position sample.",
                                where=log.source, fix="Mark the controller's in-position "
                                                      "instant (in_position = 1 from then).")
            t_att = float(t[np.argmax(inpos)])
            st = iso9283.pose_stabilization_time(t, p, band, t_attained=t_att)
            ov = iso9283.pose_overshoot(t, p, band, final=st["final"])
            peak = float(np.nanmax(np.linalg.norm(p[t >= t_att] - st["final"], axis=1)))
            rows.append((st["time_s"], ov["OV"], peak))
            records.append({"t": t, "points": p, "t_attained": t_att})
        arr = np.array(rows)
        lp = float(log.load_pct[log.speed_pct == sp][0])
        out[Condition(lp / 100.0, sp / 100.0).label] = {
            "stabilization_time_s": float(arr[:, 0].mean()), "overshoot_m": float(arr[:, 1].mean()),
            "peak_after_m": float(arr[:, 2].mean()), "per_cycle": arr, "band_m": band,
            "records": records}
    return out


def paths(log: IsoLog, inst2base, which: str) -> dict:
    """PathTest per path of a path log (§8.2, §8.3): the commanded path is the first cycle's
    commanded samples; the circles are closed."""
    pts = _base(log, inst2base)
    out = {}
    for name in dict.fromkeys(log.path):
        m = log.path == name
        cycles = np.unique(log.cycle[m])
        first = m & (log.cycle == cycles[0])
        order = np.argsort(log.time[first], kind="stable")
        cmd = log.command[first][order]
        att = []
        for c in cycles:
            mc = m & (log.cycle == c)
            att.append(pts[mc][np.argsort(log.time[mc], kind="stable")])
        out[name] = PathTest(name, which, cmd, att, name.startswith("circle"))
    return out


def drift(log: IsoLog, inst2base, command_p1) -> dict:
    """dAP and dRP (§7.7) at P1 from a drift log: groups of cycles, timed by their first row."""
    pts = _base(log, inst2base)
    m = log.point == "P1"
    groups, times = [], []
    t0 = float(log.time.min())
    for g in np.unique(log.df["group"].to_numpy(int)) if "group" in log.df.columns else []:
        mg = log.df["group"].to_numpy(int) == g
        times.append(float(log.time[mg].min()) - t0)
        groups.append(pts[mg & m])
    if not groups:
        raise DataError("A drift log needs a 'group' column (the groups of cycles measured "
                        "every interval).", where=log.source, fix="Number the groups 1, 2, …")
    d = iso9283.drift_of_pose_characteristics(times, groups, command_p1)
    return {**d, "interval_s": float(np.median(np.diff(times))) if len(times) > 1 else 0.0,
            "n_per_group": int(np.median([len(g) for g in groups]))}


def logs_by_role(files, kind: str) -> dict:
    """{role: IsoLog} of the latest file of each role of ``kind`` (role from the import, else
    from the file's header)."""
    from calibkit import inputs

    out = {}
    for name in inputs.inputs(files.cell, files.step, kind):
        path = files.cell.path / "raw" / name
        role = files.cell.raw_info(name).get("role")
        log = read_iso_log(path)
        out[role or log.run or "after"] = log
    return out


def is_ipa(path) -> bool:
    """True for an IPA series export (``measurements_*.csv``: ``;`` and ``measurement_x``)."""
    with open(path, encoding="utf-8-sig", errors="replace") as f:
        head = f.readline()
    return ";" in head and "measurement_x" in head and "Goal x" in head


def read_pose_test(path):
    """Reader of the ``pose_test`` kind: a calibkit ISO 9283 pose log, or the IPA ISO-cube
    series (``measurements_iso_cubes_*.csv``, :func:`calibkit.io.read_ipa`)."""
    if not sniff_iso_log(path) and is_ipa(path):
        from calibkit.io import read_ipa

        return read_ipa(path)
    return read_iso_log(path, "pose")


def validation_run(files, source, model, rated_load_kg: float | None = None, instrument_sigma=None):
    """The ValidationRun of the stored logs.

    Parameters
    ----------
    files : calibkit.workflow.acquire.StepFiles
    source : IdentificationSource
        The calibration under test (04_identify).
    model : KinematicModel
        The nominal model.

    Returns
    -------
    ValidationRun
    """
    from calibkit import inputs
    from calibkit.steps.validate.result import ValidationRun, instrument_sigma as sigma_of

    cell = files.cell
    res = source.result
    Y, t_smr = res.instrument2base, np.asarray(res.target2tool, float)[0]
    rated = float(RATED_LOAD_KG.get(model.name, 0.0) if rated_load_kg is None else rated_load_kg)
    iso, ipa = {}, []
    for name in inputs.inputs(cell, files.step, "pose_test"):
        path = cell.path / "raw" / name
        if is_ipa(path) and not sniff_iso_log(path):
            ipa.append(path)
        else:
            log = read_iso_log(path, "pose")
            iso[cell.raw_info(name).get("role") or log.run or "after"] = log
    run = None
    if iso:
        if set(iso) != {"before", "after"}:
            raise DataError(f"Pose test logs of run(s) {sorted(iso)} only: the validation needs "
                            "a 'before' (nominal targets) and an 'after' (calibrated) run.",
                            where=str(cell.path / "raw" / files.step / "pose_test"),
                            fix="Import both: `calibkit import CELL validate FILE --kind "
                                "pose_test --role before|after`.")
        plan = plan_from_log(iso["before"], model, t_smr)
        run = ValidationRun(source, plan, rated,
                            instrument_sigma_m=sigma_of(cell, plan, Y))
        run.pose_tests = pose_tests(iso["before"], iso["after"], Y, model, t_smr, rated)
        v = logs_by_role(files, "vap_test")
        if v:
            run.vap = {w: vap(lg, Y) for w, lg in v.items()}
        s = logs_by_role(files, "settling_test")
        if s:
            run.settling = settling(s.get("after", next(iter(s.values()))), Y)
        p = logs_by_role(files, "path_test")
        if p:
            per = {w: paths(lg, Y, w) for w, lg in p.items()}
            run.paths = {n: {w: per[w][n] for w in per if n in per[w]}
                         for n in per[next(iter(per))]}
        dr = logs_by_role(files, "drift_test")
        if dr:
            run.drift = {w: {**drift(lg, Y, run.reference[0].commanded[0]), "which": w}
                         for w, lg in dr.items()}
    if ipa:
        from calibkit.io import read_ipa
        from calibkit.steps.validate.ipa_cubes import ipa_iso_cubes

        raw, ms = read_ipa(ipa[-1])
        real = {**ipa_iso_cubes(raw, ms, model, calibrated=res), "source": ipa[-1].name,
                "calibration": f"the cell's 04_identify ({res.level})", "q": ms.q}
        if run is None:
            run = ValidationRun(source, None, rated)
        run.real_data = real
    if run is None:
        raise DataError("No pose test in raw/08_validate/pose_test/.", where=str(cell.path),
                        fix="Import the before and after pose test logs.")
    return run
