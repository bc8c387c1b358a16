"""Statistics of the controller's cycle: timing and counters (never on the bus)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class CycleStats:
    """Per-cycle timing (wall clock, s) and counters; timing never reaches the bus."""

    lateness_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    input_wait_s: list[float] = field(default_factory=list)
    cycles: int = 0
    missed_deadlines: int = 0  # cycles skipped because the loop woke a period or more late
    input_misses: int = 0  # cycles without all three fresh feedback frames
    held_cycles: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    send_errors: int = 0
    recv_errors: int = 0  # can.CanError from bus.recv (counted; the wait goes on)
    lockstep_timeouts: int = 0  # lockstep cycles whose wait for a peer process ran out
    rejected: dict[str, int] = field(default_factory=dict)
    stale_feedback: int = 0
    unknown_frames: int = 0
    fault_cycles: list[int] = field(default_factory=list)  # cycles that latched FAULT
    stopped: bool = False  # run() ended early: should_stop() (a stop signal) said so

    def record_lateness(self, lateness_s: float) -> None:
        """The wake-up lateness of one cycle, s."""
        self.lateness_s.append(lateness_s)

    def record_cycle(self, input_wait_s: float, compute_s: float) -> None:
        """One cycle's input wait and compute time, s."""
        self.input_wait_s.append(input_wait_s)
        self.compute_s.append(compute_s)

    def timing_us(self) -> dict[str, dict[str, float]]:
        """p50/p99/max of wake-up lateness, input wait and compute time, in microseconds."""
        return {
            "wakeup_lateness": _percentiles_us(self.lateness_s),
            "input_wait": _percentiles_us(self.input_wait_s),
            "compute": _percentiles_us(self.compute_s),
        }


def format_timing_us(timing: dict[str, dict[str, float]]) -> list[str]:
    """CycleStats.timing_us() as text, a line per quantity."""
    return [
        f"{name:>16} us: p50 {p['p50']:8.1f}  p99 {p['p99']:8.1f}  max {p['max']:8.1f}"
        for name, p in timing.items()
    ]


def _percentiles_us(values_s: list[float]) -> dict[str, float]:
    if not values_s:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    a = np.asarray(values_s) * 1e6
    return {
        "p50": round(float(np.percentile(a, 50)), 1),
        "p99": round(float(np.percentile(a, 99)), 1),
        "max": round(float(a.max()), 1),
    }
