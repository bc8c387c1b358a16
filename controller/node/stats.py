"""Statistics of the controller's cycle: timing and counters (never on the bus).

Bounded memory: a run of any length keeps the same few kilobytes. Timing goes into
fixed-size log-bucketed histograms (:class:`Histogram`: 1 % relative resolution from
100 ns to 100 s, exact count, sum, min and max), never into a per-cycle list; the cycles
that latched FAULT are kept for the first :data:`FAULT_CYCLES_KEPT` latches and counted
after that (:class:`FirstCycles`).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

# Histogram buckets: bucket i >= 1 holds values in [LOW * R^(i-1), LOW * R^i), R = 1.01;
# bucket 0 holds everything below LOW (zeros: lockstep lateness), the last one everything
# at or above HIGH. A quantile is reported as the upper edge of its bucket, clamped to the
# exact minimum and maximum, so it is within 1 % above the exact order statistic.
HIST_LOW_S = 1e-7
HIST_HIGH_S = 100.0
HIST_RATIO = 1.01
_LOG_RATIO = math.log(HIST_RATIO)
HIST_BUCKETS = int(math.ceil(math.log(HIST_HIGH_S / HIST_LOW_S) / _LOG_RATIO)) + 2

FAULT_CYCLES_KEPT = 32


def _bucket(value_s: float) -> int:
    """The bucket index of a value (s): see HIST_LOW_S."""
    if not value_s >= HIST_LOW_S:  # also NaN
        return 0
    if value_s >= HIST_HIGH_S:
        return HIST_BUCKETS - 1
    i = int(math.log(value_s / HIST_LOW_S) / _LOG_RATIO) + 1
    return i if i < _LAST_FINITE else _LAST_FINITE  # min(i, HIST_BUCKETS - 2)


_LAST_FINITE = HIST_BUCKETS - 2  # the last bucket below HIST_HIGH_S
_log = math.log


class Histogram:
    """A fixed-size histogram of durations in seconds (>= 0; negatives count as 0).

    add() is O(1) and allocates nothing that outlives the call; quantile() is O(buckets).
    ``append`` is the same as add (callers written for the old per-cycle lists keep
    working).
    """

    __slots__ = ("counts", "count", "sum_s", "min_s", "max_s")

    def __init__(self) -> None:
        self.counts = array("Q", bytes(8 * HIST_BUCKETS))
        self.count = 0
        self.sum_s = 0.0
        self.min_s = math.inf
        self.max_s = 0.0

    @staticmethod
    def bucket(value_s: float) -> int:
        """The bucket index of a value (s)."""
        return _bucket(value_s)

    @staticmethod
    def upper_edge_s(index: int) -> float:
        """The upper edge of bucket `index`, s (HIST_LOW_S for bucket 0)."""
        if index <= 0:
            return HIST_LOW_S
        return HIST_LOW_S * HIST_RATIO**index

    def add(self, value_s: float) -> None:
        """Count one sample (s): :func:`_bucket` written out (it runs twice a cycle)."""
        if not value_s >= HIST_LOW_S:  # also negative, zero or NaN: bucket 0
            if not value_s > 0.0:
                value_s = 0.0
            i = 0
        elif value_s >= HIST_HIGH_S:
            i = HIST_BUCKETS - 1
        else:
            i = int(_log(value_s / HIST_LOW_S) / _LOG_RATIO) + 1
            if i > _LAST_FINITE:
                i = _LAST_FINITE
        self.counts[i] += 1
        self.count += 1
        self.sum_s += value_s
        if value_s < self.min_s:
            self.min_s = value_s
        if value_s > self.max_s:
            self.max_s = value_s

    append = add

    def extend(self, values_s: Iterable[float]) -> None:
        for v in values_s:
            self.add(v)

    def __len__(self) -> int:
        return self.count

    def merge(self, other: Histogram) -> None:
        """Add another histogram's samples to this one."""
        for i, c in enumerate(other.counts):
            if c:
                self.counts[i] += c
        self.count += other.count
        self.sum_s += other.sum_s
        self.min_s = min(self.min_s, other.min_s)
        self.max_s = max(self.max_s, other.max_s)

    def quantile_s(self, q: float) -> float:
        """The q-quantile (0 <= q <= 1), s: the smallest bucket edge with at least
        ceil(q * count) samples at or below it, clamped to [min, max]; 0 when empty."""
        if self.count == 0:
            return 0.0
        if q >= 1.0:
            return self.max_s
        rank = max(1, math.ceil(q * self.count))
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= rank:
                edge = 0.0 if i == 0 else self.upper_edge_s(i)
                return min(max(edge, self.min_s), self.max_s)
        return self.max_s

    def count_above(self, threshold_s: float) -> int:
        """Samples in buckets wholly above threshold_s (within one bucket's 1 %)."""
        first = self.bucket(threshold_s) + 1
        return int(sum(self.counts[first:]))

    def buckets(self) -> Iterator[tuple[float, float, int]]:
        """(lower edge s, upper edge s, count) of every non-empty bucket."""
        for i, c in enumerate(self.counts):
            if c:
                low = 0.0 if i == 0 else self.upper_edge_s(i - 1)
                yield low, (self.upper_edge_s(i) if i < HIST_BUCKETS - 1 else self.max_s), c

    def summary_us(self) -> dict[str, float]:
        """p50 / p99 / p99.9 / max and the mean in microseconds (0.1 us rounding)."""
        mean = self.sum_s / self.count if self.count else 0.0
        return {
            "p50": round(self.quantile_s(0.50) * 1e6, 1),
            "p99": round(self.quantile_s(0.99) * 1e6, 1),
            "p99.9": round(self.quantile_s(0.999) * 1e6, 1),
            "max": round(self.max_s * 1e6, 1),
            "mean": round(mean * 1e6, 1),
            "count": self.count,
        }


