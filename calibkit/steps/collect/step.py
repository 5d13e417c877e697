"""The Collect step: plan the poses (with an accuracy forecast), export the plan for the robot,
read what the cell measured from ``raw/03_collect/``, clean.

Inputs (``docs/formats/03_collect.md``), each with a role ``train`` / ``validation`` (no role:
``train``):

* ``measurements`` — one file with joints and instrument readings: calibkit measurement CSV
  (what the virtual cell exports), IPA laser-tracker series, FIGAROH mocap CSV;
* ``joint_log`` + ``instrument`` — paired files: the robot's joint log and the instrument's
  export, matched by pose index or time stamps (:mod:`calibkit.io.paired`);
* ``generic`` + ``mapping`` — any CSV with a YAML column mapping
  (:func:`calibkit.io.read_generic_csv`).

Per role the most recently stored source is read. When no validation file is stored, calibkit
holds out :data:`SPLIT_FRACTION` of the training file's poses itself (seed :data:`SPLIT_SEED`,
recorded in the result), so validation poses are never used to fit. Cleaning
(:func:`calibkit.core.cleaning.clean`) lists every excluded pose with its reason. Nothing here knows
whether a tracker or the virtual cell wrote the files.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit import cell_config
from calibkit import inputs as _inputs
from calibkit.core.cleaning import clean
from calibkit.collected import collected_sets, read_mapping, read_source  # noqa: F401
from calibkit.core.errors import CellError
from calibkit.io import read_measurements
from calibkit.io.generic import load_table
from calibkit.io.paired import (read_instrument_points, read_joint_log, sniff_instrument, sniff_joint_log)
from calibkit.io.readers import sniff_format

STEP = "03_collect"
ROLES = ("train", "validation")
#: Share of the training poses held out for validation when no validation file is imported.
SPLIT_FRACTION = 0.25
#: Seed of that split (``numpy.random.default_rng``).
SPLIT_SEED = 0
PLAN_CSV = "plan.csv"
PLAN_SCRIPT = "plan.script"


def _describe(ms) -> str:
    n = ms.n_poses
    return f"{n} poses, {len(ms.joint_names)} joints"


def _check_generic(path):
    t = load_table(path, what="generic measurement CSV")
    return t


_inputs.register(
    _inputs.InputKind(STEP, "measurements", "Measurements (joints + instrument in one file)",
                      read=lambda p: read_measurements(p)[1],
                      sniff=lambda p: sniff_format(p) in ("calibkit", "ipa", "figaroh"),
                      required=False, roles=ROLES, anchor="measurements", describe=_describe),
    _inputs.InputKind(STEP, "joint_log", "Robot joint log (paired with an instrument export)",
                      read=read_joint_log, sniff=sniff_joint_log, required=False, roles=ROLES,
                      anchor="paired",
                      describe=lambda d: f"{len(d['q'])} rows, {len(d['joint_names'])} joints"),
    _inputs.InputKind(STEP, "instrument", "Instrument export (points, paired with a joint log)",
                      read=read_instrument_points, sniff=sniff_instrument, required=False,
                      roles=ROLES, anchor="paired",
                      describe=lambda d: f"{len(d['points'])} points ({d['unit']})"),
    _inputs.InputKind(STEP, "generic", "Generic measurement CSV (read with a column mapping)",
                      read=_check_generic, sniff=None, required=False, roles=ROLES,
                      anchor="generic", describe=lambda t: f"{len(t.df)} rows"),
    _inputs.InputKind(STEP, "mapping", "Column mapping (YAML) of the generic CSV",
                      read=read_mapping, sniff=lambda p: Path(p).suffix in (".yaml", ".yml"),
                      required=False, anchor="generic"),
)


# ---------------------------------------------------------------------------------- planning
@dataclass
class Planned:
    """The pose plan of this step (or why there is none).

    ``plan`` (:class:`calibkit.steps.collect.poses.PosePlan`), ``holdout`` (M, n) rad / m, ``instrument``
    (:class:`calibkit.steps.collect.poses.TrackerSetup`); all None when the cell gives no rough instrument
    position (the poses were then planned elsewhere), ``note`` says so.
    """

    plan: object = None
    holdout: np.ndarray | None = None
    instrument: object = None
    note: str = ""

    def summary(self):
        if self.plan is None:
            return pd.DataFrame({"plan": [self.note]})
        return pd.Series(self.plan.summary(), dtype=object).to_frame("plan")

    def _repr_html_(self):
        return self.summary().to_html()

    def scene(self, model):
        """3D view of the planned (blue) and hold-out (grey) targets; None without a plan."""
        if self.plan is None:
            return None
        from calibkit import viz

        sc = viz.robot_scene(model, self.plan.q[0])
        viz.add_points(sc, "plan_targets", planned_target_points(model, self.plan.q,
                                                                  self.instrument))
        viz.add_points(sc, "holdout_targets", planned_target_points(model, self.holdout,
                                                                     self.instrument),
                       color=0x999999)
        return sc.show()


def instrument_setup(cell):
    """The rough instrument set-up for planning (:class:`calibkit.steps.collect.poses.TrackerSetup`), or None
    when a real cell's ``instruments.tracker`` gives no ``position_m`` / ``target_offset_m``."""
    from calibkit.steps.collect.poses import TrackerSetup

    rough = cell_config.tracker_rough_setup(cell)
    if rough is None:
        return None
    inst = cell_config.instrument(cell, STEP)
    mpe = dict(mpe_const=float(inst["mpe_um"]) * 1e-6, mpe_per_m=float(inst["mpe_um_per_m"]) * 1e-6)
    return TrackerSetup(position=np.asarray(rough["position_m"], float),
                        target_offset=np.asarray(rough["target_offset_m"], float),
                        target_normal=np.asarray(rough["target_normal"], float), **mpe)


