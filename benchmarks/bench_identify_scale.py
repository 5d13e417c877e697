"""Identification speed and memory against the number of poses (Identify benchmark 4).

Virtual rigid UR10e with a laser tracker, level ``full``, every identifiable parameter
(``select=None``: the same problem at every size): wall time of the whole ``identify`` call
(median of repeats) and peak traced memory, for 100 … 10,000 poses, with the per-pose cost
relative to 100 poses (1.0 = linear); and the default call (``select="auto"``: PRESS parameter
selection below 20 poses per candidate parameter). Baseline in the same run: the same problem
solved by scipy's Levenberg–Marquardt with a finite-difference Jacobian (what FIGAROH does),
at the sizes where it finishes in reasonable time, with one BLAS thread like calibkit. Goals: 100 poses well under 50 ms, 10,000 under 2 s,
memory linear in the number of poses.

Run::

    .venv/bin/python benchmarks/bench_identify_scale.py [--sizes 100 1000 10000]
"""

from __future__ import annotations

import argparse
import statistics
import time
import tracemalloc

import numpy as np
import scipy.optimize
from threadpoolctl import threadpool_limits

from calibkit.core.identification import identify
from calibkit.core.kinematics import load_model
from calibkit.sim import SimConfig, VirtualCell


def finite_difference_baseline(model, ms, result):
    """Same unknowns as ``result`` (model parameters kept + frames), scipy LM with FD Jacobian."""
    names = [n for n in result.estimated if n in model.param_names]
    idx = [model.param_names.index(n) for n in names]
    T0 = result.instrument2base  # start the frames at the answer: a fair, favourable baseline
    p_in_base = ms.points[:, 0] @ T0[:3, :3].T + T0[:3, 3]

    def resid(x):
        p = model.nominal_params.copy()
        p[idx] = x[:len(idx)]
        T = model.fk(ms.q, p)
        pred = np.einsum("nij,j->ni", T[:, :3, :3], x[len(idx):]) + T[:, :3, 3]
        return (pred - p_in_base).ravel()

    x0 = np.concatenate([model.nominal_params[idx], result.target2tool[0]])
    with threadpool_limits(limits=1, user_api="blas"):
        t0 = time.perf_counter()
        scipy.optimize.least_squares(resid, x0, method="lm", x_scale="jac")
        return time.perf_counter() - t0


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000, 3000, 10000])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    model = load_model("ur10e")
    # a wide-angle target (e.g. a 360° reflector) so that random poses are rarely dropped
    cell = VirtualCell(model, seed=3, config=SimConfig().with_(compliance=False),
                       tracker_options={"acceptance_half_angle": np.pi})
    q_all = cell.random_reachable_poses(int(max(args.sizes) * 1.2), visible=False)
    ms_all = cell.measurement_set(cell.measure_poses(q_all))  # drop-outs left out
    print("level full, virtual UR10e; time = median of repeats of the whole identify() call")
    print(f"{'poses':>7}{'time ms':>10}{'per pose vs 100':>17}{'peak MiB':>10}"
          f"{'MiB per 1k poses':>18}{'default ms':>12}{'FD-Jacobian LM ms':>19}{'speed-up':>10}")
    ref = None
    for n in args.sizes:
        ms = ms_all.subset(np.arange(n))
        times = []
        for _ in range(max(1, args.repeats if n <= 1000 else 2)):
            t0 = time.perf_counter()
            res = identify(model, ms, "full", select=None)
            times.append(time.perf_counter() - t0)
        t = statistics.median(times)
        t_def = []
        for _ in range(max(1, args.repeats if n <= 1000 else 1)):
            t0 = time.perf_counter()
            identify(model, ms, "full")
            t_def.append(time.perf_counter() - t0)
        tracemalloc.start()
        identify(model, ms, "full", select=None)
        peak = tracemalloc.get_traced_memory()[1] / 2 ** 20
        tracemalloc.stop()
        ref = ref or t / n
        fd = finite_difference_baseline(model, ms, res) if n <= 1000 else float("nan")
        print(f"{n:>7d}{t * 1e3:>10.1f}{t / n / ref:>17.2f}{peak:>10.1f}{peak / n * 1e3:>18.1f}"
              f"{statistics.median(t_def) * 1e3:>12.1f}{fd * 1e3:>19.1f}{fd / t:>10.1f}")


if __name__ == "__main__":
    main()
