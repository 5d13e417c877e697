"""The step's result: everything the validation measured, written into the cell folder.

:class:`ValidationRun` collects the pose tests (reference condition first), vAP, settling,
paths, drift and the real-data analysis as they are measured, and turns them into the step
result: the verdict against the cell's tolerances (:meth:`ValidationRun.summary`), every
characteristic with units and conditions (:meth:`ValidationRun.data`, with the :data:`NOTES`
on what the virtual cell can show) and the attained positions (:meth:`ValidationRun.arrays`).
A failing validation is recorded with its numbers, not withheld.

Units: mm in the summary and the data, m in the arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from calibkit.core.errors import CalibkitError, CellError
from calibkit.steps.validate.cube import CubePlan
from calibkit.steps.validate.source import IdentificationSource
from calibkit.steps.validate.tables import before_after_table, load_shift, validation_gap

NOTES = [
    "Before and after are measured in the same tracker registration (the identification's "
    "instrument frame), so their difference is the model alone; the test poses were not used "
    "to fit the model.",
    "Speed: the virtual cell's static pose does not depend on speed (no servo lag, friction or "
    "dynamics-dependent pose error), so AP and RP at 100/50/10 % speed differ by noise only. "
    "Speed changes the transient, shown by the stabilisation time and overshoot of the "
    "settling scenario (joint elasticity, damping ratio 0.05 assumed).",
    "Paths are quasi-static on the virtual cell (dense poses, no trajectory generator): AT and "
    "RT are geometric and compliance errors along the path; corner deviations (CR, CO) and "
    "path velocity (AV, RV, FV) need a real controller and are not measured here.",
    "The pose test approaches each pose unidirectionally in joint space, like the calibration "
    "poses; vAP (approach from three directions) and the paths show the backlash the "
    "calibration cannot remove.",
]


def instrument_sigma(cell, plan: CubePlan, instrument2base) -> float:
    """The tracker's stated σ per axis at the cube centre, m: MPE / (2√3) with the cell's
    ``instruments.tracker`` MPE (:func:`calibkit.cell_config.instrument_sigma_m`)."""
    from calibkit.cell_config import instrument_sigma_m

    r = float(np.linalg.norm(plan.cube.centre - np.asarray(instrument2base, float)[:3, 3]))
    return instrument_sigma_m(cell, r, "08_validate")


@dataclass
class ValidationRun:
    """Everything the validation step measured, and its result for the cell folder.

    Fill the optional parts as they are measured; :meth:`write` records what is there.
    """

    source: IdentificationSource
    plan: CubePlan | None
    rated_load_kg: float
    pose_tests: list = field(default_factory=list)  # [(before, after)], reference first
    vap: dict | None = None  # {"before": {...}, "after": {...}} from multidirectional_test
    settling: dict | None = None  # condition label -> settling_test
    paths: dict | None = None  # name -> {"before": PathTest, "after": PathTest}
    drift: dict | None = None  # {"before": ..., "after": ...} from drift_test
    real_data: dict | None = None  # ipa_iso_cubes
    gap_factor: float = 2.0
    notes: list = field(default_factory=lambda: list(NOTES))
    instrument_sigma_m: float | None = None  # tracker σ per axis at the cube (instrument_sigma)

    @property
    def reference(self):
        """The (before, after) pose tests at the first condition (100 % load, 100 % speed)."""
        if not self.pose_tests:
            raise CalibkitError("No pose test has been run.", where="ValidationRun",
                                fix="Import the pose test logs (kind pose_test).")
        return self.pose_tests[0]

    def table(self) -> pd.DataFrame:
        """:func:`before_after_table` of the pose tests."""
        return before_after_table(self.pose_tests)

    def gap(self) -> dict:
        """:func:`validation_gap` of the calibrated per-visit RMS at the reference condition."""
        before, after = (t.characteristics() for t in self.reference)
        return validation_gap(after["error_rms"] * 1e3, self.source.train_rms_mm,
                              self.gap_factor, before["error_rms"] * 1e3)

    def summary(self, tolerances: dict) -> dict:
        """Headline numbers (mm) and verdicts against the cell's tolerances."""
        goal = float(tolerances.get("accuracy_goal_mm", 0.2))
        rgoal = float(tolerances.get("repeatability_goal_mm", 0.05))
        if not self.pose_tests:
            return self._real_summary(goal, rgoal)
        b, a = (t.characteristics() for t in self.reference)
        gap = self.gap()
        meets_acc = bool(a["error_mean"] * 1e3 <= goal)
        meets_rep = bool(a["RP_l_max"] * 1e3 <= rgoal)
        return {
            "verdict": "pass" if meets_acc and meets_rep else "fail",
            "ap_after_mm": a["AP_p_max"] * 1e3, "ap_before_mm": b["AP_p_max"] * 1e3,
            "rp_after_mm": a["RP_l_max"] * 1e3, "rp_before_mm": b["RP_l_max"] * 1e3,
            "mean_error_after_mm": a["error_mean"] * 1e3,
            "mean_error_before_mm": b["error_mean"] * 1e3,
            "accuracy_goal_mm": goal, "meets_accuracy_goal": meets_acc,
            "repeatability_goal_mm": rgoal, "meets_repeatability_goal": meets_rep,
            "identification_validation_rms_mm": self.source.validation_rms_mm,
            "identification_train_rms_mm": self.source.train_rms_mm,
            "gap_ratio": gap["ratio"], "gap_flagged": gap["flagged"],
            "cube_side_mm": self.plan.cube.side * 1e3, "n_cycles": int(a["poses"]["P1"]["n"]),
        }

    def _real_summary(self, goal: float, rgoal: float) -> dict:
        """The summary of a validation on a real series of ISO cubes alone (no P1..P5 test):
        AP per cube (largest of its poses), mean over the cubes; RP at the visited centres."""
        if not self.real_data:
            raise CalibkitError("No pose test and no real-data cubes.", where="ValidationRun",
                                fix="give a pose test or the real-data cubes.")
        cubes, cent = self.real_data["cubes"], self.real_data["centres"]
        after = "AP_max_mm_after" in cubes.columns
        ap_b = float(cubes["AP_max_mm"].mean())
        ap_a = float(cubes["AP_max_mm_after"].mean()) if after else None
        me_b = float(cubes["AP_mean_mm"].mean())
        me_a = float(cubes["AP_mean_mm_after"].mean()) if after else None
        rp = float(cent["RP_l_mm"].max()) if len(cent) else None
        meets_acc = bool(me_a is not None and me_a <= goal)
        meets_rep = bool(rp is not None and rp <= rgoal)
        return {"verdict": "pass" if meets_acc and meets_rep else "fail",
                "ap_after_mm": ap_a, "ap_before_mm": ap_b, "rp_after_mm": rp,
                "rp_before_mm": rp, "mean_error_after_mm": me_a, "mean_error_before_mm": me_b,
                "accuracy_goal_mm": goal, "meets_accuracy_goal": meets_acc,
                "repeatability_goal_mm": rgoal, "meets_repeatability_goal": meets_rep,
                "identification_validation_rms_mm": self.source.validation_rms_mm,
                "identification_train_rms_mm": self.source.train_rms_mm,
                "gap_ratio": None, "gap_flagged": False, "cube_side_mm": None,
                "n_cycles": None, "n_cubes": int(self.real_data["n_cubes"]),
                "basis": "real ISO cube series (AP: mean over the cubes of the largest AP_p)"}

    def data(self) -> dict:
        """Every characteristic with units and conditions (JSON-ready)."""
        def mm(x):
            return None if x is None else float(x) * 1e3

        conds = []
        for pair in self.pose_tests:
            for t in pair:
                c = t.characteristics()
                conds.append({
                    "condition": t.condition.label, "load_kg": t.load_kg,
                    "load_pct": 100 * t.condition.load_fraction,
                    "speed_pct": 100 * t.condition.speed_fraction,
                    "model": {"before": "nominal", "after": "calibrated"}[t.which],
                    "poses": {k: {"AP_p_mm": mm(p["AP_p"]), "AP_x_mm": mm(p["AP_x"]),
                                  "AP_y_mm": mm(p["AP_y"]), "AP_z_mm": mm(p["AP_z"]),
                                  "RP_l_mm": mm(p["RP_l"]), "n": p["n"]}
                              for k, p in c["poses"].items()},
                    "AD_P2_P4_mm": mm(c["AD_p"]), "RD_P2_P4_mm": mm(c["RD_p"]),
                    "AP_max_mm": mm(c["AP_p_max"]), "RP_max_mm": mm(c["RP_l_max"]),
                    "error_mean_mm": mm(c["error_mean"]), "error_rms_mm": mm(c["error_rms"]),
                    "error_max_mm": mm(c["error_max"]), "dropouts": c["n_dropouts"]})
        notes = list(self.notes)
        if self.instrument_sigma_m is not None:
            s = self.instrument_sigma_m
            notes.append(f"The tracker's stated noise, σ ≈ {s * 1e3:.4f} mm per axis at the cube, "
                         f"alone gives RP_l ≈ {3.62 * s * 1e3:.3f} mm (3.62 σ): the measured RP "
                         "is the robot's repeatability combined with the instrument's, an upper "
                         "bound of the robot's own.")
        out = {"identification": self.source.summary(),
               "cube": self.plan.summary() if self.plan is not None else {},
               "rated_load_kg": self.rated_load_kg, "pose_tests": conds,
               "gap": self.gap() if self.pose_tests else {},
               "notes": notes, "instrument_sigma_mm": mm(self.instrument_sigma_m)}
        if len(self.pose_tests) > 1:
            low = [p for p in self.pose_tests[1:]
                   if p[0].condition.load_fraction != self.reference[0].condition.load_fraction
                   and p[0].condition.speed_fraction == self.reference[0].condition.speed_fraction]
            if low:
                out["load_shift_mm"] = {
                    "between": [self.reference[0].condition.label, low[0][0].condition.label],
                    "before": (load_shift(self.reference[0], low[0][0]) * 1e3).tolist(),
                    "after": (load_shift(self.reference[1], low[0][1]) * 1e3).tolist()}
        if self.vap:
            out["vAP_mm"] = {w: {k: mm(v["vAP_p"]) for k, v in d.items()}
                             for w, d in self.vap.items()}
        if self.settling:
            out["settling"] = {lab: {"stabilization_time_s": s["stabilization_time_s"],
                                     "overshoot_mm": mm(s["overshoot_m"]),
                                     "peak_after_mm": mm(s["peak_after_m"]),
                                     "band_mm": mm(s["band_m"]),
                                     "cycles": int(len(s["per_cycle"]))}
                               for lab, s in self.settling.items()}
        if self.paths:
            out["paths"] = {name: {w: {k: (mm(v) if k in ("AT_p", "RT_l", "length_m") else v)
                                       for k, v in pt.characteristics().items()}
                                   for w, pt in d.items()} for name, d in self.paths.items()}
        if self.drift:
            out["drift"] = {w: {"dAP_mm": mm(d["dAP_p"]), "dRP_mm": mm(d["dRP_l"]),
                                "t_h": (np.asarray(d["t_s"]) / 3600).tolist(),
                                "AP_mm": (np.asarray(d["AP_p"]) * 1e3).tolist(),
                                "RP_mm": (np.asarray(d["RP_l"]) * 1e3).tolist()}
                            for w, d in self.drift.items()}
        if self.real_data:
            rd = self.real_data
            cubes = rd["cubes"]
            out["real_data"] = {
                "source": rd.get("source"), "calibration": rd.get("calibration"),
                "n_rows": rd["n_rows"], "n_cubes": rd["n_cubes"],
                "n_runs": rd["n_runs"], "registration_rms_mm": rd["registration_rms_mm"],
                "cubes": cubes.reset_index().to_dict(orient="records"),
                "centres": rd["centres"].to_dict(orient="records"), "cannot": rd["cannot"]}
        return out

    def arrays(self) -> dict:
        """Attained positions of the pose tests, (conditions, 2, cycles, 5, 3) m, and commands."""
        if not self.pose_tests:
            return {}
        att = np.array([[t.attained for t in pair] for pair in self.pose_tests])
        return {"attained_m": att, "commanded_m": self.reference[0].commanded,
                "q_before": self.reference[0].q, "q_after": self.reference[1].q}

    def write(self, cell, parameters: dict | None = None):
        """Write ``steps/08_validate/result.json`` (upstream: the 04_identify validated, and
        05_tcp_frames if present), whatever the verdict: a failing validation is recorded
        (``summary["verdict"] == "fail"``, with its numbers), not withheld.

        Raises
        ------
        CellError
            The calibration under test is not the cell's 04_identify (a stand-alone
            :func:`quick_identification` is not a result of this cell).
        """
        from calibkit.cell import notebook_for

        if self.source.origin != "04_identify":
            raise CellError(f"08_validate validates the cell's 04_identify calibration; this run "
                            f"validated a {self.source.origin!r} one.", where=str(cell.path),
                            fix=f"run {notebook_for('04_identify')}, then validate "
                                "calibration_from_cell(cell).")
        ups = {"04_identify": cell.require("04_identify", for_step="08_validate")}
        if cell.has_result("05_tcp_frames"):
            ups["05_tcp_frames"] = cell.read_result("05_tcp_frames")
        return cell.write_result("08_validate", self.summary(cell.tolerances), data=self.data(),
                                 arrays=self.arrays(), upstream=ups,
                                 parameters=parameters or {})
