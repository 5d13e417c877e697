"""The excitation programme as files a controller runs: a sampled joint trajectory (CSV) and a
URScript that plays the same Fourier series with ``servoj``.

``excitation.csv`` (written by step 06 into ``steps/06_payload/``)::

    # calibkit excitation trajectory v1
    # robot: ur10e
    # joints: shoulder_pan_joint,shoulder_lift_joint,...
    # rate_hz: 125
    # units: t s; joints rad (revolute) / m (prismatic)
    t,shoulder_pan_joint,shoulder_lift_joint,...
    0,0.12,-1.3,...

One row per controller cycle of the motion, starting and ending at rest. A controller (or a
streaming client) plays the rows at ``rate_hz``; :func:`read_trajectory_csv` reads it back as a
:class:`SampledTrajectory` (a clamped cubic spline through the rows, so q̇ and q̈ are defined
for a simulator). :func:`excitation_urscript` writes the URScript equivalent: the Fourier
coefficients and a ``servoj`` loop that evaluates the series at every cycle.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibkit.core.errors import DataError

__all__ = ["TRAJECTORY_MAGIC", "SampledTrajectory", "trajectory_csv", "read_trajectory_csv",
           "excitation_urscript"]

TRAJECTORY_MAGIC = "# calibkit excitation trajectory v1"


@dataclass
class SampledTrajectory:
    """A joint trajectory given by samples, interpolated by a clamped cubic spline.

    Attributes
    ----------
    t : (N,) array
        s from the start of the motion (t[0] = 0), increasing.
    q : (N, n) array
        Joint positions, rad / m.
    joint_names : list of str
    period_s : float
        Length of one period when the motion repeats (default the whole duration).
    """

    t: np.ndarray
    q: np.ndarray
    joint_names: list
    period_s: float | None = None
    periods: int = 1

    def __post_init__(self):
        from scipy.interpolate import CubicSpline

        self.t = np.asarray(self.t, float) - float(np.asarray(self.t, float)[0])
        self.q = np.atleast_2d(np.asarray(self.q, float))
        if self.period_s is None:
            self.period_s = float(self.t[-1])
        self._spline = CubicSpline(self.t, self.q, axis=0, bc_type="clamped")

    @property
    def n_joints(self) -> int:
        return self.q.shape[1]

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def start(self) -> np.ndarray:
        return self.q[0].copy()

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ (N, n) at times ``t`` (s, clipped to the duration)."""
        t = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration_s)
        s = self._spline
        return s(t), s(t, 1), s(t, 2)


def trajectory_csv(trajectory, joint_names, robot: str = "", rate_hz: float = 125.0) -> str:
    """The text of ``excitation.csv``: ``trajectory`` (anything with ``duration_s`` and
    ``evaluate(t) -> (q, qd, qdd)``) sampled at ``rate_hz`` over its whole duration."""
    n = int(round(float(trajectory.duration_s) * rate_hz))
    t = np.arange(n + 1) / rate_hz
    q = np.asarray(trajectory.evaluate(t)[0], float)
    names = list(joint_names)
    lines = [TRAJECTORY_MAGIC, f"# robot: {robot}", f"# joints: {','.join(names)}",
             f"# rate_hz: {rate_hz:.10g}"]
    for key in ("period_s", "periods"):
        if getattr(trajectory, key, None) is not None:
            lines.append(f"# {key}: {float(getattr(trajectory, key)):.10g}")
    lines.append("# units: t s; joints rad (revolute) / m (prismatic)")
    lines.append(",".join(["t", *names]))
    body = np.column_stack([t, q])
    lines.extend(",".join(f"{v:.10g}" for v in row) for row in body)
    return "\n".join(lines) + "\n"


