"""The setpoint-kind rule of the lifecycle (controller.node.lifecycle: a setpoint acts only
in the mode of its kind) on the node's own Lifecycle, its law and stabilization stood in
for: which operator events move the relative law's gimbal-angle setpoint."""

from __future__ import annotations

from types import SimpleNamespace

from controller.enums import Design, LifecycleState, RefFrame, StabilizationMode
from controller.enums import OperatorCommandKind as Cmd
from controller.laws.common import Measurement
from controller.laws.model import ZERO3
from controller.node.lifecycle import Lifecycle
from controller.node.operator import OperatorEvent
from controller.node.stats import CycleStats
from controller.wire.samples import PointingSetpoint, WarningBits2

ZEROS = PointingSetpoint(0, 0.0, 0.0, 0.0)


def _active_relative(setpoint_rad):
    stab = SimpleNamespace(mode=StabilizationMode.RELATIVE, warning_bits2=WarningBits2(0),
                           ref_frame=RefFrame.SPACE_AT_ENGAGE)
    life = Lifecycle(Design.UDE2, None, None, None, 10, CycleStats(), {})
    life.attach(None, SimpleNamespace(laws=dict.fromkeys(Design), stabilization=stab))
    life.state = LifecycleState.ACTIVE
    life.setpoint_rad = setpoint_rad
    return life, stab


def _switching_relative(setpoint_rad):
    """:func:`_active_relative` whose SELECT_MODE switches at once, recording the pointing
    each switch engages with."""
    life, stab = _active_relative(setpoint_rad)
    engaged = []

    def switch_mode(mode, meas):
        engaged.append(life.pointing)
        stab.mode = mode
        return True

    life._control.switch_mode = switch_mode
    return life, stab, engaged


def test_an_arm_while_active_under_a_pointing_keeps_the_angles_held():
    """ACTIVE in relative mode on the inertial profile, holding the angles it armed at
    (4, -3, 5) deg; the gimbal deflected 0.5 deg from them by the disturbance, the console
    sends ARM again (its frame a POINTING_SETPOINT). An ARM in ACTIVE arms nothing: the
    held angles stay (were they retaken, each repeated ARM would walk the reference to
    wherever the disturbance had pushed the gimbal), and the pointing is warned."""
    held = (0.0698, -0.0524, 0.0873)
    life, stab = _active_relative(held)
    deflected = tuple(a + 0.0087 for a in held)
    meas = Measurement(deflected, ZERO3, ZERO3, held, None)
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, ZERO3, 7, ZEROS))
    life.apply_operator(meas)
    assert life.state is LifecycleState.ACTIVE
    assert life.setpoint_rad == held, life.setpoint_rad
    assert stab.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED


def test_a_switch_to_inertial_engages_with_the_consoles_latest_pointing():
    """The fd profile (both setpoint frames): the console's pointing of an earlier inertial
    session is yaw 17 deg; back in relative mode it sends pointing zeros with its heartbeat
    (refused: a pointing moves no gimbal angles, SETPOINT_KIND_REJECTED), then SELECT_MODE
    inertial covering its gimbal-angle frame. The engagement holds the console's latest
    pointing (zeros: the attitude of the instant), not the earlier session's, which would
    slew the platform 17 deg in yaw on a switch meant to be bumpless in attitude."""
    life, stab, engaged = _switching_relative((0.01, 0.02, 0.03))
    life.pointing = PointingSetpoint(0, 0.3, 0.0, 0.0)
    latest = ZEROS
    life.pending_events.append(OperatorEvent(Cmd.HEARTBEAT, Design.UDE2, ZERO3, 8, latest))
    life.apply_operator(None)
    assert stab.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED
    assert life.setpoint_rad == (0.01, 0.02, 0.03)  # no gimbal angles taken from it
    life.pending_events.append(OperatorEvent(Cmd.SELECT_MODE, int(StabilizationMode.INERTIAL),
                                             (0.01, 0.02, 0.03), 9))
    life.apply_operator(None)
    assert engaged == [latest], engaged


