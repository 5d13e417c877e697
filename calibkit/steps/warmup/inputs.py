"""The files step 02_warmup reads from ``raw/02_warmup/<kind>/`` (``docs/formats/02_warmup.md``).

- ``drift`` — a drift table: reference poses measured again and again during the warm-up run
  (:func:`calibkit.io.drift.read_drift_table`);
- ``joint_log`` + ``tracker_stream`` — a streamed UR RTDE recording and a streamed tracker
  export, each on its own clock (:func:`calibkit.io.streams.read_rtde_log`,
  :func:`calibkit.io.streams.read_tracker_stream`);
- ``tracker_log`` — a long measurement log without dedicated reference poses (IPA laser-tracker
  CSV or calibkit measurement CSV, :func:`calibkit.io.readers.read_measurements`).

None is required on its own; the step needs one of them (``thermal.analyse_inputs``).
"""

from __future__ import annotations

from calibkit.inputs import InputKind, register

STEP = "02_warmup"


def _sniff_log(path) -> bool:
    from calibkit.io.readers import sniff_format

    return sniff_format(path) in ("ipa", "calibkit")


def _sniff_stream(path) -> bool:
    from calibkit.io.generic import peek

    head = peek(path, what="tracker stream")
    cols = [c.strip() for c in head.header.split(",")]
    return (("timestamp" in cols or "t_s" in cols) and ("x_mm" in cols or "x_m" in cols)
            and "pose" not in cols)


def _sniff_rtde(path) -> bool:
    from calibkit.io.generic import peek

    head = peek(path, what="joint log")
    return "timestamp" in head.header and "actual_q_0" in head.header


def _read_log(path):
    from calibkit.io.readers import read_measurements

    return read_measurements(path)[1]


def _describe_log(ms) -> str:
    note = ms.meta.get("conventions", {}).get("timestamp", "")
    return (f"{ms.n_poses} poses, temperature {'logged' if ms.temperature is not None else 'none'}"
            + (f"; {note}" if note else ""))


def _describe_stream(df) -> str:
    return (f"{len(df)} samples over {(df['t'].iloc[-1] - df['t'].iloc[0]) / 60:.0f} min"
            + (f", {len(df.attrs['meta'].get('gaps', []))} gap(s)" if "gaps" in
               df.attrs.get("meta", {}) else ""))


def _register() -> None:
    from calibkit.io.drift import describe_drift, read_drift_table, sniff_drift_table
    from calibkit.io.streams import read_rtde_log, read_tracker_stream

    register(
        InputKind(STEP, "drift", "drift table of the reference poses (tracker, time, "
                  "temperatures)", read_drift_table, sniff_drift_table, required=False,
                  anchor="drift-table", describe=describe_drift),
        InputKind(STEP, "joint_log", "robot joint log with time stamps (UR RTDE recording)",
                  read_rtde_log, _sniff_rtde, required=False, anchor="joint-log",
                  describe=_describe_stream),
        InputKind(STEP, "tracker_stream", "streamed tracker export with time stamps",
                  read_tracker_stream, _sniff_stream, required=False, anchor="tracker-stream",
                  describe=_describe_stream),
        InputKind(STEP, "tracker_log", "measurement log without reference poses (IPA or "
                  "calibkit CSV)", _read_log, _sniff_log, required=False, anchor="tracker-log",
                  describe=_describe_log),
    )


_register()
