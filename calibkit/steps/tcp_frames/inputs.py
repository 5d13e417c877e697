"""The files step 05_tcp_frames reads from ``raw/05_tcp_frames/<kind>/`` (registered on import).

Formats: ``docs/formats/05_tcp_frames.md``. Joint-reading tables are read by
:func:`calibkit.io.joint_readings.read_joint_readings`, tracker point exports and drawing
coordinates by :func:`calibkit.io.points.read_points`, robot poses with a tracker's SMR by
:func:`calibkit.io.readers.read_measurements` (calibkit's measurement CSV, as in 03_collect).
"""

from __future__ import annotations

from pathlib import Path

from calibkit.inputs import InputKind, register
from calibkit.io.joint_readings import header_columns, read_joint_readings
from calibkit.io.points import looks_like_points, read_points

STEP = "05_tcp_frames"
ORIENTATION_LABELS = ("reference", "z", "x")
FRAME_POINTS = ("origin", "x", "xy")


def _is_measurement_csv(path) -> bool:
    from calibkit.io.readers import sniff_format

    return sniff_format(path) == "calibkit"


def _joint_table(path) -> bool:
    if _is_measurement_csv(path) or looks_like_points(path):
        return False
    cols = [c.lower() for c in header_columns(path)]
    return len(cols) >= 2


def _labels(path) -> list[str]:
    try:
        return [s.lower() for s in read_joint_readings(path, None).labels]
    except Exception:  # noqa: BLE001 - a sniffer never raises
        return []


def sniff_touches(path) -> bool:
    cols = [c.lower() for c in header_columns(path)]
    return (_joint_table(path) and "frame" not in cols
            and not set(_labels(path)) <= set(ORIENTATION_LABELS))


def sniff_orientation(path) -> bool:
    cols = [c.lower() for c in header_columns(path)]
    labs = set(_labels(path))
    return _joint_table(path) and "frame" not in cols and "reference" in labs and labs <= set(
        ORIENTATION_LABELS)


def sniff_frame_points(path) -> bool:
    cols = [c.lower() for c in header_columns(path)]
    return _joint_table(path) and "frame" in cols and "point" in cols


def read_touches(path):
    """TCP touches: joint readings, one row per touch of the fixed pin (≥ 4)."""
    return read_joint_readings(Path(path), None, min_rows=4, what="TCP touches")


def read_orientation(path):
    """XYZ+Z / XYZ+X+Z jogs: rows labelled ``reference``, ``z`` and optionally ``x``."""
    from calibkit.core.errors import DataError

    r = read_joint_readings(Path(path), None, min_rows=2, required_text=("label",),
                            what="orientation jogs")
    labs = [s.lower() for s in r.labels]
    bad = [s for s in labs if s not in ORIENTATION_LABELS]
    if bad or "reference" not in labs or "z" not in labs:
        raise DataError(f"Orientation jogs need rows labelled reference, z (and x); found {labs}.",
                        where=str(path), fix="label the rows reference, z, x.")
    return r


def read_frame_points(path):
    """Touched frame points: joint readings with ``frame`` and ``point`` columns."""
    return read_joint_readings(Path(path), None, min_rows=3, required_text=("frame", "point"),
                               what="frame points")


def read_tracker_poses(path):
    """Robot poses with the tracker's SMR (calibkit measurement CSV)."""
    from calibkit.io.readers import read_measurements

    return read_measurements(path)


def _describe_ms(obj) -> str:
    _, ms = obj
    return f"{len(ms.q)} poses of {ms.q.shape[1]} joints with tracker points"


def _describe(obj) -> str:
    return obj.describe()


register(
    InputKind(STEP, "touches", "TCP touch joint readings (the tip on one fixed pin)",
              read_touches, sniff_touches, required=True, anchor="touches", describe=_describe),
    InputKind(STEP, "orientation", "orientation jog joint readings (XYZ+Z / XYZ+X+Z)",
              read_orientation, sniff_orientation, required=False, anchor="orientation",
              describe=_describe),
    InputKind(STEP, "rotate_check", "rotate-about-TCP check: joint readings and the tracker's "
              "tip points", read_tracker_poses, _is_measurement_csv, required=False,
              roles=("fitted", "wrong"), anchor="rotate-check", describe=_describe_ms),
    InputKind(STEP, "frame_points", "touched frame points (work object, table, features)",
              read_frame_points, sniff_frame_points, required=False, anchor="frame-points",
              describe=_describe),
    InputKind(STEP, "nests_tracker", "reference nests measured by the tracker (tracker frame)",
              lambda p: read_points(p, min_points=3, what="tracker nests"), looks_like_points,
              required=False, anchor="nests", describe=_describe),
    InputKind(STEP, "nests_world", "reference nests' world coordinates from the cell drawing",
              lambda p: read_points(p, min_points=3, what="drawing nests"), looks_like_points,
              required=False, anchor="nests", describe=_describe),
    InputKind(STEP, "base_poses", "robot poses with the tracker's SMR on the flange (base frame)",
              read_tracker_poses, _is_measurement_csv, required=False, anchor="base-poses",
              describe=_describe_ms),
)
