"""Configuration of the controller's cycle (time semantics and fault tolerance)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.enums import WireProfile
from controller.errors import ConfigError

INPUT_POLICIES = ("sync", "free_running")
# the longest a lockstep cycle waits for a peer in another process, s: an hour is far beyond
# any peer that still answers (a software-emulated VM answers within seconds), and it keeps
# the OS's wait (select, Condition.wait) inside its time_t range, which 1e308 s is not
MAX_LOCKSTEP_WAIT_S = 3600.0
# the longest the last good feedback sample may stand in for missing ones, s: the longest
# period the loop accepts (0.1 s); a hold beyond it is a loop that no longer controls
MAX_HOLD_S = 0.1


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """period_s: control period T, s (cycle k starts at k T).
    input_deadline_s: how long after t_k the loop waits for the three feedback frames, s
    (< period_s).
    max_hold_cycles: missing/late/stale/rejected/non-finite feedback is replaced by the last
    good sample for at most this many consecutive cycles; one more and the loop FAULTs.
    status_every: cycles between CTRL_STATUS heartbeats; telemetry_every: between
    UDE_TELEMETRY frames; 0 (default) takes them from the DBC's GenMsgCycleTime.
    input_policy: "sync" (drives answer SYNC(k) with feedback k) or "free_running" (drives
    send on their own; the latest sample no older than max_sample_age_s is used).
    lockstep_wait_s: in lockstep mode against a peer in another process, the wall-clock
    bound of a cycle's wait for its feedback, s (frames of other nodes do not extend it).
    Once the feedback has been missing for more than max_hold_cycles (FAULT,
    FEEDBACK_TIMEOUT), later cycles only poll, until feedback or a ClearFaults returns;
    in INIT (no feedback yet: the peer may still be starting) every cycle waits, until
    LOCKSTEP_GIVE_UP waits have run out with no frame at all (controller.node.inputs).
    busy_poll: in real time, wait for input by polling the bus without blocking instead of
    sleeping in the OS (a process pinned to its own core answers ~2x sooner: the kernel's
    wake-up of a sleeping process is the larger part of a frame's latency on these VMs).
    wire_profile: the frame set the node sends and expects (controller.wire.profiles; the
    deployment takes it from [bus] wire_profile, a bench from the scenario's [bus]).
    cycle_timing: time each cycle's input wait and compute by the wall clock
    (CycleStats.input_wait_s, compute_s, latency_s: what `gimbal-controller` reports and
    the Design-4 fallback monitor reads); off in a lockstep campaign run, whose figures are
    all simulated: no cycle then depends on the wall clock.
    """

    period_s: float = 0.001
    input_deadline_s: float = 0.0006
    max_hold_cycles: int = 3
    status_every: int = 0
    telemetry_every: int = 0
    input_policy: str = "sync"
    max_sample_age_s: float = 0.003
    lockstep_wait_s: float = 2.0
    busy_poll: bool = False
    wire_profile: WireProfile = WireProfile.RELATIVE
    cycle_timing: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and 0.0 < self.period_s <= 0.1):
            raise ConfigError(f"period_s must be in (0, 0.1], got {self.period_s!r}")
        if not (
            math.isfinite(self.input_deadline_s) and 0.0 < self.input_deadline_s < self.period_s
        ):
            raise ConfigError(
                f"input_deadline_s must be in (0, period_s={self.period_s}), "
                f"got {self.input_deadline_s!r}"
            )
        for name in ("max_hold_cycles", "status_every", "telemetry_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ConfigError(f"{name} must be a non-negative integer, got {value!r}")
        if self.max_hold_cycles * self.period_s > MAX_HOLD_S * (1.0 + 1e-9):
            raise ConfigError(
                f"max_hold_cycles must hold the last sample for at most {MAX_HOLD_S} s "
                f"(<= {int(MAX_HOLD_S / self.period_s + 1e-9)} cycles of period_s="
                f"{self.period_s}), got {self.max_hold_cycles!r}")
        if self.input_policy not in INPUT_POLICIES:
            raise ConfigError(
                f"input_policy must be one of {INPUT_POLICIES}, got {self.input_policy!r}"
            )
        if not (math.isfinite(self.max_sample_age_s) and self.max_sample_age_s > 0.0):
            raise ConfigError(f"max_sample_age_s must be > 0, got {self.max_sample_age_s!r}")
        if not (math.isfinite(self.lockstep_wait_s)
                and 0.0 < self.lockstep_wait_s <= MAX_LOCKSTEP_WAIT_S):
            raise ConfigError(f"lockstep_wait_s must be in (0, {MAX_LOCKSTEP_WAIT_S}], "
                              f"got {self.lockstep_wait_s!r}")
        if not isinstance(self.wire_profile, WireProfile):
            raise ConfigError(f"wire_profile must be a WireProfile, got {self.wire_profile!r}")
