"""The files step 06 reads from ``raw/06_payload/`` (``docs/formats/06_payload.md``).

=================  ==========================================================  ==========
kind               what                                                        required
=================  ==========================================================  ==========
``loaded_log``     joint log of the excitation run with the payload mounted    yes
``unloaded_log``   the same programme run without the payload                  no
``ft_log``         wrist F/T readings at static poses (with joint readings)    no
``drives``         joint-side motor torque constants (N·m/A) for current logs  no
=================  ==========================================================  ==========

A joint log is the UR RTDE recorder's CSV (:mod:`calibkit.io.rtde`), calibkit's joint-log CSV
(:func:`calibkit.steps.payload.read_joint_log`) or a generic CSV (:mod:`calibkit.io.joint_log`); an
F/T log is an RTDE recording with ``ft_raw_wrench`` or a generic F/T CSV. Logs of motor currents
need torque constants: from a ``drives`` file, else the ``drives:`` entry of cell.yaml
(``torque_constants_Nm_per_A: [...]``, one per joint, or ``motor_torque_constant_Nm_per_A`` and
``gear_ratio``), else the log's own header (calibkit joint log); see :func:`torque_constants`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import CellError, DataError
from calibkit.io import joint_log as generic
from calibkit.io import rtde
from calibkit.steps.payload.joint_logs import JOINT_LOG_MAGIC, read_joint_log

__all__ = ["read_log", "read_ft", "static_wrenches", "torque_constants", "STEP"]

STEP = "06_payload"
AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


def _first_line(path) -> str:
    try:
        return rtde._text(Path(path), 16384).split("\n", 1)[0].strip()
    except (OSError, UnicodeDecodeError, EOFError):
        return ""


def read_log(path, joint_names=None) -> pd.DataFrame:
    """A joint log from any accepted format, in SI (``t``, joints, ``tau_*`` or ``cur_*``).

    Parameters
    ----------
    path : path-like
    joint_names : list of str, optional
        The model's joints in the controller's order (the RTDE and generic formats number
        them); None for a format check only.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError("Joint log not found.", where=str(path), fix="Check the path.")
    if _first_line(path) == JOINT_LOG_MAGIC:
        df = read_joint_log(path)
        if joint_names is not None and list(df.attrs["joint_names"]) != list(joint_names):
            raise DataError(f"The joint log is for joints {df.attrs['joint_names']}, the cell's "
                            f"robot has {list(joint_names)}.", where=str(path),
                            fix="Import the log into a cell of the same robot.")
        return df
    if rtde.looks_rtde(path):
        return rtde.rtde_joint_log(rtde.read_rtde_csv(path), joint_names)
    return generic.read_joint_log_csv(path, joint_names)


def sniff_log(path) -> bool:
    return (_first_line(path) == JOINT_LOG_MAGIC
            or (rtde.sniff_rtde(path) and "actual_current" in _first_line(path))
            or generic.sniff_joint_log(path))


def read_ft(path, joint_names=None) -> pd.DataFrame:
    """F/T samples from an RTDE recording (``ft_raw_wrench``) or a generic F/T CSV: ``t``,
    joints (rad) [or ``attrs['rotations']``], ``fx fy fz`` (N), ``tx ty tz`` (N·m)."""
    if rtde.looks_rtde(path):
        return rtde.rtde_wrench_log(rtde.read_rtde_csv(path), joint_names)
    return generic.read_ft_log(path, joint_names)


def sniff_ft(path) -> bool:
    return ((rtde.sniff_rtde(path) and "ft_raw_wrench_0" in _first_line(path))
            or generic.sniff_ft_log(path))


def static_wrenches(samples: pd.DataFrame, joint_names, tol: float = 2e-4,
                    min_samples: int = 5) -> pd.DataFrame:
    """Average F/T samples per static pose (the table :func:`identify_payload_ft` takes).

    Rows are grouped by the ``pose`` column when there is one, else into stretches where every
    joint stays within ``tol`` rad (motion between poses is dropped) of at least
    ``min_samples`` rows.

    Returns
    -------
    pandas.DataFrame
        ``pose``, ``t``, the joints, ``fx … tz`` (means) and ``<axis>_std``, ``n_samples``.
    """
    names = list(joint_names)
    where = samples.attrs.get("source", "F/T log")
    if "pose" in samples.columns:
        groups = [g.index.to_numpy() for _, g in samples.groupby("pose", sort=False)]
    elif all(n in samples.columns for n in names):
        from calibkit.io.streams import static_plateaus

        t = samples["t"].to_numpy(float)
        pl = static_plateaus(t, samples[names].to_numpy(float), tol=tol, min_duration=0.0)
        groups = [np.flatnonzero((t >= a) & (t <= b)) for a, b in zip(pl["t_start"], pl["t_end"])]
    else:
        raise DataError("The F/T log has neither a pose column nor joint readings to group its "
                        "rows into static poses.", where=where,
                        fix="Add a pose column (the pose number of each row).")
    rows = []
    for k, idx in enumerate(g for g in groups if len(g) >= min_samples):
        seg = samples.iloc[idx]
        row = {"pose": k, "t": float(seg["t"].mean()), "n_samples": len(idx)}
        row.update({n: float(seg[n].mean()) for n in names if n in seg.columns})
        for ax in AXES:
            row[ax] = float(seg[ax].mean())
            row[ax + "_std"] = float(seg[ax].std(ddof=1)) if len(idx) > 1 else 0.0
        rows.append(row)
    out = pd.DataFrame(rows)
    out.attrs.update({k: v for k, v in samples.attrs.items() if k != "rotations"})
    if "rotations" in samples.attrs:
        R = samples.attrs["rotations"]
        out.attrs["rotations"] = np.array([R[g].mean(axis=0) for g in groups
                                           if len(g) >= min_samples])
    if len(out) < 4:
        raise DataError(f"The F/T log has {len(out)} static poses of ≥ {min_samples} samples; "
                        "the F/T method needs at least 4.", where=where,
                        fix="Hold each pose ~1 s while recording, at 4-8 tilted poses.")
    return out