def payload(cell) -> tuple[float, tuple]:
    """The payload declared for the measurements: mass kg and centre of mass (m, tool frame),
    from cell.yaml ``tool:`` (a virtual cell: its tool's data sheet); CellError when blank."""
    try:
        tool = cell.declared_tool(["mass_kg", "com_mm"])
    except CellError:
        cell_config.need(cell, "tool.mass_kg", STEP)
        cell_config.need(cell, "tool.com_mm", STEP)
        raise
    return float(tool["mass_kg"]), tuple(float(c) / 1e3 for c in tool["com_mm"])


def plan(cell, level: str = "full+compliance", n_poses: int = 30, n_validation: int = 100,
         smoke: bool = False, model=None) -> Planned:
    """Plan the fitting poses (D-optimal, with forecast) and the hold-out poses, and write the
    plan the robot runs: ``steps/03_collect/plan.csv`` (roles ``fit`` / ``holdout``) and
    ``plan.script`` (URScript). No plan (and a note) without a rough instrument position."""
    from calibkit.steps.collect import poses

    model = model if model is not None else cell.model()
    instrument = instrument_setup(cell)
    if instrument is None:
        return Planned(note="no plan: the cell gives no rough instrument position "
                       "(instruments.tracker.position_m / target_offset_m in cell.yaml); the "
                       "imported poses were planned elsewhere")
    kg, com = payload(cell)
    p = poses.plan_poses(model, instrument, level, n_poses=n_poses, payload_kg=kg,
                         payload_com=com, n_candidates=1000 if smoke else 5000,
                         rng=cell.virtual_seed or 0)
    hold = poses.holdout_poses(model, instrument, p.q, n=40 if smoke else n_validation, rng=1,
                               collision=p.collision)
    out = Planned(p, hold, instrument)
    write_plan(cell, out)
    return out


def write_plan(cell, planned: Planned) -> Path | None:
    """``steps/03_collect/plan.csv`` (fit then hold-out poses) and ``plan.script``."""
    if planned.plan is None:
        return None
    from calibkit.io.plan_csv import write_plan_csv

    p = planned.plan
    d = cell.step_dir(STEP)
    d.mkdir(parents=True, exist_ok=True)
    q = np.vstack([p.q, planned.holdout])
    roles = ["fit"] * len(p.q) + ["holdout"] * len(planned.holdout)
    write_plan_csv(d / PLAN_CSV, q, p.joint_names, role=roles,
                   meta={"robot": p.design.model.name, "level": p.level,
                         "approach_offset": p.approach_offset, "settle_s": p.settle_s})
    (d / PLAN_SCRIPT).write_text(p.to_urscript(), encoding="utf-8")
    return d / PLAN_CSV


