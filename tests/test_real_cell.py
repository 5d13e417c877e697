"""A real-type cell end to end: measurement files from a real robot imported by notebook 03 and
identified by notebook 04 (TIAGo + motion capture, the shared figaroh-tiago data).

No virtual cell is behind it: the robot is the dataset's URDF, the files go into ``raw/`` as
received, 03 skips planning (the poses were planned elsewhere), and 04 fits and validates them.
"""

from __future__ import annotations

import json

import nbformat
import yaml

from calibkit import cli
from calibkit.demo import execute_notebook
from conftest import NOTEBOOKS_DIR

JOINTS = ["torso_lift_joint"] + [f"arm_{i}_joint" for i in range(1, 8)]


def _with_parameter(src, out, old: str, new: str):
    """A copy of notebook ``src`` whose parameter line ``old`` reads ``new`` (what a user edits
    in the notebook's first code cell)."""
    nb = nbformat.read(src, 4)
    cell = next(c for c in nb.cells if c.cell_type == "code" and old in c.source)
    cell.source = cell.source.replace(old, new)
    nbformat.write(nb, out)
    return out


def test_tiago_files_through_collect_and_identify(public_datasets, tmp_path, capsys):
    d = public_datasets / "figaroh-tiago"
    cell_dir = tmp_path / "tiago"
    assert cli.main(["new", str(cell_dir), "--urdf", str(d / "tiago_48_schunk_nomesh.urdf"),
                     "--tool-frame", "wrist_ft_tool_link", "--joints", ",".join(JOINTS)]) == 0
    # a mobile manipulator measured by motion capture: a goal of a few mm, not an arm's 0.2
    cfg = yaml.safe_load((cell_dir / "cell.yaml").read_text())
    cfg["tolerances"]["accuracy_goal_mm"] = 4.0
    (cell_dir / "cell.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    files = {"train": str(d / "qualisys_2021-11-30_static_postures.csv"),
             "validation": str(d / "qualisys_2021-11-26_static_postures.csv")}
    env = {"CALIBKIT_CELL": str(cell_dir), "CALIBKIT_SMOKE": "1", "CALIBKIT_AUTO_ACCEPT": "1"}
    nb03 = _with_parameter(NOTEBOOKS_DIR / "03_collect.ipynb", tmp_path / "03_collect.ipynb",
                           "files = None", f"files = {files!r}")
    execute_notebook(nb03, tmp_path / "03.out.ipynb", env=env, cwd=NOTEBOOKS_DIR)
    r03 = json.loads((cell_dir / "steps" / "03_collect" / "result.json").read_text())
    assert r03["summary"]["n_train"] == 37 and r03["summary"]["n_validation"] == 62
    assert r03["data"]["plan"] == {} and r03["provenance"]["parameters"]["imported"] is True
    raw = (cell_dir / "raw" / "qualisys_2021-11-30_static_postures.csv").read_bytes()
    assert raw == (d / "qualisys_2021-11-30_static_postures.csv").read_bytes()  # as received

    execute_notebook(NOTEBOOKS_DIR / "04_identify.ipynb", tmp_path / "04.out.ipynb", env=env,
                     cwd=NOTEBOOKS_DIR)
    s = json.loads((cell_dir / "steps" / "04_identify" / "result.json").read_text())["summary"]
    # calibrated on 11-30, validated on 11-26 with the training frames: better than nominal
    assert s["validation_rms_mm"] < 0.9 * s["nominal_validation_rms_mm"]
    assert s["meets_goal"] and s["forecast_validation_rms_mm"] is None
    assert (cell_dir / "steps" / "04_identify" / "calibrated.urdf").is_file()
    assert cli.main(["status", str(cell_dir)]) == 0
    assert "04_identify    done" in capsys.readouterr().out
