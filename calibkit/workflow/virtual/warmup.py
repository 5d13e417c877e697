"""The virtual operator of step 02_warmup: a warm-up run from a cold start, as a drift table.

:func:`produce` plays the engineer on a virtual cell: switches the (simulated) robot on cold,
runs the warm-up programme and has the tracker measure the reference poses every
``interval_min``, then stores what a real cell exports — the drift table
(``docs/formats/02_warmup.md#drift-table``, :func:`calibkit.io.drift.write_drift_table`) — in
``raw/02_warmup/drift/``. :func:`drift_series` is the measurement itself (the clock is the
virtual cell's: an hour of cell time takes about a second); :func:`write_sample` regenerates
``sample_data/02_warmup/``.

Units: s, m, °C; poses (P, n) rad / m.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError

#: Wall-clock time of the virtual robot's switch-on, written in the drift table's timestamps.
T_START = "2024-05-02T07:00:00"


def drift_series(vcell, q_refs, duration_s: float = 2 * 3600.0, interval_s: float = 60.0,
                 cycle=None, progress: bool = False) -> pd.DataFrame:
    """Record the drift of reference poses while the virtual robot runs a warm-up program.

    Every ``interval_s`` the robot visits the reference poses and the tracker measures them;
    in between it runs the warm-up cycle (moving through ``cycle`` poses until the interval has
    elapsed). The clock is the virtual cell's: an hour of cell time takes about a second.

    Parameters
    ----------
    vcell : calibkit.sim.VirtualCell
    q_refs : (P, n) array_like
        Reference poses (joint readings), rad / m.
    duration_s : float
        Length of the series, s of cell time.
    interval_s : float
        Time between two visits of the reference poses, s.
    cycle : (C, n) array_like, optional
        The warm-up program's poses (default: the reference poses themselves).
    progress : bool

    Returns
    -------
    pandas.DataFrame
        The :meth:`~calibkit.sim.VirtualCell.measure_poses` table of every visit (``t``,
        joint readings, ``tracker_x/y/z``, ``tracker_std``, ``visible``, ``temperature_c``)
        with ``pose`` = index of the reference pose and ``sample`` = visit number.
    """
    Q = np.atleast_2d(np.asarray(q_refs, float))
    C = Q if cycle is None else np.atleast_2d(np.asarray(cycle, float))
    if not (np.isfinite(duration_s) and np.isfinite(interval_s)) or interval_s <= 0 \
            or duration_s < interval_s:
        raise DataError(f"Duration {duration_s!r} s / interval {interval_s!r} s make no series.",
                        where="drift_series", fix="give duration ≥ interval > 0, in s.")
    t_start = vcell.time_s
    frames, k = [], 0
    n_samples = int(math.floor(duration_s / interval_s)) + 1
    per_pose = 5.0  # s per cycle pose, refined as the program runs
    ci = 0
    for k in range(n_samples):
        t_visit = t_start + k * interval_s
        while vcell.time_s < t_visit - 1e-9:  # the warm-up program
            left = t_visit - vcell.time_s
            m = int(left // per_pose)
            if m < 1:  # too short for another move: idle
                vcell.wait(left)
                break
            idx = (ci + np.arange(m)) % len(C)
            t0 = vcell.time_s
            vcell.measure_poses(C[idx], settle_s=0.5)
            per_pose = max(0.5 * per_pose + 0.5 * (vcell.time_s - t0) / m, 0.5)
            ci += m
        df = vcell.measure_poses(Q)
        df["sample"] = k
        frames.append(df)
        if progress and (k + 1 == n_samples or (k + 1) % max(1, n_samples // 10) == 0):
            import sys
            print(f"\rdrift series: {k + 1}/{n_samples} visits", end="\n" if k + 1 == n_samples
                  else "", file=sys.stderr, flush=True)
    out = pd.concat(frames, ignore_index=True)
    out.attrs.update(frames[0].attrs)
    return out


def _series(vcell, model, seed: int, n_reference_poses: int, duration_min: float,
            interval_min: float) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    q_refs = vcell.random_reachable_poses(n_reference_poses, rng=rng)
    cycle = vcell.random_reachable_poses(6, rng=rng)  # the warm-up programme
    return drift_series(vcell, q_refs, duration_s=duration_min * 60, interval_s=interval_min * 60,
                        cycle=cycle)


def drift_text(series: pd.DataFrame, model) -> str:
    """The drift table a real cell would export for a :func:`drift_series` table."""
    from calibkit.io.drift import write_drift_table

    return write_drift_table(series, robot=model.name, t_start=T_START,
                             extra_columns=list(model.joint_names))


def produce(cell, n_reference_poses: int = 3, duration_min: float = 150.0,
            interval_min: float = 1.0, **_ignored) -> list[str]:
    """Record a warm-up run on the virtual cell and store its drift table (``drift`` kind).

    Parameters
    ----------
    cell : calibkit.cell.Cell
        A virtual cell; its robot is opened cold, as mastering left it.
    n_reference_poses : int
    duration_min, interval_min : float
        Length of the run and time between two visits of the reference poses, min.

    Returns
    -------
    list of str
        The raw name stored.
    """
    from calibkit.inputs import store_input
    from calibkit.workflow.scenarios import open_virtual_cell

    vcell = open_virtual_cell(cell)
    model = cell.model()
    series = _series(vcell, model, cell.virtual_seed, n_reference_poses, duration_min,
                     interval_min)
    text = drift_text(series, model)
    return [store_input(cell, "02_warmup", "drift", text.encode("utf-8"), "drift_table.csv",
                        source="virtual cell: warm-up run from a cold start")]


def write_sample(out_dir, seed: int = 7) -> list:
    """Regenerate ``sample_data/02_warmup/``: a virtual ur10e's cold-start warm-up run.

    150 min, 3 reference poses measured every minute (seed ``seed``); the truth (the thermal
    time constant, the drift still to come) stays out of the file: :func:`sample_truth`.

    Returns
    -------
    list of Path
        The files written.
    """
    from pathlib import Path

    import calibkit
    from calibkit.sim import VirtualCell

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = calibkit.load_model("ur10e")
    vcell = VirtualCell(model, seed=seed)
    series = _series(vcell, model, seed, 3, 150.0, 1.0)
    path = out / "drift_table.csv"
    path.write_text(drift_text(series, model), encoding="utf-8")
    return [path]


def sample_truth(seed: int = 7) -> dict:
    """What the virtual ur10e of :func:`write_sample` really does (the known answer).

    Returns
    -------
    dict
        ``tau_min`` (the thermal time constant), ``delta_t_max_C``, ``alpha_per_K``.
    """
    import calibkit
    from calibkit.sim import VirtualCell

    vc = VirtualCell(calibkit.load_model("ur10e"), seed=seed)
    c = vc.config
    return {"tau_min": c.thermal_tau / 60.0, "delta_t_max_C": c.thermal_dt_max,
            "alpha_per_K": c.thermal_alpha}
