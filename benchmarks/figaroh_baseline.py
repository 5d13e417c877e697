"""FIGAROH 1.0.2 baseline on the TIAGo motion-capture data, run in-process.

This drives the real FIGAROH package (``pip install -r benchmarks/requirements.txt``), not a
re-implementation: a unified-format FIGAROH config is written to a temporary YAML, a
``BaseCalibration`` subclass (the per-robot class figaroh-examples ships, reconstructed from the
package's own docstrings) loads it with the URDF and the CSVs, and ``initialize()`` + ``solve()``
do the parameter selection, the scipy ``least_squares`` (``method="lm"``, finite-difference
Jacobian) fit with outlier rounds, and the held-out validation. The numbers printed are FIGAROH's
own metrics (``evaluation_metrics["rmse"]``, ``results_data["validation_metrics"]``).

Levels (the three rows of the published table):

========  ================================  ==========================================  ======
level     FIGAROH ``calibration_level``     parameter selection (``estimation.method``)  params
========  ================================  ==========================================  ======
frames    ``joint_offset``                  ``excitation`` with ``excitation_k: 0``:     9
                                            every joint parameter removed, base (6) and
                                            marker position (3) frames kept
offsets   ``joint_offset``                  ``structural`` (default): QR base params,    14
                                            then the frame-absorbed offsets dropped
full      ``full_params``                   ``structural`` (default)                     30
========  ================================  ==========================================  ======

Validation follows FIGAROH's own ``validation_data_file`` path: the training parameters, base
frame (base2mocap) and marker offset included, are applied unchanged to the 11-26 postures;
nothing is re-fitted on the validation day. That reproduces the published validation numbers.

Run::

    .venv/bin/python benchmarks/figaroh_baseline.py [--data-dir DIR] [--repeats 3] [--verbose]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import yaml

LEVELS = ("frames", "offsets", "full")

# level -> (FIGAROH calibration_level, FIGAROH estimation settings)
_FIGAROH_LEVEL = {
    "frames": ("joint_offset", {"method": "excitation", "excitation_k": 0.0}),
    "offsets": ("joint_offset", {"method": "structural"}),
    "full": ("full_params", {"method": "structural"}),
}

# Published FIGAROH 1.0.2 results on this pair (sample_data/public/README.md, figaroh-tiago).
PUBLISHED = {
    "frames": {"n_params": 9, "train_rms_mm": 3.37, "val_rms_mm": 4.87, "solve_seconds": None},
    "offsets": {"n_params": 14, "train_rms_mm": 2.88, "val_rms_mm": 4.23, "solve_seconds": 0.3},
    "full": {"n_params": 30, "train_rms_mm": 1.68, "val_rms_mm": 3.22, "solve_seconds": 0.7},
}

TRAIN_FILE = "qualisys_2021-11-30_static_postures.csv"
EVAL_FILE = "qualisys_2021-11-26_static_postures.csv"
URDF_FILE = "tiago_48_schunk_nomesh.urdf"

BASE_FRAME = "universe"
TOOL_FRAME = "wrist_ft_tool_link"


def default_data_dir() -> Path:
    """``$FIGAROH_TIAGO_DIR``, else ``<repo>/sample_data/public/figaroh-tiago``."""
    env = os.environ.get("FIGAROH_TIAGO_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[1] / "sample_data" / "public" / "figaroh-tiago"


def figaroh_config(level: str, train_csv, eval_csv) -> dict:
    """The unified-format (FIGAROH >= 1.0) config for one level, as a dict.

    It carries the fields of the legacy figaroh-examples TIAGo mocap ``calibration:`` section,
    under the names ``figaroh.utils.config_migration.legacy_calibration_to_unified`` maps them
    to: ``calib_level``, ``base_frame`` / ``tool_frame``, one marker on ``arm_7_joint``
    measuring x, y, z only (point 1), ``free_flyer: False``, ``non_geom: False``,
    ``outlier_eps: 0.05`` (the default), no known base/tip pose, ``data_file``. Active joints
    are not listed: FIGAROH derives them from the chain universe -> wrist_ft_tool_link
    (torso_lift_joint, arm_1_joint ... arm_7_joint). No ``extends:`` template (the templates
    are not shipped in the wheel); every field FIGAROH reads is given here.
    """
    if level not in _FIGAROH_LEVEL:
        raise ValueError(f"level must be one of {LEVELS}, got {level!r}")
    calib_level, estimation = _FIGAROH_LEVEL[level]
    return {
        "meta": {"schema_version": "2.0"},
        "robot": {"name": "tiago"},
        "tasks": {
            "calibration": {
                "enabled": True,
                "type": "kinematic_calibration",
                "kinematics": {
                    "base_frame": BASE_FRAME,
                    "tool_frame": TOOL_FRAME,
                    "free_flying_base": False,
                },
                "parameters": {
                    "calibration_level": calib_level,
                    "include_non_geometric": False,
                    "regularization_coefficient": 0.0,
                    "outlier_threshold": 0.05,
                    "random_seed": 0,
                    "estimation": dict(estimation),
                },
                "measurements": {
                    "markers": [
                        {
                            "reference_joint": "arm_7_joint",
                            "measurable_dof": [True, True, True, False, False, False],
                        }
                    ],
                    "poses": {"base_pose": None, "tool_pose": None},
                },
                "data": {
                    "source_file": str(Path(train_csv).resolve()),
                    "validation_data_file": str(Path(eval_csv).resolve()),
                },
            }
        },
    }


def _import_figaroh():
    """Import FIGAROH, silencing only ndcurves' duplicate boost converter warning."""
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*to-Python converter.*")
            import figaroh
            from figaroh.calibration import BaseCalibration
            from figaroh.calibration.calibration_tools import calc_updated_fkm
            from figaroh.tools.load_robot import load_robot
    except ImportError as e:  # pragma: no cover - depends on the optional install
        raise RuntimeError(
            "FIGAROH is not installed: pip install -r benchmarks/requirements.txt "
            f"({type(e).__name__}: {e})"
        ) from e
    return figaroh, BaseCalibration, calc_updated_fkm, load_robot


