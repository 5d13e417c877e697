"""The 01_master step over a cell's files: inputs, the sweep plan, one mastering session, result.

The step reads only ``raw/01_master/`` (:mod:`calibkit.inputs`):

- ``marks`` — reference-mark joint readings (:func:`calibkit.io.mastering.read_marks`), one file
  per reading, role ``as_found`` or ``after_correction``;
- ``sweeps`` — single-joint sweep measurements (:func:`calibkit.io.mastering.read_sweeps`),
  role ``as_found`` (measured before the corrections were entered: after a service, what
  changed) or ``after_correction``.

A **session** is one mastering: the files stored since the ones the stored ``01_master``
result used (re-running on the same files re-analyses that result's session, against the
baseline it was compared with). Without roles, the first marks file of the session is the
as-found reading and the last one, when there are two or more, the reading after correction;
role-less sweeps are the final sweeps. The previous result's sweeps are the **baseline**: the
session's as-found sweeps (or its final ones) are compared with them (:func:`zero_shifts`).

The step writes the sweep plan ``steps/01_master/sweep_plan.csv`` (:func:`write_plan`) that the
controller runs: the previous mastering's plan (compare like with like) or one around a given
reference pose.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit import inputs as _inputs
from calibkit.core.errors import CellError, DataError
from calibkit.io import mastering as mio
from calibkit.steps.master.circle_point import CirclePointResult, circle_point_analysis
from calibkit.steps.master.marks import MasteringCheck, mastering_from_marks
from calibkit.steps.master.nominal import (DEFAULT_AXIS_TOL_DEG, DEFAULT_AXIS_TOL_MM,
                                        NominalComparison, compare_with_nominal)
from calibkit.steps.master.shifts import ZeroShiftResult, zero_shifts

STEP = "01_master"
ROLES = ("as_found", "after_correction")
PLAN_FILE = "sweep_plan.csv"

_inputs.register(
    _inputs.InputKind(STEP, "marks", "reference-mark joint readings", mio.read_marks,
                      sniff=mio.sniff_marks, required=True, roles=ROLES, anchor="marks",
                      describe=lambda df: f"{len(df)} joint(s) on their marks "
                                          f"(unit {df.attrs.get('unit')})"),
    _inputs.InputKind(STEP, "sweeps", "single-joint sweep measurements (laser tracker)",
                      mio.read_sweeps, sniff=mio.sniff_sweeps, required=True, roles=ROLES,
                      anchor="sweeps",
                      describe=lambda df: f"{df['sweep'].nunique()} sweep(s), {len(df)} points, "
                                          f"{int((~df['visible']).sum())} drop-out(s)"),
)


# ----------------------------------------------------------------------------- joints
def joint_index(label, names) -> int:
    """Model index of a file's joint label: the name, or ``J1``/``A1``/``axis 1``/``1``."""
    s = str(label).strip()
    if s in names:
        return names.index(s)
    m = re.fullmatch(r"(?:j|a|joint|axis|q)?[ _]?(\d+)", s, re.I)
    if m and 1 <= int(m.group(1)) <= len(names):
        return int(m.group(1)) - 1
    raise DataError(f"Unknown joint {s!r}.", where="joint label",
                    fix=f"use the model's names {names} or J1…J{len(names)}.")


def _prismatic_si(values, unit: str) -> np.ndarray:
    """A prismatic joint's value as read with an angle factor, back to m (mm for deg files)."""
    v = np.asarray(values, float)
    return v / (np.pi / 180.0) * 1e-3 if unit == "deg" else v


def marks_table(model, df: pd.DataFrame) -> pd.DataFrame:
    """A read mark file on the model's joints: ``joint``, ``reading_rad``, ``reference_rad``."""
    names = list(model.joint_names)
    src = df.attrs.get("source", "reference-mark file")
    out = df.copy()
    try:
        idx = [joint_index(j, names) for j in df["joint"]]
    except DataError as e:
        raise DataError(e.what, where=src, fix=e.fix) from None
    out["joint"] = [names[k] for k in idx]
    for k, row in zip(idx, out.index):
        if model.joint_types[k] == "prismatic":
            for c in ("reading_rad", "reference_rad"):
                out.loc[row, c] = _prismatic_si(out.loc[row, c], df.attrs.get("unit", "rad"))
    return out


