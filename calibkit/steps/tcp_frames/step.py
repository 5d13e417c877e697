"""Step 05_tcp_frames on files: the touch plan, the rotate-about-TCP programmes, and the run.

The step reads only ``raw/05_tcp_frames/`` (:mod:`calibkit.steps.tcp_frames.inputs`), whoever wrote it (a
real controller's and tracker's exports, or the virtual operator). It writes the programmes a
controller runs to ``steps/05_tcp_frames/``:

- ``touch_plan.csv`` — the tool orientations to touch the pin from (TCP orientation in base as a
  rotation vector, rad, as in a UR pose ``p[x, y, z, rx, ry, rz]``), and the orientation jogs;
- ``rotate_about_tcp.csv`` / ``rotate_about_wrong_tcp.csv`` — joint positions (rad) that
  reorient the tool about the fitted TCP (and about a deliberately wrong one) at the first
  touch: run them with a tracker SMR nested at the tip and import the measurement.

:func:`run` fits everything the files allow and says what is missing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core import frames
from calibkit.core import se3
from calibkit.core.errors import CalibkitError, DataError
from calibkit.io.joint_readings import read_joint_readings, write_joint_readings
from calibkit.steps.tcp_frames.cad import tcp_from_cad, touch_check
from calibkit.controller import ControllerModel, model_for_cell
from calibkit.steps.tcp_frames.inputs import STEP
from calibkit.steps.tcp_frames.orientation import tcp_orientation
from calibkit.steps.tcp_frames.position import tcp_from_joints
from calibkit.steps.tcp_frames.result import result_record, tcp_frame
from calibkit.steps.tcp_frames.rotate import rotate_about_tcp_poses, tip_sweep
from calibkit.steps.tcp_frames.touches import touch_orientations

__all__ = ["TouchPlan", "write_touch_plan", "read_touch_plan", "write_rotate_plans",
           "read_joint_plan", "fit_touches", "run", "frames_table", "spin_only_refusal",
           "TABLE_MARKS", "WRONG_ROLE"]

PLAN = "touch_plan.csv"
ROTATE = {"fitted": "rotate_about_tcp.csv", "wrong": "rotate_about_wrong_tcp.csv"}
WRONG_ROLE = "wrong"
#: Names of the table's three marks in the drawing and the tracker export (origin, +X, +XY).
TABLE_MARKS = ("table_origin", "table_x", "table_xy")


@dataclass
class TouchPlan:
    """The touch plan: TCP orientations (N, 3, 3) in base, labels, the orientation jog distance
    (m), the rotate-about-TCP angle (deg) and the deliberately wrong TCP offset (m)."""

    rotations: np.ndarray
    labels: list
    elongator: float
    sweep_angle_deg: float
    wrong_offset: np.ndarray
    path: Path | None = None


def write_touch_plan(cell, n_touches: int = 6, tilt_deg: float = 45.0,
                     elongator_mm: float = 150.0, sweep_angle_deg: float = 20.0,
                     wrong_tcp_offset_mm=(1.0, 0.0, 2.0)) -> TouchPlan:
    """Write ``steps/05_tcp_frames/touch_plan.csv`` (the orientations to touch from).

    Rows ``T1…TN`` (kind ``touch``): the TCP orientation in base as a rotation vector
    ``rx, ry, rz`` (rad) and its tilt from vertical; rows ``reference``, ``z``, ``x`` (kind
    ``orientation``): the reference orientation, and how far (``offset_mm``) to jog the tool
    without reorienting until the pin lies on its +Z / +X axis. Comment lines carry the
    rotate-about-TCP angle and the wrong TCP offset of the check.
    """
    R = touch_orientations(n_touches, tilt_deg=tilt_deg)
    labels = [f"T{k + 1}" for k in range(n_touches)]
    rv = Rotation.from_matrix(R).as_rotvec()
    down = np.array([0.0, 0.0, -1.0])
    tilt = np.degrees(np.arccos(np.clip(R[:, :, 2] @ down, -1, 1)))
    path = cell.step_dir(STEP) / PLAN
    w = np.asarray(wrong_tcp_offset_mm, float).reshape(3)
    lines = ["# calibkit touch plan: TCP orientations in base (rotation vector rx, ry, rz, rad)",
             f"# sweep_angle_deg: {sweep_angle_deg:g}",
             "# wrong_tcp_offset_mm: " + " ".join(f"{v:g}" for v in w),
             "label,kind,rx,ry,rz,tilt_deg,offset_mm"]
    for lab, v, t in zip(labels, rv, tilt):
        lines.append(f"{lab},touch,{v[0]:.9f},{v[1]:.9f},{v[2]:.9f},{t:.2f},0")
    for lab, off in (("reference", 0.0), ("z", elongator_mm), ("x", elongator_mm)):
        v = rv[0]
        lines.append(f"{lab},orientation,{v[0]:.9f},{v[1]:.9f},{v[2]:.9f},{tilt[0]:.2f},{off:g}")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return read_touch_plan(path)


def read_touch_plan(path) -> TouchPlan:
    """Read a touch plan written by :func:`write_touch_plan`."""
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise CalibkitError("No touch plan.", where=str(path),
                            fix="run the plan cell of notebook 05 (tcp.step.write_touch_plan).")
    meta = {}
    for ln in path.read_text(encoding="utf-8").splitlines():
        if ln.startswith("#") and ":" in ln:
            k, v = ln.lstrip("# ").split(":", 1)
            meta[k.strip()] = v.strip()
    df = pd.read_csv(path, comment="#")
    t = df[df["kind"] == "touch"]
    o = df[df["kind"] == "orientation"].set_index("label")
    R = Rotation.from_rotvec(t[["rx", "ry", "rz"]].to_numpy(float)).as_matrix()
    return TouchPlan(R, t["label"].tolist(), float(o.loc["z", "offset_mm"]) / 1e3,
                     float(meta.get("sweep_angle_deg", 20.0)),
                     np.array(meta.get("wrong_tcp_offset_mm", "1 0 2").split(), float) / 1e3,
                     path)


def write_rotate_plans(cell, model: ControllerModel, q_ref, tcp2flange, angle_deg: float,
                       wrong_offset) -> dict:
    """Write the rotate-about-TCP programmes (joint positions, rad) for the fitted TCP and for a
    TCP ``wrong_offset`` (m, TCP frame) off it; the paths by role (``fitted``, ``wrong``)."""
    out = {}
    wrong = np.asarray(tcp2flange, float) @ se3.trans(np.asarray(wrong_offset, float))
    for role, X in (("fitted", tcp2flange), (WRONG_ROLE, wrong)):
        q, _ = rotate_about_tcp_poses(model, q_ref, X, angle_deg=angle_deg)
        labels = ["reference"] + [f"{s}{a}" for a in "xyz" for s in ("+", "-")]
        out[role] = write_joint_readings(
            cell.step_dir(STEP) / ROTATE[role], q, model.model.joint_names,
            text={"label": labels},
            comment=f"rotate about the {'fitted' if role == 'fitted' else 'deliberately wrong'} "
                    f"TCP by ±{angle_deg:g}° about x, y, z; joint positions to run (movej)")
    return out


def read_joint_plan(path, model) -> np.ndarray:
    """Joint positions (M, n) of a programme written by :func:`write_rotate_plans`."""
    return read_joint_readings(path, model.model.joint_names, model.model.joint_types).q


def _joints(cell, model, path, **kw):
    return read_joint_readings(path, model.model.joint_names, model.model.joint_types, **kw)


def fit_touches(model: ControllerModel, path, jog_sigma: float = 0.05e-3):
    """The N-point TCP from a touches file; (TcpResult, joint readings (N, n))."""
    r = read_joint_readings(path, model.model.joint_names, model.model.joint_types,
                            min_rows=4, what="TCP touches")
    return tcp_from_joints(model, r.q, touch_sigma=jog_sigma, labels=r.labels), r.q


def spin_only_refusal(model: ControllerModel, q_ref, fit) -> str:
    """What a refusal looks like: four touches that only turn the tool about its own axis (flange
    poses made from the first touch, turned about the fitted TCP's z), fitted; the message."""
    F0 = model.flange2base(np.atleast_2d(q_ref))[0]
    X = fit.tcp2flange
    F = np.array([F0 @ X @ se3.rot_z(a) @ se3.inverse(X) for a in np.radians([0, 70, 140, 210])])
    from calibkit.steps.tcp_frames.position import tcp_from_touches

    try:
        tcp_from_touches(F)
    except CalibkitError as e:
        return str(e)
    return "not refused"


def frames_table(fs: dict):
    """One row per frame estimate: xyz, rpy, σ, RMS, method."""
    import pandas as pd

    return pd.DataFrame({k: f.to_dict() for k, f in fs.items()}).T[
        ["xyz_m", "rpy_rad", "std_mm", "std_deg", "rms_mm", "method"]]


def _table2world(P: np.ndarray) -> np.ndarray:
    o, x, y = P
    ex = (x - o) / np.linalg.norm(x - o)
    ez = np.cross(ex, y - o)
    ez /= np.linalg.norm(ez)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([ex, np.cross(ez, ex), ez])
    T[:3, 3] = o
    return T


def _tracker_sigma(cell, range_m: float = 3.0) -> float:
    from calibkit.cell_config import instrument_sigma_m

    return instrument_sigma_m(cell, range_m, STEP)


def _frame_groups(r) -> dict:
    """frame name -> (point names, (k, n) joint readings)."""
    fr, pt = r.text["frame"], r.text["point"]
    out: dict = {}
    for k, (f, p) in enumerate(zip(fr, pt)):
        out.setdefault(f, ([], []))
        out[f][0].append(p)
        out[f][1].append(r.q[k])
    return {f: (names, np.array(q)) for f, (names, q) in out.items()}


def _three(group, frame, where):
    names, q = group
    idx = []
    for p in ("origin", "x", "xy"):
        if p not in names:
            raise DataError(f"Frame {frame!r} has no point {p!r} (has {names}).", where=where,
                            fix="touch the origin, a point on +X and a point in the +XY plane.")
        idx.append(names.index(p))
    return q[idx]


def run(cell, files, *, jog_sigma_mm: float = 0.05, cad_xyz_mm=None, cad_rpy_deg=None,
        nest_cad_tol_mm: float = 0.02, parameters: dict | None = None) -> dict:
    """Step 05 on the cell's files: TCP, orientation, CAD check, rotate check, frames, chain.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    files : calibkit.workflow.acquire.StepFiles
    jog_sigma_mm : float
        The operator's jog accuracy (σ per axis), mm.
    cad_xyz_mm, cad_rpy_deg : (3,) array_like, optional
        The drawing's TCP (default: cell.yaml ``tool:``).
    nest_cad_tol_mm : float
        σ per axis of the reference nests' manufacturing error against the drawing, mm.

    Returns
    -------
    dict
        ``model``, ``plan``, ``fit``, ``q_touch``, ``orientation``, ``cad_check``, ``sweep`` /
        ``sweep_wrong`` (None until measured), ``frames`` (dict of FrameEstimate), ``budget``,
        ``portability``, ``unit_check`` (the refusal of a drawing pasted in mm), ``notes``
        (what is missing and how to get it), ``frame_poses`` (for the 3D view) and ``record``
        (for ``cell.write_result``).
    """
    cm = model_for_cell(cell)
    jog = jog_sigma_mm / 1e3
    notes: list[str] = []
    out: dict = {"model": cm, "notes": notes}
    fit, q_touch = fit_touches(cm, files.latest("touches"), jog)
    out["q_touch"] = q_touch
    p_orient = files.latest("orientation")
    orientation = None
    if p_orient is not None:
        r = _joints(cell, cm, p_orient, min_rows=2, required_text=("label",))
        labs = [s.lower() for s in r.labels]
        F = {lab: cm.flange2base(r.q[labs.index(lab)][None])[0] for lab in set(labs)}
        orientation = tcp_orientation(fit, F["reference"], F["z"], F.get("x"), jog_sigma=jog)
        fit = fit.with_orientation(orientation)
    else:
        notes.append("no orientation jogs (XYZ+Z / XYZ+X+Z): the TCP has no orientation")
    out["fit"], out["orientation"] = fit, orientation
    if cad_xyz_mm is None or cad_rpy_deg is None:
        declared = cell.declared_tool(["tcp_xyz_mm", "tcp_rpy_deg"])
        cad_xyz_mm = declared["tcp_xyz_mm"] if cad_xyz_mm is None else cad_xyz_mm
        cad_rpy_deg = declared["tcp_rpy_deg"] if cad_rpy_deg is None else cad_rpy_deg
    out["cad_xyz_mm"], out["cad_rpy_deg"] = list(cad_xyz_mm), list(cad_rpy_deg)
    cad = tcp_from_cad(np.array(cad_xyz_mm, float) / 1e3, np.radians(cad_rpy_deg))
    out["cad_check"] = touch_check(cad, fit.flange2base, fitted=fit,
                                   tol=cell.tolerances["cad_tcp_tol_mm"] / 1e3)
    out["refusal"] = spin_only_refusal(cm, q_touch[0], fit)
    # rotate about TCP: the programmes, and the tracker's tips where measured
    try:
        plan = read_touch_plan(cell.step_dir(STEP) / PLAN)
    except CalibkitError:
        plan = write_touch_plan(cell, n_touches=len(q_touch))
    out["plan"] = plan
    out["rotate_plans"] = write_rotate_plans(cell, cm, q_touch[0], fit.tcp2flange,
                                             plan.sweep_angle_deg, plan.wrong_offset)
    sweeps = {}
    for role in ("fitted", WRONG_ROLE):
        p = files.latest("rotate_check", role=role)
        if p is None:
            continue
        from calibkit.inputs import kind

        _, ms = kind(STEP, "rotate_check").read(p)
        sweeps[role] = tip_sweep(ms.points[:, 0])
    out["sweep"], out["sweep_wrong"] = sweeps.get("fitted"), sweeps.get(WRONG_ROLE)
    if out["sweep_wrong"] is not None:
        out["sweep_wrong"]["tcp_offset_mm"] = float(np.linalg.norm(plan.wrong_offset) * 1e3)
    if out["sweep"] is None:
        notes.append(f"rotate-about-TCP not measured: run steps/{STEP}/{ROTATE['fitted']} with a "
                     f"tracker SMR at the tip and import it (--kind rotate_check --role fitted)")
    frames_out = _frames(cell, cm, files, fit, jog, nest_cad_tol_mm, out)
    out["frames"] = frames_out
    rec_frames = {k: v for k, v in frames_out.items()}
    params = {"jog_sigma_mm": jog_sigma_mm, "n_touches": int(len(q_touch)),
              "sweep_angle_deg": plan.sweep_angle_deg, **(parameters or {})}
    out["record"] = result_record(
        fit, model=cm, sweep=out["sweep"], sweep_wrong=out["sweep_wrong"],
        cad_check=out["cad_check"], frames=rec_frames, budget=out.get("budget"),
        portability=out.get("portability"), tolerances=cell.tolerances, parameters=params)
    out["record"]["data"]["notes"] = list(notes)
    out["record"]["data"]["inputs"] = {k: v for k, v in files.names.items() if v}
    return out


def _frames(cell, cm, files, fit, jog, nest_cad_tol_mm, out) -> dict:
    from calibkit.inputs import kind

    notes = out["notes"]
    fs: dict = {}
    p_nt, p_nw, p_bp = (files.latest(k) for k in ("nests_tracker", "nests_world", "base_poses"))
    world = None
    if p_nt is not None and p_nw is not None:
        nt = kind(STEP, "nests_tracker").read(p_nt)
        world = kind(STEP, "nests_world").read(p_nw)
        common = [n for n in world.names if n in nt.names]
        sigma = float(np.hypot(_tracker_sigma(cell), nest_cad_tol_mm / 1e3))
        src, dst = nt.get(common), world.get(common)
        fs["tracker2world"] = frames.register_points(src, dst, "tracker2world", sigma=sigma)
        try:  # the drawing's coordinates pasted as if they were m
            frames.register_points(src, dst * 1000, "tracker2world")
            out["unit_check"] = "not refused"
        except CalibkitError as e:
            out["unit_check"] = str(e)
    else:
        notes.append("no tracker nests / drawing coordinates: no base2world from the tracker")
    if p_bp is not None:
        _, ms = kind(STEP, "base_poses").read(p_bp)
        q = ms.q
        fs["tracker2base"] = frames.base_from_tracker(cm.flange2base(q), ms.points[:, 0])
        if cm.instrument2base is not None:
            out["tracker_vs_identify_mm"] = float(np.linalg.norm(
                fs["tracker2base"].T[:3, 3] - cm.instrument2base[:3, 3]) * 1e3)
        if "tracker2world" in fs:
            fs["base2world"] = fs["tracker2world"] @ fs["tracker2base"].inverse()
    robot_sigma = (cm.accuracy_mm / 1e3 if cm.accuracy_mm else
                   fs["tracker2base"].info["sigma_hat_m"] if "tracker2base" in fs else jog)
    point_sigma = float(np.hypot(jog, fs["tracker2base"].info["sigma_hat_m"])
                        if "tracker2base" in fs else np.hypot(jog, robot_sigma))
    p_fp = files.latest("frame_points")
    groups = {}
    if p_fp is not None:
        r = _joints(cell, cm, p_fp, min_rows=3, required_text=("frame", "point"))
        groups = _frame_groups(r)
    X = fit.tcp2flange

    def pts(q):
        return (cm.flange2base(q) @ X)[:, :3, 3]

    where = str(p_fp)
    if "table" in groups:
        fs["table2base"] = frames.frame_from_points_touched(
            pts(_three(groups["table"], "table", where)), "table2base",
            point_sigma=point_sigma, up=[0, 0, 1], ortho_tol_deg=0.5)
        if world is not None and all(m in world.names for m in TABLE_MARKS):
            t2w = frames.FrameEstimate("table2world", _table2world(world.get(TABLE_MARKS)))
            fs["base2world_3pt"] = t2w @ fs["table2base"].inverse()
    if "wobj" in groups:
        fs["wobj2base"] = frames.frame_from_points_touched(
            pts(_three(groups["wobj"], "wobj", where)), "wobj2base", point_sigma=point_sigma,
            up=[0, 0, 1])
    else:
        notes.append("no work-object touches (frame_points, frame 'wobj')")
    if "wobj2base" in fs and "features" in groups:
        w0 = fs["wobj2base"]
        taught = pts(groups["features"][1])
        inv0 = se3.inverse(w0.T)
        prog = taught @ inv0[:3, :3].T + inv0[:3, 3]
        out["program_wobj_m"] = prog
        target = se3.trans(prog[min(2, len(prog) - 1)]) @ se3.rot_x(np.pi)
        if "base2world" in fs:
            chain = frames.teaching_chain(fs["base2world"], w0, target, tcp_frame(fit),
                                          robot_sigma=robot_sigma)
            out["chain"] = chain
            out["budget"] = chain.budget()
        if "wobj_moved" in groups and "features_moved" in groups:
            w1 = frames.frame_from_points_touched(
                pts(_three(groups["wobj_moved"], "wobj_moved", where)), "wobj2base",
                point_sigma=point_sigma, up=[0, 0, 1])
            check = pts(groups["features_moved"][1])
            out["portability"] = frames.portability_from_touches(w0, w1, prog, taught, check)
    F0 = cm.flange2base(out["q_touch"][:1])[0]
    poses = {"tcp": F0 @ X}
    if "base2world" in fs:
        poses["world"] = fs["base2world"].inverse().T
    for k, nm in (("tracker2base", "tracker"), ("table2base", "table"), ("wobj2base", "wobj")):
        if k in fs:
            poses[nm] = fs[k].T
    out["frame_poses"] = poses
    return fs