def planned_target_points(model, q, instrument) -> np.ndarray:
    """Where the target will be at the planned poses (nominal model, rough offset), (N, 3) m."""
    T = model.fk(np.asarray(q, float))
    off = np.asarray(instrument.target_offset, float).reshape(-1, 3)[0]
    return np.einsum("nij,j->ni", T[:, :3, :3], off) + T[:, :3, 3]


# ------------------------------------------------------------------------------------ reading
def _role_of(cell, name) -> str:
    return cell.raw_info(name).get("role") or "train"


def sources(cell) -> dict:
    """Role -> ``{"kind", "files"}``: the most recently stored source of each role."""
    out = {}
    for name in _inputs.inputs(cell, STEP):  # oldest first: later ones win
        info = cell.raw_info(name)
        k, role = info.get("kind"), _role_of(cell, name)
        if k in ("measurements", "generic"):
            out[role] = {"kind": k, "files": [name]}
        elif k in ("joint_log", "instrument"):
            cur = out.get(role)
            pair = dict(cur["pair"]) if cur and cur["kind"] == "paired" else {}
            pair[k] = name
            out[role] = {"kind": "paired", "pair": pair,
                         "files": [pair[x] for x in ("joint_log", "instrument") if x in pair]}
    for role, s in out.items():
        if s["kind"] == "paired" and len(s["pair"]) < 2:
            have = next(iter(s["pair"]))
            other = "instrument" if have == "joint_log" else "joint_log"
            raise CellError(f"{STEP}: the {role} {have.replace('_', ' ')} has no {other} file "
                            "to pair with.", where=f"raw/{STEP}/{other}/",
                            fix="import it: " + _inputs.import_hint(cell, STEP,
                                                                    _inputs.kind(STEP, other))
                            + f" with --role {role}.")
    if "train" not in out:
        raise CellError(f"{STEP} needs a training measurement file: none in raw/{STEP}/.",
                        where=str(cell.path), fix="import one: " + _inputs.import_hint(cell, STEP))
    return out


def split_ids(pose_ids, fraction: float = SPLIT_FRACTION, seed: int = SPLIT_SEED) -> np.ndarray:
    """The pose ids held out for validation: a seeded random ``fraction`` of them (sorted)."""
    ids = np.asarray(pose_ids)
    n = int(round(fraction * len(ids)))
    pick = np.random.default_rng(seed).permutation(len(ids))[:n]
    return np.sort(ids[pick])


@dataclass
class Loaded:
    """What the step read: per role the set as read, cleaned, the exclusion report; the sources
    and the hold-out split (None when a validation file was imported)."""

    raw: dict
    cleaned: dict
    reports: dict
    sources: dict
    split: dict | None


def load_sets(cell, model=None) -> Loaded:
    """Read the stored files of ``raw/03_collect/`` through the readers and clean them."""
    model = model if model is not None else cell.model()
    srcs = sources(cell)
    raw = {role: read_source(cell, s, model) for role, s in srcs.items() if role in ROLES}
    split = None
    if "validation" not in raw:
        ms = raw["train"]
        val = split_ids(ms.pose_ids)
        split = {"fraction": SPLIT_FRACTION, "seed": SPLIT_SEED,
                 "validation_pose_ids": val.tolist(), "from": "train"}
        is_val = np.isin(ms.pose_ids, val)
        raw = {"train": ms.subset(~is_val), "validation": ms.subset(is_val)}
    cleaned, reports = {}, {}
    for role, ms in raw.items():
        cleaned[role], reports[role] = clean(ms, model)
    return Loaded(raw, cleaned, reports, srcs, split)


