"""The pose plan as CSV: the file the Collect step and the robot-side tooling read.

``#`` header lines (:data:`PLAN_CSV_MAGIC` first, then ``joints``, ``units`` and any metadata
as ``# key: value``), then the table ``pose,role,<joints...>`` with one row per pose (role
``fit`` / ``holdout``, or an ISO point label). Joint values are rad (revolute) / m
(prismatic), written with 10 significant digits; the file is written atomically.
"""

from __future__ import annotations

import numpy as np

from calibkit.core.errors import DataError

PLAN_CSV_MAGIC = "# calibkit pose plan v1"


def write_plan_csv(path, q, joint_names, role="fit", meta: dict | None = None):
    """Write joint targets as CSV: ``#`` header lines, then ``pose,role,<joints...>``.

    Parameters
    ----------
    path : str or Path
    q : (N, n) array
        rad (revolute) / m (prismatic).
    joint_names : list of str
    role : str or sequence of str
        ``fit`` / ``holdout`` per pose (or one for all).
    meta : dict, optional
        More header lines (``# key: value``).

    Returns
    -------
    Path
    """
    from pathlib import Path

    path = Path(path)
    q = np.atleast_2d(np.asarray(q, float))
    if q.shape[1] != len(joint_names):
        raise DataError(f"{q.shape[1]} joint columns for {len(joint_names)} joint names.",
                        where=str(path), fix="give one joint name per joint column of the plan.")
    roles = [role] * len(q) if isinstance(role, str) else list(role)
    lines = [PLAN_CSV_MAGIC, f"# joints: {','.join(joint_names)}",
             "# units: rad (revolute) / m (prismatic)"]
    for k, v in (meta or {}).items():
        lines.append(f"# {k}: {v}")
    lines.append(",".join(["pose", "role", *joint_names]))
    for i, (row, r) in enumerate(zip(q, roles)):
        lines.append(",".join([str(i), r, *(f"{v:.10g}" for v in row)]))
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def read_plan_csv(path) -> dict:
    """Read a plan written by :func:`write_plan_csv`.

    Returns
    -------
    dict: ``q`` (N, n), ``joint_names``, ``role`` (list of str), ``meta`` (dict of str).
    """
    from pathlib import Path

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DataError("The plan is not UTF-8 text.", where=str(path),
                        fix="import the plan.csv calibkit wrote (steps/03_collect/plan.csv) as "
                            "it is.") from None
    except OSError as e:
        raise DataError(f"Cannot read the plan: {e.strerror}.", where=str(path),
                        fix="check the path and that the file is readable.") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != PLAN_CSV_MAGIC:
        raise DataError("Not a calibkit pose plan (first line is not "
                        f"{PLAN_CSV_MAGIC!r}).", where=str(path),
                        fix=("import the plan.csv calibkit wrote (steps/03_collect/plan.csv), not "
                             "another file."))
    meta, body = {}, []
    for ln in lines[1:]:
        if ln.startswith("#"):
            k, _, v = ln[1:].partition(":")
            meta[k.strip()] = v.strip()
        elif ln.strip():
            body.append(ln)
    if not body:
        raise DataError("The plan has no table (only its comment lines).", where=str(path),
                        fix="write the plan again with notebook 03 (steps/03_collect/plan.csv).")
    header = body[0].split(",")
    if header[:2] != ["pose", "role"]:
        raise DataError("Plan table must start with columns pose,role.", where=f"{path}, line "
                        f"{lines.index(body[0]) + 1}",
                        fix=("keep the header calibkit wrote (pose,role,<joints>); write the plan "
                             "again with notebook 03."))
    q, roles = [], []
    for k, ln in enumerate(body[1:]):
        cells = ln.split(",")
        if len(cells) != len(header):
            raise DataError(f"Row has {len(cells)} cells for {len(header)} columns.",
                            where=f"{path}, pose row {k}",
                            fix=("give every row a value per column (write the plan again with "
                                 "notebook 03)."))
        try:
            q.append([float(c) for c in cells[2:]])
        except ValueError:
            raise DataError("Non-numeric joint value.", where=f"{path}, pose row {k}",
                            fix=("write joint values as numbers in rad / m (write the plan again "
                                 "with notebook 03).")) from None
        if not np.all(np.isfinite(q[-1])) or np.max(np.abs(q[-1]), initial=0.0) > 100.0:
            raise DataError("A joint target is not finite, or beyond 100 (rad or m).",
                            where=f"{path}, pose row {k}",
                            fix="write the plan again with notebook 03 (do not edit it by hand).")
        roles.append(cells[1])
    if not q:
        raise DataError("The plan has a header but no poses.", where=str(path),
                        fix="write the plan again with notebook 03 (steps/03_collect/plan.csv).")
    return {"q": np.array(q).reshape(-1, len(header) - 2), "joint_names": header[2:],
            "role": roles, "meta": meta}