def sweeps_table(model, frames) -> pd.DataFrame:
    """Read sweep files on the model's joints, concatenated; a joint swept in several files
    is taken from the last one. Columns as :func:`~calibkit.steps.master.sweeps.split_sweeps`."""
    names = list(model.joint_names)
    parts = {}
    for df in frames:
        src = df.attrs.get("source", "sweep file")
        cols = df.attrs.get("joints", [])
        try:
            idx = [joint_index(c, names) for c in cols]
            sw = [names[joint_index(s, names)] for s in df["sweep"]]
        except DataError as e:
            raise DataError(e.what, where=src, fix=e.fix) from None
        if sorted(idx) != list(range(len(names))):
            miss = [names[k] for k in range(len(names)) if k not in idx]
            raise DataError(f"The sweep file lacks the joint(s) {miss}.", where=src,
                            fix="export the readings of every joint on every row.")
        d = df.rename(columns={c: names[k] for c, k in zip(cols, idx)}).copy()
        d["sweep"] = sw
        for k, j in enumerate(names):
            if model.joint_types[k] == "prismatic":
                d[j] = _prismatic_si(d[j], df.attrs.get("joint_unit", "rad"))
        d["pose"] = np.arange(len(d))
        d["file"] = Path(src).name
        for j in pd.unique(d["sweep"]):
            parts[j] = d[d["sweep"] == j]
    if not parts:
        raise DataError("No sweeps.", where="raw/01_master/sweeps",
                        fix="measure the sweeps of the plan and import them.")
    out = pd.concat([parts[j] for j in names if j in parts], ignore_index=True)
    return out[["sweep", "pose", *names, "tracker_x", "tracker_y", "tracker_z", "visible", "t",
                "file"]]


# ----------------------------------------------------------------------------- session
def _seq(cell, name) -> int:
    return int(cell.raw_info(name).get("seq", 0))


@dataclass
class Session:
    """The files of one mastering (raw names) and the result it is compared with."""

    marks_as_found: str
    marks_after: str | None
    sweeps_as_found: list = field(default_factory=list)
    sweeps_final: list = field(default_factory=list)
    previous: object = None
    reanalysis: bool = False

    @property
    def names(self) -> list[str]:
        out = [self.marks_as_found] + ([self.marks_after] if self.marks_after else [])
        return out + [n for n in self.sweeps_as_found + self.sweeps_final if n not in out]


def session(cell) -> Session:
    """The current mastering session's files (module docstring)."""
    prev = cell.read_result(STEP) if cell.has_result(STEP) else None
    names = {k: _inputs.inputs(cell, STEP, k) for k in ("marks", "sweeps")}
    used = set((prev.provenance.get("inputs") or {}) if prev is not None else ())
    last_used = max((_seq(cell, n) for n in used if n in cell.raw_names()), default=0)
    new = {k: [n for n in v if _seq(cell, n) > last_used] for k, v in names.items()}
    reanalysis = not new["marks"] and not new["sweeps"] and bool(used)
    if reanalysis:
        new = {k: [n for n in v if n in used] for k, v in names.items()}
    if not new["marks"]:
        raise CellError("01_master: no reference-mark reading in this mastering session "
                        "(only sweeps were imported since the last mastering).",
                        where=f"{cell.path}/raw/01_master/marks",
                        fix="import the readings at the marks: "
                            + _inputs.import_hint(cell, STEP, _inputs.kind(STEP, "marks")) + ".")

    def role(n):
        return cell.raw_info(n).get("role")

    m = new["marks"]
    found = [n for n in m if role(n) == "as_found"] or [n for n in m if role(n) is None][:1]
    after = [n for n in m if role(n) == "after_correction"] or \
        [n for n in m if role(n) is None][1:][-1:]
    as_found = found[-1] if found else m[0]
    after_n = after[-1] if after and after[-1] != as_found else None
    s = new["sweeps"]
    sw_found = [n for n in s if role(n) == "as_found"]
    sw_final = [n for n in s if role(n) != "as_found"] or sw_found
    return Session(as_found, after_n, sw_found, sw_final,
                   prev if (prev is not None and not reanalysis) else None, reanalysis)


