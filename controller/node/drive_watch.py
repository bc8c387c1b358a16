"""What the controller watches of the drives' stop functions and of its own CAN controller:
DRIVE_SAFETY (an SS1 past its time limit, a brake that did not engage), whether a drive
follows a stop request (its AXIS_FB DriveEnabled must drop within stop_ack_cycles), and the
driver's bus-off report (an error frame with CAN_ERR_BUSOFF; at CAN_ERR_RESTARTED the stale
transmit queue is flushed: frames queued during the bus-off are not sent late).
"""

from __future__ import annotations

import can

from controller.enums import Axis, BrakeState
from controller.node.lifecycle import Lifecycle
from controller.wire.samples import (
    AxisFeedback,
    ControllerFault,
    DriveFault2,
    DriveSafety,
    FaultBits2,
)

CAN_ERR_BUSOFF = 0x040  # linux/can/error.h: the error classes of an error frame's ID
CAN_ERR_RESTARTED = 0x100
_OPEN = (BrakeState.RELEASED, BrakeState.NOT_FITTED)  # a brake no torque acts against
STOP_ACK_CYCLES = 3
"""Cycles a drive may take to follow a stop request: the request goes out in TORQUE_CMD(k),
the drive latches it on reception and its AXIS_FB(k+1) says DriveEnabled 0; two cycles
more for a frame lost on the way (the feedback hold's allowance is max_hold_cycles = 3)."""


class DriveWatch:
    """ack_wait: per axis, cycles its drive has followed commands since its stop was asked;
    bus_offs / tx_flushes: counts of the driver's reports acted on."""

    def __init__(self, life: Lifecycle, bus: can.BusABC) -> None:
        self._life = life
        self._bus = bus
        self.ack_wait = [0, 0, 0]
        self.bus_offs = 0
        self.tx_flushes = 0

    def on_drive_safety(self, sample: DriveSafety) -> None:
        """A drive's DRIVE_SAFETY: SS1_TIMEOUT is SAFE_STOP_FAILED, a brake fault
        BRAKE_FAULT (each on that axis); a brake applied or faulted blocks arming (Lifecycle)."""
        self._life.brake_applied[sample.axis] = sample.brake_state not in _OPEN
        bits = FaultBits2(0)
        if sample.fault_bits2 & DriveFault2.SS1_TIMEOUT:
            bits |= FaultBits2.SAFE_STOP_FAILED
        if sample.brake_state is BrakeState.FAULT or sample.fault_bits2 & DriveFault2.BRAKE:
            bits |= FaultBits2.BRAKE_FAULT
        if bits & ~self._life.faults2:
            self._life.fault(ControllerFault(0), sample.axis, bits2=bits)

    def on_feedback(self, fb: tuple[AxisFeedback, ...]) -> None:
        """This cycle's AXIS_FB: a drive asked to stop (in a frame sent) that still follows
        commands for more than STOP_ACK_CYCLES cycles is SAFE_STOP_FAILED (then STO and the
        brakes at once)."""
        stopped = self._life.stops.sent
        for f in fb:
            i = f.axis
            if not stopped[i] or not (f.drive_enabled and not f.drive_fault):
                self.ack_wait[i] = 0
                continue
            self.ack_wait[i] += 1
            if self.ack_wait[i] > STOP_ACK_CYCLES and not (
                self._life.faults2 & FaultBits2.SAFE_STOP_FAILED
            ):
                self._life.fault(ControllerFault(0), Axis(i), bits2=FaultBits2.SAFE_STOP_FAILED)

    def on_error_frame(self, msg: can.Message) -> None:
        """The CAN driver's error frame: a bus-off stops every axis (the loop cannot send:
        the drives' command watchdog runs their SS1; the feedback is lost, latched as
        FEEDBACK_TIMEOUT at once: the wire has no bus-off bit); the restart flushes the
        transmit queue."""
        if msg.arbitration_id & CAN_ERR_BUSOFF:
            self.bus_offs += 1
            self._life.fault(ControllerFault.FEEDBACK_TIMEOUT)
        if msg.arbitration_id & CAN_ERR_RESTARTED:
            try:
                self._bus.flush_tx_buffer()
            except NotImplementedError:
                return  # an interface without a transmit queue of its own
            self.tx_flushes += 1
