"""Virtual operator of step 06: runs the step's excitation programme on the virtual robot,
without and with the tool, and the F/T poses, and stores what a UR cell's RTDE recorder writes.

It reads the programme the step wrote (``steps/06_payload/excitation.csv``, ``ft_poses.csv``),
plays it on the simulator (:class:`calibkit.sim.dynamics.JointTorqueSensor`: motor currents of
the true robot's dynamics, encoder readings) and stores, in ``raw/06_payload/``:

- ``unloaded_log/rtde_unloaded.csv`` and ``loaded_log/rtde_loaded.csv``: RTDE recorder CSVs
  (space-separated, ``timestamp actual_q_0 … actual_current_0 …``), the tool mounted between
  the two runs (:func:`calibkit.sim.dynamics.demo_tool` of the cell's seed);
- ``drives/drives.csv``: the drives' joint-side torque constants (the virtual robot's data sheet);
- ``ft_log/rtde_ft.csv``: an RTDE recording (``actual_q``, ``ft_raw_wrench``) at the static
  F/T poses, when the step wrote them.
"""

from __future__ import annotations

import gzip
import shutil
import tempfile
from pathlib import Path

import numpy as np

from calibkit.core.errors import CellError
from calibkit.inputs import store_input

STEP = "06_payload"

__all__ = ["produce", "rtde_csv", "write_sample", "truth"]


def _fmt(v: float) -> str:
    return f"{v:.9g}"


def rtde_csv(t, fields: dict) -> str:
    """The text the RTDE recorder writes: header ``timestamp <name>_<i> …``, then one row per
    package, space-separated (``csv_writer.CSVWriter``'s default)."""
    cols = [("timestamp", np.asarray(t, float)[:, None])]
    cols += [(name, np.atleast_2d(np.asarray(v, float).T).T) for name, v in fields.items()]
    header = ["timestamp"] + [f"{n}_{i}" for n, a in cols[1:] for i in range(a.shape[1])]
    data = np.column_stack([a for _, a in cols])
    lines = [" ".join(header)] + [" ".join(_fmt(x) for x in row) for row in data]
    return "\n".join(lines) + "\n"


def truth(seed: int) -> dict:
    """The tool the virtual operator mounts on a cell of this seed (mass kg, com m, inertia)."""
    from calibkit.sim.dynamics import demo_tool

    return demo_tool(seed)


def produce(cell, rate_hz: float = 500.0, ft_samples: int = 50, compress: bool = False,
            **_ignored) -> list[str]:
    """Run the step's programme on the virtual cell and store the RTDE recordings.

    Parameters
    ----------
    rate_hz : float
        RTDE recording frequency (500 Hz on an e-Series; 125 Hz is record.py's default).
    ft_samples : int
        F/T rows recorded at each static pose.
    compress : bool
        Store the recordings gzip-compressed (``.csv.gz``).
    """
    import pandas as pd

    from calibkit.workflow.virtual.collect import open_plain
    from calibkit.io.trajectory import read_trajectory_csv
    from calibkit.sim.dynamics import (DynamicsConfig, FTSensor, JointTorqueSensor,
                                       record_static_wrenches)

    d = cell.path / "steps" / STEP
    prog = d / "excitation.csv"
    if not prog.is_file():
        raise CellError("06_payload: no excitation programme to run (steps/06_payload/"
                        "excitation.csv).", where=str(cell.path),
                        fix="run the programme cell of notebook 06 first.")
    traj = read_trajectory_csv(prog)
    vcell = open_plain(cell)  # the robot as mastering left it
    names = list(vcell.joint_names)
    sensor = JointTorqueSensor(vcell, config=DynamicsConfig(sample_rate_hz=rate_hz),
                               output="current")
    suffix = ".csv.gz" if compress else ".csv"

    def store(kind, text, name):
        blob = text.encode("utf-8")
        if compress:
            blob = gzip.compress(blob, mtime=0)
        return store_input(cell, STEP, kind, blob, name + suffix, source="virtual cell")

    out = []
    tool = truth(cell.virtual_seed)
    for kind, name in (("unloaded_log", "rtde_unloaded"), ("loaded_log", "rtde_loaded")):
        if kind == "loaded_log":  # the engineer mounts the tool and runs the same programme
            vcell.set_payload(tool["mass_kg"], tool["com"], tool["inertia"])
        df = sensor.record(traj)
        out.append(store(kind, rtde_csv(df["t"], {
            "actual_q": df[names].to_numpy(),
            "actual_current": df[[f"cur_{n}" for n in names]].to_numpy()}), name))
    kt = sensor.dynamics.torque_constants
    rows = ["joint,torque_constant_Nm_per_A,source"] + [
        f"{n},{k:.10g},virtual robot drive data sheet" for n, k in zip(names, kt)]
    out.append(store_input(cell, STEP, "drives", ("\n".join(rows) + "\n").encode("utf-8"),
                           "drives.csv", source="virtual cell"))
    poses = d / "ft_poses.csv"
    if poses.is_file():
        q = pd.read_csv(poses)[names].to_numpy(float)
        ft = record_static_wrenches(vcell, FTSensor(vcell), q, samples=ft_samples,
                                    rate_hz=min(rate_hz, 125.0))
        out.append(store("ft_log", rtde_csv(ft["t"], {
            "actual_q": ft[names].to_numpy(),
            "ft_raw_wrench": ft[["fx", "fy", "fz", "tx", "ty", "tz"]].to_numpy()}), "rtde_ft"))
    return out


def write_sample(out_dir, seed: int = 7, rate_hz: float = 125.0) -> list[Path]:
    """Regenerate ``sample_data/06_payload/``: a virtual ur10e cell of ``seed`` runs a short
    excitation (2 periods) and the F/T poses; the RTDE recordings (gzip), the drive table and
    the programme files are copied out. The truth is :func:`truth` of the seed, not in the files.
    """
    from calibkit.cell import Cell
    from calibkit.steps.payload.excitation import programme

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cell = Cell.create(Path(tmp) / "cell", robot="ur10e", virtual_seed=seed)
        programme(cell, cell.model(), "short", smoke=True)
        names = produce(cell, rate_hz=rate_hz, ft_samples=20, compress=True)
        written = []
        for n in names:
            dst = out_dir / Path(n).name
            shutil.copyfile(cell.path / "raw" / n, dst)
            written.append(dst)
        for f in ("excitation.script", "ft_poses.csv"):  # excitation.csv: 200 kB, regenerated
            shutil.copyfile(cell.path / "steps" / STEP / f, out_dir / f)
            written.append(out_dir / f)
    return written
