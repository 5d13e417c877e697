"""Virtual operator of step 05_tcp_frames: touches, jogs, the rotate check and the frames.

Plays the engineer on the virtual cell: reads the step's touch plan
(``steps/05_tcp_frames/touch_plan.csv``), jogs the *true* robot
(:class:`calibkit.sim.touch.TouchOperator`) until the *true* tip touches the pin from each planned
orientation and logs the controller's joint readings; does the XYZ+X+Z jogs; computes the TCP as
the engineer would (the step's own fit) and runs the step's rotate-about-TCP programmes
(``rotate_about_tcp.csv``, ``rotate_about_wrong_tcp.csv``) with a tracker SMR at the tip; measures
the cell's reference nests with the tracker and writes the drawing's nest coordinates; measures
the SMR on the flange at random poses; touches the table marks, a fixture's marks and features,
knocks the fixture and touches them again. Everything is stored as the files a real cell exports
(``docs/formats/05_tcp_frames.md``); no truth goes into them.

:func:`effective_truth` (tests only) and :func:`write_sample` (``sample_data/05_tcp_frames``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from calibkit.core import se3
from calibkit.inputs import store_input
from calibkit.io.joint_readings import write_joint_readings
from calibkit.io.points import write_points

STEP = "05_tcp_frames"
NEST_NAMES = ("table_origin", "table_x", "table_xy", "N1", "N2", "N3", "N4")
#: The fixture of the demonstration: near the pin, turned 15°; knocked by 10 mm and 1°.
FIXTURE_OFFSET = (-0.15, -0.10, -0.18)
FIXTURE_YAW_DEG = 15.0
MOVE = {"shift": (0.010, 0.0, 0.0), "angle_deg": 1.0}


def _scene(cell, jog_sigma_mm=0.05, tool_xyz_mm=None, tool_rpy_deg=None):
    from calibkit.workflow.virtual.collect import open_plain as virtual_cell
    from calibkit.sim.tool import true_tool
    from calibkit.sim.touch import TouchOperator
    from calibkit.steps.tcp_frames import model_for_cell

    vc = virtual_cell(cell)
    vc.warm_up(2 * 3600.0)
    tool = true_tool(cell.virtual_seed)
    xyz = tool["tcp_xyz_mm"] if tool_xyz_mm is None else tool_xyz_mm
    rpy = tool["tcp_rpy_deg"] if tool_rpy_deg is None else tool_rpy_deg
    T = se3.matrix_from_xyz_rpy(np.array(xyz, float) / 1e3, np.radians(rpy))
    cm = model_for_cell(cell)
    return vc, cm, TouchOperator(vc, T, cm, jog_sigma=jog_sigma_mm / 1e3)


def _plan(cell):
    from calibkit.core.errors import CalibkitError
    from calibkit.steps.tcp_frames import step

    try:
        return step.read_touch_plan(cell.step_dir(STEP) / step.PLAN)
    except CalibkitError:
        return step.write_touch_plan(cell)


def teach_wobj(operator, fixture, tcp2flange, rotation=None, point_sigma=None,
               name="wobj2base"):
    """Touch a fixture's three marks; the 3-point frame of the points the controller computes."""
    from calibkit.core.frames import frame_from_3_points
    from calibkit.sim.touch import TOOL_DOWN

    R = TOOL_DOWN if rotation is None else np.asarray(rotation, float)
    q = operator.touch_points(fixture.marks_in_base(), R)
    P = operator.controller_points(q, tcp2flange)
    if point_sigma is None:
        acc = (operator.model.accuracy_mm or 0.0) * 1e-3 / np.sqrt(3)
        point_sigma = float(np.hypot(operator.jog_sigma, acc))
    return frame_from_3_points(P[0], P[1], P[2], name, point_sigma=point_sigma, up=(0, 0, 1))


def portability(operator, fixture, moved, tcp2flange, rotation=None) -> dict:
    """:func:`calibkit.core.frames.portability_check` against the truth (where the true tip lands)."""
    from calibkit.core.frames import portability_check
    from calibkit.sim.touch import TOOL_DOWN

    X = np.asarray(tcp2flange, float)
    R = TOOL_DOWN if rotation is None else np.asarray(rotation, float)
    return portability_check(
        lambda f: teach_wobj(operator, f, X, R),
        lambda P: operator.controller_points(operator.touch_points(P, R), X),
        lambda P: operator.land(P, R, X), fixture, moved)


def _store_joints(cell, kind, name, q, names, text, comment, role=None):
    with tempfile.TemporaryDirectory() as d:
        p = write_joint_readings(Path(d) / name, q, names, text=text, comment=comment)
        return store_input(cell, STEP, kind, p.read_bytes(), name, role=role)


def _store_ms(cell, kind, name, q, points, joint_names, role=None, std=None):
    from calibkit.io.readers import write_calibkit_csv
    from calibkit.core.measurements import MeasurementSet

    ms = MeasurementSet(list(joint_names), np.asarray(q, float),
                        np.asarray(points, float).reshape(len(q), 1, 3),
                        point_std=None if std is None else np.asarray(std).reshape(len(q), 1),
                        pose_ids=np.arange(len(q)))
    with tempfile.TemporaryDirectory() as d:
        p = write_calibkit_csv(ms, Path(d) / name)
        return store_input(cell, STEP, kind, p.read_bytes(), name, role=role)


