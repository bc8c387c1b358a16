"""Rebuild a run's trace from the frames that crossed the bus (decoded via the DBC)."""

from __future__ import annotations

from collections.abc import Iterable

import can
import numpy as np

from controller.codec import (
    AxisFeedback,
    Decoder,
    Rejection,
    Sync,
    TorqueCommand,
    TruthAngles,
    TruthDisturbance,
    UdeTelemetry,
)
from controller.enums import Design
from plant_emulator.bench.reference import Trace


def trace_from_frames(frames: Iterable[can.Message], period_s: float, design: Design) -> Trace:
    """Per SYNC cycle: feedback angle/rate, commanded torque, last UDE telemetry (NaN
    between telemetry frames) and the emulation truth disturbance, as a Trace.

    Cycles are counted from the first SYNC; the 8-bit counter is unwrapped; cycles with
    no feedback frame at all are left out.
    d_true_rad_s2 holds the external disturbance from the truth frames (the bus does not
    carry the lumped uncertainty). d_hat and d_true are NaN in cycles without their frame
    (UDE_TELEMETRY and TRUTH_DISTURBANCE run at their own DBC rates); the metrics compare
    them only where both are present.
    """
    decoder = Decoder()
    rows: list[dict] = []
    last_counter: int | None = None
    for msg in frames:
        result = decoder.decode(msg)
        if isinstance(result, Rejection):
            continue
        s = result.sample
        if isinstance(s, Sync):
            k = 0 if last_counter is None else rows[-1]["k"] + ((s.counter - last_counter) % 256)
            last_counter = s.counter
            rows.append(
                {
                    "k": k,
                    "angle": [np.nan] * 3,
                    "rate": [np.nan] * 3,
                    "torque": [np.nan] * 3,
                    "d_hat": [np.nan] * 3,
                    "dist": [np.nan] * 3,
                }
            )
        elif not rows:
            continue
        elif isinstance(s, AxisFeedback):
            rows[-1]["angle"][s.axis] = s.angle_rad
            rows[-1]["rate"][s.axis] = s.rate_rad_s
        elif isinstance(s, TorqueCommand):
            rows[-1]["torque"] = list(s.torque_nm)
        elif isinstance(s, UdeTelemetry):
            rows[-1]["d_hat"] = list(s.d_hat_rad_s2)
        elif isinstance(s, TruthDisturbance):
            rows[-1]["dist"] = list(s.disturbance_rad_s2)
        elif isinstance(s, TruthAngles):
            pass
    # a cycle without any feedback (the shutdown cycle, a silenced drive) carries no state
    rows = [r for r in rows if not all(np.isnan(r["angle"]))]
    t = np.array([r["k"] * period_s for r in rows])
    arr = {
        key: np.array([r[key] for r in rows], dtype=float).reshape(-1, 3)
        for key in ("angle", "rate", "torque", "d_hat", "dist")
    }
    return Trace(
        design=design,
        t_s=t,
        angle_rad=arr["angle"],
        rate_rad_s=arr["rate"],
        torque_nm=arr["torque"],
        d_hat_rad_s2=arr["d_hat"],
        d_true_rad_s2=arr["dist"],
        disturbance_rad_s2=arr["dist"],
        saturated=np.zeros((len(rows), 3), dtype=bool),
    )