def _calibration_class():
    """The per-robot ``BaseCalibration`` subclass FIGAROH expects (figaroh-examples style)."""
    _, BaseCalibration, calc_updated_fkm, _ = _import_figaroh()

    class TiagoMocapCalibration(BaseCalibration):
        """TIAGo mocap calibration: base (mocap) frame and marker point both unknown."""

        def load_param(self, config_file, setting_type="calibration"):
            super().load_param(config_file, setting_type)
            # FIGAROH 1.0.2's config conversion does not set these; create_param_list and the
            # estimation methods read them. Both frames are fitted (mocap data).
            self.calib_config["known_baseframe"] = False
            self.calib_config["known_tipframe"] = False

        def cost_function(self, var):
            # The implementation BaseCalibration's docstring gives for derived classes.
            PEEe = calc_updated_fkm(
                self.model, self.data, var, self.q_measured, self.calib_config
            )
            residuals = self._compute_logmap_residuals(
                self.PEE_measured, PEEe, position_frame="body"
            )
            return self.apply_measurement_weighting(residuals)

        def _optimize_with_outlier_removal(self, *args, **kwargs):
            # timing only: the least_squares rounds, without FIGAROH's reporting
            t0 = time.perf_counter()
            try:
                return super()._optimize_with_outlier_removal(*args, **kwargs)
            finally:
                self.lm_seconds = time.perf_counter() - t0

    return TiagoMocapCalibration


def _run_once(level, train_csv, eval_csv, urdf):
    figaroh, _, _, load_robot = _import_figaroh()
    cls = _calibration_class()
    with tempfile.TemporaryDirectory(prefix="figaroh_tiago_") as tmp:
        cfg_path = Path(tmp) / f"tiago_mocap_{level}.yaml"
        cfg_path.write_text(yaml.safe_dump(figaroh_config(level, train_csv, eval_csv)))
        robot = load_robot(str(Path(urdf).resolve()))
        calib = cls(robot, str(cfg_path))
        t0 = time.perf_counter()
        calib.initialize()  # load CSVs, parameter selection
        setup_s = time.perf_counter() - t0
        report = io.StringIO()
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(report):  # FIGAROH prints its quality report
            result = calib.solve(enable_logging=False)
        solve_s = time.perf_counter() - t0
    return calib, result, setup_s, solve_s, report.getvalue(), figaroh.__version__


