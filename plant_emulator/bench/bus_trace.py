"""A run's trace from what crossed the bus: per SYNC cycle, the decoded samples.

:class:`TraceBuilder` takes samples the nodes already decoded, in the order they were
decoded (``run_hil`` sets it as the ``sample_sink`` of both nodes), so a run's frames are
decoded once, and the trace grows by 16 floats per cycle while the run goes on;
:func:`trace_from_frames` decodes a frame list (a log) into the same.  A long run streams
instead (:class:`StreamingTrace`): its cycles go, a chunk at a time, into the bounded
summaries of its report and an optional decimated series for figures.
"""

from __future__ import annotations

import math
import sys
from array import array
from collections.abc import Callable, Iterable

import can
import numpy as np

from controller.enums import Design
from controller.wire.codec import Decoder, Rejection
from controller.wire.samples import (
    AxisFeedback,
    Sample,
    Sync,
    TorqueCommand,
    TruthDisturbance,
    UdeTelemetry,
)
from plant_emulator.bench.metrics import Rows, StreamingMetrics
from plant_emulator.bench.reference import Trace

_NAN3 = (math.nan, math.nan, math.nan)
_NAN_ROW = array("d", _NAN3)  # a cycle's new row of a column (array += array: a copy)


CHUNK_CYCLES = 4096
"""A streaming builder hands its rows on every this many cycles (~0.5 MB of columns)."""
MAX_SERIES_POINTS = 20_000
"""At most this many (+1) cycles of a decimated series (a figure's lines): a 10 s run at
1 kHz is drawn from every cycle; a longer one from every ceil(cycles / 20000)-th."""


