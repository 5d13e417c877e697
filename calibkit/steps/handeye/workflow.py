"""The hand-eye step on the cell's files: :func:`run_step` (what notebook 07 shows) and
:func:`write_step` (what Accept writes).

In order: the views from ``raw/07_handeye/`` (:func:`calibkit.steps.handeye.files.assemble`), the
board from ``cell.yaml`` (images only), detection and intrinsics (images only), the motion
diagnostics, the transform directions (stated by the file, or found from the data and
stated), then :func:`~calibkit.steps.handeye.step.calibrate_handeye`. The same code runs on image
sessions and on pose pairs (robot + board pose per view from other vision software).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.steps.handeye.config import board_for_cell, setup_for_cell
from calibkit.steps.handeye.conventions import check_conventions
from calibkit.steps.handeye.diagnostics import diagnose_motions, require_observable
from calibkit.steps.handeye.files import STEP, HandEyeViews, assemble
from calibkit.steps.handeye.refinement import robot_sigma_from_accuracy
from calibkit.steps.handeye.step import calibrate_handeye

__all__ = ["HandEyeRun", "run_step", "write_step"]


def _note(text: str):
    from IPython.display import Markdown

    return Markdown(text)


@dataclass
class HandEyeRun:
    """What the hand-eye step found on the cell's files (see :func:`run_step`)."""

    cell: object
    setup: str
    cm: object
    views: HandEyeViews
    board: object
    detections: list | None
    intr: object
    intrinsics: object
    target2cam: np.ndarray
    diag: object
    conv: object
    result: object
    statements: list = field(default_factory=list)
    next: object = None

    # ------------------------------------------------------------------ text and tables
    def text(self) -> str:
        """What was read and assumed (units, directions, model), one line each."""
        return "\n".join(self.statements)

    def detection_table(self):
        from calibkit.core import vision

        if self.detections is None:
            return _note("Pose pairs: the board poses come from the file (no images to detect).")
        return vision.detection_table(self.detections, self.board)

    def detections_figure(self, max_images: int = 8):
        from calibkit.steps.handeye import report as view

        if self.detections is None:
            return _note("No images in this session.")
        return view.plot_detections(self.views.images, self.detections, self.result,
                                    max_images=max_images)

    def intrinsics_table(self):
        if self.intr is not None:
            return self.intr.table()
        if self.intrinsics is not None:
            k = self.intrinsics
            return _note(f"Intrinsics from the imported file: {k.width}x{k.height} px, "
                         f"fx {k.fx:.2f}, fy {k.fy:.2f}, cx {k.cx:.2f}, cy {k.cy:.2f} px, "
                         f"distortion {np.round(k.dist_coeffs, 5).tolist()}.")
        return _note("Pose pairs: no camera model needed (the board poses are given).")

    def coverage_figure(self):
        from calibkit.steps.handeye import report as view

        if self.intr is None:
            return _note("No intrinsic calibration in this run (no images, or intrinsics "
                         "imported).")
        return view.plot_coverage(self.intr, self.result)

    def conventions_table(self):
        return self.conv.table

    def scene(self):
        """3-D view: the robot at the first view (when joint readings exist), the board and a
        camera at every view."""
        from calibkit import viz
        from calibkit.steps.handeye import report as view

        if self.views.q is not None and self.board is not None:
            return view.handeye_scene(self.cm.model, self.views.q, self.result, self.board)
        r = self.result
        scene = viz.Scene(f"hand-eye ({r.setup}): {r.X_name}")
        viz.add_frame(scene, "base", np.eye(4), scale=0.15)
        used = np.flatnonzero(r.used)
        F = self.views.flange2base
        for i in used:
            viz.add_frame(scene, f"flange/{i}", F[i], scale=0.05)
        if r.setup == "eye_in_hand":
            for i in used:
                viz.add_frame(scene, f"cameras/{i}", F[i] @ r.X, scale=0.04)
            viz.add_frame(scene, "target", r.Y, scale=0.08)
        else:
            viz.add_frame(scene, "camera", r.X, scale=0.1)
        scene.legend = [f"frames: base, flange at each view used ({len(used)}), "
                        f"{r.X_name} refined"]
        return scene

    def next_views(self, n: int = 20, top: int = 3):
        """Candidate poses ranked by how much one more view would shrink X's uncertainty
        (needs joint readings and images; None otherwise)."""
        from calibkit.steps.handeye.planning import plan_views, recommend_views

        if self.views.q is None or self.board is None or self.intrinsics is None:
            return None
        intr = self.result.refined.intrinsics or self.intrinsics
        cand = plan_views(self.cm.model, n, self.result.X, self.result.Y, self.board, intr,
                          self.setup, rng=np.random.default_rng(11), q_seed=self.views.q[0])
        self.next = recommend_views(self.result.refined, cand["flange2base"], self.board,
                                    intr, top=top)
        return self.next

    def verdicts(self) -> dict:
        _, data, _ = self.record()
        return {k: bool(v) for k, v in (data.get("verdicts") or {}).items()}

    def record(self):
        """(summary, data, arrays) for the cell (:meth:`HandEyeResult.to_record`)."""
        s, d, a = self.result.to_record(board=self.board, tolerances=self.cell.tolerances,
                                        next_views=self.next)
        d["inputs_read"] = list(self.statements)
        d["input_format"] = self.views.poses.format
        return s, d, a


