"""The recorded demo cell in sample_data/: regenerated bit-identically, read by the readers,
identified to the virtual robot's accuracy."""

import hashlib
from pathlib import Path

import pytest

from calibkit import load_model
from calibkit.core.cleaning import clean
from calibkit.core.identification import identify
from calibkit.io import read_measurements
from calibkit.workflow.sample import SAMPLE_FILES, SESSION, main, write_sample_data

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "03_collect"


def sha(p):
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sample")
    assert main(["--out", str(out)]) == 0
    return out


def test_regeneration_is_bit_identical(regenerated):
    committed = sorted(p.name for p in SAMPLE.iterdir() if p.is_file())  # steps: sub-folders
    assert committed == sorted([*SAMPLE_FILES.values(), "README.md"])
    for name in committed:
        assert sha(regenerated / name) == sha(SAMPLE / name), name
    assert sum((SAMPLE / n).stat().st_size for n in committed) < 1_000_000


def test_readme_lists_the_hashes_and_commands():
    text = (SAMPLE / "README.md").read_text(encoding="utf-8")
    for name in SAMPLE_FILES.values():
        assert sha(SAMPLE / name) in text
    assert "python -m calibkit.workflow.sample --out sample_data" in text
    assert "calibkit new my_cell --robot ur10e" in text and "files = {" in text


def test_other_seed_differs(tmp_path):
    h = write_sample_data(tmp_path, seed=8)
    assert h[SAMPLE_FILES["train"]] != sha(SAMPLE / SAMPLE_FILES["train"])


def test_files_read_and_identify():
    model = load_model("ur10e")
    sets = {}
    for role, name in SAMPLE_FILES.items():
        raw, ms = read_measurements(SAMPLE / name, joint_names=model.joint_names)
        assert ms.joint_names == list(model.joint_names)
        sets[role], excluded = clean(ms, model)
        assert len(excluded) == 0
    assert sets["train"].n_poses == SESSION["n_poses"]
    assert sets["validation"].n_poses == SESSION["n_validation"]
    kw = dict(payload_kg=SESSION["payload_kg"], payload_com=SESSION["payload_com"])
    nominal = identify(load_model("ur10e"), sets["train"], "frames").evaluate(sets["validation"])
    full = identify(model, sets["train"], "full", **kw).evaluate(sets["validation"])
    comp = identify(model, sets["train"], "full+compliance", **kw).evaluate(sets["validation"])
    # the 10 kg payload bends the arm: geometry alone leaves ~0.15 mm, the compliance level
    # gets to the tracker's noise
    assert nominal["rms_mm"] > 1.0
    assert full["rms_mm"] < 0.3
    assert comp["rms_mm"] < 0.05
