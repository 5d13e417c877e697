"""Hand-eye pose files: one row per view, the robot pose (and, for pose pairs, the board pose).

:func:`read_handeye_poses` reads every pose file the hand-eye step accepts
(``docs/formats/07_handeye.md``) into a :class:`HandEyePoses` in SI units:

``calibkit``  a CSV with an ``image`` column (the image file of the view) and/or groups of
              columns named ``<prefix>_<field>``. Prefixes: the robot pose ``flange2base``,
              ``base2flange`` or ``flange`` (direction not stated), the board pose
              ``target2cam``, ``cam2target`` or ``board`` / ``target`` (not stated). Fields:
              ``x, y, z`` with one rotation: ``rx, ry, rz`` (rotation vector, UR style),
              ``qx, qy, qz, qw`` (quaternion), ``roll, pitch, yaw`` (URDF: about fixed x, y, z)
              or ``r11 … r33``; or a flattened matrix ``m00 … m23`` (``m30 … m33`` optional).
              A unit suffix ``_mm`` / ``_m`` / ``_deg`` / ``_rad`` on a column states its unit;
              without one, lengths are mm when the median translation is over 20 (m otherwise)
              and rotation vectors / Euler angles are degrees when any exceeds π (the unit found
              is stated in ``notes``). Joint readings (``q1 …``, ``j1 …``, ``joint_1 …`` or
              ``…_joint``, rad; ``_deg`` suffix for degrees) may replace the robot pose: the
              step turns them into flange poses with the cell's model.
``matrices``  plain text, per view the robot pose 4×4 then the board pose 4×4: 8 lines of 4
              numbers, or 2 lines of 16 (each matrix row-major on one line), or 1 line of 32
              (``#`` comments; a comment naming ``flange2base`` / ``base2flange`` /
              ``target2cam`` / ``cam2target`` states the directions; a line of 12 numbers is a
              4×4 without its ``0 0 0 1`` row). Units (mm or m) are detected and stated.
``ipa``       Fraunhofer IPA ``calibration_handeye_*.csv`` (:func:`calibkit.io.read_ipa_handeye`:
              flange pose + T-Mac pose in the laser tracker: the tracker is the fixed "camera").
``figaroh``   FIGAROH ``x1, y1, z1, phix1, phiy1, phiz1`` + joint columns (board pose of a
              flange camera, direction not documented).

Directions left unstated are found from the data by the hand-eye step
(:func:`calibkit.steps.handeye.check_conventions`) and stated in its result.

Shapes and units: (N, 4, 4) transforms, m; joint readings (N, n) rad / m.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.errors import DataError
from calibkit.io import units as U
from calibkit.io.generic import load_table, peek

__all__ = ["HandEyePoses", "read_handeye_poses", "sniff_handeye_poses", "write_handeye_poses",
           "ROBOT_PREFIXES", "BOARD_PREFIXES"]

#: Column prefix -> direction stated (None: not stated, found from the data).
ROBOT_PREFIXES = {"flange2base": "flange2base", "base2flange": "base2flange", "flange": None}
BOARD_PREFIXES = {"target2cam": "target2cam", "cam2target": "cam2target", "board": None,
                  "target": None}
IMAGE_COLUMNS = ("image", "file", "filename", "image_file")
_JOINT = re.compile(r"^(q|j|joint_?|a)(\d+)(_deg|_rad)?$|^(.+_joint)(_deg|_rad)?$", re.I)
_UNIT = re.compile(r"^(.*?)(?:_(mm|m|deg|rad)|\s*\[(mm|m|deg|rad)\])$", re.I)
_ROT_FIELDS = {"rotvec": ("rx", "ry", "rz"), "quat": ("qx", "qy", "qz", "qw"),
               "rpy": ("roll", "pitch", "yaw"),
               "matrix3": tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))}
_MAT = tuple(f"m{i}{j}" for i in range(3) for j in range(4))


@dataclass
class HandEyePoses:
    """The views of a hand-eye pose file, in SI units.

    Attributes
    ----------
    n : int
        Number of views (rows).
    images : list of str or None
        Image file name per view (None: no image column).
    robot : (N, 4, 4) array or None
        The robot pose as given (m), ``robot_direction`` says which way it maps.
    robot_direction : {"flange2base", "base2flange"} or None
        None: not stated (taken as flange2base and checked against the data).
    q : (N, n) array or None
        Joint readings (rad / m) when the file gives them (``joint_columns`` name them).
    board : (N, 4, 4) array or None
        Board pose (pose pairs), m.
    board_direction : {"target2cam", "cam2target"} or None
    setup : {"eye_in_hand", "eye_to_hand"} or None
        What the format implies (IPA: eye-to-hand with the tracker), else None.
    format : str
    notes : list of str
        What was detected (units, directions) and warnings, in words.
    X_name, Y_name : str or None
        Names of the unknowns when the format has its own (IPA: tracker2base, tmac2flange).
    """

    n: int
    images: list | None = None
    robot: np.ndarray | None = None
    robot_direction: str | None = None
    q: np.ndarray | None = None
    joint_columns: list = field(default_factory=list)
    board: np.ndarray | None = None
    board_direction: str | None = None
    setup: str | None = None
    format: str = "calibkit"
    notes: list = field(default_factory=list)
    X_name: str | None = None
    Y_name: str | None = None
    source: str = ""

    def describe(self) -> str:
        what = [f"{self.n} views"]
        if self.images is not None:
            what.append("image names")
        if self.q is not None:
            what.append(f"{self.q.shape[1]} joints")
        elif self.robot is not None:
            what.append(f"robot pose ({self.robot_direction or 'direction from the data'})")
        if self.board is not None:
            what.append(f"board pose ({self.board_direction or 'direction from the data'})")
        return f"hand-eye poses ({self.format}): " + ", ".join(what)


def _split_unit(col: str) -> tuple[str, str | None]:
    m = _UNIT.match(col.strip())
    if m and m.group(1):
        return m.group(1).lower(), (m.group(2) or m.group(3)).lower()
    return col.strip().lower(), None


def _groups(columns) -> dict:
    """{prefix: {field: (column, unit)}} for the known prefixes."""
    out: dict = {}
    for c in columns:
        base, unit = _split_unit(str(c))
        if "_" not in base:
            continue
        prefix, fld = base.split("_", 1)
        if prefix in ROBOT_PREFIXES or prefix in BOARD_PREFIXES:
            out.setdefault(prefix, {})[fld] = (c, unit)
    return out


def _pose_group(table, prefix: str, g: dict, notes: list) -> np.ndarray:
    """(N, 4, 4) from one column group (units converted to m / rad)."""
    where = str(table.path)
    n = len(table.df)
    T = np.tile(np.eye(4), (n, 1, 1))
    if all(f in g for f in _MAT):
        vals = table.columns([g[f][0] for f in _MAT]).reshape(n, 3, 4)
        T[:, :3, :] = vals
        trans_cols = [g[f] for f in ("m03", "m13", "m23")]
        rot = None
    else:
        missing = [f for f in ("x", "y", "z") if f not in g]
        if missing:
            raise DataError(f"The {prefix} pose has no {', '.join(prefix + '_' + m for m in missing)}"
                            " column(s).", where=f"{where} (columns {list(table.df.columns)})",
                            fix=f"give {prefix}_x, {prefix}_y, {prefix}_z and one rotation "
                                f"({prefix}_rx/ry/rz, {prefix}_qx/qy/qz/qw, {prefix}_roll/pitch/"
                                f"yaw or {prefix}_r11…r33), or {prefix}_m00…m23.")
        trans_cols = [g[f] for f in ("x", "y", "z")]
        T[:, :3, 3] = table.columns([c for c, _ in trans_cols])
        kinds = [k for k, fs in _ROT_FIELDS.items() if all(f in g for f in fs)]
        if not kinds:
            raise DataError(f"The {prefix} pose has a position but no complete rotation.",
                            where=f"{where} (columns {list(table.df.columns)})",
                            fix=f"add {prefix}_rx, {prefix}_ry, {prefix}_rz (rotation vector), "
                                f"{prefix}_qx…qw (quaternion), {prefix}_roll/pitch/yaw or "
                                f"{prefix}_r11…r33.")
        rot = kinds[0]
        cols = [g[f] for f in _ROT_FIELDS[rot]]
        v = table.columns([c for c, _ in cols])
        bad = ~np.isfinite(v).all(axis=1)
        if bad.any():
            raise DataError(f"Missing or non-numeric {prefix} rotation in {int(bad.sum())} row(s).",
                            where=f"{where}, {table.row_text(int(np.flatnonzero(bad)[0]))}",
                            fix="complete the row or delete it (with its image).")
        if rot == "quat":
            nrm = np.linalg.norm(v, axis=1)
            if np.any(nrm < 1e-9) or np.any(np.abs(nrm - 1) > 1e-2):
                k = int(np.flatnonzero((nrm < 1e-9) | (np.abs(nrm - 1) > 1e-2))[0])
                raise DataError(f"{prefix} quaternion of norm {nrm[k]:.4g} (not a rotation).",
                                where=f"{where}, {table.row_text(k)}",
                                fix="give unit quaternions qx, qy, qz, qw (scalar last).")
            T[:, :3, :3] = Rotation.from_quat(v).as_matrix()
        elif rot == "matrix3":
            T[:, :3, :3] = v.reshape(n, 3, 3)
        else:
            unit = cols[0][1]
            big = np.abs(v).max() if rot == "rpy" else np.linalg.norm(v, axis=1).max()
            if unit is None:
                unit = "deg" if big > np.pi * 1.02 else "rad"
                notes.append(f"{prefix} rotation ({'rotation vector' if rot == 'rotvec' else 'roll-pitch-yaw'}) in {unit} "
                             f"(detected: largest {big:.4g})")
            elif unit == "rad" and big > np.pi * 1.02 * (2 if rot == "rpy" else 1):
                raise DataError(f"{prefix} rotation declared in rad reaches {big:.4g}: degrees?",
                                where=where, fix="name the columns …_deg, or convert to rad.")
            v = v * U.angle_factor(unit, where)
            T[:, :3, :3] = (Rotation.from_rotvec(v) if rot == "rotvec" else
                            Rotation.from_euler("xyz", v)).as_matrix()
    t = T[:, :3, 3]
    bad = ~np.isfinite(T).all(axis=(1, 2))
    if bad.any():
        raise DataError(f"Missing or non-numeric {prefix} values in {int(bad.sum())} row(s).",
                        where=f"{where}, {table.row_text(int(np.flatnonzero(bad)[0]))}",
                        fix="complete the row or delete it (with its image).")
    unit = next((u for _, u in trans_cols if u in ("mm", "m")), None)
    med = float(np.median(np.linalg.norm(t, axis=1)))
    if unit is None:
        unit = "mm" if med > U.MAX_CELL_LENGTH_M else "m"
        notes.append(f"{prefix} translation in {unit} (detected: median |t| {med:.4g})")
    else:
        U.check_lengths(np.linalg.norm(t, axis=1), unit, f"{prefix} translation", where)
    T[:, :3, 3] = t * U.length_factor(unit, where)
    _check_rigid(T, prefix, table)
    return T


def _check_rigid(T, prefix, table):
    R = T[:, :3, :3]
    err = np.abs(np.einsum("nij,nkj->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((err > 1e-3) | (det < 0.5))
    if bad.size:
        raise DataError(f"The {prefix} rotation of {bad.size} row(s) is not a rotation "
                        f"(orthonormality error {err[bad[0]]:.2g}, det {det[bad[0]]:.3g}).",
                        where=f"{table.path}, {table.row_text(int(bad[0]))}",
                        fix="check the Euler convention, the quaternion order (qx, qy, qz, qw) "
                            "or the matrix layout (row-major m00 … m23).")
    last = T[:, 3]
    if np.abs(last - [0, 0, 0, 1]).max() > 1e-6:
        k = int(np.flatnonzero(np.abs(last - [0, 0, 0, 1]).max(axis=1) > 1e-6)[0])
        raise DataError(f"The {prefix} matrix's last row is not 0 0 0 1.",
                        where=f"{table.path}, {table.row_text(k)}", fix="give rigid transforms.")


def _joints(table, notes: list) -> tuple[np.ndarray | None, list]:
    cols = [c for c in table.df.columns if _JOINT.match(str(c).strip())]
    if not cols:
        return None, []
    q = table.columns(cols)
    where = str(table.path)
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        raise DataError(f"Missing or non-numeric joint readings in {int(bad.sum())} row(s).",
                        where=f"{where}, {table.row_text(int(np.flatnonzero(bad)[0]))}",
                        fix="complete the row or delete it (with its image).")
    names = []
    for k, c in enumerate(cols):
        m = _JOINT.match(str(c).strip())
        unit = (m.group(3) or m.group(5) or "_rad")[1:].lower()
        U.check_angles(q[:, k], unit, str(c), where, notes)
        q[:, k] *= U.angle_factor(unit, where)
        names.append(re.sub(r"_(deg|rad)$", "", str(c).strip(), flags=re.I))
    return q, names


def _read_calibkit(path: Path) -> HandEyePoses:
    table = load_table(path, what="hand-eye pose file")
    df = table.df
    notes = list(table.warnings)
    img_col = next((c for c in df.columns if c.strip().lower() in IMAGE_COLUMNS), None)
    images = None
    if img_col is not None:
        s = df[img_col]
        if s.isna().any():
            k = int(np.flatnonzero(s.isna().to_numpy())[0])
            raise DataError("A view has no image file name.",
                            where=f"{path}, {table.row_text(k)}, column {img_col!r}",
                            fix="name the image of every row (delete the rows without one).")
        images = [Path(str(v).strip()).name for v in s]
        dup = sorted({n for n in images if images.count(n) > 1})
        if dup:
            raise DataError(f"Image file name(s) listed twice: {dup[:5]}.",
                            where=f"{path}, column {img_col!r}",
                            fix="one row per image: a pose belongs to exactly one image.")
    groups = _groups(df.columns)
    robot = [p for p in groups if p in ROBOT_PREFIXES]
    board = [p for p in groups if p in BOARD_PREFIXES]
    for kind, ps in (("robot", robot), ("board", board)):
        if len(ps) > 1:
            raise DataError(f"Two {kind} poses given ({', '.join(ps)}).", where=str(path),
                            fix=f"keep one {kind} pose group per file.")
    q, joints = _joints(table, notes)
    out = HandEyePoses(len(df), images, format="calibkit", notes=notes, source=str(path))
    if robot:
        out.robot = _pose_group(table, robot[0], groups[robot[0]], notes)
        out.robot_direction = ROBOT_PREFIXES[robot[0]]
    if board:
        out.board = _pose_group(table, board[0], groups[board[0]], notes)
        out.board_direction = BOARD_PREFIXES[board[0]]
    out.q, out.joint_columns = q, joints
    if out.robot is None and q is None:
        raise DataError("No robot pose and no joint readings in the pose file.",
                        where=f"{path} (columns {list(df.columns)})",
                        fix="give flange2base_x … (or base2flange_…/flange_…) columns, or one "
                            "column per joint (q1 … qn, rad); see docs/formats/07_handeye.md.")
    if images is None and out.board is None:
        raise DataError("The pose file has neither an image column nor board poses.",
                        where=f"{path} (columns {list(df.columns)})",
                        fix="add an 'image' column naming each view's image file, or the board "
                            "pose of each view (target2cam_… / cam2target_… / board_…).")
    return out


def _read_matrices(path: Path) -> HandEyePoses:
    text = Path(path).read_text(encoding="utf-8-sig", errors="replace")
    rows, notes, comments, widths = [], [], [], set()
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            comments.append(s.lower())
            continue
        parts = [p for p in re.split(r"[,;\s]+", s) if p]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise DataError(f"Line {lineno} is not 4 numbers: {s[:60]!r}.",
                            where=f"{path}, line {lineno}",
                            fix="8 lines of 4 numbers per view (robot 4×4, then board 4×4).") from None
        if len(vals) not in (4, 12, 16, 24, 32):
            raise DataError(f"Line {lineno} has {len(vals)} numbers, not 4 (a matrix row), 16 "
                            "(a matrix) or 32 (both matrices of a view).",
                            where=f"{path}, line {lineno}",
                            fix="one matrix row per line (4 numbers), one 4×4 per line (16, "
                                "row-major) or both 4×4 of a view per line (32).")
        if len(vals) in (12, 24):  # 3×4 matrices: add the 0 0 0 1 row
            vals = sum([vals[k:k + 12] + [0.0, 0.0, 0.0, 1.0]
                        for k in range(0, len(vals), 12)], [])
        widths.add(len(vals))
        rows.extend(vals[k:k + 4] for k in range(0, len(vals), 4))
    if len(widths) > 1:
        raise DataError("The file mixes lines of different lengths (matrix rows, whole "
                        "matrices and whole views).", where=str(path),
                        fix="use one layout for the whole file.")
    if len(rows) % 8 or not rows:
        raise DataError(f"{len(rows)} matrix rows: not a whole number of views (8 rows each: "
                        "the robot pose 4×4, then the board pose 4×4).", where=str(path),
                        fix="give both 4×4 matrices of every view.")
    M = np.array(rows).reshape(-1, 2, 4, 4)
    notes.append({4: "one matrix row per line", 16: "one 4×4 (row-major) per line",
                  32: "both 4×4 of a view on one line"}[widths.pop()])
    com = " ".join(comments)
    rdir = next((d for d in ("base2flange", "flange2base") if d in com), None)
    bdir = next((d for d in ("cam2target", "target2cam") if d in com), None)

    class _T:  # the minimal table interface _check_rigid needs
        def __init__(self):
            self.path = path

        def row_text(self, k):
            return f"view {k} (lines {8 * k + 1}-{8 * k + 8} of the matrices)"

    out = HandEyePoses(len(M), None, format="matrices", notes=notes, source=str(path))
    for which, k in (("robot", 0), ("board", 1)):
        T = M[:, k].copy()
        _check_rigid(T, f"{which} pose", _T())
        med = float(np.median(np.linalg.norm(T[:, :3, 3], axis=1)))
        if med > U.MAX_CELL_LENGTH_M:
            T[:, :3, 3] *= 1e-3
            notes.append(f"{which} translation in mm (detected: median |t| {med:.4g})")
        else:
            notes.append(f"{which} translation in m (detected: median |t| {med:.4g})")
        setattr(out, which, T)
    out.robot_direction, out.board_direction = rdir, bdir
    return out


def _read_ipa(path: Path) -> HandEyePoses:
    from calibkit.io.ipa import handeye_transforms, read_ipa_handeye

    df = read_ipa_handeye(path)
    F, T = handeye_transforms(df)
    notes = list(df.attrs.get("meta", {}).get("warnings", []))
    notes.append("IPA hand-eye file: flange pose (m, quaternion) and T-Mac pose in the laser "
                 "tracker (mm, deg, converted); the tracker is the fixed 'camera'")
    return HandEyePoses(len(F), None, F, "flange2base", None, [], T, "target2cam", "eye_to_hand",
                        "ipa", notes, "tracker2base", "tmac2flange", str(path))


def _read_figaroh(path: Path) -> HandEyePoses:
    from calibkit.io.figaroh import read_figaroh

    _, ms = read_figaroh(path)
    if ms.rotations is None or ms.n_points != 1:
        raise DataError("A FIGAROH file for hand-eye needs one pose per row (x1, y1, z1, phix1, "
                        "phiy1, phiz1).", where=str(path),
                        fix="give the board pose of every row with its rotation.")
    C = np.tile(np.eye(4), (ms.n_poses, 1, 1))
    C[:, :3, :3] = ms.rotations
    C[:, :3, 3] = ms.points[:, 0]
    notes = list(ms.meta.get("warnings", []))
    notes.append("FIGAROH file: board pose x1 … phiz1 (m, roll-pitch-yaw rad), direction not "
                 "documented; joint readings " + ", ".join(ms.joint_names))
    return HandEyePoses(ms.n_poses, None, None, None, np.asarray(ms.q, float),
                        list(ms.joint_names), C, None, "eye_in_hand", "figaroh", notes,
                        source=str(path))


def _sniff_kind(path: Path) -> str | None:
    head = peek(path, what="hand-eye pose file")
    h = head.header.strip().lower()
    if "flange_qx" in h and "measurement_x" in h:
        return "ipa"
    if h.replace(" ", "").startswith("x1,y1,z1,phix1"):
        return "figaroh"
    nums = [x for x in re.split(r"[,;\s]+", h) if x]
    if len(nums) in (4, 12, 16, 24, 32) and all(re.fullmatch(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", x)
                              for x in nums):
        return "matrices"
    cols = [c.strip().strip('"') for c in re.split(r"[,;\t]", head.header)]
    if (any(c.lower() in IMAGE_COLUMNS for c in cols) or _groups(cols)
            or sum(bool(_JOINT.match(c)) for c in cols) >= 2):
        return "calibkit"
    return None


def sniff_handeye_poses(path) -> bool:
    """True when ``path`` looks like a hand-eye pose file (any format of this module)."""
    path = Path(path)
    if path.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".yaml",
                               ".yml", ".json", ".xml"):
        return False
    try:
        return _sniff_kind(path) is not None
    except DataError:
        return False


def read_handeye_poses(path) -> HandEyePoses:
    """Read a hand-eye pose file (calibkit CSV, 4×4 matrices, IPA, FIGAROH).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    HandEyePoses
        SI units; ``notes`` states the units and directions detected.

    Raises
    ------
    DataError
        Not a pose file, missing columns, text or NaN in a number, a rotation that is not
        one, wrong units, duplicated image names, fewer than 3 views.
    """
    path = Path(path)
    kind = _sniff_kind(path)
    if kind is None:
        raise DataError("Not a hand-eye pose file: its header names no image column and no "
                        "pose columns.", where=str(path),
                        fix="see docs/formats/07_handeye.md (image, flange2base_x … or "
                            "q1 … columns).")
    out = {"ipa": _read_ipa, "figaroh": _read_figaroh, "matrices": _read_matrices,
           "calibkit": _read_calibkit}[kind](path)
    if out.n < 3:
        raise DataError(f"Only {out.n} views in the pose file.", where=str(path),
                        fix="hand-eye needs at least 3 views (10 or more, rotated about "
                            "several axes).")
    return out


def write_handeye_poses(path, images, q=None, joint_names=None, flange2base=None,
                        target2cam=None) -> Path:
    """Write a calibkit hand-eye pose CSV (what :func:`read_handeye_poses` reads back).

    Parameters
    ----------
    path : path-like
    images : list of str or None
        Image file per view.
    q : (N, n) array, optional
        Joint readings, rad (columns ``joint_names``).
    flange2base, target2cam : (N, 4, 4) arrays, optional
        Written as ``<name>_x, _y, _z`` (m) and ``_qx … _qw``.

    Returns
    -------
    Path
    """
    cols, data = [], []
    n = len(images) if images is not None else len(q if q is not None else flange2base)
    if images is not None:
        cols.append("image")
        data.append([str(s) for s in images])
    if q is not None:
        q = np.asarray(q, float)
        for k, name in enumerate(joint_names):
            cols.append(name)
            data.append([f"{v:.12g}" for v in q[:, k]])
    for name, T in (("flange2base", flange2base), ("target2cam", target2cam)):
        if T is None:
            continue
        T = np.asarray(T, float)
        quat = Rotation.from_matrix(T[:, :3, :3]).as_quat()
        for k, a in enumerate("xyz"):
            cols.append(f"{name}_{a}")
            data.append([f"{v:.10g}" for v in T[:, k, 3]])
        for k, a in enumerate(("qx", "qy", "qz", "qw")):
            cols.append(f"{name}_{a}")
            data.append([f"{v:.12g}" for v in quat[:, k]])
    lines = [",".join(cols)] + [",".join(col[i] for col in data) for i in range(n)]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