def torque_constants(cell, files=None, joint_names=None) -> tuple[dict | None, str]:
    """Joint-side torque constants (N·m per A) for logs of motor currents, and their source.

    In order: the latest ``drives`` file of the step; the ``drives:`` entry of cell.yaml
    (``torque_constants_Nm_per_A: [k1, …]`` or ``motor_torque_constant_Nm_per_A`` and
    ``gear_ratio`` lists, one value per joint); else ``(None, "...")`` — a calibkit joint log
    may carry them in its header; any other current log then stops with a CellError naming
    both ways to give them.
    """
    from calibkit import inputs

    names = list(joint_names) if joint_names is not None else list(cell.model().joint_names)
    paths = inputs.input_paths(cell, STEP, "drives")
    if paths:
        d = generic.read_drives(paths[-1], names)
        src = d.pop("source")
        return d, f"{src} ({paths[-1].name})"
    cfg = cell.config.get("drives") or {}
    if cfg:
        if "torque_constants_Nm_per_A" in cfg:
            k = np.asarray(cfg["torque_constants_Nm_per_A"], float)
        elif "motor_torque_constant_Nm_per_A" in cfg and "gear_ratio" in cfg:
            k = (np.asarray(cfg["motor_torque_constant_Nm_per_A"], float)
                 * np.asarray(cfg["gear_ratio"], float))
        else:
            raise CellError("cell.yaml `drives:` has no torque_constants_Nm_per_A.",
                            where=str(cell.path / "cell.yaml"),
                            fix="give `drives: {torque_constants_Nm_per_A: [k1, …]}` (N·m per A "
                                "at the joint, one per joint).")
        if k.shape != (len(names),) or not np.all(k > 0):
            raise CellError(f"cell.yaml `drives:` gives {k.size} torque constants for "
                            f"{len(names)} joints (all must be > 0).",
                            where=str(cell.path / "cell.yaml"), fix="one per joint.")
        return dict(zip(names, k.tolist())), str(cfg.get("source", "cell.yaml drives"))
    return None, "none given"


def check_currents(df: pd.DataFrame, kt: dict | None, cell) -> None:
    """CellError when a log of motor currents has no torque constants from anywhere."""
    names = df.attrs.get("joint_names") or []
    if any(f"cur_{n}" in df.columns for n in names) and kt is None and not df.attrs.get(
            "torque_constants"):
        from calibkit.inputs import import_hint, kind

        raise CellError(f"{Path(str(df.attrs.get('source', 'the joint log'))).name} holds motor "
                        "currents (A) but no torque constants are known.", where=str(cell.path),
                        fix="import the drive table (" + import_hint(cell, STEP, kind(STEP, "drives"))
                            + ") or add `drives: {torque_constants_Nm_per_A: [...]}` to "
                            "cell.yaml (N·m per A at the joint: motor constant × gear ratio).")


def _describe_log(df) -> str:
    n = len(df.attrs.get("joint_names") or [])
    what = "torques" if any(c.startswith("tau_") for c in df.columns) else "motor currents"
    rate = df.attrs.get("sample_rate_hz") or float("nan")
    return (f"{len(df)} rows over {df['t'].iloc[-1] - df['t'].iloc[0]:.1f} s at {rate:.4g} Hz, "
            f"{n} joints, {what}")


def _register() -> None:
    from calibkit.inputs import InputKind, register

    register(
        InputKind(STEP, "loaded_log", "joint log of the excitation run with the payload",
                  read_log, sniff_log, required=True, anchor="joint-logs",
                  describe=_describe_log),
        InputKind(STEP, "unloaded_log", "joint log of the same run without the payload",
                  read_log, sniff_log, required=False, anchor="joint-logs",
                  describe=_describe_log),
        InputKind(STEP, "ft_log", "wrist F/T readings at static poses", read_ft, sniff_ft,
                  required=False, anchor="ft-logs",
                  describe=lambda d: f"{len(d)} F/T samples"),
        InputKind(STEP, "drives", "drive table: torque constants (N·m/A at the joint)",
                  _read_drives_check, generic.sniff_drives, required=False,
                  anchor="drives", describe=lambda d: f"{len(d) - 1} torque constants"),
    )


def _read_drives_check(path) -> dict:
    """Format check of a drive table without the cell's joint names (its own joint column)."""
    df = generic._table(path, "drive table").df
    col = next((c for c in df.columns if str(c).strip().lower() == "joint"), None)
    return generic.read_drives(path, [str(v).strip() for v in df[col]] if col is not None else [])