class TraceBuilder:
    """Collects a trace from samples in bus order, as they come (see trace_from_samples):
    a SYNC opens a cycle, the samples after it belong to it.  Keeps 16 floats per cycle
    (compact arrays), not the samples.

    on_rows None: every cycle is kept, for :meth:`trace`.  Otherwise the builder streams:
    every `chunk_cycles` cycles, and at :meth:`flush`, the complete cycles go to
    ``on_rows(k, columns)`` (cycle indices, and the columns "angle", "rate", "torque",
    "d_hat", "dist" of shape (n, 3), the cycles without feedback left out) and are dropped
    here, so it holds at most `chunk_cycles` cycles."""

    def __init__(
        self,
        on_rows: Callable[[np.ndarray, dict[str, np.ndarray]], None] | None = None,
        chunk_cycles: int = CHUNK_CYCLES,
    ) -> None:
        if chunk_cycles < 1:
            raise ValueError(f"chunk_cycles must be >= 1, got {chunk_cycles}")
        self._ks = array("q")
        self._cols = {name: array("d") for name in _COLUMNS}
        self._all = tuple(self._cols.values())
        c = self._cols
        self._angle, self._rate, self._torque = c["angle"], c["rate"], c["torque"]
        self._d_hat, self._dist = c["d_hat"], c["dist"]
        self._last_counter: int | None = None
        self._k = 0  # the current cycle's index
        self._row = -3  # index of the current cycle's first entry
        self._on_rows = on_rows
        # the row index at which a SYNC first hands the cycles before it on
        self._drain_row = 3 * (chunk_cycles - 1) if on_rows is not None else sys.maxsize
        # a profile whose encoders skip cycles (inertial: AXIS_FB at 500 Hz, staggered): a
        # cycle starts with each axis' last feedback, overwritten where a frame comes
        self.hold_feedback = False
        # watch(sample): every sample but the AXIS_FB ones, before it is taken here (a run's
        # follower of SYNC, commands and status, without a second call per feedback frame)
        self.watch: Callable[[Sample], None] | None = None

    @property
    def held_cycles(self) -> int:
        """The cycles held here now (bounded by chunk_cycles when streaming)."""
        return len(self._ks)

    def add(self, s: Sample) -> None:
        """Take the next sample in bus order (the kinds tested by how often they come: three
        AXIS_FB, a SYNC and a TORQUE_CMD per cycle)."""
        kind = type(s)
        row = self._row
        if kind is AxisFeedback:
            if row >= 0:
                i = row + s.axis
                self._angle[i] = s.angle_rad
                self._rate[i] = s.rate_rad_s
            return
        watch = self.watch
        if watch is not None:
            watch(s)
        if kind is Sync:  # a new cycle k (the 8-bit counter unwrapped), its row of NaNs
            last = self._last_counter
            k = 0 if last is None else self._k + ((s.counter - last) % 256)
            self._last_counter = s.counter
            held = (self._angle[row:row + 3], self._rate[row:row + 3]) \
                if self.hold_feedback and row >= 0 else None
            if row >= self._drain_row:
                self.flush()
            self._k = k
            self._ks.append(k)
            for values in self._all:
                values += _NAN_ROW
            self._row += 3
            if held is not None:
                n = self._row
                self._angle[n:n + 3], self._rate[n:n + 3] = held
            return
        if row < 0:
            return
        if kind is TorqueCommand:
            col, v = self._torque, s.torque_nm
        elif kind is UdeTelemetry:
            col, v = self._d_hat, s.d_hat_rad_s2
        elif kind is TruthDisturbance:
            col, v = self._dist, s.disturbance_rad_s2
        else:
            return
        col[row], col[row + 1], col[row + 2] = v

    def _rows(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The cycles held, those without any feedback left out (the shutdown cycle, a
        silenced drive: they carry no state; with hold_feedback, the first cycles, before
        every axis has answered once)."""
        arr = {name: np.frombuffer(values, dtype=float).reshape(-1, 3).copy()
               for name, values in self._cols.items()}
        missing = np.isnan(arr["angle"])
        keep = ~(np.any(missing, axis=1) if self.hold_feedback else np.all(missing, axis=1))
        return np.array(self._ks, dtype=np.int64)[keep], {k: a[keep] for k, a in arr.items()}

    def flush(self) -> None:
        """Streaming: hand the cycles held on (call it once more after the run: the last
        cycle is complete when the run ends)."""
        if self._on_rows is None:
            raise ValueError("flush() streams rows: this builder keeps them (on_rows=None)")
        if not self._ks:
            return
        ks, cols = self._rows()
        del self._ks[:]
        for values in self._all:
            del values[:]
        self._row = -3
        if ks.size:
            self._on_rows(ks, cols)

    def trace(self, period_s: float, design: Design) -> Trace:
        if self._on_rows is not None:
            raise ValueError("a streaming builder keeps no trace (on_rows is set)")
        ks, cols = self._rows()
        return _trace_of(ks, cols, period_s, design)


_COLUMNS = ("angle", "rate", "torque", "d_hat", "dist")


def _trace_of(
    ks: np.ndarray, cols: dict[str, np.ndarray], period_s: float, design: Design
) -> Trace:
    return Trace(
        design=design,
        t_s=ks.astype(float) * period_s,
        angle_rad=cols["angle"],
        rate_rad_s=cols["rate"],
        torque_nm=cols["torque"],
        d_hat_rad_s2=cols["d_hat"],
        d_true_rad_s2=cols["dist"],
        disturbance_rad_s2=cols["dist"],
        # the bus carries no saturation flag: a bus trace counts no saturated sample
        saturated=np.zeros((ks.size, 3), dtype=bool),
    )


class StreamingTrace:
    """A run's trace kept as bounded summaries while it streams past (set ``add`` as the
    nodes' sample_sink, call :meth:`finish` after the run): the figures of the report
    (bench.metrics.StreamingMetrics, which keeps the cycles before `window_start_s`) and,
    with `series_cycles` > 0, a decimated series for figures (every stride-th cycle, the
    stride chosen from the run's `series_cycles` so that at most MAX_SERIES_POINTS + 1
    cycles are kept).  What it holds does not grow with the run past its window start."""

    def __init__(
        self,
        period_s: float,
        design: Design,
        window_start_s: float,
        *,
        series_cycles: int = 0,
        chunk_cycles: int = CHUNK_CYCLES,
    ) -> None:
        self.period_s = period_s
        self.design = design
        self.metrics = StreamingMetrics(window_start_s)
        self.stride = max(1, math.ceil(series_cycles / MAX_SERIES_POINTS)) if series_cycles else 0
        self._series: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        self.series_rows = 0
        self._builder = TraceBuilder(self._take, chunk_cycles)
        self.add = self._builder.add

    @property
    def hold_feedback(self) -> bool:
        """Carry each axis' feedback into the cycles without its frame (TraceBuilder)."""
        return self._builder.hold_feedback

    @hold_feedback.setter
    def hold_feedback(self, value: bool) -> None:
        self._builder.hold_feedback = value

    @property
    def watch(self) -> Callable[[Sample], None] | None:
        """Called with every sample but AXIS_FB (TraceBuilder.watch)."""
        return self._builder.watch

    @watch.setter
    def watch(self, watch: Callable[[Sample], None] | None) -> None:
        self._builder.watch = watch

    def _take(self, ks: np.ndarray, cols: dict[str, np.ndarray]) -> None:
        self.metrics.add(
            Rows(ks.astype(float) * self.period_s, cols["angle"], cols["torque"],
                 cols["d_hat"], cols["dist"])
        )  # fmt: skip
        if self.stride:
            pick = ks % self.stride == 0
            self._series.append((ks[pick], {k: a[pick] for k, a in cols.items()}))
            self.series_rows += int(pick.sum())

    def finish(self) -> None:
        """The run has ended: its last cycles go to the summaries."""
        self._builder.flush()

    @property
    def retained_cycles(self) -> int:
        """Cycles held in memory: the head of the metrics, the builder's chunk, the series."""
        return self.metrics.head_rows + self._builder.held_cycles + self.series_rows

    def series(self) -> Trace | None:
        """The decimated series as a Trace (None without series_cycles)."""
        if not self.stride:
            return None
        parts = self._series or [(np.empty(0, np.int64), {k: np.empty((0, 3)) for k in _COLUMNS})]
        ks = np.concatenate([p[0] for p in parts])
        cols = {k: np.concatenate([p[1][k] for p in parts]) for k in _COLUMNS}
        return _trace_of(ks, cols, self.period_s, self.design)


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
    builder = TraceBuilder()
    for s in samples:
        builder.add(s)
    return builder.trace(period_s, design)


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
