"""What step 02 (02_warmup) writes: :func:`warmup_result` of a :class:`WarmupAnalysis`.

``(summary, data, arrays)`` for :meth:`calibkit.cell.Cell.write_result`; non-finite table
entries become ``None`` so that the record is plain JSON.
"""

from __future__ import annotations

import numpy as np

from calibkit.steps.warmup.analysis import WarmupAnalysis


def warmup_result(a: WarmupAnalysis) -> tuple[dict, dict, dict]:
    """Summary, data and arrays of a ``02_warmup`` result (:meth:`Cell.write_result`)."""
    summary = a.summary()
    summary["drift_tol_mm"] = a.drift_tol_mm
    summary["rate_tol_per_min_mm"] = a.rate_tol_mm_per_min
    def rec(df):
        out = []
        for _, r in df.reset_index().iterrows():
            out.append({k: (None if isinstance(v, float) and not np.isfinite(v) else
                            (v.item() if hasattr(v, "item") else v)) for k, v in r.items()})
        return out
    data = {"per_axis": rec(a.per_axis), "models": rec(a.models),
            "remaining_std_mm": a.remaining_std_mm, "time_to_warm_std_min": a.time_to_warm_std_min,
            "recommendation": a.recommendation, "warnings": list(a.warnings),
            "noise_um": a.noise_um, "method": a.method, "assumptions": list(a.assumptions),
            "inputs": list(a.inputs), "time_unit": a.time_unit,
            "shared_fit": None if a.shared is None else {
                "tau_s": a.shared.tau_s, "tau_std_s": a.shared.tau_std_s, "t0_s": a.shared.t0,
                "offsets_m": a.shared.offsets.tolist(),
                "amplitudes_m": a.shared.amplitudes.tolist()},
            "linear_fit": None if a.linear is None else {
                "slopes_m_per_K": a.linear.slopes.tolist(),
                "slopes_std_m_per_K": a.linear.slopes_std.tolist(), "T0_C": a.linear.T0},
            "temperature_fit": None if a.temperature_fit is None else {
                "offset_C": a.temperature_fit.offset, "amplitude_C": a.temperature_fit.amplitude,
                "tau_s": a.temperature_fit.tau_s}}
    arrays = {"t_s": a.data["t"].to_numpy(float), "pose": a.data["pose"].to_numpy(float),
              "displacement_m": a.data[["dx", "dy", "dz"]].to_numpy(float),
              "temperature_C": a.data["temperature_c"].to_numpy(float)}
    return summary, data, arrays
