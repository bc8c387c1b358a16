"""Operator commands before the first good feedback (the lifecycle's INIT): they act as in
READY, and a console's ARM waits a few cycles for that feedback, then lapses, so it never
arms the platform when feedback comes, perhaps minutes later; the bench door's requested
ARM still waits."""

from __future__ import annotations

from types import SimpleNamespace

from controller.enums import Design, LifecycleState, RefFrame, StabilizationMode
from controller.enums import OperatorCommandKind as Cmd
from controller.laws.model import ZERO3
from controller.node.lifecycle import INIT_ARM_WAIT_CYCLES, Lifecycle
from controller.node.operator import OperatorEvent
from controller.node.stats import CycleStats
from controller.wire.samples import WarningBits2


def _lifecycle_in_init():
    stab = SimpleNamespace(mode=StabilizationMode.RELATIVE, warning_bits2=WarningBits2(0),
                           ref_frame=RefFrame.SPACE_AT_ENGAGE)
    armed = []
    control = SimpleNamespace(laws=dict.fromkeys(Design), stabilization=stab,
                              on_arm=lambda design, meas: armed.append(design),
                              handover=lambda old, new, meas, bumpless: None)
    life = Lifecycle(Design.UDE2, None, None, None, 10, CycleStats(), {})
    life.attach(None, control)
    assert life.state is LifecycleState.INIT
    return life, armed


def _ready(life, monkeypatch):
    life.state = LifecycleState.READY
    monkeypatch.setattr(life, "arm_blocker", lambda: None)


def test_a_consoles_arm_in_init_lapses_and_never_arms_later(monkeypatch):
    """An ARM given in INIT waits INIT_ARM_WAIT_CYCLES for the first good feedback, then
    lapses: feedback that comes later arms nothing; an ARM given then arms."""
    life, armed = _lifecycle_in_init()
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, (0.1, 0.0, 0.0), 5))
    for k in range(INIT_ARM_WAIT_CYCLES + 5):  # the drives silent
        life.k = k
        life.apply_operator(None)
        assert life.pending_events == [] and life.state is LifecycleState.INIT
    _ready(life, monkeypatch)  # the first good feedback, the drives enabled
    for _ in range(3):
        life.k += 1
        life.apply_operator(None)
    assert life.state is LifecycleState.READY and armed == []
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, (0.1, 0.0, 0.0), 6))
    life.apply_operator(None)  # an ARM given now arms
    assert life.state is LifecycleState.ACTIVE and armed == [Design.UDE2]


def test_an_arm_at_start_up_arms_with_the_first_good_feedback(monkeypatch):
    """The console arms in cycle 0, the drives' first frames come in cycle 1: it arms."""
    life, armed = _lifecycle_in_init()
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, (0.1, 0.0, 0.0), 5))
    life.apply_operator(None)
    assert life.state is LifecycleState.INIT and armed == []
    _ready(life, monkeypatch)
    life.k = 1
    life.apply_operator(None)
    assert life.state is LifecycleState.ACTIVE and armed == [Design.UDE2]
    assert life.setpoint_rad == (0.1, 0.0, 0.0)


def test_events_in_init_act_and_do_not_pile_up():
    """A console's heartbeats for a minute of INIT (600 events) leave nothing queued; its
    design choice and setpoint act at once, as in READY."""
    life, _ = _lifecycle_in_init()
    life.pending_events.append(OperatorEvent(Cmd.SELECT_DESIGN, Design.UDE, ZERO3, 1))
    life.apply_operator(None)
    assert life.design is Design.UDE and life.operator_designs == 1
    for n in range(600):
        life.pending_events.append(OperatorEvent(Cmd.HEARTBEAT, Design.UDE, (0.02, 0.0, 0.0),
                                                 2 + n))
        life.apply_operator(None)
        assert len(life.pending_events) == 0
    assert life.setpoint_rad == (0.02, 0.0, 0.0)


def test_the_bench_doors_requested_arm_still_waits_through_init(monkeypatch):
    life, armed = _lifecycle_in_init()
    monkeypatch.setattr(life, "arm_blocker", lambda: "no good feedback yet")
    life.request(OperatorEvent(Cmd.ARM, Design.UDE2, ZERO3, 0))
    life.apply_operator(None)
    assert life.state is LifecycleState.INIT and armed == []
    _ready(life, monkeypatch)
    life.apply_operator(None)
    assert life.state is LifecycleState.ACTIVE and armed == [Design.UDE2]


def test_the_requested_arm_in_the_inertial_mode_warns_no_setpoint_kind(monkeypatch):
    """`run --arm` in the inertial mode: the bench door's ARM carries no console frame, so
    it arms without SETPOINT_KIND_REJECTED and leaves the setpoints as they are."""
    life, armed = _lifecycle_in_init()
    stab = life._control.stabilization
    stab.mode = StabilizationMode.INERTIAL
    life.setpoint_rad = (0.01, 0.02, 0.03)
    life.request(OperatorEvent(Cmd.ARM, Design.UDE2, ZERO3, 0))
    _ready(life, monkeypatch)
    life.apply_operator(None)
    assert life.state is LifecycleState.ACTIVE and armed == [Design.UDE2]
    assert not stab.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED
    assert life.setpoint_rad == (0.01, 0.02, 0.03)