def _statement_directions(conv, views: HandEyeViews, from_images: bool) -> tuple[bool, bool, list]:
    """Decide the inversions: stated directions are kept (a contradiction is an error), the
    unstated ones follow the data."""
    p = views.poses
    robot_stated = p.q is not None or p.robot_direction is not None
    board_stated = from_images or p.board_direction is not None
    out = []
    inv_f = inv_c = False
    if conv.shift:
        raise DataError(conv.message, where=views.poses.source,
                        fix="pair each image / board pose with its robot pose (by file name or "
                            "row) and import the pose file again.")
    if not conv.given_ok:
        if conv.invert_flange2base:
            if robot_stated:
                raise DataError(conv.message + " The file states flange2base (or gives joints).",
                                where=views.poses.source,
                                fix="check the file's robot pose columns and the setup "
                                    "(handeye.setup in cell.yaml).")
            inv_f = True
            out.append(f"robot poses are base2flange (found from the data: rotation-axis misfit "
                       f"{conv.table['axis_residual_deg'].iloc[0]:.2f}° as given, "
                       f"{conv.table.loc[conv.best, 'axis_residual_deg']:.2f}° inverted)")
        if conv.invert_target2cam:
            if board_stated:
                raise DataError(conv.message + " The board direction is stated (or the images "
                                "give target2cam).", where=views.poses.source,
                                fix="check the file's board pose columns and the setup.")
            inv_c = True
            out.append(f"board poses are cam2target (found from the data: rotation-axis misfit "
                       f"{conv.table['axis_residual_deg'].iloc[0]:.2f}° as given, "
                       f"{conv.table.loc[conv.best, 'axis_residual_deg']:.2f}° with {conv.best})")
    if not robot_stated and not inv_f:
        out.append("robot poses are flange2base (not stated; consistent with the data)")
    if not board_stated and not inv_c:
        out.append("board poses are target2cam (not stated; consistent with the data)")
    if conv.message and conv.given_ok:
        out.append(conv.message)
    return inv_f, inv_c, out


