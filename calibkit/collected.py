"""The Collect step's measurement sets as the later steps read them: the raw files of
``raw/03_collect`` read again through the readers, with the recorded split and exclusions.

A neutral module between the cell and the steps (no step imports another step): Collect writes
its result with these readers, Identify reads its sets with :func:`collected_sets`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from calibkit import inputs as _inputs
from calibkit.core.errors import CellError, DataError, yaml_problem
from calibkit.io import read_measurements
from calibkit.io.paired import read_paired

__all__ = ["collected_sets", "read_source", "read_mapping", "STEP"]

STEP = "03_collect"


def read_mapping(path) -> dict:
    try:
        m = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        what, at = yaml_problem(e, path)
        raise DataError(f"The column mapping is not valid YAML: {what}.", where=at,
                        fix=("correct the YAML at the line named "
                             "(docs/formats/03_collect.md#generic).")) from None
    if not isinstance(m, dict) or "joints" not in m or "points" not in m:
        raise DataError("The column mapping needs `joints:` and `points:`.", where=str(path),
                        fix="see docs/formats/03_collect.md#generic.")
    return m


def read_source(cell, src: dict, model):
    if src["kind"] == "paired":
        ms = read_paired(cell.raw_path(src["pair"]["joint_log"]),
                         cell.raw_path(src["pair"]["instrument"]), joint_names=model.joint_names)
    elif src["kind"] == "generic":
        maps = _inputs.inputs(cell, STEP, "mapping")
        if not maps:
            raise CellError(f"{STEP}: the generic CSV needs its column mapping.",
                            where=f"raw/{STEP}/mapping/", fix="import the YAML mapping: "
                            + _inputs.import_hint(cell, STEP, _inputs.kind(STEP, "mapping")))
        _, ms = read_measurements(cell.raw_path(src["files"][0]),
                                  mapping=read_mapping(cell.raw_path(maps[-1])))
    else:
        _, ms = read_measurements(cell.raw_path(src["files"][0]), joint_names=model.joint_names)
    ms.source = " + ".join(src["files"])
    if list(ms.joint_names) != list(model.joint_names):
        raise DataError(f"The file's joints {ms.joint_names} are not the model's "
                        f"{list(model.joint_names)}.", where=ms.source,
                        fix="export the model's joints, in any order, named as in the model.")
    return ms



def collected_sets(cell, model=None) -> dict:
    """The cleaned training and validation sets of the Collect step (for Identify).

    The raw files are read again through the readers, the recorded split and exclusions
    re-applied, so the sets are exactly those the Collect step reported.
    """
    res = cell.require(STEP, for_step="04_identify")
    model = model if model is not None else cell.model()
    split = res.data.get("split")
    out = {}
    for role, src in res.data["sources"].items():
        ms = read_source(cell, src, model)
        if split:
            is_val = np.isin(ms.pose_ids, split["validation_pose_ids"])
            ms = ms.subset(is_val if role == "validation" else ~is_val)
        excluded = {int(r["pose_id"]) for r in res.data["excluded"].get(role, [])}
        out[role] = ms.subset(~np.isin(ms.pose_ids, list(excluded)))
    return out
