"""The files step 08 reads: the ISO 9283 test logs (``raw/08_validate/<kind>/``).

Registered with :func:`calibkit.inputs.register` when :mod:`calibkit.steps.validate` is imported;
formats in ``docs/formats/08_validate.md``. Roles: ``before`` (the nominal joint targets),
``after`` (the calibrated / compensated ones).
"""

from __future__ import annotations

from functools import partial

from calibkit.inputs import InputKind, register
from calibkit.io.iso_log import read_iso_log, sniff_iso_log
from calibkit.steps.validate.logs import is_ipa, read_pose_test

STEP = "08_validate"
ROLES = ("before", "after")


def _describe(obj) -> str:
    if isinstance(obj, tuple):
        return f"IPA ISO-cube series: {len(obj[0])} measured poses"
    return obj.describe()


def _sniff_pose(path) -> bool:
    return sniff_iso_log(path, "pose") or is_ipa(path)


KINDS = (
    InputKind(STEP, "pose_test", "ISO 9283 pose test log (tracker positions at P1 … P5, n cycles)",
              read_pose_test, _sniff_pose, True, ROLES, "pose-test-log", _describe),
    InputKind(STEP, "vap_test", "ISO 9283 vAP log (P1, P2, P4 approached along x, y, z)",
              partial(read_iso_log, test="vap"), partial(sniff_iso_log, test="vap"), False,
              ROLES, "vap-log", _describe),
    InputKind(STEP, "settling_test", "ISO 9283 settling log (tracker stream of the move into P1)",
              partial(read_iso_log, test="settling"), partial(sniff_iso_log, test="settling"),
              False, ROLES, "settling-log", _describe),
    InputKind(STEP, "path_test", "ISO 9283 path log (tracker stream along the line and circles)",
              partial(read_iso_log, test="path"), partial(sniff_iso_log, test="path"), False,
              ROLES, "path-log", _describe),
    InputKind(STEP, "drift_test", "ISO 9283 drift log (P1 … P5 groups every interval, from cold)",
              partial(read_iso_log, test="drift"), partial(sniff_iso_log, test="drift"), False,
              ROLES, "drift-log", _describe),
)

register(*KINDS)
