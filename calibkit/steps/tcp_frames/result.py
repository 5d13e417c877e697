"""The TCP step's result: the TCP as a frame estimate and what 05_tcp_frames writes.

:func:`tcp_frame` turns a :class:`~calibkit.steps.tcp_frames.position.TcpResult` into a
:class:`~calibkit.core.frames.FrameEstimate` for the frame chain; :func:`result_record` gathers the
summary, data, arrays and verdicts against the cell's tolerances for ``cell.write_result``.

Shapes and units: m and rad inside; the summary carries ``_mm`` / ``_deg``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from calibkit.core.frames import FrameEstimate
from calibkit.controller import ControllerModel
from calibkit.steps.tcp_frames.position import TcpResult


def tcp_frame(tcp: TcpResult) -> FrameEstimate:
    """The TCP as a :class:`~calibkit.core.frames.FrameEstimate` ``tcp2flange`` (6×6 covariance in the
    TCP frame's axes: position from the touches, rotation from the orientation method)."""
    R = tcp.tcp2flange[:3, :3]
    cov = np.zeros((6, 6))
    cov[:3, :3] = R.T @ tcp.tcp_cov @ R
    if tcp.rotation_cov is not None:
        cov[3:, 3:] = tcp.rotation_cov
    return FrameEstimate("tcp2flange", tcp.tcp2flange, cov,
                         method=f"{tcp.n_touches}-point touches"
                         + (f" + {tcp.orientation_method}" if tcp.orientation_method else ""),
                         residuals=tcp.residuals, warnings=list(tcp.warnings))


def result_record(tcp: TcpResult, *, model: ControllerModel, frames: dict | None = None,
                  sweep: dict | None = None, sweep_wrong: dict | None = None,
                  cad_check: dict | None = None, sixdof: FrameEstimate | None = None,
                  budget=None, portability: dict | None = None, truth: dict | None = None,
                  parameters: dict | None = None, tolerances: dict | None = None) -> dict:
    """Everything 05_tcp_frames writes, as keyword arguments of ``cell.write_result``.

    Parameters
    ----------
    tcp : TcpResult
        With its orientation (:meth:`TcpResult.with_orientation`) if one was taught.
    model : ControllerModel
        The model the touches were evaluated with.
    frames : dict of str to FrameEstimate, optional
        E.g. ``{"tracker2base": ..., "base2world": ..., "wobj2base": ...}``.
    sweep, sweep_wrong : dict, optional
        :func:`tip_sweep` results with the identified and with a deliberately wrong TCP.
    cad_check : dict, optional
        :func:`touch_check` of the CAD value.
    sixdof : FrameEstimate, optional
        The TCP from a 6-DoF target, for comparison.
    budget : pandas.DataFrame, optional
        :meth:`calibkit.core.frames.FrameChain.budget`.
    portability : dict, optional
        :func:`calibkit.core.frames.portability_check`.
    truth : dict, optional
        Virtual cell only: ``tcp2flange`` (true), for the error vs truth.
    parameters : dict, optional
        The notebook's parameters.
    tolerances : dict, optional
        The cell's tolerances (``tcp_tol_mm``, ``tcp_tol_deg``, ``frame_tol_mm``) for the verdicts.

    Returns
    -------
    dict
        ``summary``, ``data``, ``arrays``, ``parameters``, ``upstream`` (for ``write_result``).
    """
    tol = {"tcp_tol_mm": 0.1, "tcp_tol_deg": 0.05, "frame_tol_mm": 0.2, **(tolerances or {})}
    frames = dict(frames or {})
    s = tcp.summary()
    summary = {"tcp_mm": s["tcp_mm"], "tcp_std_mm": s["tcp_std_mm"],
               "sweep_mm": None if sweep is None else sweep["sweep_mm"]}
    if "tcp_rpy_deg" in s:
        summary["tcp_rpy_deg"] = s["tcp_rpy_deg"]
        summary["tcp_rot_std_deg"] = s["tcp_rot_std_deg"]
    summary.update({"n_touches": s["n_touches"], "min_angle_deg": s["min_angle_deg"],
                    "max_residual_mm": s["max_residual_mm"],
                    "condition_number": s["condition_number"], "touch_verdict": s["verdict"]})
    if sweep_wrong is not None:
        summary["sweep_wrong_tcp_mm"] = sweep_wrong["sweep_mm"]
    for key, nm in (("tracker2base", "tracker_frame"), ("base2world", "base"),
                    ("wobj2base", "wobj")):
        if key in frames:
            summary[f"{nm}_std_mm"] = frames[key].std_mm
    if budget is not None:
        summary["chain_std_mm"] = float(budget["std_mm"].iloc[-1])
    if portability is not None:
        summary["reteached_max_mm"] = portability["reteached_max_mm"]
        summary["not_reteached_max_mm"] = portability["not_reteached_max_mm"]
    summary["model"] = "calibrated" if model.calibrated else "nominal"
    verdicts = {"tcp_position": bool(tcp.tcp_std_mm <= tol["tcp_tol_mm"]),
                "touches": tcp.verdict == "ok"}
    if tcp.rotation_std_deg is not None:
        verdicts["tcp_orientation"] = bool(tcp.rotation_std_deg <= tol["tcp_tol_deg"])
    for key in ("base2world", "wobj2base"):
        if key in frames:
            verdicts[key] = bool(frames[key].std_mm <= tol["frame_tol_mm"])
    if sweep is not None:
        # the sweep should stay within what the TCP's uncertainty and the robot allow
        verdicts["sweep"] = bool(sweep["sweep_mm"] <= max(3 * tcp.tcp_std_mm, tol["tcp_tol_mm"])
                                 + 2 * (model.accuracy_mm or 0.0))
    if truth is not None:
        T = np.asarray(truth["tcp2flange"], float)
        summary["tcp_error_mm"] = float(np.linalg.norm(tcp.xyz - T[:3, 3]) * 1e3)
        if tcp.rotation_cov is not None:
            summary["tcp_rot_error_deg"] = float(np.degrees(np.linalg.norm(
                Rotation.from_matrix(T[:3, :3].T @ tcp.tcp2flange[:3, :3]).as_rotvec())))
    summary["verdict"] = "pass" if all(verdicts.values()) else "check"
    data = {"tcp": {**s, "tcp2flange": tcp.tcp2flange, "cov": tcp.cov,
                    "rotation_cov": tcp.rotation_cov, "orientation_info": tcp.orientation_info,
                    "touches": tcp.table().reset_index().to_dict(orient="list"),
                    "labels": tcp.labels},
            "model": {"source": model.source, "accuracy_mm": model.accuracy_mm,
                      "notes": list(model.notes)},
            "frames": {k: v.to_dict() for k, v in frames.items()},
            "verdicts": verdicts, "tolerances": tol,
            "warnings": list(tcp.warnings) + [w for f in frames.values() for w in f.warnings]}
    if sweep is not None:
        data["sweep"] = sweep
    if sweep_wrong is not None:
        data["sweep_wrong"] = sweep_wrong
    if cad_check is not None:
        data["cad_check"] = cad_check
    if sixdof is not None:
        data["sixdof"] = sixdof.to_dict()
        data["sixdof"]["vs_touches_mm"] = float(np.linalg.norm(sixdof.xyz - tcp.xyz) * 1e3)
    if budget is not None:
        data["budget"] = budget.to_dict(orient="list")
    if portability is not None:
        data["portability"] = {k: (v.to_dict() if isinstance(v, FrameEstimate) else v)
                               for k, v in portability.items()}
    if truth is not None:
        data["truth"] = {k: v for k, v in truth.items()}
    arrays = {"flange2base": tcp.flange2base, "residuals_m": tcp.residuals}
    return {"summary": summary, "data": data, "arrays": arrays,
            "parameters": dict(parameters or {}),
            "upstream": [model.upstream] if model.upstream is not None else []}