def is_new_session(cell) -> bool:
    """Whether files were stored since the stored result's (a new mastering has begun)."""
    if not cell.has_result(STEP):
        return bool(_inputs.inputs(cell, STEP))
    used = set(cell.read_result(STEP).provenance.get("inputs") or ())
    last = max((_seq(cell, n) for n in used if n in cell.raw_names()), default=0)
    return any(_seq(cell, n) > last for n in _inputs.inputs(cell, STEP))


def virtual_options(cell, files=None, service_joint=None, service_shift_deg: float = 0.3,
                    points_per_sweep: int = 20, smoke: bool = False) -> dict:
    """Options of ``acquire(cell, "01_master", ...)``: on a virtual cell with a service named
    (and no files given, no new session yet), the virtual operator measures again after
    replacing that motor; otherwise the default (import the files, or measure when missing)."""
    opts = {"n_points": int(points_per_sweep), "step_deg": 10.0 if smoke else 5.0}
    if service_joint and files is None and cell.virtual_seed is not None and \
            cell.has_result(STEP) and not is_new_session(cell):
        opts.update(measure=True, service_joint=service_joint,
                    service_shift_deg=float(service_shift_deg))
    return opts


# ----------------------------------------------------------------------------- the plan
def plan_path(cell) -> Path:
    """``steps/01_master/sweep_plan.csv``."""
    return cell.step_dir(STEP) / PLAN_FILE


def write_plan(cell, reference_pose_deg=None, n_points: int = 20, half_span_deg: float = 30.0):
    """Write the sweep plan the controller runs, ``steps/01_master/sweep_plan.csv``.

    The previous mastering's plan when there is one (the comparison needs the same readings),
    else single-joint sweeps of ±``half_span_deg`` (±100 mm for a prismatic joint) around
    ``reference_pose_deg`` — a pose where the tracker sees the SMR through every sweep,
    found by jogging. Without either, no plan is written (sweep by hand, or — on the virtual
    cell — the virtual operator finds a pose and writes the plan).

    Returns
    -------
    pandas.DataFrame or None
        The plan (``sweep``, ``index``, joints in rad), or None.
    """
    from calibkit.steps.master.results import plan_from_result
    from calibkit.steps.master.sweeps import plan_sweeps

    model = cell.model()
    names = list(model.joint_names)
    plan = None
    if cell.has_result(STEP):
        plan = plan_from_result(cell.read_result(STEP))
        if plan is not None and list(plan.columns[2:]) != names:
            plan = None
    if plan is None and reference_pose_deg is not None:
        q = np.asarray(reference_pose_deg, float).reshape(len(names))
        rev = np.array([t == "revolute" for t in model.joint_types])
        q_ref = np.where(rev, np.deg2rad(q), q * 1e-3)
        hs = np.where(rev, np.deg2rad(half_span_deg), 0.1)
        ranges = np.clip(np.stack([q_ref - hs, q_ref + hs], 1), model.lower[:, None],
                         model.upper[:, None])
        plan = plan_sweeps(model, q_ref, ranges, n_points=n_points, margin=0.0)
    if plan is not None:
        mio.write_sweep_plan(plan, names, plan_path(cell))
    return plan


def read_plan(cell) -> pd.DataFrame | None:
    """The sweep plan in ``steps/01_master/sweep_plan.csv``, or None."""
    p = plan_path(cell)
    return mio.read_sweep_plan(p) if p.is_file() else None


