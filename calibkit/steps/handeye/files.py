"""The hand-eye step's input files (``raw/07_handeye/<kind>/``) and how the views are assembled.

Kinds (``docs/formats/07_handeye.md``):

``poses``       required: one row per view — the image file and the robot pose (flange pose or
                joint readings), or robot + board pose pairs (:func:`calibkit.io.handeye.
                read_handeye_poses`).
``images``      the camera images (PNG / JPEG …), paired with the rows of the pose file by
                file name.
``intrinsics``  optional camera calibration (OpenCV YAML / JSON); without it the intrinsics
                are calibrated from the images.

:func:`assemble` turns the latest pose file, the images it names and the cell's model into
aligned arrays: image i stays with pose i; a missing image keeps its place (None).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibkit import inputs
from calibkit.core import se3
from calibkit.core.errors import DataError
from calibkit.io.camera import read_image, read_intrinsics, sniff_image, sniff_intrinsics
from calibkit.io.handeye import HandEyePoses, read_handeye_poses, sniff_handeye_poses

STEP = "07_handeye"

__all__ = ["STEP", "HandEyeViews", "assemble", "image_paths"]


def _describe_image(img) -> str:
    return f"image {img.shape[1]}x{img.shape[0]} px"


def _describe_intrinsics(k) -> str:
    return (f"camera intrinsics {k.width}x{k.height} px, fx {k.fx:.1f} px, "
            f"fy {k.fy:.1f} px")


inputs.register(
    inputs.InputKind(STEP, "poses", "hand-eye poses: one row per view (image + robot pose, or "
                     "robot + board pose pairs)", read_handeye_poses, sniff_handeye_poses,
                     required=True, anchor="poses", describe=lambda p: p.describe()),
    inputs.InputKind(STEP, "images", "camera images of the ChArUco board (one per view)",
                     read_image, sniff_image, required=False, anchor="images",
                     describe=_describe_image),
    inputs.InputKind(STEP, "intrinsics", "camera intrinsics (OpenCV YAML / JSON)",
                     read_intrinsics, sniff_intrinsics, required=False, anchor="intrinsics",
                     describe=_describe_intrinsics),
)


@dataclass
class HandEyeViews:
    """The views of the session, aligned (one entry per row of the pose file).

    Attributes
    ----------
    poses : HandEyePoses
        The pose file as read.
    flange2base : (N, 4, 4) array
        m (from the joint readings with the model, or the file's robot pose in that direction).
    q : (N, n) array or None
        Joint readings in the model's joint order.
    images : list of (H, W) uint8 arrays or None, or None
        None when the views are pose pairs without images.
    image_names : list of str or None
    target2cam : (N, 4, 4) array or None
        The file's board poses (pose pairs), in the direction stated (or as given).
    intrinsics : CameraIntrinsics or None
        From an imported intrinsics file.
    statements : list of str
        What was read and assumed, in words.
    """

    poses: HandEyePoses
    flange2base: np.ndarray
    q: np.ndarray | None
    images: list | None
    image_names: list | None
    target2cam: np.ndarray | None
    intrinsics: object = None
    statements: list = field(default_factory=list)
    files: list = field(default_factory=list)

    @property
    def n(self) -> int:
        return len(self.flange2base)


def image_paths(files) -> dict:
    """Stored images by their original file name (the latest stored wins)."""
    out = {}
    for p in files.paths("images"):
        m = re.fullmatch(r"(.+?)(?:_(\d+))?(\.[A-Za-z0-9]+)", p.name)
        out[p.name] = p
        if m and m.group(2):
            out[m.group(1) + m.group(3)] = p  # the same name imported again: the newer file
    return out


def _joints_for_model(poses: HandEyePoses, model) -> tuple[np.ndarray, str]:
    names = list(poses.joint_columns)
    want = list(model.joint_names)
    if set(names) == set(want):
        return poses.q[:, [names.index(n) for n in want]], "joint columns named as the model's"
    if len(names) == len(want):
        return poses.q, (f"joint columns {', '.join(names)} taken in order as the model's "
                         f"{', '.join(want)}")
    raise DataError(f"The pose file has {len(names)} joint columns ({', '.join(names)}) but the "
                    f"model {model.name} has {len(want)} joints.", where=poses.source,
                    fix=f"give one column per joint: {', '.join(want)} (rad).")


def assemble(files, model) -> HandEyeViews:
    """The views of the latest pose file, with its images and the flange poses.

    Parameters
    ----------
    files : calibkit.workflow.acquire.StepFiles
    model : KinematicModel
        Turns joint readings into ``flange2base``.

    Returns
    -------
    HandEyeViews

    Raises
    ------
    DataError
        No image of the session found, joints that do not match the model, a pose file with
        neither images nor board poses.
    """
    path = files.latest("poses")
    poses = read_handeye_poses(path)
    said = [f"pose file {path.name}: {poses.describe()}"] + [f"{path.name}: {n}"
                                                             for n in poses.notes]
    used = [path]
    q = None
    if poses.q is not None:
        q, how = _joints_for_model(poses, model)
        F = model.fk(q)
        said.append(f"flange2base from the joint readings with {model.name} ({how})")
    elif poses.robot_direction == "base2flange":
        F = se3.inverse(poses.robot)
        said.append("robot poses are base2flange (stated): inverted to flange2base")
    else:
        F = poses.robot
    images = names = None
    if poses.images is not None:
        stored = image_paths(files)
        names = list(poses.images)
        paths = [stored.get(n) for n in names]
        if not any(p is not None for p in paths) and poses.board is None:
            k = inputs.kind(STEP, "images")
            raise DataError(f"None of the {len(names)} images the pose file names is in the "
                            f"cell (first: {names[0]}).", where=str(path),
                            fix="import them with the pose file: "
                                + inputs.import_hint(files.cell, STEP, k).replace("FILE",
                                                                                 "IMAGES..."))
        if any(p is not None for p in paths):
            images = [read_image(p) if p is not None else None for p in paths]
            used += [p for p in paths if p is not None]
            miss = [n for n, p in zip(names, paths) if p is None]
            said.append(f"{len(names) - len(miss)} of {len(names)} images found by file name"
                        + (f"; missing (kept in place): {', '.join(miss[:6])}" if miss else ""))
    C = None
    if poses.board is not None and images is None:
        C = poses.board
        if poses.board_direction == "cam2target":
            C = se3.inverse(C)
            said.append("board poses are cam2target (stated): inverted to target2cam")
    elif poses.board is not None:
        said.append("the board poses of the pose file are not used: the images give them")
    intr = None
    ip = files.latest("intrinsics")
    if ip is not None:
        intr = read_intrinsics(ip)
        used.append(ip)
        said.append(f"camera intrinsics from {ip.name} ({_describe_intrinsics(intr)})")
    return HandEyeViews(poses, np.asarray(F, float), q, images, names, C, intr, said,
                        [str(Path(p).relative_to(files.cell.path / "raw")).replace("\\", "/")
                         for p in used])
