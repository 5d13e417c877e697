"""Each step's result in one short sentence, and its verdict in words.

Used by ``calibkit status``, the dashboard and the report's summary page, so a step reads the
same everywhere. Sentences are built from the step's ``result.json`` summary (the keys its
writer records) and formatted by :func:`calibkit.core.numbers.fmt`; a summary written by something
else (no known keys) gets :func:`generic_headline`: its first quantities, humanised, with how
many more there are — never a field name cut off with "…".
"""

from __future__ import annotations

from typing import Callable

from calibkit.core.numbers import count, fmt, limit, split_key, vector

__all__ = ["headline", "generic_headline", "step_verdict", "HEADLINES"]

HeadlineFn = Callable[[dict], "str | None"]
HEADLINES: dict[str, HeadlineFn] = {}


def _register(step: str):
    def deco(fn):
        HEADLINES[step] = fn
        return fn
    return deco


def _has(s: dict, *keys: str) -> bool:
    return all(k in s for k in keys)


def _vec_digits(std) -> int:
    """Decimals of a vector shown with a per-axis 1σ: those of its largest σ."""
    try:
        m = max(float(x) for x in std)
    except (TypeError, ValueError):
        return 1
    if not m > 0:
        return 1
    text = fmt(1.0, None, std=m)  # "1.00 ± 0.05": take the decimals of the rounded σ
    tail = text.rpartition("± ")[2]
    return len(tail.partition(".")[2])


@_register("01_master")
def _master(s: dict) -> str | None:
    if s.get("max_zero_error_deg") is None and s.get("residual_zero_error_deg") is None:
        return None
    parts = []
    if s.get("max_zero_error_deg") is not None:
        parts.append(f"largest zero error {fmt(s['max_zero_error_deg'], '°')} as found")
    if s.get("residual_zero_error_deg") is not None:
        parts.append(f"{'' if parts else 'zero error '}{fmt(s['residual_zero_error_deg'], '°')} "
                     "after correcting "
                     + (count(s["joints_corrected"], "joint") if "joints_corrected" in s
                        else "the joints out of tolerance"))
    text = ", ".join(parts)
    if s.get("max_tool_effect_mm") is not None:
        text += f" (up to {fmt(s['max_tool_effect_mm'], 'mm', 2)} at the tool)"
    return text


@_register("02_warmup")
def _warmup(s: dict) -> str | None:
    if not _has(s, "time_to_warm_min"):
        return None
    text = f"warm {fmt(s['time_to_warm_min'], 'min', 0)} after a cold start"
    if s.get("remaining_drift_mm") is not None:
        text += f", {fmt(s['remaining_drift_mm'], 'mm')} of drift still to come"
        if s.get("drift_tol_mm") is not None:
            text += f" (tolerance {limit(s['drift_tol_mm'], 'mm')})"
    if s.get("time_constant_min") is not None:
        tau = fmt(s["time_constant_min"], "min", std=s.get("time_constant_std_min"))
        text += f"; time constant {tau}"
    return text


@_register("03_collect")
def _collect(s: dict) -> str | None:
    if not _has(s, "n_train"):
        return None
    excl = int(s.get("excluded_train") or 0) + int(s.get("excluded_validation") or 0)
    parts = [count(s["n_train"], "training pose")]
    if s.get("n_validation") is not None:
        parts.append(count(s["n_validation"], "hold-out pose", zero="no hold-out poses"))
    parts.append("none excluded" if excl == 0 else f"{excl} excluded by cleaning")
    text = ", ".join(parts)
    if s.get("forecast_validation_rms_mm") is not None:
        text += f"; forecast hold-out RMS {fmt(s['forecast_validation_rms_mm'], 'mm')}"
    return text


@_register("04_identify")
def _identify(s: dict) -> str | None:
    if not _has(s, "level"):
        return None
    if s.get("validation_mean_mm") is not None:
        text = "hold-out mean error "
        if s.get("nominal_validation_mean_mm") is not None:
            text += f"{fmt(s['nominal_validation_mean_mm'], 'mm')} → "
        text += fmt(s["validation_mean_mm"], "mm")
        if s.get("accuracy_goal_mm") is not None:
            text += f" (goal {limit(s['accuracy_goal_mm'], 'mm')})"
    else:
        text = f"fit residual {fmt(s.get('train_rms_mm'), 'mm')} RMS, no hold-out poses"
    return text + f"; level {s['level']}, {count(s.get('n_params'), 'parameter')}"


@_register("05_tcp_frames")
def _tcp(s: dict) -> str | None:
    if not _has(s, "tcp_mm"):
        return None
    std = s.get("tcp_std_mm")
    d = _vec_digits([std]) if std is not None else 2
    text = f"TCP {vector(s['tcp_mm'], 'mm', d)}"
    if std is not None:
        text += f" ± {fmt(std, 'mm', d)}"
    if s.get("n_touches") is not None:
        text += f" from {count(s['n_touches'], 'touch', 'touches')}"
    if s.get("chain_std_mm") is not None:
        text += f"; whole frame chain {fmt(s['chain_std_mm'], 'mm')} (1σ)"
    return text


