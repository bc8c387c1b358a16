"""The second input policy: drives that do not answer SYNC (free-running feedback)."""

import threading
from dataclasses import replace

import can
import pytest
from bench_nodes import no_operator_supervision

from controller.enums import Design, LifecycleState, OperatorCommandKind
from controller.laws.design import make_law
from controller.laws.model import ZERO3
from controller.node.clock import RealtimeClock
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorEvent
from controller.node.runtime import ControllerNode
from controller.wire.samples import ControllerFault
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

# the verdict needs this host to meet the 1 ms loop's wall-clock deadlines: `make test`
# runs these alone, after the rest of the suite ran on every core
pytestmark = pytest.mark.wallclock


def test_free_running_drives_regulate_then_fault_when_they_stop(paper):
    """Emulator sends feedback every 4 ms on its own clock (no SYNC); the controller runs
    at 4 ms on the wall clock and uses the latest sample no older than 12 ms. It
    regulates while the drives talk and FAULTs with zero torque once they stop."""
    period = 0.004
    sc = replace(paper, sample_period_s=period)
    ch = "test-free-running"
    cbus = can.Bus(interface="virtual", channel=ch)
    ebus = can.Bus(interface="virtual", channel=ch)
    emu = EmulatorNode(ebus, sc, EmulatorConfig(period_s=period, actuation_delay_s=0.0,
                                                torque_limit_nm=sc.control.torque_limit_nm))
    laws = {d: make_law(d, sc.nominal, sc.control) for d in Design}
    loop = LoopConfig(period_s=period, input_deadline_s=0.003, input_policy="free_running",
                      max_sample_age_s=0.012, max_hold_cycles=3)
    node = ControllerNode(cbus, laws, Design.FL, loop, RealtimeClock(),
                          supervision=no_operator_supervision(sc))
    node.request(OperatorEvent(OperatorCommandKind.ARM, Design.FL, ZERO3, 0))
    drives = threading.Thread(target=emu.serve_free_running,
                              args=(RealtimeClock(), period, 0.6), daemon=True)
    seen_active = []
    node.on_cycle = lambda k, n: seen_active.append(n.state is LifecycleState.ACTIVE)
    try:
        drives.start()
        node.run(250)  # 1.0 s: the drives stop talking after 0.6 s
        drives.join(timeout=2.0)
    finally:
        cbus.shutdown()
        ebus.shutdown()
    assert emu.stats.syncs >= 100  # the drives sent on their own clock (no SYNC used)
    assert emu.stats.commands_applied > 50
    assert sum(seen_active) > 80
    # regulated: 3 deg initial error well reduced while the drives were talking
    assert max(abs(a) for a in emu.state.angle_rad) < 0.5 * max(sc.initial_angle_rad)
    assert node.state is LifecycleState.FAULT
    assert node.faults & ControllerFault.FEEDBACK_TIMEOUT
    assert node.last_torque_nm == (0.0, 0.0, 0.0)


def test_free_running_samples_seen_again_are_not_this_cycle_s_encoders(paper):
    """The free-running policy hands the latest samples on while no newer one came: the
    measurement is then the last good one again (`repeated`), good for the law but not
    this cycle's encoders (the cross-check must not take it as cycle k's)."""
    from controller.enums import Axis
    from controller.wire.samples import AxisFeedback

    bus = can.Bus(interface="virtual", channel="test-free-running-fresh")
    laws = {d: make_law(d, paper.nominal, paper.control) for d in Design}
    loop = LoopConfig(period_s=0.004, input_deadline_s=0.003, input_policy="free_running",
                      max_sample_age_s=0.012, max_hold_cycles=3)
    node = ControllerNode(bus, laws, Design.FL, loop, RealtimeClock(),
                          supervision=no_operator_supervision(paper))
    try:
        def samples(k: int, angle: float) -> dict:
            return {a: AxisFeedback(a, angle, 0.0, k, True, True, False) for a in Axis}

        first = samples(1, 0.01)
        assert node.feedback.step(first, 1) is not None and not node.feedback.repeated
        again = node.feedback.step(first, 2)  # the same samples: no newer one yet
        assert again is node.feedback.last_good and node.feedback.repeated
        assert node.feedback.step(samples(3, 0.011), 3) is not None and not node.feedback.repeated
    finally:
        bus.shutdown()
