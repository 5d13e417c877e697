"""Atomicity (issue 18, class 6) of every step's write and of ``calibkit new``: kill -9 at
random points leaves the old outputs or the new ones, never a mix, and no temporary files once
the next write ran.

Each step writes what it writes on a real cell (``tests/test_tamper.py`` lists the sealed files:
result.json, the arrays file, 04_identify's calibrated.urdf / calibrated_mdh.yaml) through
``Cell.write_result``; the writer is slowed so that a kill lands inside a commit.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from calibkit.cell import STEPS, Cell
from test_hostile import _SLOW, _kill_at

REPO = Path(__file__).resolve().parents[1]
#: What each step writes besides result.json (the arrays file is always there).
EXPORTS = {s: [] for s in STEPS} | {"04_identify": ["calibrated.urdf", "calibrated_mdh.yaml"]}

_WRITER = _SLOW + """
import json
import numpy as np
step, exports = sys.argv[2], json.loads(sys.argv[3])
c = cm.Cell.open(sys.argv[1])
print("ready", flush=True)
for v in range(1, 10000):
    c.write_result(step, {"v": v}, arrays={"r": np.full(40, v), "q": np.full((5, 6), -v)},
                   exports={n: f"{n} v={v}\\n".encode() for n in exports}, upstream={})
"""


@pytest.mark.parametrize("step", STEPS)
def test_kill9_during_each_steps_write(tmp_path, step):
    import json

    from calibkit.seal import verify

    c = Cell.create(tmp_path / "cell", robot="ur10e", virtual_seed=3)
    rng = np.random.default_rng(STEPS.index(step))
    seen = set()
    for _ in range(4):
        _kill_at(_WRITER, [str(c.path), step, json.dumps(EXPORTS[step])],
                 float(rng.uniform(0.05, 0.35)))
        if not c.has_result(step):
            continue
        res = c.read_result(step)  # rolls an interrupted commit forward
        v = res.summary["v"]
        d = c.step_dir(step)
        for n in EXPORTS[step]:
            assert (d / n).read_text() == f"{n} v={v}\n"
        assert float(res.arrays["r"][0]) == v and float(res.arrays["q"][0, 0]) == -v
        assert verify(d) == []
        assert len(list(d.glob("arrays.*.npz"))) in (1, 2)  # the old one goes on the next write
        seen.add(v)
    assert seen, "never killed after a first commit"
    c.write_result(step, {"v": 0}, arrays={"r": np.zeros(2)},
                   exports={n: b"x\n" for n in EXPORTS[step]}, upstream={})
    d = c.step_dir(step)
    assert [p.name for p in d.iterdir() if p.name.startswith(".")] == []
    assert len(list(d.glob("arrays.*.npz"))) == 1


def test_kill9_during_cli_new_is_recoverable(public_datasets, tmp_path):
    """`python -m calibkit new` (the command, not the API) killed at random points: `new
    --force` then makes a cell, no temporary file is left."""
    model = public_datasets / "kinova-gen3/gen3_nominal.yaml"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    rng = np.random.default_rng(4)
    for k in range(3):
        path = tmp_path / f"c{k}"
        p = subprocess.Popen([sys.executable, "-m", "calibkit", "new", str(path), "--mdh",
                              str(model)], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        t0 = time.monotonic()
        while not path.exists() and time.monotonic() - t0 < 60 and p.poll() is None:
            time.sleep(0.002)
        time.sleep(float(rng.uniform(0.0, 0.05)))
        p.kill()
        p.wait()
        r = subprocess.run([sys.executable, "-m", "calibkit", "new", str(path), "--mdh",
                            str(model), "--force"], env=env, capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr
        assert Cell.open(path).robot["source"] == "config/gen3_nominal.yaml"
        assert not [q for q in path.rglob(".*")], "temporary files left"