def cleaning_table(loaded) -> pd.DataFrame:
    """One table of every excluded pose with its role and reason (empty when none)."""
    reports = loaded.reports if isinstance(loaded, Loaded) else loaded
    frames = [r.assign(role=role) for role, r in reports.items() if len(r)]
    if not frames:
        return pd.DataFrame(columns=["role", "pose_id", "reason", "check"])
    return pd.concat(frames, ignore_index=True)[["role", "pose_id", "reason", "check"]]


def write_result(cell, loaded: Loaded, planned: Planned | None = None,
                 level: str = "full+compliance"):
    """Write ``steps/03_collect/result.json``: the sources, the split, what cleaning excluded
    and why, the plan and its forecast, the payload declared for the measurements."""
    rec = result_record(cell, loaded, planned, level)
    files = sorted({f for s in loaded.sources.values() for f in s["files"]})
    return cell.write_result(STEP, rec["summary"], data=rec["data"], inputs=files,
                             parameters=rec["parameters"])


def result_record(cell, loaded: Loaded, planned: Planned | None, level: str) -> dict:
    """Summary, data and parameters :func:`write_result` records."""
    plan_ = planned.plan if planned is not None else None
    kg, com = payload(cell)
    summary, excluded = {}, {}
    for role in loaded.cleaned:
        summary[f"n_{role}"] = int(loaded.cleaned[role].n_poses)
        summary[f"excluded_{role}"] = int(len(loaded.reports[role]))
        excluded[role] = loaded.reports[role].to_dict(orient="records")
    summary["validation_source"] = "held out by calibkit" if loaded.split else "file"
    forecast = {}
    if plan_ is not None:
        forecast = {"rms_mm": plan_.forecast.rms_mm, "p95_mm": plan_.forecast.p95_mm,
                    "validation_rms_mm": plan_.forecast.validation_rms_mm}
        summary["forecast_rms_mm"] = float(forecast["rms_mm"])
        summary["forecast_validation_rms_mm"] = float(forecast["validation_rms_mm"])
    srcs = {role: {**s, "role": role} for role, s in loaded.sources.items()}
    if loaded.split:
        srcs["validation"] = {**loaded.sources["train"], "role": "validation",
                              "pose_ids": loaded.split["validation_pose_ids"]}
    data = {"raw": {role: " + ".join(s["files"]) for role, s in srcs.items()},
            "sources": srcs, "split": loaded.split, "excluded": excluded,
            "plan": plan_.summary() if plan_ is not None else {}, "forecast": forecast}
    params = {"level": level, "payload_kg": kg, "payload_com": list(com),
              "imported": plan_ is None,
              "n_poses": len(plan_.q) if plan_ is not None else
              int(sum(ms.n_poses for ms in loaded.cleaned.values()))}
    return {"summary": summary, "data": data, "parameters": params}


def acceptance_facts(cell, model, loaded: Loaded, planned: Planned | None = None
                     ) -> tuple[dict, dict]:
    """What the Collect checklist and its Accept need: the facts and the step's verdicts.

    With a plan: the largest tracker-to-target distance of the planned and hold-out targets,
    and the forecast's verdict against the accuracy goal. Without (poses planned elsewhere):
    the largest distance measured (the points are in the instrument frame: their norm).

    Returns
    -------
    facts : dict
        ``range_m`` for :func:`calibkit.workflow.ui.checklist`'s instrument check.
    verdicts : dict name -> bool
    """
    if planned is None or planned.plan is None:
        r = max(float(np.nanmax(np.linalg.norm(ms.points, axis=-1)))
                for ms in loaded.cleaned.values() if ms.n_poses)
        return {"range_m": r}, {}
    goal = cell_config.accuracy_goal_mm(cell)
    p, inst = planned.plan, planned.instrument
    targets = planned_target_points(model, np.vstack([p.q, planned.holdout]), inst)
    r = float(np.linalg.norm(targets - inst.position, axis=1).max())
    return {"range_m": r}, {f"forecast hold-out RMS ≤ accuracy goal ({goal} mm)":
                            p.forecast.validation_rms_mm <= goal}
