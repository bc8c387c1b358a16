"""Operator commands before the first good feedback (the lifecycle's INIT): they act as in
READY, and an ARM lapses instead of waiting, so a console's ARM never arms the platform
when feedback comes, perhaps minutes later; the bench door's requested ARM still waits."""

from __future__ import annotations

from types import SimpleNamespace

from controller.enums import Design, LifecycleState, StabilizationMode
from controller.enums import OperatorCommandKind as Cmd
from controller.laws.model import ZERO3
from controller.node.lifecycle import Lifecycle
from controller.node.operator import OperatorEvent
from controller.node.stats import CycleStats
from controller.wire.samples import WarningBits2


def _lifecycle_in_init():
    stab = SimpleNamespace(mode=StabilizationMode.RELATIVE, warning_bits2=WarningBits2(0))
    armed = []
    control = SimpleNamespace(laws=dict.fromkeys(Design), stabilization=stab,
                              on_arm=lambda design, meas: armed.append(design),
                              handover=lambda old, new, bumpless: None)
    life = Lifecycle(Design.UDE2, None, None, None, 10, CycleStats(), {})
    life.attach(None, control)
    assert life.state is LifecycleState.INIT
    return life, armed


def _ready(life, monkeypatch):
    life.state = LifecycleState.READY
    monkeypatch.setattr(life, "arm_blocker", lambda: None)


def test_a_consoles_arm_in_init_lapses_and_never_arms_later(monkeypatch):
    life, armed = _lifecycle_in_init()
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, (0.1, 0.0, 0.0), 5))
    life.apply_operator(None)
    assert life.pending_events == [] and life.state is LifecycleState.INIT
    _ready(life, monkeypatch)  # the first good feedback, the drives enabled
    for _ in range(3):
        life.apply_operator(None)
    assert life.state is LifecycleState.READY and armed == []
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, (0.1, 0.0, 0.0), 6))
    life.apply_operator(None)  # an ARM given now arms
    assert life.state is LifecycleState.ACTIVE and armed == [Design.UDE2]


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
