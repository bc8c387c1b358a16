"""The stop requests the controller has in force (TORQUE_CMD bits 12..15, mirrored in
CTRL_STATUS2) and which reaction of the table (controller.node.reactions) a latched fault
asks for. Requests only grow until CLEAR_FAULTS: a drive never sees one withdrawn."""

from __future__ import annotations

from controller.enums import Axis
from controller.node.reactions import COMMS_ROW, Reaction, row
from controller.wire.samples import FAULT2_COMMS, ControllerFault, FaultBits2

AXES = tuple(Axis)
_RANK = {
    Reaction.WARN: 0,
    Reaction.INDIRECT: 0,  # the inertial stabilization's own fallbacks: no stop
    Reaction.RELATIVE_HOLD: 0,
    Reaction.HOLD_ALL_SS1: 1,
    Reaction.AXIS_SS1_HOLD: 2,
    Reaction.SS1_ALL: 3,
    Reaction.DRIVES_SS1: 3,
    Reaction.STO_SBC_ALL: 4,
}
NO_STOP = (False, False, False)


def fault_rows(bits: ControllerFault, bits2: FaultBits2, axis: Axis | None,
               variant: str | None) -> list[str]:
    """The table's row names of the latched bits: FEEDBACK_TIMEOUT is the one-axis row when
    the axis is known; `variant` names the row of a bit with several (INTRUSION)."""
    names = []
    if bits & ControllerFault.COMMS or bits2 & FAULT2_COMMS:
        names.append(COMMS_ROW)  # commands/feedback compromised: one row for the group
    for flag in ControllerFault:
        if bits & flag and flag.name not in ("SENSOR", "COMMS", "SAFE_STOP"):
            name = flag.name
            if flag is ControllerFault.FEEDBACK_TIMEOUT:
                name += " (one axis)" if axis is not None else " (every axis)"
            elif flag is ControllerFault.INTRUSION:
                name += f" ({variant or 'another own ID'})"
            names.append(name)
    names.extend(flag.name for flag in FaultBits2 if bits2 & flag and not flag & FAULT2_COMMS)
    return names


def strongest(names: list[str]) -> Reaction:
    """The strongest reaction of the rows named (a named row without a reaction yet: SS1 on
    every axis, the table's default for a fault that leaves nothing to trust)."""
    reactions = [row(n).reaction or Reaction.SS1_ALL for n in names]
    return max(reactions, key=_RANK.__getitem__, default=Reaction.WARN)


class StopRequests:
    """axes: per axis, SS1 asked; immediate: StopImmediate (STO + brakes) asked."""

    def __init__(self) -> None:
        self.axes = [False, False, False]
        self.immediate = False
        self.bits: tuple[bool, bool, bool] = NO_STOP  # TORQUE_CMD's StopReq, prebuilt

    def stop(self, axis: Axis) -> None:
        self.axes[axis] = True
        self.bits = (self.axes[0], self.axes[1], self.axes[2])

    def stop_all(self, *, immediate: bool = False) -> None:
        for axis in AXES:
            self.stop(axis)
        self.immediate = self.immediate or immediate

    @property
    def all_stopped(self) -> bool:
        return all(self.axes)

    @property
    def any(self) -> bool:
        return self.bits is not NO_STOP

    def mask(self) -> int:
        """CTRL_STATUS2.StopRequest: bit 0 phi, 1 psi, 2 theta."""
        phi, psi, theta = self.bits  # (axes as of the last stop: every cycle, no loop)
        return phi | psi << 1 | theta << 2

    def clear(self) -> None:
        self.axes = [False, False, False]
        self.immediate = False
        self.bits = NO_STOP
