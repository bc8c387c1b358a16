"""Faults in a one-process HIL run (harness.run_hil): the parts of a FaultPlan that are not
the emulator's own frames.

* send errors on the controller's frames: its bus wrapped so that send() raises, as a
  driver with a full queue does (ENOBUFS), for the CTRL frames a send_error targets;
* the controller's other frames meet their faults at the emulator's receive side (its
  FaultBus), so each frame meets the plan once;
* kill_emulator: from its time on the emulator processes nothing (a dead process);
* kill_controller: the controller's cycles stop at its time, with no shutdown cycle; the
  bench clock runs on to the end of the run and the emulator's drives see it (their
  command watchdog removes torque), as a dead controller process would leave them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can

from controller.wire.specs import frame_ids_sent_by
from plant_emulator.faults import FaultBus, FaultInjector, FaultPlan
from plant_emulator.plant.emulator import EmulatorNode

CTRL_IDS = frame_ids_sent_by("CTRL")


def controller_bus(bus: can.BusABC, plan: FaultPlan, period_s: float, clock) -> can.BusABC:
    """`bus`, wrapped if the plan has send errors on frames the controller sends."""
    if not any(
        f.kind == "send_error" and (f.target_ids is None or f.target_ids & CTRL_IDS)
        for f in plan.faults
    ):
        return bus
    injector = FaultInjector(plan, period_s, clock, kinds=frozenset({"send_error"}))
    return FaultBus(bus, injector, CTRL_IDS, rx_faults=False)


def fault_counts(emu: EmulatorNode, controller_side: can.BusABC) -> dict[str, int]:
    """Per fault: what it affected at the emulator and on the controller's sends."""
    counts = emu.fault_counts()
    if isinstance(controller_side, FaultBus):
        for key, n in controller_side.injector.counts().items():
            counts[key] = counts.get(key, 0) + n
    return counts


def emulator_poll(emu: EmulatorNode, clock, plan: FaultPlan) -> Callable[[], bool]:
    """The controller's peer_poll: the emulator's poll, until a kill_emulator time."""
    kill_s = plan.kill_time_s("kill_emulator")
    if kill_s is None:
        return guarded(emu.poll)
    return guarded(lambda: clock.now_s() < kill_s and emu.poll())


class PeerFailed(RuntimeError):
    """A bench node polled inside the controller's cycle (the emulator, an attacker)
    raised: a failure of the bench, which the controller's own guard would otherwise take
    as its INTERNAL_ERROR (and a lockstep result would blame the controller for)."""


def guarded(poll: Callable[[], bool]) -> Callable[[], bool]:
    """``poll`` that keeps the first exception it raised (``.failed``), re-raised as it
    goes (the controller's cycle still ends in its zero-torque guard)."""
    failed: list[BaseException] = []

    def call() -> bool:
        try:
            return poll()
        except can.CanError:  # the bus's error, which the controller counts and reads on
            raise
        except Exception as err:
            if not failed:
                failed.append(err)
            raise

    call.failed = failed  # type: ignore[attr-defined]
    return call


def raise_if_failed(poll) -> None:
    """PeerFailed from the first exception a :func:`guarded` poll raised, if any."""
    failed = getattr(poll, "failed", None)
    if failed:
        raise PeerFailed(f"a bench node raised in the controller's cycle: {failed[0]!r} "
                         "(a failure of the bench, not of the controller)") from failed[0]


def controller_cycles(plan: FaultPlan, period_s: float, cycles: int) -> int:
    """How many cycles the controller runs before a kill_controller (all if none)."""
    kill_s = plan.kill_time_s("kill_controller")
    if kill_s is None:
        return cycles
    return min(cycles, math.ceil(round(kill_s / period_s, 9)))


def run_on_without_controller(emu: EmulatorNode, clock, period_s: float, k0: int, k1: int):
    """The bench's time runs from cycle k0 to k1 with no controller: each period the
    emulator's drives run their checks (lockstep: on the bench's virtual time)."""
    for k in range(k0, k1):
        clock.sleep_until(k * period_s)
        if emu.clock is None:
            emu.advance_time(k * period_s)
        else:
            emu.poll()
