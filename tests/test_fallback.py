"""The Design-4 -> Design-3 fallback criterion: thresholds from the margins, a decision
with hysteresis, and the stall pattern of these machines (3-10 ms about once a second,
../shared/rt-notes.md) replayed through the node's own statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.enums import Design, RefFrame
from controller.errors import ConfigError
from controller.laws import inertial
from controller.laws.design import make_params
from controller.laws.margins import ms_worst
from controller.laws.model import ZERO3
from controller.node.fallback import (
    MS_COME_BACK,
    MS_FALL_BACK,
    FallbackLimits,
    FallbackMonitor,
    FallbackState,
    LatencyWindow,
    decide,
    fallback_limits,
)
from controller.node.stats import CycleStats

PERIOD_S = 0.001
COMPUTE_S = 50e-6  # per cycle, the order the node measures here


@pytest.fixture(scope="module")
def limits(paper):
    fast = make_params(Design.UDE2, paper.nominal, paper.control)
    return fallback_limits(fast, paper.nominal, PERIOD_S)


def test_thresholds_are_where_design4_reaches_the_ms_levels(paper, limits):
    """Ms of Design-4 (relative, nominal model) is MS_FALL_BACK at the fall-back latency
    and MS_COME_BACK at the come-back one (within the bisection's 2 us)."""
    fast = make_params(Design.UDE2, paper.nominal, paper.control)
    nominal = paper.nominal
    for delay, level in ((limits.fall_back_latency_s, MS_FALL_BACK),
                         (limits.come_back_latency_s, MS_COME_BACK)):  # fmt: skip
        assert ms_worst(fast, nominal, ZERO3, PERIOD_S, delay) < level
        assert ms_worst(fast, nominal, ZERO3, PERIOD_S, delay + 4e-6) >= level
    # Design-4 relative: Ms 2 a little below one period of delay (one extra period of
    # 0.2 ms + 1 ms gives 2.06), Ms 1.7 about a quarter period earlier
    assert 0.9e-3 < limits.fall_back_latency_s < 1.1e-3
    assert 0.6e-3 < limits.come_back_latency_s < limits.fall_back_latency_s - 0.15e-3
    assert limits.window_cycles == 1000


def test_direct_mode_with_a_one_sample_gyro_leaves_design4_no_latency(paper):
    """At the presets' one sample of group delay the direct Design-4 loop has Ms above 2
    already: its fall-back latency is 0, so any window falls back."""
    fast = inertial.make_params(Design.UDE2, paper.nominal, paper.control)
    lim = fallback_limits(fast, paper.nominal, PERIOD_S, gyro_delay_samples=1.0)
    assert lim.fall_back_latency_s == 0.0 == lim.come_back_latency_s
    state = decide(lim, FallbackState(), LatencyWindow(1000, 0, 1000, 1000))
    assert state.fallen_back


def test_decide_share_boundary_and_hysteresis():
    lim = FallbackLimits(1e-3, 0.75e-3, 1000, late_share=0.1, clean_windows=3)
    s0 = FallbackState()
    assert decide(lim, s0, LatencyWindow(1000, 0, 100, 500)) == s0  # exactly 10 %: not late
    assert decide(lim, s0, LatencyWindow(1000, 0, 101, 500)).fallen_back
    assert decide(lim, s0, LatencyWindow(990, 10, 91, 500)).fallen_back  # skipped count too
    down = FallbackState(True, 0)
    # between the thresholds: not clean, the fallback stays
    assert decide(lim, down, LatencyWindow(1000, 0, 0, 400)) == FallbackState(True, 0)
    s = down
    for _ in range(2):
        s = decide(lim, s, LatencyWindow(1000, 0, 0, 50))
        assert s.fallen_back
    assert decide(lim, s, LatencyWindow(1000, 0, 0, 50)) == FallbackState(False, 0)
    assert decide(lim, s0, LatencyWindow(0, 0, 0, 0)) == s0
    with pytest.raises(ConfigError, match="come back <= fall back"):
        FallbackLimits(0.5e-3, 0.75e-3, 1000)


class _Node:
    """What the monitor reads and calls on a ControllerNode; a requested design switch
    takes effect at once (the node applies it the next cycle)."""

    def __init__(self, design: Design) -> None:
        from types import SimpleNamespace

        self.stats = CycleStats()
        self.design = design
        self.lifecycle = SimpleNamespace(operator_designs=0)  # the console's choices
        self.setpoint_rad = ZERO3
        self.designs: list[tuple[int, Design]] = []

    def request(self, event) -> None:
        self.design = event.design
        self.designs.append((self.stats.cycles, event.design))


def _replay(node: _Node, monitor: FallbackMonitor, seconds: float, seed: int,
            latency_s=None) -> None:  # fmt: skip
    """Cycles as the node records them: a base latency (lognormal, median 150 us, clipped at
    the 0.6 ms input deadline) plus COMPUTE_S; a stall of U(3, 10) ms every U(0.7, 1.3) s,
    half of them before the wake-up (those cycles skipped: missed deadlines), half inside
    the input wait (that cycle's latency is the stall, the cycles it spans skipped).
    latency_s(t) > 0 replaces the base latency from t on (a load that persists)."""
    rng = np.random.default_rng(seed)
    cycles = int(round(seconds / PERIOD_S))
    base = np.minimum(rng.lognormal(math.log(150e-6), 0.5, cycles), 0.6e-3) + COMPUTE_S
    next_stall = rng.uniform(0.7, 1.3)
    stats = node.stats
    k = 0
    while k < cycles:
        t = k * PERIOD_S
        lat = float(base[k])
        if latency_s is not None and latency_s(t) > 0.0:
            lat = latency_s(t)
        skipped = 0
        if t >= next_stall:
            stall = rng.uniform(3e-3, 10e-3)
            next_stall = t + rng.uniform(0.7, 1.3)
            skipped = int(stall // PERIOD_S)
            if rng.random() < 0.5:
                lat = stall
        stats.missed_deadlines += skipped
        k += skipped
        stats.record_cycle(lat - COMPUTE_S, COMPUTE_S)
        stats.cycles += 1
        monitor(k, node)
        k += 1


@pytest.mark.parametrize("seed", [1, 2])
def test_the_machines_stalls_never_make_it_fall_back(limits, seed):
    """Ten minutes of the stall pattern on Design-4: not one switch."""
    node = _Node(Design.UDE2)
    monitor = FallbackMonitor(limits)
    _replay(node, monitor, 600.0, seed)
    assert node.designs == [] and monitor.switches == 0
    # with a share below the stalls' own, the same pattern would take Design-4 away
    strict = FallbackLimits(
        limits.fall_back_latency_s, limits.come_back_latency_s, 1000, late_share=0.005
    )
    flappy = _Node(Design.UDE2)
    _replay(flappy, FallbackMonitor(strict), 60.0, seed)
    assert [d for _, d in flappy.designs][:1] == [Design.UDE]
    # the pattern did stall: a few thousand skipped cycles, latencies beyond the threshold
    assert node.stats.missed_deadlines > 2000
    assert node.stats.latency_s.count_above(limits.fall_back_latency_s) > 100


def test_a_persistent_latency_falls_back_and_comes_back_once(limits):
    """1.2 ms of latency in every cycle from 100 s to 130 s (beyond the fall-back latency):
    Design-3 within two windows of the onset, Design-4 again 5 to 7 windows after it ends;
    the stalls around it change nothing."""
    node = _Node(Design.UDE2)
    monitor = FallbackMonitor(limits)
    _replay(node, monitor, 200.0, 4, latency_s=lambda t: 1.2e-3 if 100.0 <= t < 130.0 else 0.0)
    assert [d for _, d in node.designs] == [Design.UDE, Design.UDE2]
    (k_down, _), (k_up, _) = node.designs  # cycles run: the stalls skip some
    assert 100.0 <= k_down * PERIOD_S * _time_per_cycle(node) <= 102.5
    assert 135.0 <= k_up * PERIOD_S * _time_per_cycle(node) <= 138.5


def _time_per_cycle(node: _Node) -> float:
    """Seconds per cycle run (the stalls skip cycles: run cycles are fewer than periods)."""
    return (node.stats.cycles + node.stats.missed_deadlines) / node.stats.cycles


def test_a_latency_between_the_thresholds_does_not_flap(limits):
    """0.85 ms, between come-back (Ms 1.7) and fall-back (Ms 2) latency: after a spell
    above, Design-3 stays; on Design-4 from the start, Design-4 stays."""
    between = 0.5 * (limits.fall_back_latency_s + limits.come_back_latency_s)
    node = _Node(Design.UDE2)
    monitor = FallbackMonitor(limits)

    def spell_then_between(t: float) -> float:
        return 1.2e-3 if 10.0 <= t < 20.0 else (between if t >= 20.0 else 0.0)

    _replay(node, monitor, 120.0, 5, latency_s=spell_then_between)
    assert [d for _, d in node.designs] == [Design.UDE]
    node = _Node(Design.UDE2)
    monitor = FallbackMonitor(limits)
    _replay(node, monitor, 60.0, 6, latency_s=lambda t: between)
    assert node.designs == []


def test_an_operators_design3_is_left_alone(limits):
    node = _Node(Design.UDE)  # the operator runs Design-3: no fallback to come back from
    monitor = FallbackMonitor(limits)
    _replay(node, monitor, 60.0, 7, latency_s=lambda t: 1.2e-3 if t < 20.0 else 0.0)
    assert node.designs == []


class _Stab:
    def __init__(self, source) -> None:
        self.source = source


def test_the_direct_loop_is_judged_by_its_own_limits(paper, limits):
    """A monitor with the direct loop's limits (the platform gyro's delay in the loop)
    judges a window by them when the direct source ran in it, by the relative ones
    otherwise: the same 0.7 ms latency (below the relative 0.99 ms, above the direct
    0.55 ms of an undelayed gyro) leaves Design-4 on the encoders and takes it away on the
    direct source, and a window back on the encoders brings it back after five."""
    from controller.enums import StabSource

    fast = inertial.make_params(Design.UDE2, paper.nominal, paper.control)
    direct = fallback_limits(fast, paper.nominal, PERIOD_S, gyro_delay_samples=0.0)
    assert direct.fall_back_latency_s < 0.7e-3 < limits.come_back_latency_s
    for source, expected in ((StabSource.ENCODERS, []),
                             (StabSource.DIRECT, [Design.UDE])):  # fmt: skip
        node = _Node(Design.UDE2)
        node.stabilization = _Stab(source)
        monitor = FallbackMonitor(limits, direct_limits=direct)
        _replay(node, monitor, 20.0, 8, latency_s=lambda t: 0.7e-3)
        assert [d for _, d in node.designs] == expected, source
    node.stabilization.source = StabSource.ENCODERS  # the relative hold: its limits
    _replay(node, monitor, 8.0, 9, latency_s=lambda t: 0.7e-3)
    assert [d for _, d in node.designs] == [Design.UDE, Design.UDE2]


def test_monitor_for_takes_the_gyro_presets_delay(paper, limits):
    """The deployed node's monitor: the relative limits of Design-4, and the direct ones
    at the named platform gyro's group delay (the tactical preset's one sample: the law's
    rate predicted over it, 0.65 / 0.25 ms; no preset named: the ideal's, 0.55 ms)."""
    from controller.node.fallback import monitor_for
    from controller.spec.vehicle import SensorsSpec

    m = monitor_for(paper.nominal, paper.control, None, PERIOD_S)
    assert m.limits == limits
    assert 0.5e-3 < m.direct_limits.fall_back_latency_s < 0.6e-3
    tactical = SensorsSpec(platform_gyro="tactical_fog")
    m = monitor_for(paper.nominal, paper.control, tactical, PERIOD_S)
    assert 0.6e-3 < m.direct_limits.fall_back_latency_s < 0.7e-3
    assert 0.2e-3 < m.direct_limits.come_back_latency_s < 0.3e-3
    # a profile without the platform gyro: no direct source, no direct limits computed
    m = monitor_for(paper.nominal, paper.control, tactical, PERIOD_S, direct=False)
    assert m.direct_limits is None and m.limits == limits


def test_the_run_commands_hooks_switch_and_say_so(limits, caplog):
    """`gimbal-controller run`'s per-cycle hooks call the monitor: a late window switches
    to Design-3 through the node's request and logs one design_fallback line."""
    import logging

    from controller.cli.run import CycleHooks
    from controller.enums import LifecycleState

    class Quiet:
        def cycle(self, *args) -> None:
            return None

        status = cycle

    node = _Node(Design.UDE2)
    node.state, node.faults = LifecycleState.ACTIVE, 0
    node.arm_blocker = lambda: None
    hooks = CycleHooks(Quiet(), Quiet(), 0, FallbackMonitor(limits))
    with caplog.at_level(logging.INFO):
        for k in range(2 * limits.window_cycles + 1):
            node.stats.record_cycle(1.5e-3 - COMPUTE_S, COMPUTE_S)
            node.stats.cycles += 1
            hooks(k, node)
    assert [d for _, d in node.designs] == [Design.UDE]
    lines = [r.getMessage() for r in caplog.records if "design_fallback" in r.getMessage()]
    assert len(lines) == 1 and "to=UDE " in lines[0] + " " and "fallen_back=True" in lines[0]


def test_the_fallbacks_switch_leaves_the_setpoints_and_warnings_alone(limits):
    """The monitor's switch goes through the operator's design-switch path (a queued
    SELECT_DESIGN) but covers no setpoint frame: in the inertial mode the node's lifecycle
    switches the design, keeps the console's pointing, and warns no SETPOINT_KIND_REJECTED
    (the console sent nothing of the wrong kind); in relative it keeps the gimbal angles."""
    from types import SimpleNamespace

    from controller.enums import LifecycleState, OperatorCommandKind, StabilizationMode
    from controller.node.lifecycle import Lifecycle
    from controller.node.operator import OperatorEvent
    from controller.wire.samples import PointingSetpoint, WarningBits2

    for mode in (StabilizationMode.INERTIAL, StabilizationMode.RELATIVE):
        stab = SimpleNamespace(mode=mode, warning_bits2=WarningBits2(0),
                               ref_frame=RefFrame.SPACE_AT_ENGAGE)
        switched: list[Design] = []
        control = SimpleNamespace(laws=dict.fromkeys(Design), stabilization=stab,
                                  handover=lambda old, new, out=switched, **kw: out.append(new))
        life = Lifecycle(Design.UDE2, None, None, None, 10, CycleStats(), {})
        life.attach(None, control)
        life.state = LifecycleState.ACTIVE
        pointing = PointingSetpoint(0, 0.1, -0.05, 0.02)
        life.pointing, life.setpoint_rad = pointing, (0.07, -0.03, 0.05)
        node = _Node(Design.UDE2)
        node.request, node.setpoint_rad = life.request, life.setpoint_rad
        life.setpoint_rad = (0.01, 0.02, 0.03)  # moved on since the request was queued
        FallbackMonitor(limits)._select(node, Design.UDE)
        life.apply_operator(None)
        assert life.design is Design.UDE and switched == [Design.UDE]
        assert life.pointing is pointing and life.setpoint_rad == (0.01, 0.02, 0.03)
        assert stab.warning_bits2 == WarningBits2(0), mode
        assert life.operator_designs == 0  # the monitor's switch is not the console's
        life.request(OperatorEvent(OperatorCommandKind.SELECT_DESIGN, Design.UDE,
                                   life.setpoint_rad, 1, pointing))
        life.apply_operator(None)
        assert life.operator_designs == 1  # the console's, even of the design running


def test_an_operators_design4_while_fallen_back_falls_back_again(limits):
    """1.2 ms of latency throughout: Design-3 after the first late window; the operator
    then selects Design-4 again (the latency still there). Design-4 beyond Ms 2 is what
    the fallback exists to end: the next late window falls back again, not five clean ones
    later (the operator's Design-3 is theirs to keep; Design-4 is not theirs to force)."""
    node = _Node(Design.UDE2)
    monitor = FallbackMonitor(limits)
    _replay(node, monitor, 3.0, 10, latency_s=lambda t: 1.2e-3)
    assert [d for _, d in node.designs] == [Design.UDE] and monitor.state.fallen_back
    node.design = Design.UDE2  # the operator's SELECT_DESIGN
    _replay(node, monitor, 3.0, 11, latency_s=lambda t: 1.2e-3)
    assert [d for _, d in node.designs] == [Design.UDE, Design.UDE], node.designs


def test_an_operators_design3_chosen_while_fallen_back_is_kept(limits):
    """1.2 ms of latency for 3 s: Design-3. The operator then selects Design-3 themselves
    (it already runs: nothing moves, but the node counts the console's choice). The
    latency goes; after the clean windows the monitor does not bring Design-4 back over
    the operator's choice. Without the choice it does (the control run)."""

    for chosen, expected in ((False, [Design.UDE, Design.UDE2]), (True, [Design.UDE])):
        node = _Node(Design.UDE2)
        monitor = FallbackMonitor(limits)
        _replay(node, monitor, 3.0, 12, latency_s=lambda t: 1.2e-3)
        assert [d for _, d in node.designs] == [Design.UDE]
        if chosen:
            node.lifecycle.operator_designs += 1  # SELECT_DESIGN Design-3 from the console
        _replay(node, monitor, 10.0, 13, latency_s=lambda t: 0.0)
        assert [d for _, d in node.designs] == expected, (chosen, node.designs)
