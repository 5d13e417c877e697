"""Hand-eye sessions: robot joint readings and one image per pose, as a session exports them.

:class:`HandEyeSession` keeps a missing image as None in its place (image i stays with pose i),
writes and reads the exported folder (``poses.csv`` and one PNG per image);
:func:`store_session` stores it as the step's input files (``raw/07_handeye/poses/`` and
``images/``), which the step reads like an import.

Shapes and units: joint readings (N, n) rad / m; images (H, W) uint8.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibkit.core.errors import DataError


@dataclass
class HandEyeSession:
    """What a hand-eye session exports: robot joint readings and one image per pose.

    Attributes
    ----------
    joint_names : list of str
    q : (N, n) array
        Joint readings at each image, rad / m.
    images : list of (H, W) uint8 arrays or None
        None for a pose whose image is missing (kept, so that image i stays with pose i).
    pose_ids : (N,) int array
    image_names : list of str
    source : str
    """

    joint_names: list
    q: np.ndarray
    images: list
    pose_ids: np.ndarray | None = None
    image_names: list | None = None
    source: str = ""

    def __post_init__(self):
        self.q = np.asarray(self.q, dtype=float)
        if self.q.ndim != 2 or self.q.shape[1] != len(self.joint_names):
            raise DataError(f"Joint readings have shape {self.q.shape} for "
                            f"{len(self.joint_names)} joints.", where=self.source or "session",
                            fix="give one joint column per joint name in the session.")
        if len(self.images) != len(self.q):
            raise DataError(f"{len(self.q)} robot poses but {len(self.images)} images.",
                            where=self.source or "hand-eye session",
                            fix="give one image per pose in the same order (None for a "
                                "missing one); never drop an image without its pose.")
        if self.pose_ids is None:
            self.pose_ids = np.arange(len(self.q))
        self.pose_ids = np.asarray(self.pose_ids, int)
        if self.image_names is None:
            self.image_names = [f"img_{int(i):03d}.png" for i in self.pose_ids]

    @property
    def n_poses(self) -> int:
        return len(self.q)

    def poses_csv(self) -> str:
        """The robot log as CSV text: ``pose, image, <joints...>`` (rad / m)."""
        lines = ["pose,image," + ",".join(self.joint_names)]
        for k in range(self.n_poses):
            lines.append(f"{int(self.pose_ids[k])},{self.image_names[k]},"
                         + ",".join(f"{v:.12g}" for v in self.q[k]))
        return "\n".join(lines) + "\n"

    def save(self, folder) -> list:
        """Write ``poses.csv`` and one PNG per image into ``folder``; returns the paths."""
        from pathlib import Path

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, img in zip(self.image_names, self.images):
            if img is not None:
                p = folder / name
                cv2.imwrite(str(p), img)
                paths.append(p)
        p = folder / "poses.csv"
        p.write_text(self.poses_csv(), encoding="utf-8")
        return [p, *paths]

    @classmethod
    def load(cls, folder) -> "HandEyeSession":
        """Read ``poses.csv`` and the images it names (a missing image file gives None)."""
        import pandas as pd
        from pathlib import Path

        folder = Path(folder)
        csv = folder / "poses.csv"
        if not csv.is_file():
            raise DataError("No poses.csv in the session folder.", where=str(folder),
                            fix="export the robot log as poses.csv (pose, image, joints...).")
        df = pd.read_csv(csv)
        for col in ("pose", "image"):
            if col not in df.columns:
                raise DataError(f"poses.csv has no {col!r} column.", where=str(csv),
                                fix="columns: pose, image, then one column per joint.")
        joints = [c for c in df.columns if c not in ("pose", "image")]
        q = df[joints].to_numpy(float)
        imgs = []
        for name in df["image"].astype(str):
            p = folder / name
            imgs.append(cv2.imread(str(p), cv2.IMREAD_UNCHANGED) if p.is_file() else None)
        return cls(joints, q, imgs, df["pose"].to_numpy(int), list(df["image"].astype(str)),
                   str(folder))


def store_session(cell, session: HandEyeSession, prefix: str = "07_handeye") -> list:
    """Store a session's robot log and images in the cell as the step's input files.

    The log goes to ``raw/07_handeye/poses/poses.csv`` and each image to
    ``raw/07_handeye/images/<name>`` (PNG), exactly as :func:`calibkit.inputs.store_input`
    stores an import: the same file again is stored once; another file under a taken name gets
    ``_2`` (raw data is never overwritten).

    Returns
    -------
    list of str
        The raw names stored (pass them as ``inputs=`` to ``cell.write_result``).
    """
    from calibkit.inputs import store_input

    names = [store_input(cell, prefix, "poses", session.poses_csv().encode("utf-8"),
                         "poses.csv", source=session.source or "session")]
    for name, img in zip(session.image_names, session.images):
        if img is None:
            continue
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise DataError("An image could not be encoded as PNG.", where="store_session",
                            fix="give images as 8- or 16-bit grey or colour arrays.")
        names.append(store_input(cell, prefix, "images", buf.tobytes(), name,
                                 source=session.source or "session"))
    return names