class FirstCycles(list):
    """The first FAULT_CYCLES_KEPT cycle numbers appended; later ones are only counted
    (``total``). A list, so it compares with and serializes as one."""

    def __init__(self, limit: int = FAULT_CYCLES_KEPT) -> None:
        super().__init__()
        self.limit = limit
        self.total = 0

    def append(self, k: int) -> None:  # type: ignore[override]
        self.total += 1
        if len(self) < self.limit:
            super().append(k)


@dataclass
class CycleStats:
    """Per-cycle timing (wall clock, s) and counters; timing never reaches the bus."""

    lateness_s: Histogram = field(default_factory=Histogram)
    compute_s: Histogram = field(default_factory=Histogram)
    input_wait_s: Histogram = field(default_factory=Histogram)
    # SYNC out to TORQUE_CMD out, per cycle: the node's part of the actuation delay
    latency_s: Histogram = field(default_factory=Histogram)
    cycles: int = 0
    missed_deadlines: int = 0  # cycles skipped because the loop woke a period or more late
    input_misses: int = 0  # cycles without all three fresh feedback frames
    held_cycles: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    send_errors: int = 0
    recv_errors: int = 0  # can.CanError from bus.recv (counted; the wait goes on)
    lockstep_timeouts: int = 0  # lockstep cycles whose wait for a peer process ran out
    rejected: dict[str, int] = field(default_factory=dict)  # keys: message:check, bounded
    stale_feedback: int = 0
    unknown_frames: int = 0
    fault_cycles: FirstCycles = field(default_factory=FirstCycles)  # cycles that latched
    stopped: bool = False  # run() ended early: should_stop() (a stop signal) said so
    peer_absent: bool = False  # run() ended early: no lockstep peer answered (INIT)

    def record_lateness(self, lateness_s: float) -> None:
        """The wake-up lateness of one cycle, s."""
        self.lateness_s.append(lateness_s)

    def record_cycle(self, input_wait_s: float, compute_s: float) -> None:
        """One cycle's input wait and compute time, s."""
        self.input_wait_s.add(input_wait_s)
        self.compute_s.add(compute_s)
        self.latency_s.add(input_wait_s + compute_s)

    def timing_us(self) -> dict[str, dict[str, float]]:
        """p50/p99/p99.9/max/mean of wake-up lateness, input wait and compute time, us."""
        return {
            "wakeup_lateness": self.lateness_s.summary_us(),
            "input_wait": self.input_wait_s.summary_us(),
            "compute": self.compute_s.summary_us(),
        }


def format_timing_us(timing: dict[str, dict[str, float]]) -> list[str]:
    """CycleStats.timing_us() as text, a line per quantity."""
    return [
        f"{name:>16} us: p50 {p['p50']:8.1f}  p99 {p['p99']:8.1f}  "
        f"p99.9 {p.get('p99.9', 0.0):8.1f}  max {p['max']:8.1f}"
        for name, p in timing.items()
    ]
