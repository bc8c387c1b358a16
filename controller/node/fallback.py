"""The Design-4 -> Design-3 fallback: when the loop's measured latency leaves Design-4 too
little margin, run Design-3 (pure decision, and a thin monitor on the node's statistics).

Why. Design-4's type-2 filter buys a faster loop with less delay margin (`gimbal-hil
margins`: relative, 0.2 ms actuation delay, Ms 1.26 and a delay margin of 2.7 ms; one
extra period of delay takes Ms to 2.06 and the phase margin to 36 deg, two to Ms 5.1).
In the `inertial` direct mode the platform gyro's own group delay is in the loop as well.
Design-3 tolerates about 2.5 times more delay. The node measures, every cycle, its latency
from SYNC out to TORQUE_CMD out (CycleStats.latency_s: the sample-to-command part of the
actuation delay) and counts the cycles it skipped (an overrun: the torque held a period or
more); this module turns those, per window, into fall back / come back.

The thresholds, from the margins (controller.laws.margins.delay_for_ms, on the nominal
model at q = 0 in the configured mode):
* fall_back_latency_s: the actuation delay at which Design-4's worst-axis peak
  sensitivity Ms reaches MS_FALL_BACK = 2 (1 / Ms = 0.5 is the distance of the Nyquist
  curve from -1; Ms <= 2 guarantees GM >= Ms / (Ms - 1) = 6 dB and PM >= 2 asin(1 / (2 Ms))
  = 29 deg: the aggressive end of the stability margin s_m = 1 / Ms of 0.5 .. 0.8 that
  Astrom & Murray, "Feedback Systems" (2008), call reasonable);
* come_back_latency_s: the delay at which it reaches MS_COME_BACK = 1.7, so a latency
  between the two keeps whatever runs (hysteresis in the physics, not in a timer alone).

The share. The margins speak of a delay the loop sees in (nearly) every sample. These
machines stop a process for 3-10 ms about once a second (../shared/rt-notes.md): at 1 kHz
that is at most 10 late or skipped cycles in a second, 1 %, or 2 % when two stalls fall
in one window; each is a transient the loop recovers from between stalls, not a delay in
the loop. A window is LATE when more than LATE_SHARE = 10 % of its cycles (skipped ones
counted as late) exceed the fall-back latency, i.e. when its 90th percentile does: five
times the stall pattern's share. A window is CLEAN when at most that share exceeds the
come-back latency. Fall back on one late window (Ms 2 is still stable: no need to wait,
and no reason to wait either); come back after CLEAN_WINDOWS = 5 clean windows in a row
(5 s at WINDOW_S = 1 s: a load that comes and goes does not toggle the law at its own
rate). Only the monitor's own fallback comes back: an operator who selected Design-3
keeps it, before the fallback or while it is in force (the node counts the console's
SELECT_DESIGNs). An operator who selects Design-4 while fallen back gets it, judged as Design-4
from the next window on (a late one falls back again).

The switch goes through the operator's design-switch path (node.request of a
SELECT_DESIGN event), which is bumpless (controller.laws.design.handover_state) and shows
on the bus (CTRL_STATUS carries the design).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.enums import Design, OperatorCommandKind, StabSource
from controller.errors import ConfigError
from controller.laws.linear import LawParams
from controller.laws.margins import delay_for_ms
from controller.laws.model import ZERO3, GimbalParams
from controller.node.operator import OperatorEvent

MS_FALL_BACK = 2.0
MS_COME_BACK = 1.7
LATE_SHARE = 0.10
WINDOW_S = 1.0
CLEAN_WINDOWS = 5


@dataclass(frozen=True, slots=True)
class FallbackLimits:
    """fall_back_latency_s / come_back_latency_s: see the module docstring, s.
    window_cycles: cycles per window. late_share: the share of a window's cycles that may
    exceed a threshold. clean_windows: clean windows in a row before coming back."""

    fall_back_latency_s: float
    come_back_latency_s: float
    window_cycles: int
    late_share: float = LATE_SHARE
    clean_windows: int = CLEAN_WINDOWS

    def __post_init__(self) -> None:
        fall, back = self.fall_back_latency_s, self.come_back_latency_s
        if not (math.isfinite(fall) and math.isfinite(back) and 0.0 <= back <= fall):
            raise ConfigError(
                f"fallback latencies need 0 <= come back <= fall back, got {back!r}, {fall!r}"
            )
        if self.window_cycles < 1 or self.clean_windows < 1:
            raise ConfigError("fallback window_cycles and clean_windows must be >= 1")
        if not 0.0 <= self.late_share < 1.0:
            raise ConfigError(f"fallback late_share must be in [0, 1), got {self.late_share!r}")


def fallback_limits(
    fast: LawParams,
    nominal: GimbalParams,
    period_s: float,
    *,
    gyro_delay_samples: float | None = None,
    ms_fall_back: float = MS_FALL_BACK,
    ms_come_back: float = MS_COME_BACK,
    window_s: float = WINDOW_S,
) -> FallbackLimits:
    """The limits for the `fast` law (Design-4, relative or inertial) on the nominal
    model at q = 0, in the mode given by gyro_delay_samples (linear.sampled_loop).
    A few seconds of numpy: once, at start-up."""
    if not ms_fall_back > ms_come_back > 1.0:
        raise ConfigError(
            f"need ms_fall_back > ms_come_back > 1, got {ms_fall_back}, {ms_come_back}"
        )
    fall, back = (
        delay_for_ms(fast, nominal, ZERO3, period_s, level, gyro_delay_samples=gyro_delay_samples)
        for level in (ms_fall_back, ms_come_back)
    )
    return FallbackLimits(fall, min(back, fall), max(1, round(window_s / period_s)))


def monitor_for(nominal: GimbalParams, control, sensors, period_s: float, *,
                direct: bool = True) -> FallbackMonitor:
    """The deployed node's monitor (`gimbal-controller run` in real time): the limits of
    Design-4's relative law (also those of the indirect source and of the relative hold,
    whose loops close on the encoders) and, with `direct` (a wire profile that carries the
    platform gyro), of its direct inertial law with the gyro's group delay
    (controller.laws.gyro_delays; the ideal's when no preset is named, as the node's case
    track takes it), the law's rate prediction configured for that delay as the node's is.
    control: the validated ControlSpec; sensors: a SensorsSpec or None.
    Half a second to a second of numpy per set here (several on a loaded machine): once,
    before the loop."""
    from controller.laws import inertial
    from controller.laws.design import make_params
    from controller.laws.gyro_delays import platform_gyro_delay_samples
    from controller.laws.gyro_prediction import configured

    relative = fallback_limits(make_params(Design.UDE2, nominal, control), nominal, period_s)
    if not direct:
        return FallbackMonitor(relative)
    delay = platform_gyro_delay_samples(sensors)
    fast = configured(inertial.make_params(Design.UDE2, nominal, control), period_s, delay)
    limits = fallback_limits(fast, nominal, period_s, gyro_delay_samples=delay)
    return FallbackMonitor(relative, direct_limits=limits)


@dataclass(frozen=True, slots=True)
class LatencyWindow:
    """One window of the node's statistics: cycles run, cycles skipped (overruns), and the
    cycles whose latency exceeded each threshold."""

    cycles: int
    skipped: int
    over_fall_back: int
    over_come_back: int


@dataclass(frozen=True, slots=True)
class FallbackState:
    """fallen_back: the fallback is in force. clean_windows: clean windows in a row since."""

    fallen_back: bool = False
    clean_windows: int = 0


def decide(limits: FallbackLimits, state: FallbackState, window: LatencyWindow) -> FallbackState:
    """The state after one window (module docstring)."""
    total = window.cycles + window.skipped
    if total <= 0:
        return state
    allowed = limits.late_share * total
    if not state.fallen_back:
        late = window.over_fall_back + window.skipped > allowed
        return FallbackState(True, 0) if late else state
    clean = window.over_come_back + window.skipped <= allowed
    if not clean:
        return FallbackState(True, 0)
    if state.clean_windows + 1 >= limits.clean_windows:
        return FallbackState(False, 0)
    return FallbackState(True, state.clean_windows + 1)


class FallbackMonitor:
    """An on_cycle hook (ControllerNode(on_cycle=...), or called from one): every
    `window_cycles` cycles it reads the node's statistics, decides, and asks for the
    switch through the operator's bumpless design-switch path. `switches` counts them
    (a log line per switch is the caller's: the command line logs every design change)."""

    def __init__(
        self, limits: FallbackLimits, fast: Design = Design.UDE2, slow: Design = Design.UDE,
        direct_limits: FallbackLimits | None = None,
    ) -> None:
        self.limits = limits
        self.direct_limits = direct_limits
        self.fast, self.slow = fast, slow
        self.state = FallbackState()
        self.switches = 0
        self._mark: tuple[int, ...] | None = None
        self._direct = False  # the direct loop ran in this window
        self._chosen = 0  # the console's design choices counted at the last fallback

    def _totals(self, stats) -> tuple[int, ...]:
        hist = stats.latency_s
        sets = (self.limits,) if self.direct_limits is None else (self.limits,
                                                                   self.direct_limits)
        out = [stats.cycles, stats.missed_deadlines]
        for lim in sets:
            out += (hist.count_above(lim.fall_back_latency_s),
                    hist.count_above(lim.come_back_latency_s))
        return tuple(out)

    def __call__(self, k: int, node) -> None:
        stats = node.stats
        if self.direct_limits is not None and not self._direct:
            self._direct = node.stabilization.source is StabSource.DIRECT
        if self._mark is None:
            self._mark = self._totals(stats)
            return
        if stats.cycles - self._mark[0] < self.limits.window_cycles:
            return
        now = self._totals(stats)
        d = [a - b for a, b in zip(now, self._mark, strict=True)]
        self._mark = now
        # a window in which the direct loop ran is judged by the direct loop's limits
        limits, over = (self.direct_limits, d[4:6]) if self._direct else (self.limits, d[2:4])
        self._direct = False
        window = LatencyWindow(d[0], d[1], *over)
        before = self.state
        if before.fallen_back and node.design is self.fast:
            before = FallbackState()  # the operator's Design-4 again: judged as Design-4
        self.state = decide(limits, before, window)
        if self.state.fallen_back == before.fallen_back:
            return
        if self.state.fallen_back and node.design is not self.fast:
            self.state = FallbackState()  # not running Design-4: nothing to fall back from
            return
        chosen = node.lifecycle.operator_designs  # the console's SELECT_DESIGNs so far
        if not self.state.fallen_back and (node.design is not self.slow
                                            or chosen != self._chosen):
            return  # the operator chose a design meanwhile (Design-3 too): theirs stands
        self._chosen = chosen
        self._select(node, self.slow if self.state.fallen_back else self.fast)

    def _select(self, node, design: Design) -> None:
        # no setpoint frame: the console's setpoints stay (no SETPOINT_KIND_REJECTED)
        node.request(OperatorEvent(OperatorCommandKind.SELECT_DESIGN, design, node.setpoint_rad,
                                   0, covers_setpoint=False))
        self.switches += 1
