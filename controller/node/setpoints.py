"""Which setpoint a verified operator event leaves in force (pure: the lifecycle applies it).

A setpoint acts only in the mode of its kind (after the event's own command): gimbal angles
(OPERATOR_SETPOINT) in `relative`, a pointing (POINTING_SETPOINT) in `inertial`. Another kind
is ignored and warned (SETPOINT_KIND_REJECTED): a console that goes on sending its pointing
while the node holds the gimbal angles in the relative hold (both inertial sensors lost), or
after a switch to `relative`, would otherwise retarget the relative law at zero angles (a
pointing event carries no gimbal angles). An ARM in `relative` under a pointing holds the
angles it arms at (no gimbal angles were asked for; `meas`: given only for an ARM that
armed, so an ARM in ACTIVE, refused or repeated, leaves the angles held as they are). A
refused pointing is still the console's latest: a switch to `inertial` under gimbal angles
(the fd profile) engages with it, not with an earlier session's.

A pointing in a frame not held (``pointing_held`` False: controller.node.inputs) is never
taken: in `inertial` the pointing in force stays, but an engagement under it (an ARM that
arms, a switch to `inertial`, the next one after it in `relative`) holds the attitude of the
instant (zeros in the frame held), never an earlier session's pointing, which would slew the
platform unasked. The command it came with acts as any verified command does.
"""

from __future__ import annotations

from controller.enums import OperatorCommandKind, RefFrame
from controller.laws.common import Measurement
from controller.laws.model import Vec3
from controller.node.operator import OperatorEvent
from controller.wire.samples import PointingSetpoint


def held_pointing(ev: OperatorEvent, frame: RefFrame) -> PointingSetpoint:
    """The pointing `ev` leaves in force for an engagement: its own if in the frame held,
    else zeros in `frame` (the attitude at the engagement)."""
    assert ev.pointing is not None
    if ev.pointing_held:
        return ev.pointing
    return PointingSetpoint(frame, 0.0, 0.0, 0.0)


def pointing_at_switch(ev: OperatorEvent, inertial: bool, frame: RefFrame,
                       pointing: PointingSetpoint | None) -> PointingSetpoint | None:
    """The pointing a SELECT_MODE switch holds (`inertial`: the mode in force before it):
    the one it covers if held; one in a frame not held leaves the pointing in force in
    `inertial`, and outside it engages at the attitude of the instant."""
    if ev.pointing is None or (not ev.pointing_held and inertial):
        return pointing
    return held_pointing(ev, frame)


def setpoints_after(ev: OperatorEvent, inertial: bool, frame: RefFrame,
                    pointing: PointingSetpoint | None, setpoint_rad: Vec3,
                    meas: Measurement | None) -> tuple[PointingSetpoint | None, Vec3, bool]:
    """(pointing, gimbal-angle setpoint, warned) after the verified event `ev` that covers a
    setpoint frame, in the mode in force after its command (`inertial`), the frame held
    `frame` (the module docstring)."""
    wrong = ev.pointing is not None and not ev.pointing_held  # in a frame not held
    if not wrong and (ev.pointing is not None) is inertial:
        if inertial:
            return ev.pointing, setpoint_rad, False
        return pointing, ev.setpoint_rad, False
    arm = ev.command is OperatorCommandKind.ARM and meas is not None
    if ev.pointing is not None and not inertial:  # not acted on; the console's latest
        pointing = held_pointing(ev, frame)  # (if not held: zeros)
        if arm:
            setpoint_rad = meas.angle_rad
    elif wrong and arm:
        pointing = held_pointing(ev, frame)  # engaged now: the attitude of the instant
    return pointing, setpoint_rad, True
