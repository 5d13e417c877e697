"""Hand-eye on real datasets: FIGAROH's UR10e flange camera and the IPA tracker / T-Mac loop.

:func:`figaroh_ur10_handeye` reads ``figaroh-ur10/calibration.csv`` (board poses of a camera on
the flange, whose direction the data do not document: the convention check finds it);
:func:`ipa_handeye` treats the laser tracker as the fixed camera and the T-Mac probe on the
flange as the board (eye-to-hand, X = tracker2base, Y = tmac2flange).

Shapes and units: as :func:`~calibkit.steps.handeye.step.calibrate_handeye` (m, rad).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from calibkit.steps.handeye.solvers import ALL_METHODS
from calibkit.steps.handeye.step import HandEyeResult, calibrate_handeye


def figaroh_ur10_handeye(folder, model=None, robot_sigma=(1e-3, np.radians(0.05)),
                         methods: Sequence[str] = ALL_METHODS) -> HandEyeResult:
    """Hand-eye on the FIGAROH UR10e flange-camera data (``figaroh-ur10/calibration.csv``).

    The file gives, per row, a board pose ``x1 … phiz1`` (m, roll-pitch-yaw rad) of a fixed
    chessboard seen by a camera on the flange, and the six joint angles; the direction of that
    pose is not documented. The robot poses are the UR10e's ``base`` → ``tool0`` (the ISO
    flange) of the URDF shipped beside the data (identical to calibkit's built-in ``ur10e``);
    :func:`check_conventions` finds the direction (the data are camera-in-board, i.e.
    cam2target), the inputs are inverted accordingly (recorded in ``warnings``), and every
    method is run with the board-pose refinement (no images: pose model), which also
    estimates the UR10e's kinematic errors from the joint readings (an uncalibrated arm).

    Parameters
    ----------
    folder : str or Path
        The dataset folder.
    model : KinematicModel, optional
        Default: the folder's URDF (``base`` → ``tool0``) or the built-in ``ur10e``.
    robot_sigma : (float, float)
        Robot pose error per axis (m, rad) for the refinement: an uncalibrated UR10e.
    methods : sequence of str

    Returns
    -------
    HandEyeResult
        X = cam2flange (tool0 frame), Y = target2base.
    """
    from pathlib import Path

    from calibkit.io import read_figaroh
    from calibkit.core.kinematics import load_model

    folder = Path(folder)
    _, ms = read_figaroh(folder / "calibration.csv")
    if model is None:
        urdf = folder / "ur10_robot_nomesh.urdf"
        if urdf.is_file():
            model = load_model(urdf, base_frame="base", tool_frame="tool0")
            used = f"{urdf.name} (base → tool0)"
        else:
            model = load_model("ur10e")
            used = "built-in ur10e"
    else:
        used = getattr(model, "name", "model")
    F = model.fk(ms.q)
    C = np.tile(np.eye(4), (ms.n_poses, 1, 1))
    C[:, :3, :3] = ms.rotations
    C[:, :3, 3] = ms.points[:, 0]
    return calibrate_handeye(F, C, "eye_in_hand", methods=methods, robot_sigma=robot_sigma,
                             on_inconsistent="fix", model_used=used, joints=ms.q, model=model)


def ipa_handeye(path, robot_sigma=(1e-3, np.radians(0.05)),
                methods: Sequence[str] = ALL_METHODS) -> HandEyeResult:
    """Tracker-to-base and T-Mac-to-flange from an IPA ``calibration_handeye_*.csv``.

    The laser tracker plays the fixed camera and the T-Mac probe on the flange the board:
    ``flange2base · tmac2flange = tracker2base · tmac2tracker`` is the eye-to-hand loop, so the
    same solvers apply (X = tracker2base, Y = tmac2flange).

    Returns
    -------
    HandEyeResult
        With ``X_name = "tracker2base"``, ``Y_name = "tmac2flange"``.
    """
    from calibkit.io import handeye_transforms, read_ipa_handeye

    F, T = handeye_transforms(read_ipa_handeye(path))
    res = calibrate_handeye(F, T, "eye_to_hand", methods=methods, robot_sigma=robot_sigma,
                            on_inconsistent="fix", model_used="robot controller poses")
    res.X_name, res.Y_name = "tracker2base", "tmac2flange"
    return res