@_register("06_payload")
def _payload(s: dict) -> str | None:
    if not _has(s, "mass_kg"):
        return None
    text = f"payload {fmt(s['mass_kg'], 'kg', std=s.get('mass_std_kg'))}"
    if s.get("com_mm") is not None:
        text += f", COM {vector(s['com_mm'], 'mm', _vec_digits(s.get('com_std_mm')))}"
    return text


@_register("07_handeye")
def _handeye(s: dict) -> str | None:
    if not _has(s, "translation_std_mm"):
        return None
    setup = {"eye_in_hand": "camera on the flange", "eye_to_hand": "camera fixed in the cell"}
    text = (f"{setup.get(s.get('setup'), 'hand-eye')}: known to "
            f"{fmt(s['translation_std_mm'], 'mm')}"
            f" and {fmt(s.get('rotation_std_deg'), '°', 3)} (1σ)")
    if s.get("n_used") is not None:
        text += f", {fmt(s['n_used'])} of {count(s.get('n_poses'), 'view')} used"
    return text


@_register("08_validate")
def _validate(s: dict) -> str | None:
    if not _has(s, "mean_error_after_mm"):
        return None
    text = (f"ISO 9283 mean position error {fmt(s.get('mean_error_before_mm'), 'mm')} → "
            f"{fmt(s['mean_error_after_mm'], 'mm')}")
    if s.get("accuracy_goal_mm") is not None:
        text += f" (goal {limit(s['accuracy_goal_mm'], 'mm')})"
    if s.get("rp_after_mm") is not None:
        text += f"; repeatability {fmt(s['rp_after_mm'], 'mm')}"
        if s.get("repeatability_goal_mm") is not None:
            text += f" (goal {limit(s['repeatability_goal_mm'], 'mm')})"
    return text


def generic_headline(summary: dict, n: int = 3) -> str:
    """The first ``n`` numeric summary entries as "label value" pairs, then "and k more"."""
    items = [(k, v) for k, v in summary.items()
             if isinstance(v, (int, float, bool)) or v is None]
    shown = []
    for k, v in items[:n]:
        label, unit, digits = split_key(k)
        shown.append(f"{label} {fmt(v, unit, digits)}")
    rest = len(summary) - len(shown)
    return "; ".join(shown) + (f" (and {rest} more in its section)" if rest > 0 else "")


def headline(step: str, summary: dict | None) -> str:
    """One sentence with units of what ``step`` found ("" for no summary)."""
    if not summary:
        return ""
    fn = HEADLINES.get(step)
    text = fn(summary) if fn is not None else None
    return text if text else generic_headline(summary)


def step_verdict(step: str, summary: dict | None, data: dict | None = None,
                 tolerances: dict | None = None) -> tuple[bool | None, str]:
    """(ok, words) of a step's own verdict: True pass, False fail, None no verdict to give."""
    s, d, tol = summary or {}, data or {}, tolerances or {}
    if step == "01_master" and "mastered" in s:
        return bool(s["mastered"]), ("zeros within tolerance" if s["mastered"]
                                     else "zero error above tolerance")
    if step == "02_warmup" and "warm" in s:
        return bool(s["warm"]), "robot warm" if s["warm"] else "robot not warm yet"
    if step == "03_collect" and "n_train" in s:
        return None, "poses measured (no pass/fail in this step)"
    if step == "04_identify" and "meets_goal" in s:
        return bool(s["meets_goal"]), ("hold-out error within the goal" if s["meets_goal"]
                                       else "hold-out error above the goal")
    if step == "05_tcp_frames" and "verdict" in s:
        ok = s["verdict"] == "pass"
        bad = [k.replace("_", " ") for k, v in (d.get("verdicts") or {}).items() if not v]
        return ok, "TCP and frames within tolerance" if ok else "out of tolerance: " + (
            ", ".join(bad) or "see its section")
    if step == "06_payload" and "mass_kg" in s:
        ok = bool(s.get("physically_consistent", True))
        t = tol.get("payload_mass_tol_kg")
        if t is not None and s.get("mass_std_kg") is not None:
            ok = ok and s["mass_std_kg"] <= t
        return ok, ("payload identified, physically consistent" if ok else
                    "payload not determined well enough (see its section)")
    if step == "07_handeye" and d.get("verdicts"):
        ok = all(d["verdicts"].values())
        return ok, "hand-eye within tolerance" if ok else "hand-eye residual above tolerance"
    if step == "08_validate" and "verdict" in s:
        ok = s["verdict"] == "pass"
        return ok, "accuracy and repeatability goals met" if ok else "a goal was not met"
    return None, "no verdict recorded"

