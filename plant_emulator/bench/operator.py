"""The bench's operator console: the committed bench key and a console that arms a design
and sends its heartbeat, in process (the HIL harness, replay) or on any bus.

The bench key (``bench.key`` beside this file, KCV ``secoc.BENCH_KEY_KCV``) is public: the
controller accepts it only on the virtual bus or with an explicit bench flag.
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib import resources

import can

from controller.enums import Design, OperatorCommandKind, RefFrame, WireProfile
from controller.laws.model import ZERO3, Vec3
from controller.node.operator import OperatorSender
from controller.wire import secoc
from controller.wire.samples import PointingSetpoint
from controller.wire.secoc import OperatorKey

HEARTBEAT_EVERY_S = 0.1  # OPERATOR_AUTH's GenMsgCycleTime


def bench_key_path():
    """Where the bench key file is (package data)."""
    return resources.files("plant_emulator.bench").joinpath("bench.key")


def bench_key() -> OperatorKey:
    """The committed bench key (read without the 0600 mode check: it is public)."""
    text = bench_key_path().read_text()
    return OperatorKey.from_bytes(secoc.parse_key_text(text, "bench.key"), source="bench.key")


def hold_at_engage(frame: RefFrame) -> PointingSetpoint:
    """The inertial profile's pointing: the platform's attitude at engagement (zeros), in
    `frame`, the one the controller holds (its configuration's, InertialSpec.ref_frame: it
    refuses a pointing in any other)."""
    return PointingSetpoint(frame, 0.0, 0.0, 0.0)


Command = tuple[OperatorCommandKind, int] | tuple[OperatorCommandKind, int, PointingSetpoint]
"""A scheduled command: (command, its Design field), or with a pointing that the console
sends with it and from then on."""


class BenchOperator:
    """Arms ``design`` at ``setpoint_rad`` with its first frames, then sends a HEARTBEAT
    every ``every_cycles`` cycles (the controller's operator timeout watches them).  On the
    inertial profile its setpoint frame is POINTING_SETPOINT (``pointing``, default: hold
    the attitude at engagement in space; a run of a configuration that holds another frame
    passes ``hold_at_engage`` of it).  ``commands``: further authenticated commands at the
    end of given cycles (a mode or design switch in a run, a new pointing: Command)."""

    def __init__(
        self,
        bus: can.BusABC,
        design: Design,
        period_s: float,
        *,
        setpoint_rad: Vec3 = ZERO3,
        key: OperatorKey | None = None,
        profile: WireProfile = WireProfile.RELATIVE,
        pointing: PointingSetpoint | None = None,
        commands: Mapping[int, Command] | None = None,
    ) -> None:
        self.commands = dict(commands or {})
        self.bus = bus
        if pointing is None:
            pointing = hold_at_engage(RefFrame.SPACE_AT_ENGAGE)
        self.pointing = pointing if profile is WireProfile.INERTIAL else None
        self.design = design
        self.setpoint_rad = setpoint_rad
        self.sender = OperatorSender(key or bench_key())
        self.every_cycles = max(1, round(HEARTBEAT_EVERY_S / period_s))
        self.period_s = period_s

    def send(self, command: OperatorCommandKind, t_s: float = 0.0,
             design: Design | int | None = None) -> None:
        """One authenticated update (`design`: the Design field, default the console's)."""
        field = self.design if design is None else design
        for msg in self.sender.frames(command, field, self.setpoint_rad, t_s,
                                      pointing=self.pointing):
            self.bus.send(msg)

    def arm(self) -> None:
        """The arm at t = 0 (selects the design first, so the arm is of that design)."""
        self.send(OperatorCommandKind.SELECT_DESIGN)
        self.send(OperatorCommandKind.ARM)

    def on_cycle(self, k: int, node=None) -> None:  # noqa: ARG002 - ControllerNode.on_cycle
        """The heartbeat, sent at the end of every every_cycles-th cycle; a scheduled
        command (``commands``: cycle -> Command) at the end of its cycle (its pointing, if
        it carries one on the inertial profile, the console's from then on)."""
        scheduled = self.commands.get(k)
        if scheduled is not None:
            if len(scheduled) == 3 and self.pointing is not None:
                self.pointing = scheduled[2]
            self.send(scheduled[0], (k + 1) * self.period_s, design=scheduled[1])
        if k % self.every_cycles == self.every_cycles - 1:
            while self.bus.recv(timeout=0.0) is not None:
                pass  # the console reads nothing: drop what queued up (bounded memory)
            self.send(OperatorCommandKind.HEARTBEAT, (k + 1) * self.period_s)