def read_trajectory_csv(path) -> SampledTrajectory:
    """Read ``excitation.csv`` (:func:`trajectory_csv`).

    Raises
    ------
    DataError
        Missing file, not this format, a non-numeric value, too few rows, time not increasing.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"Cannot read the excitation trajectory ({e}).", where=str(path),
                        fix="Write it again with the step's notebook.") from None
    if not lines or lines[0].strip() != TRAJECTORY_MAGIC:
        raise DataError(f"Not a calibkit excitation trajectory (first line is not "
                        f"{TRAJECTORY_MAGIC!r}).", where=f"{path}, line 1",
                        fix="use the excitation trajectory calibkit wrote (notebook 06).")
    head, k = {}, 0
    while k < len(lines) and lines[k].startswith("#"):
        key, _, val = lines[k][1:].partition(":")
        head[key.strip()] = val.strip()
        k += 1
    cols = lines[k].split(",") if k < len(lines) else []
    names = cols[1:]
    try:
        data = np.array([[float(v) for v in ln.split(",")] for ln in lines[k + 1:] if ln.strip()])
    except ValueError:
        raise DataError("The excitation trajectory has a non-numeric value.", where=str(path),
                        fix="Write it again with the step's notebook.") from None
    if data.ndim != 2 or data.shape[0] < 4 or data.shape[1] != len(cols) or not names:
        raise DataError("The excitation trajectory has too few rows or ragged rows.",
                        where=str(path), fix="Write it again with the step's notebook.")
    if not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) <= 0):
        raise DataError("The excitation trajectory has a non-finite value or time that does "
                        "not increase.", where=str(path),
                        fix="write the trajectory again with notebook 06 (do not edit it by hand).")
    period = float(head["period_s"]) if "period_s" in head else None
    periods = int(float(head.get("periods", 1)))
    return SampledTrajectory(data[:, 0], data[:, 1:], names, period, periods)


def _num(v: float) -> str:
    return f"{float(v):.9g}"


def _list(v) -> str:
    return "[" + ", ".join(_num(x) for x in np.ravel(v)) + "]"


def excitation_urscript(trajectory, name: str = "calibkit_excitation", servo_dt: float = 0.008,
                        title: str = "") -> str:
    """URScript that runs a :class:`~calibkit.steps.payload.excitation.FourierTrajectory` with ``servoj``.

    It moves to the start pose (``movej``, slowly), waits 1 s at rest, then evaluates
    ``q_j(t) = q0_j + Σ_l a_jl/(lω) sin(lωt) − b_jl/(lω) cos(lωt)`` every ``servo_dt`` seconds
    (0.008 s: 125 Hz, CB3 and e-Series; 0.002 s on e-Series for 500 Hz) for the whole
    duration, and rests 1 s at the end. Record the run with the RTDE recorder meanwhile.
    Run it once in URSim or at reduced speed first.
    """
    a, b, q0 = np.asarray(trajectory.a), np.asarray(trajectory.b), np.asarray(trajectory.q0)
    n, L = a.shape
    w = 2 * np.pi * float(trajectory.base_frequency_hz)
    lines = [f"def {name}():",
             f"  # {title or 'calibkit excitation trajectory (Fourier series, servoj)'}",
             f"  # {n} joints, {L} harmonics of {trajectory.base_frequency_hz:g} Hz, "
             f"{trajectory.duration_s:g} s; joint values in rad",
             f"  q0 = {_list(q0)}",
             f"  ca = {_list(a)}", f"  cb = {_list(b)}",
             f"  w = {_num(w)}", f"  dt = {_num(servo_dt)}",
             f"  T = {_num(trajectory.duration_s)}",
             f"  movej({_list(trajectory.start)}, a=0.5, v=0.3)",
             "  sleep(1.0)", "  t = 0.0", f"  q = {_list(trajectory.start)}",
             "  while t <= T:", "    j = 0", f"    while j < {n}:", "      s = q0[j]",
             "      l = 1", f"      while l <= {L}:",
             f"        k = j * {L} + l - 1",
             "        s = s + ca[k] / (l * w) * sin(l * w * t) - cb[k] / (l * w) * cos(l * w * t)",
             "        l = l + 1", "      end", "      q[j] = s", "      j = j + 1", "    end",
             "    servoj(q, t=dt, lookahead_time=0.1, gain=300)", "    t = t + dt", "  end",
             "  stopj(2.0)", "  sleep(1.0)", "end", ""]
    return "\n".join(lines)
