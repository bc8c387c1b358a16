"""A run's trace from what crossed the bus: per SYNC cycle, the decoded samples.

:func:`trace_from_samples` takes samples the nodes already decoded, in the order they were
decoded (``run_hil`` taps both nodes' decoders: :class:`SampleTap`), so a run's frames
are decoded once; :func:`trace_from_frames` decodes a frame list (a log) into the same.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import can
import numpy as np

from controller.codec import (
    AxisFeedback,
    Decoder,
    Rejection,
    Sample,
    Sync,
    TorqueCommand,
    TruthDisturbance,
    UdeTelemetry,
)
from controller.enums import Design
from plant_emulator.bench.reference import Trace

_NAN3 = (math.nan, math.nan, math.nan)


class SampleTap:
    """Stands in for a node's :class:`~controller.codec.Decoder` and keeps every sample it
    accepts in ``sink`` (a list shared by the nodes of one run, in decode order); anything
    else (counters, rejection counts, resets) is the wrapped decoder's."""

    def __init__(self, decoder: Decoder, sink: list[Sample]) -> None:
        self._decoder = decoder
        self._append = sink.append

    def decode(self, msg: can.Message, *args: Any, **kwargs: Any):
        result = self._decoder.decode(msg, *args, **kwargs)
        if not isinstance(result, Rejection):
            self._append(result.sample)
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self._decoder, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name.startswith("_"):
            object.__setattr__(self, name, value)
        else:  # e.g. the controller setting its decoder's cycle
            setattr(self._decoder, name, value)


def trace_from_samples(samples: Iterable[Sample], period_s: float, design: Design) -> Trace:
    """Per SYNC cycle: feedback angle/rate, commanded torque, last UDE telemetry (NaN
    between telemetry frames) and the emulation truth disturbance, as a Trace.

    `samples` in bus order: a SYNC opens a cycle, the samples after it belong to it.
    Cycles are counted from the first SYNC; the 8-bit counter is unwrapped; cycles with
    no feedback frame at all are left out.
    d_true_rad_s2 holds the external disturbance from the truth frames (the bus does not
    carry the lumped uncertainty). d_hat and d_true are NaN in cycles without their frame
    (UDE_TELEMETRY and TRUTH_DISTURBANCE run at their own DBC rates); the metrics compare
    them only where both are present.
    """
    ks: list[int] = []
    angle: list[float] = []  # 3 entries per cycle, axis order
    rate: list[float] = []
    torque: list[float] = []
    d_hat: list[float] = []
    dist: list[float] = []
    last_counter: int | None = None
    row = -3  # index of the current cycle's first entry
    for s in samples:
        kind = type(s)
        if kind is Sync:
            k = 0 if last_counter is None else ks[-1] + ((s.counter - last_counter) % 256)
            last_counter = s.counter
            ks.append(k)
            for values in (angle, rate, torque, d_hat, dist):
                values.extend(_NAN3)
            row += 3
        elif row < 0:
            continue
        elif kind is AxisFeedback:
            angle[row + s.axis] = s.angle_rad
            rate[row + s.axis] = s.rate_rad_s
        elif kind is TorqueCommand:
            torque[row : row + 3] = s.torque_nm
        elif kind is UdeTelemetry:
            d_hat[row : row + 3] = s.d_hat_rad_s2
        elif kind is TruthDisturbance:
            dist[row : row + 3] = s.disturbance_rad_s2
    arr = {
        name: np.array(values, dtype=float).reshape(-1, 3)
        for name, values in (
            ("angle", angle), ("rate", rate), ("torque", torque), ("d_hat", d_hat),
            ("dist", dist),
        )
    }
    # a cycle without any feedback (the shutdown cycle, a silenced drive) carries no state
    keep = ~np.all(np.isnan(arr["angle"]), axis=1)
    t = np.array(ks, dtype=float)[keep] * period_s
    arr = {key: a[keep] for key, a in arr.items()}
    return Trace(
        design=design,
        t_s=t,
        angle_rad=arr["angle"],
        rate_rad_s=arr["rate"],
        torque_nm=arr["torque"],
        d_hat_rad_s2=arr["d_hat"],
        d_true_rad_s2=arr["dist"],
        disturbance_rad_s2=arr["dist"],
        saturated=np.zeros((int(keep.sum()), 3), dtype=bool),
    )


def trace_from_frames(frames: Iterable[can.Message], period_s: float, design: Design) -> Trace:
    """:func:`trace_from_samples` of a frame list (e.g. a bus log), decoded via the DBC
    (rejected frames are left out)."""
    decoder = Decoder()
    samples = []
    for msg in frames:
        result = decoder.decode(msg)
        if not isinstance(result, Rejection):
            samples.append(result.sample)
    return trace_from_samples(samples, period_s, design)