# ----------------------------------------------------------------------------- the run
@dataclass
class MasterRun:
    """One mastering session analysed (:func:`run`)."""

    session: Session
    check: MasteringCheck
    recheck: MasteringCheck | None
    cpa: CirclePointResult | None
    nominal: NominalComparison | None
    shifts: ZeroShiftResult | None
    baseline: CirclePointResult | None
    plan: pd.DataFrame | None
    service: dict | None
    marks_after_table: pd.DataFrame | None = None

    @property
    def final(self) -> MasteringCheck:
        return self.recheck if self.recheck is not None else self.check

    def verdicts(self) -> dict:
        return {"every joint within tolerance after correction": self.final.ok}

    def shifts_table(self):
        """Zero changes since the previous mastering, or a sentence saying why there are none."""
        if self.shifts is None:
            return ("first mastering of this cell (or no sweeps): nothing to compare with"
                    if self.baseline is None else "no sweeps in this session")
        return self.shifts.table[["shift_deg", "std_deg", "tool_effect_mm", "significant"]]


def run(cell, files=None, tool_point=None, service_joint=None) -> MasterRun:
    """Analyse the current mastering session of a cell (marks, sweeps, comparisons).

    Parameters
    ----------
    cell : calibkit.cell.Cell
    files : calibkit.workflow.acquire.StepFiles, optional
        Unused beyond documenting that :func:`acquire` ran; the session is read from ``raw/``.
    tool_point : (3,) array_like, optional
        Tool point in the flange frame for the lever arms, m.
    service_joint : str, optional
        The joint whose motor was replaced (the engineer knows), for the after-service record.

    Returns
    -------
    MasterRun
    """
    from calibkit.steps.master.results import baseline_from_result, has_sweeps

    model = cell.model()
    tol = cell.tolerances
    ses = session(cell)
    raw = cell.path / "raw"
    kw = dict(tol_deg=tol["mastering_tol_deg"], tool_point=tool_point)
    check = mastering_from_marks(model, marks_table(model, mio.read_marks(raw /
                                                                          ses.marks_as_found)),
                                 **kw)
    recheck = None
    if ses.marks_after:
        recheck = mastering_from_marks(model, marks_table(model, mio.read_marks(
            raw / ses.marks_after)), **kw)
    cpa = nominal = shifts = baseline = None
    if ses.previous is not None and has_sweeps(ses.previous):
        baseline = baseline_from_result(model, ses.previous)
    elif ses.reanalysis and cell.has_result(STEP) and has_sweeps(cell.read_result(STEP),
                                                                  prefix="baseline_"):
        baseline = baseline_from_result(model, cell.read_result(STEP), prefix="baseline_")
    if ses.sweeps_final:
        final = sweeps_table(model, [mio.read_sweeps(raw / n) for n in ses.sweeps_final])
        cpa = circle_point_analysis(model, final, source="raw/01_master/sweeps")
        nominal = compare_with_nominal(
            model, cpa, tol_deg=tol["mastering_tol_deg"],
            tol_axis_deg=tol.get("mastering_axis_tol_deg", DEFAULT_AXIS_TOL_DEG),
            tol_axis_mm=tol.get("mastering_axis_tol_mm", DEFAULT_AXIS_TOL_MM))
        if baseline is not None:
            found = (sweeps_table(model, [mio.read_sweeps(raw / n) for n in ses.sweeps_as_found])
                     if ses.sweeps_as_found else final)
            shifts = zero_shifts(baseline, found)
    service = None
    if service_joint or (shifts is not None and (shifts.changed or check.failing)
                         and ses.sweeps_as_found):
        from calibkit.steps.master.results import after_service_summary

        service = after_service_summary(service_joint, check, shifts)
    return MasterRun(ses, check, recheck, cpa, nominal, shifts, baseline, read_plan(cell),
                     service)


def write(cell, run_: MasterRun, parameters=None) -> Path:
    """Write the ``01_master`` result of a run (its inputs: the session's files)."""
    from calibkit.steps.master.results import master_result

    model = cell.model()
    summary, data, arrays = master_result(
        model, run_.check, run_.recheck, run_.cpa, run_.nominal, run_.shifts,
        after_service=run_.service,
        applied=run_.check.needed if run_.recheck is not None else None, plan=run_.plan,
        baseline=run_.baseline)
    return cell.write_result(STEP, summary, data, arrays, inputs=run_.session.names,
                             parameters=dict(parameters or {}))
