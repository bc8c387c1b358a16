"""The node's lifecycle: the state machine, the fault latch and the operator's commands.

INIT -> READY (first good feedback, every drive's identity seen and equal to ours; zero
torque) -> ACTIVE (an authenticated ARM; the law runs) -> FAULT (latched, until an
authenticated CLEAR_FAULTS and a new ARM). A fault acts by its row of the reaction table
(:mod:`controller.node.reactions`): stop requests to the drives (TORQUE_CMD bits 12..15),
for one axis while the others hold the measured angles through a controlled stop, or for
every axis at once; FAULT (zero torque, every axis stopped) when the hold ends.
Commands are edge-triggered: one verified OPERATOR_AUTH acts once.  An operator heartbeat
lost beyond its timeout disarms through a controlled stop.
Every transition is bumpless (the setpoint ramp and torque slew limit of
:mod:`controller.node.supervisor`, the law-state handover of
:func:`controller.laws.design.handover_state`).

:class:`Lifecycle` also holds what CTRL_STATUS reports (state, design, faults, and the
warnings since the last CTRL_STATUS) and what arming waits for (the drives' readiness and
identities); the other parts of the node latch faults and raise warnings through it.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

from controller.enums import (
    Axis,
    Design,
    LifecycleState,
    OperatorCommandKind,
    StabilizationMode,
)
from controller.laws.common import Measurement
from controller.laws.design import Law
from controller.laws.model import ZERO3, Vec3
from controller.node.operator import OperatorEvent, OperatorGate
from controller.node.reactions import ONE_AXIS, Reaction
from controller.node.setpoints import pointing_at_switch, setpoints_after
from controller.node.stats import CycleStats
from controller.node.stop_requests import StopRequests, fault_rows, strongest
from controller.node.supervisor import Supervisor
from controller.wire.samples import (
    ControllerFault,
    ControllerWarning,
    FaultBits2,
    PointingSetpoint,
    WarningBits2,
    fault_summary,
)
from controller.wire.specs import DRIVE_NODES, IDENTITY
from controller.wire.wire_hash import identity_key

# the lifecycle states as module constants: an enum member read through its class costs
# ~75 ns in CPython 3.11 (a global ~10 ns), and the cycle asks for the state a dozen times
INIT, READY, ACTIVE, FAULT = (
    LifecycleState.INIT,
    LifecycleState.READY,
    LifecycleState.ACTIVE,
    LifecycleState.FAULT,
)
DRIVE_IDENTITIES = frozenset(IDENTITY[DRIVE_NODES[a]] for a in Axis)
_ARM_BLOCKERS = (
    "no feedback",
    "a drive is disabled or faulted",
    "drive identity missing",
    "a node has another protocol version or wire hash",
    "the feedback fails a plausibility check",
    "an encoder is frozen",
    "a holding brake is applied",
    "a holding brake is not reported since its drive was last disabled",
)
_NO_FAULTS = ControllerFault(0)
_NO_FAULTS2 = FaultBits2(0)
_AT_ONCE = (Reaction.SS1_ALL, Reaction.DRIVES_SS1, Reaction.STO_SBC_ALL)
_IMMEDIATE = (Reaction.STO_SBC_ALL, Reaction.AXIS_STO_HOLD)  # STO + SBC, not SS1


class _Measured(Protocol):
    """What the lifecycle reads of the feedback (controller.node.feedback.Feedback)."""

    last_good: Measurement | None  # the last good measurement
    hold_count: int  # cycles it has been held in a row
    implausible_in_row: int  # cycles in a row whose samples were implausible
    frozen_axes: set[int]  # axes that tripped FEEDBACK_FROZEN and have not changed since

    def restart_checks(self) -> None: ...


class _Laws(Protocol):
    """What the lifecycle asks of the law (controller.node.control.Control)."""

    laws: dict[Design, Law]

    def on_arm(self, design: Design, meas: Measurement | None) -> None: ...

    def handover(self, old: Design, new: Design, *, meas: Measurement | None,
                 bumpless: bool) -> None: ...

    def switch_mode(self, mode: StabilizationMode, meas: Measurement | None) -> bool: ...

    def on_clear(self) -> None: ...

    @property
    def stabilization(self): ...  # controller.node.stabilization.Stabilization


INIT_ARM_WAIT_CYCLES = 10
"""How many cycles a console's ARM given in INIT waits for the first good feedback."""