def run_step(cell, files, setup: str | None = None, robot_sigma=None,
             board_required: bool | None = None) -> HandEyeRun:
    """The hand-eye step on the files stored in ``raw/07_handeye/``.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    files : calibkit.workflow.acquire.StepFiles
    setup : {"eye_in_hand", "eye_to_hand"}, optional
        Default: ``cell.yaml`` ``handeye.setup``, else the pose file's format, else eye-in-hand.
    robot_sigma : (float, float), optional
        Robot pose error per axis (m, rad); default from the model's accuracy (04_identify).

    Returns
    -------
    HandEyeRun

    Raises
    ------
    CellError
        Images but no board in ``cell.yaml``.
    DataError
        Bad files, degenerate motions, directions contradicting the file, every solver failing.
    """
    from calibkit.core import vision
    from calibkit.controller import model_for_cell

    cm = model_for_cell(cell)
    views = assemble(files, cm.model)
    setup = setup_for_cell(cell, setup, views.poses.setup)
    said = [f"setup: {setup}"] + list(views.statements)
    if views.q is not None:
        said.append(f"robot model: {cm.source}" + (f" ({'; '.join(cm.notes)})" if cm.notes
                                                    else ""))
    if robot_sigma is None:
        robot_sigma = robot_sigma_from_accuracy(cm.accuracy_mm if views.q is not None else None)
    said.append(f"robot pose error assumed: {robot_sigma[0] * 1e3:.3f} mm, "
                f"{np.degrees(robot_sigma[1]):.4f}° per axis")
    board = board_for_cell(cell, required=views.images is not None or bool(board_required))
    if board is not None:
        said.append(f"board (cell.yaml handeye.board): {board.describe()}")
    dets = intr = None
    intrinsics = views.intrinsics
    if views.images is not None:
        dets = vision.detect_boards(views.images, board)
        if intrinsics is None:
            intr = vision.calibrate_intrinsics(dets, board)
            intrinsics = intr.intrinsics
            said.append(f"intrinsics calibrated from the images: RMS {intr.rms_px:.3f} px")
        C = vision.board_poses(dets, intrinsics).target2cam
    else:
        C = views.target2cam
    F = views.flange2base
    ok = np.all(np.isfinite(C), axis=(1, 2)) & np.all(np.isfinite(F), axis=(1, 2))
    diag = diagnose_motions(F[ok], setup)
    require_observable(diag)
    conv = check_conventions(F[ok], C[ok], setup)
    inv_f, inv_c, dirs = _statement_directions(conv, views, views.images is not None)
    said += dirs
    if inv_f:
        F = se3.inverse(F)
        views.flange2base = F
    if inv_c:
        C = np.where(np.isfinite(C), se3.inverse(np.nan_to_num(C)), np.nan)
    kin = {}
    if views.q is not None and not inv_f:
        std = None
        if cm.calibrated and cm.upstream is not None:
            std = {k: float(v) for k, v in (cm.upstream.data.get("std") or {}).items()
                   if v is not None}
        kin = {"joints": views.q, "model": cm.model, "model_calibrated": cm.calibrated,
               "model_accuracy_mm": cm.accuracy_mm, "model_param_std": std}
        said.append("robot pose errors: the model's kinematic errors (estimated with X and Y, "
                    "prior: " + (f"04_identify's σ of its {len(std)} parameters, the class "
                                 "prior of a calibrated arm for the rest" if std else
                                 f"{'a calibrated' if cm.calibrated else 'an uncalibrated'} "
                                 "arm") + ") plus a white rest per view")
    if views.images is not None and not inv_c:
        res = calibrate_handeye(F, setup=setup, detections=dets, intrinsics=intrinsics,
                                board=board, intrinsics_result=intr, robot_sigma=robot_sigma,
                                model_used=cm.source if views.q is not None else
                                "robot controller poses", on_inconsistent="warn", **kin)
    else:
        res = calibrate_handeye(F, C, setup, board=board, robot_sigma=robot_sigma,
                                model_used=cm.source if views.q is not None else
                                "robot controller poses", on_inconsistent="warn", **kin)
    if views.poses.X_name:
        res.X_name, res.Y_name = views.poses.X_name, views.poses.Y_name
    conv_after = res.conventions
    return HandEyeRun(cell, setup, cm, views, board, dets, intr, intrinsics, C, diag,
                      conv_after if conv_after is not None else conv, res, said)


def write_step(cell, run: HandEyeRun):
    """Write the step's result, figures and printable board; returns the summary (Series)."""
    import pandas as pd

    from calibkit.steps.handeye import report as view

    summary, data, arrays = run.record()
    d = cell.step_dir(STEP)
    view.save_figures(cell, run.result, run.views.images, run.detections, run.cm.model,
                      run.views.q, run.board)
    if run.board is not None:
        run.board.save_printable(d / "board.pdf")
    cell.write_result(STEP, summary, data, arrays, inputs=run.views.files,
                      upstream=[run.cm.upstream] if (run.cm.upstream is not None
                                                     and run.views.q is not None) else [],
                      parameters={"setup": run.setup, "format": run.views.poses.format})
    return pd.Series(cell.read_result(STEP).summary)