def run_figaroh(level, train_csv, eval_csv, urdf, *, repeats: int = 1) -> dict:
    """Calibrate with FIGAROH on ``train_csv`` and validate on ``eval_csv``.

    Returns ``level``, ``n_params``, ``train_rms_mm`` (FIGAROH's RMS of the point-1 position
    error norm on the training postures, outliers excluded, none are here), ``val_rms_mm``
    (the same on ``eval_csv`` with the training parameters, frames included, unchanged),
    ``solve_seconds`` (wall time of ``BaseCalibration.solve()``, median over ``repeats``
    fresh runs) and ``note``; plus ``lm_seconds`` (the least_squares rounds alone),
    ``setup_seconds`` (``initialize()``: data + parameter selection), ``param_names``,
    ``nfev``, ``n_outliers``, ``val_nominal_rms_mm``, ``success`` and ``figaroh_report``
    (FIGAROH's printed quality report).
    """
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    runs = [_run_once(level, train_csv, eval_csv, urdf) for _ in range(repeats)]
    calib, result, _, _, report, version = runs[-1]
    ev = calib.evaluation_metrics
    val = calib.results_data.get("validation_metrics") or {}
    if val.get("validation_source") != "validation_data":
        raise RuntimeError(f"FIGAROH did not load the validation file {eval_csv}")
    calib_level, estimation = _FIGAROH_LEVEL[level]
    note = (
        f"figaroh {version}, calibration_level={calib_level}, "
        f"estimation.method={estimation['method']}"
        + (f" (excitation_k={estimation['excitation_k']})" if "excitation_k" in estimation else "")
        + "; least_squares(method='lm', finite-difference Jacobian), outlier threshold 50 mm, "
        f"{ev['n_outliers']} excluded; validation = training parameters incl. base/marker "
        "frames applied unchanged (no re-fit on the validation day)"
    )
    return {
        "level": level,
        "n_params": len(result.x),
        "train_rms_mm": float(ev["rmse"]) * 1e3,
        "val_rms_mm": float(val["pos_rmse_calibrated_mm"]),
        "solve_seconds": statistics.median(r[3] for r in runs),
        "note": note,
        "lm_seconds": statistics.median(r[0].lm_seconds for r in runs),
        "setup_seconds": statistics.median(r[2] for r in runs),
        "param_names": list(calib.calib_config["param_name"]),
        "nfev": int(result.nfev),
        "n_outliers": int(ev["n_outliers"]),
        "val_nominal_rms_mm": float(val["pos_rmse_nominal_mm"]),
        "success": bool(result.success),
        "figaroh_report": report,
    }


def _fmt(x, spec):
    return "—" if x is None else format(x, spec)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=default_data_dir())
    ap.add_argument("--levels", nargs="+", choices=LEVELS, default=list(LEVELS))
    ap.add_argument("--repeats", type=int, default=3, help="fresh runs per level (timing)")
    ap.add_argument("--verbose", action="store_true", help="print FIGAROH's quality reports")
    args = ap.parse_args(argv)
    d = args.data_dir
    train, val, urdf = d / TRAIN_FILE, d / EVAL_FILE, d / URDF_FILE
    rows = [run_figaroh(lv, train, val, urdf, repeats=args.repeats) for lv in args.levels]

    print(f"FIGAROH on TIAGo mocap: train {TRAIN_FILE} (37), validate {EVAL_FILE} (62); "
          "RMS of the point-1 position error norm")
    head = (f"{'level':<8} {'params':>6} {'(pub)':>5} {'train mm':>9} {'(pub)':>6} "
            f"{'val mm':>7} {'(pub)':>6} {'solve s':>8} {'(pub)':>5} {'lm s':>6} {'setup s':>8}")
    print(head)
    print("-" * len(head))
    for r in rows:
        p = PUBLISHED[r["level"]]
        print(f"{r['level']:<8} {r['n_params']:>6} {p['n_params']:>5} "
              f"{r['train_rms_mm']:>9.3f} {p['train_rms_mm']:>6.2f} "
              f"{r['val_rms_mm']:>7.3f} {p['val_rms_mm']:>6.2f} "
              f"{r['solve_seconds']:>8.3f} {_fmt(p['solve_seconds'], '>5.1f')} "
              f"{r['lm_seconds']:>6.3f} {r['setup_seconds']:>8.3f}")
    print(f"(solve s = BaseCalibration.solve() incl. FIGAROH's evaluation/report, median of "
          f"{args.repeats}; lm s = its least_squares rounds; setup s = initialize())")
    for r in rows:
        print(f"- {r['level']}: {r['note']}")
        if args.verbose:
            print(r["figaroh_report"])


if __name__ == "__main__":
    main()