def produce(cell, jog_sigma_mm: float = 0.05, n_tracker_poses: int | None = None,
            tool_xyz_mm=None, tool_rpy_deg=None, frames: bool = True, **_ignored) -> list[str]:
    """Do the step's measurements on the virtual cell and store the files; the raw names.

    Parameters
    ----------
    jog_sigma_mm : float
        The operator's jog accuracy, σ per axis, mm.
    n_tracker_poses : int, optional
        Robot poses for the base registration (default 20; 8 in smoke mode).
    tool_xyz_mm, tool_rpy_deg : (3,), optional
        The tool really mounted (default: the virtual cell's tool).
    frames : bool
        Also the tracker nests, base poses and frame touches.
    """
    from calibkit.workflow.notebook import smoke_mode
    from calibkit.sim.touch import VirtualFixture, VirtualWorld
    from calibkit.steps.tcp_frames import step

    vc, cm, op = _scene(cell, jog_sigma_mm, tool_xyz_mm, tool_rpy_deg)
    names = cm.model.joint_names
    plan = _plan(cell)
    point = op.default_point()
    stored = []
    q_touch = op.touches(point, plan.rotations)
    stored.append(_store_joints(cell, "touches", "tcp_touches.csv", q_touch, names,
                                {"label": plan.labels},
                                "TCP touches: the tool tip on the fixed pin; controller joint "
                                "readings"))
    el = op.elongator_poses(point, plan.rotations[0], distance=plan.elongator)
    stored.append(_store_joints(cell, "orientation", "tcp_orientation.csv",
                                np.array([el[k] for k in ("reference", "z", "x")]), names,
                                {"label": ["reference", "z", "x"]},
                                f"XYZ+X+Z: the pin on the tool's +Z / +X axis "
                                f"{plan.elongator * 1e3:g} mm away"))
    fit, _ = step.fit_touches(cm, cell.path / "raw" / stored[0], jog_sigma_mm / 1e3)
    paths = step.write_rotate_plans(cell, cm, q_touch[0], fit.tcp2flange, plan.sweep_angle_deg,
                                    plan.wrong_offset)
    for role, p in paths.items():
        q_cmd = step.read_joint_plan(p, cm)
        tips = op.measure_tip(q_cmd)
        stored.append(_store_ms(cell, "rotate_check", f"rotate_check_{role}.csv", q_cmd, tips,
                                names, role=role))
    if not frames:
        return stored
    world = VirtualWorld.default(np.random.default_rng([cell.virtual_seed, 5]), work_point=point)
    nests = world.measure_nests(vc.tracker)
    with tempfile.TemporaryDirectory() as d:
        p = write_points(Path(d) / "nests_tracker.csv", NEST_NAMES, nests,
                         comment="laser tracker: reference nests, tracker frame, mm")
        stored.append(store_input(cell, STEP, "nests_tracker", p.read_bytes(), p.name))
        p = write_points(Path(d) / "nests_world.csv", NEST_NAMES, world.nests_world,
                         comment="cell drawing: reference nests, world frame, mm", decimals=1)
        stored.append(store_input(cell, STEP, "nests_world", p.read_bytes(), p.name))
        n = n_tracker_poses or (8 if smoke_mode() else 20)
        df = vc.measure_poses(vc.random_reachable_poses(n))
        p = vc.to_csv(df, Path(d) / "base_poses.csv")
        stored.append(store_input(cell, STEP, "base_poses", p.read_bytes(), p.name))
    R0 = plan.rotations[0]
    fixture = VirtualFixture(se3.trans(point + np.array(FIXTURE_OFFSET))
                             @ se3.rot_z(np.radians(FIXTURE_YAW_DEG)))
    moved = fixture.moved(**MOVE)
    groups = [("table", ["origin", "x", "xy"], world.nests_in_base()[:3]),
              ("wobj", ["origin", "x", "xy"], fixture.marks_in_base()),
              ("features", [f"F{k + 1}" for k in range(len(fixture.features))],
               fixture.features_in_base()),
              ("wobj_moved", ["origin", "x", "xy"], moved.marks_in_base()),
              ("features_moved", [f"F{k + 1}" for k in range(len(moved.features))],
               moved.features_in_base())]
    fr, pt, qs = [], [], []
    for frame, labels, P in groups:
        qs.append(op.touch_points(P, R0))
        fr += [frame] * len(labels)
        pt += labels
    stored.append(_store_joints(cell, "frame_points", "frame_points.csv", np.vstack(qs), names,
                                {"frame": fr, "point": pt},
                                "touched frame points: table marks, work object, features, after "
                                "the fixture moved"))
    return stored


def effective_truth(cell, n: int = 8) -> dict:
    """The true TCP as the cell's controller model sees it (tests only: reads the truth).

    :meth:`calibkit.sim.touch.TouchOperator.effective_truth` at 8 orientations other than the
    touches', on the default pin of the virtual cell of ``cell``'s seed.
    """
    from calibkit.steps.tcp_frames import touch_orientations

    _, _, op = _scene(cell)
    point = op.default_point()
    R = touch_orientations(n, tilt_deg=35, spin_deg=140, rng=np.random.default_rng(1))
    return op.effective_truth(point, R)


def write_sample(out_dir, seed: int = 7) -> list[Path]:
    """Regenerate ``sample_data/05_tcp_frames``: the files of a virtual ur10e cell (``seed``),
    nominal model, smoke-size base registration; the paths written."""
    import shutil

    from calibkit.cell import Cell

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as d:
        cell = Cell.create(Path(d) / "cell", robot="ur10e", virtual_seed=seed)
        names = produce(cell, n_tracker_poses=12)
        written = []
        for nm in names:
            dst = out / Path(nm).name
            shutil.copyfile(cell.path / "raw" / nm, dst)
            written.append(dst)
        shutil.copyfile(cell.step_dir(STEP) / "touch_plan.csv", out / "touch_plan.csv")
        written.append(out / "touch_plan.csv")
    return written
