"""Step 07 on files: the sample session (error against the seed-7 truth) and the public real
pose files (IPA D tracker pairs, FIGAROH UR10e board poses), each through
:func:`calibkit.steps.handeye.run_step` on a real-type cell.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_handeye_files.py``
"""

import tempfile
from pathlib import Path

import numpy as np

from calibkit.steps import handeye as he
from calibkit.cell import Cell
from calibkit.steps.collect.step import virtual_cell
from calibkit.sim.camera import make_rig
from calibkit.workflow.acquire import acquire

ROOT = Path(__file__).resolve().parent.parent
S, P = ROOT / "sample_data" / "07_handeye", ROOT / "sample_data" / "public"
BOARD = {"squares_x": 9, "squares_y": 7, "square_mm": 30, "marker_mm": 22,
         "dictionary": "DICT_5X5_100"}


def main():
    t = Path(tempfile.mkdtemp())
    c = Cell.create(t / "s", robot="ur10e")
    he.set_handeye(c, he.config.board_from_config(BOARD), "eye_in_hand")
    r = he.run_step(c, acquire(c, "07_handeye", files=[S / "poses.csv", *sorted(S.glob("*.jpg"))]))
    v = Cell.create(t / "v", robot="ur10e", virtual_seed=7)
    rot, tr = he.transform_error(r.result.X, make_rig(virtual_cell(v), "eye_in_hand").X_true)
    print(f"sample: X error {tr:.3f} mm, {rot:.4f} deg; loop {r.result.loop['position_rms_mm']:.3f}"
          f" mm; 1-sigma {r.result.X_std[3:].max():.3f} mm")
    c = Cell.create(t / "i", robot="ur10")
    r = he.run_step(c, acquire(c, "07_handeye", files=P / "ipa-ur10/calibration_handeye_D.csv"))
    print(f"IPA D: loop {r.result.loop['position_rms_mm']:.3f} mm, "
          f"{r.result.loop['rotation_rms_deg']:.4f} deg; |tmac2flange| "
          f"{np.linalg.norm(r.result.Y[:3, 3]) * 1e3:.1f} mm")
    c = Cell.create(t / "f", robot="ur10e")
    r = he.run_step(c, acquire(c, "07_handeye", files=P / "figaroh-ur10/calibration.csv"))
    print(f"FIGAROH: loop {r.result.loop['position_rms_mm']:.2f} mm, "
          f"{r.result.loop['rotation_rms_deg']:.3f} deg; |cam2flange t| "
          f"{np.linalg.norm(r.result.X[:3, 3]) * 1e3:.1f} mm; used {int(r.result.used.sum())}/23")
    print("\n".join(s for s in r.statements if "found" in s))


if __name__ == "__main__":
    main()