class Lifecycle:
    """The state machine of one node (see the module docstring).

    k: the cycle running (set by the node at its start); a controlled stop is counted in
    cycles from it and a latch records it. stop_cycles: the controlled stop's length.
    """

    def __init__(
        self,
        design: Design,
        supervisor: Supervisor,
        operator: OperatorGate,
        operator_timeout_s: float | None,
        stop_cycles: int,
        stats: CycleStats,
        counts: dict[str, int],
        *,
        identity: tuple[int, int, int] | None = None,
    ) -> None:
        self.state = INIT
        self.design = design
        self.faults = _NO_FAULTS
        self.faults2 = _NO_FAULTS2  # CTRL_STATUS2.FaultBits2
        self.stops = StopRequests()  # the stop requests in force (TORQUE_CMD bits 12..15)
        self.fault_hold = False  # the controlled stop running is a fault's: no ramp, then FAULT
        self.warnings = ControllerWarning(0)  # since the last CTRL_STATUS
        self.k = 0  # the cycle running (or last run)
        self.stop_until_k: int | None = None  # a controlled stop runs until this cycle
        self.stop_cycles = stop_cycles
        self.setpoint_rad: Vec3 = ZERO3  # the operator's (authenticated) setpoint
        self.pointing: PointingSetpoint | None = None  # ... and pointing (inertial profile)
        self.operator_designs = 0  # the console's SELECT_DESIGNs (controller.node.fallback)
        self.pending_events: list[OperatorEvent] = []
        self._requested_arm: OperatorEvent | None = None  # the bench's ARM, until it can
        self._init_arm: tuple[OperatorEvent, int] | None = None  # a console's, in INIT
        self.drive_ok: dict[Axis, bool] = dict.fromkeys(Axis, False)
        # per axis: its drive's last DRIVE_SAFETY says its holding brake is applied or
        # faulted (True: it opens over brake_release_s after the drive is enabled, no
        # torque against it), released or not fitted (False), or none has come since the
        # start or since the drive was last disabled (None: a state heard before is no
        # proof the brake is open, and a lost report must not read as one)
        self.brake_applied: list[bool | None] = [None, None, None]
        self.identities: dict[str, tuple[int, int, int]] = {}
        # (version, profile, wire hash) every node must announce: our wire profile's
        self.identity = identity if identity is not None else identity_key()
        self._supervisor = supervisor
        self._operator = operator
        self._operator_timeout_s = operator_timeout_s
        self._stats = stats
        self._counts = counts
        self._feedback: _Measured | None = None
        self._control: _Laws | None = None

    def attach(self, feedback: _Measured, control: _Laws) -> None:
        """The peers that hold the last good measurement and the law's state (built after
        the lifecycle: they latch faults through it)."""
        self._feedback = feedback
        self._control = control

    # ----------------------------------------------------------------- faults and stops
    def fault(self, bit: ControllerFault, axis: Axis | None = None, *,
              bits2: FaultBits2 = _NO_FAULTS2, variant: str | None = None) -> None:
        """Latch `bit` (and `bits2`; `axis`: the one axis it concerns, if known; `variant`:
        the row of a bit with several) and act by the strongest reaction of their rows."""
        new = (bit & ~self.faults) or (bits2 & ~self.faults2)
        self.faults |= bit
        self.faults2 |= bits2
        if new:
            self._counts["fault_latches"] += 1
        reaction = strongest(fault_rows(bit, bits2, axis, variant))
        if reaction is Reaction.WARN:
            return
        stops = self.stops
        immediate = reaction in _IMMEDIATE
        if reaction in _AT_ONCE or (reaction in ONE_AXIS and axis is None):
            stops.stop_all(immediate=immediate)
            self._to_fault()
            return
        if reaction in ONE_AXIS:
            stops.stop(axis, immediate=immediate)
        if (self.state is ACTIVE and not stops.all_stopped
                and self._feedback.last_good is not None):
            self.fault_hold = True  # the others hold with their good feedback, then stop
            self.begin_stop()
            return
        stops.stop_all()
        self._to_fault()

    def _to_fault(self) -> None:
        if self.state is not FAULT:
            self._stats.fault_cycles.append(self.k)
        self.state = FAULT
        self.stop_until_k = None
        self.fault_hold = False

    def fault2(self, bit: FaultBits2) -> None:
        """Latch a CTRL_STATUS2 fault bit; its summary bit of CTRL_STATUS acts as a fault
        of :meth:`fault`."""
        self.fault(fault_summary(int(bit)), bits2=bit)

    def begin_stop(self) -> None:
        """Disarm through a controlled stop: hold the measured angles for controlled_stop_s,
        then READY (or FAULT, every axis stopped, if a fault asked for the stop)."""
        if self.stop_until_k is None:
            self.stop_until_k = self.k + self.stop_cycles
            last_good = self._feedback.last_good
            if last_good is not None:
                self._supervisor.hold_at(last_good.angle_rad, self.stop_cycles)

    def end_stop(self, k: int) -> None:
        """After the law of cycle k: a controlled stop that has run its course ends."""
        if self.stop_until_k is not None and k >= self.stop_until_k:
            self.stop_until_k = None
            if self.faults or self.faults2:
                self.stops.stop_all()
                self.k = k
                self._to_fault()
            else:
                self.state = READY

    def on_first_feedback(self) -> None:
        """INIT -> READY: the first good measurement."""
        self.state = READY

    def drive_bad(self, axis: Axis, *, faulted: bool) -> None:
        """A drive is disabled or faulted: no torque can be applied on its axis. ACTIVE:
        DRIVE_FAULT (the estimator stops with the law: torque off, no wind-up). A drive in
        FAULT latches DRIVE_FAULT in READY too: its latch clears when the controller leaves
        FAULT (after an authenticated CLEAR_FAULTS), so the fault must be the loop's too.
        A merely disabled drive (enable input off) in READY only blocks arming. Its
        brake's state is unknown until its next DRIVE_SAFETY (a disabled drive brakes)."""
        self.brake_applied[axis] = None
        if self.stops.axes[axis]:
            self.drive_ok[axis] = False
            return  # a drive we asked to stop: it follows no command, as asked
        if self.drive_ok[axis]:
            self._counts["drive_fault_events"] += 1
        self.drive_ok[axis] = False
        if self.state is ACTIVE or (
            faulted and self.state is READY
        ):
            self.fault(ControllerFault.DRIVE_FAULT, axis)

    def operator_timeout(self, now_s: float, started_s: float) -> None:
        """An operator heartbeat silent beyond its timeout (the node's clock) disarms
        through a controlled stop."""
        timeout = self._operator_timeout_s
        if (
            timeout is not None
            and self.state is ACTIVE
            and self.stop_until_k is None
            and self._operator.silent_for_s(now_s, started_s) > timeout
        ):
            self._counts["operator_lost"] += 1
            self.warnings |= ControllerWarning.OPERATOR_LOST
            self.begin_stop()

    def torque_off(self) -> None:
        """The process stops (after the node's shutdown cycle): ACTIVE is READY, faults
        stay latched."""
        if self.state is ACTIVE:
            self.state = READY

    # ----------------------------------------------------------------- operator commands
    def request(self, event: OperatorEvent) -> None:
        """Queue an operator event without a frame (see ControllerNode.request). A requested
        ARM arms at the setpoints in force: it covers no setpoint frame (its gimbal angles
        would be refused, and warned, in the inertial mode)."""
        if event.command is OperatorCommandKind.ARM:
            self._requested_arm = replace(event, covers_setpoint=False)
        else:
            self.pending_events.append(event)

    def arm_blocker(self) -> str | None:
        """Why the loop cannot arm now (None: it can)."""
        feedback = self._feedback
        if feedback.last_good is None or feedback.hold_count:
            return _ARM_BLOCKERS[0]
        if not all(self.drive_ok.values()):
            return _ARM_BLOCKERS[1]
        if not DRIVE_IDENTITIES <= self.identities.keys():
            return _ARM_BLOCKERS[2]
        ours = self.identity
        if any(ident != ours for ident in self.identities.values()):
            return _ARM_BLOCKERS[3]
        if feedback.implausible_in_row:
            return _ARM_BLOCKERS[4]
        if feedback.frozen_axes:
            return _ARM_BLOCKERS[5]
        brakes = self.brake_applied
        if brakes[0] or brakes[1] or brakes[2]:
            return _ARM_BLOCKERS[6]
        if None in brakes:
            return _ARM_BLOCKERS[7]
        return None

    def apply_operator(self, meas: Measurement | None) -> None:
        """Act on the queued operator events, in order, with this cycle's measurement."""
        if not self.pending_events and self._requested_arm is None and self._init_arm is None:
            return  # nothing asked (nearly every cycle)
        self.pending_events, self._init_arm = _init_arm(
            self.state is INIT, self.k, self.pending_events, self._init_arm)
        for ev in self.pending_events:
            armed = False
            if ev.command is OperatorCommandKind.CLEAR_FAULTS:
                if self.state is FAULT:
                    self.faults = _NO_FAULTS
                    self.faults2 = _NO_FAULTS2
                    self.stops.clear()
                    self.fault_hold = False
                    self._feedback.hold_count = 0
                    self.stop_until_k = None
                    self._supervisor.reset()
                    self._control.on_clear()
                    self._feedback.restart_checks()
                    self.state = READY if self._feedback.last_good else INIT
                else:  # a sensor distrusted while the loop ran on (no stop): trusted again,
                    self._control.on_clear()  # its checks starting over
            elif ev.command is OperatorCommandKind.DISARM:
                if self.state is ACTIVE:
                    self.begin_stop()
            elif ev.command is OperatorCommandKind.SELECT_DESIGN:
                self._switch_design(ev.design, meas)
                if ev.covers_setpoint:  # the console's own choice (the fallback's is not)
                    self.operator_designs += 1
            elif ev.command is OperatorCommandKind.SELECT_MODE:
                stab = self._control.stabilization
                self.pointing = pointing_at_switch(
                    ev, stab.mode is StabilizationMode.INERTIAL, stab.ref_frame, self.pointing)
                self._switch_mode(ev.mode_number, meas)
            elif ev.command is OperatorCommandKind.ARM:
                if self.state is READY and self.arm_blocker() is None:
                    self._arm(meas)
                    armed = True
            self._take_setpoint(ev, meas if armed else None)
        self.pending_events.clear()
        ev = self._requested_arm
        if ev is not None and self.state is not READY and self.state is not INIT:
            self._requested_arm = None  # in FAULT (or already ACTIVE) a requested arm lapses
        elif ev is not None and self.arm_blocker() is None:
            self._requested_arm = None
            self._take_setpoint(ev, meas)
            self._arm(meas)

    def _take_setpoint(self, ev: OperatorEvent, meas: Measurement | None) -> None:
        """The setpoints a verified event leaves in force (controller.node.setpoints: a
        setpoint acts only in the mode of its kind and in the frame held). An event that
        covers no setpoint frame (the latency fallback's design switch) leaves them."""
        if not ev.covers_setpoint:
            return
        stab = self._control.stabilization
        self.pointing, self.setpoint_rad, warned = setpoints_after(
            ev, stab.mode is StabilizationMode.INERTIAL, stab.ref_frame, self.pointing,
            self.setpoint_rad, meas)
        if warned:
            stab.warning_bits2 |= WarningBits2.SETPOINT_KIND_REJECTED

    def _arm(self, meas: Measurement | None) -> None:
        """READY -> ACTIVE from the current measured state (soft start, setpoint ramp)."""
        self.state = ACTIVE
        self._control.on_arm(self.design, meas)

    def _switch_mode(self, number: int, meas: Measurement | None) -> None:
        """SELECT_MODE (READY or ACTIVE; bumpless, controller.node.control.switch_mode); a
        mode the node cannot run (an unknown number, or inertial without its laws or the
        gyro's profile) is refused as a command no node of this wire can act on: counted
        with the rejected commands (auth_rejected) and warned AUTH_REJECTED."""
        try:
            mode = StabilizationMode(number)
        except ValueError:
            mode = None
        if mode is None or not self._control.switch_mode(mode, meas):
            self._counts["auth_rejected"] += 1
            self.warnings |= ControllerWarning.AUTH_REJECTED

    def _switch_design(self, design: Design, meas: Measurement | None) -> None:
        """A bumpless design switch (READY or ACTIVE): the new law's state from the old
        one where it means the same thing (the UDE estimate), else a fresh state; the
        torque slew limit bounds the step."""
        control = self._control
        if design not in control.laws or design is self.design:
            return
        control.handover(self.design, design, meas=meas,
                         bumpless=self.state is ACTIVE and meas is not None)
        self.design = design


def _init_arm(in_init: bool, k: int, events: list[OperatorEvent],
              waiting: tuple[OperatorEvent, int] | None):
    """(this cycle's events, the console's ARM still waiting). In INIT (no good feedback
    yet) the events act as in READY, but a console's ARM waits for the first good feedback
    for INIT_ARM_WAIT_CYCLES at most (a console arming at start-up, before the drives'
    first frames), then lapses: it never arms the platform whenever the feedback comes,
    perhaps minutes later. Out of INIT the waiting ARM is this cycle's first event (and
    lapses behind a blocker, as any)."""
    if not in_init:
        return ([waiting[0], *events] if waiting is not None else events), None
    for ev in events:
        if ev.command is OperatorCommandKind.ARM:
            waiting = (ev, k)
    if waiting is not None and k - waiting[1] >= INIT_ARM_WAIT_CYCLES:
        waiting = None
    return [ev for ev in events if ev.command is not OperatorCommandKind.ARM], waiting