def test_a_pointing_in_a_frame_not_held_is_never_taken_nor_kept():
    """A verified event whose pointing asks for another frame than the one held
    (pointing_held False, controller.node.inputs): in relative mode it is not kept as the
    console's latest (a later switch to inertial must not engage with it) and an ARM under
    it holds the angles it arms at; in inertial mode it does not move the pointing, nor
    does a SELECT_MODE that covers it; each is warned."""
    life, stab = _active_relative((0.01, 0.02, 0.03))
    life.state = LifecycleState.READY
    life.pointing = ZEROS
    wrong = PointingSetpoint(1, 0.3, 0.0, 0.0)
    life._control.on_arm = lambda design, meas: None
    life.arm_blocker = lambda: None  # (its feedback stood in for: it can arm)
    meas = Measurement((0.04, -0.05, 0.06), ZERO3, ZERO3, (0.04, -0.05, 0.06), None)
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, ZERO3, 7, wrong,
                                             pointing_held=False))
    life.apply_operator(meas)
    assert life.state is LifecycleState.ACTIVE
    assert life.pointing == ZEROS and life.setpoint_rad == (0.04, -0.05, 0.06)
    assert stab.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED

    stab.mode, stab.warning_bits2 = StabilizationMode.INERTIAL, WarningBits2(0)
    life._control.switch_mode = lambda mode, meas: True
    for event in (OperatorEvent(Cmd.HEARTBEAT, Design.UDE2, ZERO3, 8, wrong,
                                pointing_held=False),
                  OperatorEvent(Cmd.SELECT_MODE, int(StabilizationMode.INERTIAL), ZERO3, 9,
                                wrong, pointing_held=False)):
        life.pending_events.append(event)
        life.apply_operator(None)
        assert life.pointing == ZEROS, event
        assert stab.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED
    life.pending_events.append(OperatorEvent(Cmd.HEARTBEAT, Design.UDE2, ZERO3, 10, wrong))
    life.apply_operator(None)
    assert life.pointing is wrong  # the control: held, it is taken


def test_an_engagement_under_a_pointing_in_a_frame_not_held_holds_the_attitude_of_the_instant():
    """The console's pointing of an earlier inertial session was yaw 17 deg (in the held
    frame); back in relative mode, or READY, it now sends zeros in a frame not held
    (pointing_held False). Nothing of that pointing is taken, yet the next engagement must
    not engage with the earlier session's yaw 17 deg either (a slew the console never asked
    for, on an ARM or a switch meant to hold the attitude): an engagement under a pointing
    in a frame not held holds the attitude of the instant (zeros). A SELECT_MODE to
    inertial covering it, and an ARM in inertial mode that arms under it, each engage so."""
    earlier = PointingSetpoint(0, 0.3, 0.0, 0.0)
    wrong = PointingSetpoint(1, 0.0, 0.0, 0.0)
    meas = Measurement((0.04, -0.05, 0.06), ZERO3, ZERO3, (0.04, -0.05, 0.06), None)

    # a switch to inertial (ACTIVE in relative mode)
    life, stab, engaged = _switching_relative((0.01, 0.02, 0.03))
    life.pointing = earlier
    life.pending_events.append(OperatorEvent(Cmd.HEARTBEAT, Design.UDE2, ZERO3, 8, wrong,
                                             pointing_held=False))
    life.apply_operator(None)
    life.pending_events.append(OperatorEvent(Cmd.SELECT_MODE, int(StabilizationMode.INERTIAL),
                                             ZERO3, 9, wrong, pointing_held=False))
    life.apply_operator(meas)
    assert len(engaged) == 1 and engaged[0] is not None, engaged
    assert (engaged[0].yaw_rad, engaged[0].pitch_rad, engaged[0].roll_rad) == (0.0, 0.0, 0.0)

    # an ARM in inertial mode (READY): what the engagement and the law's steps hold
    life, stab = _active_relative((0.01, 0.02, 0.03))
    life.state, stab.mode = LifecycleState.READY, StabilizationMode.INERTIAL
    life.pointing = earlier
    life.arm_blocker = lambda: None
    life._control.on_arm = lambda design, meas: engaged.append(life.pointing)
    life.pending_events.append(OperatorEvent(Cmd.ARM, Design.UDE2, ZERO3, 10, wrong,
                                             pointing_held=False))
    life.apply_operator(meas)
    assert life.state is LifecycleState.ACTIVE
    held = life.pointing  # what stabilization.step takes from this cycle on
    assert held is not None and (held.yaw_rad, held.pitch_rad, held.roll_rad) == (0.0, 0.0, 0.0)
    assert stab.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED
