"""The Collect step: measure a pose plan (virtual cell) or import a real cell's files, clean.

Either way the data reach identification through the same path: the files are stored in the
cell's ``raw/`` exactly as received (the virtual cell writes what a real cell exports), read back
with :func:`calibkit.io.read_measurements`, and cleaned by :func:`calibkit.cleaning.clean`, whose
exclusions (pose ids + reasons) are recorded in the step's result. Nothing downstream knows
whether a tracker or the virtual cell produced them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.cleaning import clean
from calibkit.errors import CellError, DataError
from calibkit.io import read_measurements

STEP = "03_collect"
ROLES = ("train", "validation")


def virtual_cell(cell, **kw):
    """The virtual cell of a cell folder, as the earlier steps left it.

    Same seed → same true robot in every notebook; the scenario events recorded by the
    mastering step (a motor replaced, a zero correction entered) are replayed
    (:func:`calibkit.scenarios.open_virtual_cell`).

    Parameters
    ----------
    cell : calibkit.cell.Cell
        A cell created with ``--virtual``.
    **kw
        Passed to :class:`calibkit.sim.VirtualCell` (``payload_kg``, ``config``...).
    """
    from calibkit.scenarios import open_virtual_cell

    if cell.virtual_seed is None:
        raise CellError("This is a real cell: there is no virtual cell to measure with.",
                        where=f"cell {cell.path}", fix="Import the measurement files instead "
                        "(calibkit.collect.import_files).")
    return open_virtual_cell(cell, **kw)


def tracker_setup(cell, vcell=None, rng=None, tape_sigma_m: float = 0.03,
                  offset_sigma_m: float = 0.003):
    """What the engineer knows about the tracker before measuring: a rough setup for planning.

    On a real cell, give :class:`calibkit.poses.TrackerSetup` the tape-measured tracker position
    and the SMR nest's nominal position on the tool. On the virtual cell this plays the
    engineer's tape measure: the true placement plus ``tape_sigma_m`` (tracker) and
    ``offset_sigma_m`` (SMR on the tool) of random error — the planner never sees the truth
    itself, and identification never uses this at all.

    Returns
    -------
    calibkit.poses.TrackerSetup
    """
    from calibkit.poses import TrackerSetup

    inst = cell.instruments.get("tracker", {})
    mpe = dict(mpe_const=float(inst.get("mpe_um", 15.0)) * 1e-6,
               mpe_per_m=float(inst.get("mpe_um_per_m", 6.0)) * 1e-6)
    if cell.virtual_seed is None:
        if "position_m" not in inst or "target_offset_m" not in inst:
            raise CellError("The cell's tracker has no rough position / SMR offset for planning.",
                            where=f"{cell.path / 'cell.yaml'} (instruments.tracker)",
                            fix="Add position_m: [x, y, z] (tracker head in the robot base "
                            "frame, tape measure) and target_offset_m: [x, y, z] (SMR on the "
                            "tool) to instruments.tracker.")
        return TrackerSetup(position=np.asarray(inst["position_m"], float),
                            target_offset=np.asarray(inst["target_offset_m"], float),
                            target_normal=np.asarray(inst.get("target_normal", [0, 0, 1]), float),
                            **mpe)
    vc = vcell if vcell is not None else virtual_cell(cell)
    rng = np.random.default_rng(rng if rng is not None else cell.virtual_seed + 1000)
    t2b, s2t = vc.tracker.tracker2base, vc.tracker.target2tool
    return TrackerSetup(position=t2b[:3, 3] + rng.normal(0, tape_sigma_m, 3),
                        target_offset=s2t[:3, 3] + rng.normal(0, offset_sigma_m, 3),
                        target_normal=s2t[:3, 2], **mpe)


def measure_virtual(cell, plans: dict, *, warm_up_s: float = 2 * 3600.0, payload_kg: float = 0.0,
                    progress: bool = False, vcell=None) -> dict:
    """Run pose plans on the virtual cell and store what it exports in ``raw/``.

    Parameters
    ----------
    cell : calibkit.cell.Cell
    plans : dict role -> (N, n) array
        Joint targets per role (``"train"``, ``"validation"``), rad / m.
    warm_up_s : float
        Warm-up before measuring (the field rule: warm up first), s.
    payload_kg : float
        Payload on the tool during the measurements.
    vcell : calibkit.sim.VirtualCell, optional
        Reuse a virtual cell (its clock and thermal state carry on).

    Returns
    -------
    dict role -> raw file name in the cell
    """
    vc = vcell if vcell is not None else virtual_cell(cell, payload_kg=payload_kg)
    if warm_up_s > 0:
        vc.warm_up(warm_up_s)
    names = {}
    for role, q in plans.items():
        df = vc.measure_poses(np.asarray(q, float), unidirectional=True, progress=progress)
        name = f"collect_{role}_{_next_index(cell, role)}.csv"
        tmp = cell.path / "raw" / f".{name}.export"
        try:
            vc.to_csv(df, tmp)
            cell.store_raw(name, tmp.read_bytes(), source="virtual cell (laser tracker + "
                           "robot joint log)")
        finally:
            tmp.unlink(missing_ok=True)
        names[role] = name
    return names


def import_files(cell, files: dict) -> dict:
    """Store a real cell's measurement files in ``raw/`` exactly as received.

    Parameters
    ----------
    files : dict role -> path
        e.g. ``{"train": "tracker_day1.csv", "validation": "tracker_day1_holdout.csv"}``.

    Returns
    -------
    dict role -> raw file name in the cell
    """
    names = {}
    for role, path in files.items():
        path = Path(path)
        if not path.is_file():
            raise DataError("Measurement file not found.", where=str(path),
                            fix="Give the path of the exported tracker/robot CSV.")
        name = path.name
        cell.store_raw(name, path, source=str(path))
        names[role] = name
    return names


def _next_index(cell, role) -> int:
    existing = [n for n in cell.raw_names() if n.startswith(f"collect_{role}_")]
    return len(existing) + 1


def load_sets(cell, raw_names: dict, model=None) -> tuple[dict, dict, dict]:
    """Read stored raw files with the readers and clean them.

    Returns
    -------
    raw : dict role -> MeasurementSet as read (nothing removed)
    cleaned : dict role -> MeasurementSet
    reports : dict role -> pandas.DataFrame (pose_id, reason, check) of excluded poses
    """
    model = model if model is not None else cell.model()
    raw, cleaned, reports = {}, {}, {}
    for role, name in raw_names.items():
        _, ms = read_measurements(cell.raw_path(name), joint_names=model.joint_names)
        ms.source = name
        raw[role] = ms
        cleaned[role], reports[role] = clean(ms, model)
    return raw, cleaned, reports


def write_result(cell, raw_names: dict, cleaned: dict, reports: dict, plan: dict | None = None,
                 forecast: dict | None = None, parameters: dict | None = None):
    """Write ``steps/03_collect/result.json``: the sets, what cleaning excluded and why."""
    summary = {}
    data = {"raw": raw_names, "excluded": {}, "plan": plan or {}, "forecast": forecast or {}}
    for role in raw_names:
        summary[f"n_{role}"] = int(cleaned[role].n_poses)
        summary[f"excluded_{role}"] = int(len(reports[role]))
        data["excluded"][role] = reports[role].to_dict(orient="records")
    if forecast and "rms_mm" in forecast:
        summary["forecast_rms_mm"] = float(forecast["rms_mm"])
    if forecast and "validation_rms_mm" in forecast:
        summary["forecast_validation_rms_mm"] = float(forecast["validation_rms_mm"])
    return cell.write_result(STEP, summary, data=data, inputs=list(raw_names.values()),
                             parameters=parameters or {})


def collected_sets(cell, model=None) -> dict:
    """The cleaned training and validation sets of the Collect step (for Identify).

    The raw files are read again through the readers and the recorded exclusions re-applied,
    so the sets are exactly those the Collect step reported.
    """
    res = cell.require(STEP, for_step="04_identify")
    model = model if model is not None else cell.model()
    out = {}
    for role, name in res.data["raw"].items():
        _, ms = read_measurements(cell.raw_path(name), joint_names=model.joint_names)
        ms.source = name
        excluded = {int(r["pose_id"]) for r in res.data["excluded"].get(role, [])}
        out[role] = ms.subset(~np.isin(ms.pose_ids, list(excluded)))
    return out


def cleaning_table(reports: dict) -> pd.DataFrame:
    """One table of every excluded pose with its role and reason (empty when none)."""
    frames = [r.assign(role=role) for role, r in reports.items() if len(r)]
    if not frames:
        return pd.DataFrame(columns=["role", "pose_id", "reason", "check"])
    return pd.concat(frames, ignore_index=True)[["role", "pose_id", "reason", "check"]]



def planned_target_points(model, q, instrument) -> np.ndarray:
    """Where the target will be at the planned poses (nominal model, rough offset), (N, 3) m."""
    T = model.fk(np.asarray(q, float))
    off = np.asarray(instrument.target_offset, float).reshape(-1, 3)[0]
    return np.einsum("nij,j->ni", T[:, :3, :3], off) + T[:, :3, 3]


def acceptance_facts(cell, model, cleaned: dict, plan=None, holdout=None,
                     instrument=None) -> tuple[dict, dict]:
    """What the Collect checklist and its Accept need: the facts and the step's verdicts.

    With a plan (calibkit planned the poses): the largest tracker-to-target distance of the
    planned and hold-out targets, and the forecast's verdict against the accuracy goal. With
    imported files only (poses planned elsewhere): the largest distance actually measured
    (the points are in the instrument frame, so it is their norm), and no forecast verdict.

    Returns
    -------
    facts : dict
        ``range_m`` for :func:`calibkit.ui.checklist`'s instrument check.
    verdicts : dict name -> bool
    """
    goal = cell.tolerances["accuracy_goal_mm"]
    if plan is None:
        r = max(float(np.linalg.norm(ms.points, axis=-1).max()) for ms in cleaned.values())
        return {"range_m": r}, {}
    targets = planned_target_points(model, np.vstack([plan.q, holdout]), instrument)
    r = float(np.linalg.norm(targets - instrument.position, axis=1).max())
    return {"range_m": r}, {f"forecast hold-out RMS ≤ accuracy goal ({goal} mm)":
                            plan.forecast.validation_rms_mm <= goal}


def result_record(plan=None, *, level: str, payload_kg: float, payload_com, n_imported=None):
    """The plan, forecast and parameters :func:`write_result` records (plan may be None)."""
    params = {"level": level, "payload_kg": payload_kg, "payload_com": list(payload_com)}
    if plan is None:
        return {"plan": None, "forecast": None,
                "parameters": {**params, "imported": True, "n_poses": n_imported}}
    return {"plan": plan.summary(),
            "forecast": {"rms_mm": plan.forecast.rms_mm, "p95_mm": plan.forecast.p95_mm,
                         "validation_rms_mm": plan.forecast.validation_rms_mm},
            "parameters": {**params, "n_poses": len(plan.q)}}
