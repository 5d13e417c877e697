"""Input checks of an identification: joint names, finite values, enough poses, units, spread."""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError


def _check_joint_names(model, ms):
    if list(ms.joint_names) != list(model.joint_names):
        missing = [j for j in model.joint_names if j not in ms.joint_names]
        raise DataError(
            f"The measurements' joints {list(ms.joint_names)} do not match the model's "
            f"{model.joint_names}" + (f" (missing: {missing})" if missing else "") + ".",
            where=ms.source or "measurement set",
            fix="Name the joint columns as in the model (or pass joints= when loading a URDF).")


def _check_data(model, ms):
    _check_joint_names(model, ms)
    where = ms.source or "measurement set"
    bad = ~np.isfinite(ms.q).all(axis=1) | ~np.isfinite(ms.points).all(axis=(1, 2))
    if bad.any():
        raise DataError(f"{int(bad.sum())} poses have NaN or infinite values "
                        f"(pose ids {ms.pose_ids[bad][:10].tolist()}).", where=where,
                        fix="Clean the set first (calibkit.core.cleaning.clean) — it lists and "
                        "excludes such poses with a reason.")
    if ms.n_poses < 3:
        raise DataError(f"Only {ms.n_poses} poses; identification needs many more.", where=where,
                        fix=("measure more poses (calibkit plans them in notebook 03; 5 per "
                             "parameter or more)."))
    p = ms.points[:, 0]
    spread = np.ptp(p, axis=0).max()
    if spread > 100:
        raise DataError(f"Measured points span {spread:.0f} units; they look like millimetres "
                        "where metres are expected.", where=where,
                        fix="Convert the instrument readings to metres (the readers do it).")
    if spread < 1e-3:
        raise DataError("All measured points are within 1 mm of each other: the poses are "
                        "(nearly) all the same.", where=where, fix="Measure a spread of poses.")
