"""FaultProxy: a node that joins two buses (or two channels of one interface) and passes
every frame from one to the other through one FaultInjector, so that a controller and
its drives, real or emulated, can be put under the same faults as the emulator injects.

Side A is the controller's, side B the drives'. Node faults (a drive disabling itself, an
encoder failure) are shown the way a proxy can: the drive's frames rewritten to that
picture and its share of TORQUE_CMD set to zero. Frames the proxy sent come back on some
buses (udp_multicast echoes to the sender): they are recognised by a short ledger of what
it sent on each side and not passed back. In lockstep (injector without a clock), its
time is the cycle time of the SYNCs passing, so it gives the same frames as the emulator's
own injection of the same plan.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass

import can

from controller.errors import ConfigError
from plant_emulator.faults.injector import FaultInjector

A2B, B2A = "a2b", "b2a"
ECHO_WINDOW_S = 0.5  # a frame it sent is an echo if it comes back within this long


@dataclass
class ProxyStats:
    forwarded_a2b: int = 0  # frames in from A, before faults
    forwarded_b2a: int = 0
    sent_a: int = 0  # frames out on A, after faults
    sent_b: int = 0
    send_errors: int = 0  # sends that raised (injected or real)
    echoes: int = 0  # own frames that came back
    recv_errors: int = 0


class _Ledger:
    """What was sent on one side in the last ECHO_WINDOW_S (monotonic wall time)."""

    def __init__(self) -> None:
        self._sent: deque[tuple[float, tuple]] = deque()
        self._count: Counter[tuple] = Counter()

    @staticmethod
    def key(msg: can.Message) -> tuple:
        return (msg.arbitration_id, msg.is_extended_id, bytes(msg.data))

    def add(self, msg: can.Message, now_s: float) -> None:
        k = self.key(msg)
        self._sent.append((now_s, k))
        self._count[k] += 1

    def take_echo(self, msg: can.Message, now_s: float) -> bool:
        while self._sent and self._sent[0][0] < now_s - ECHO_WINDOW_S:
            _, old = self._sent.popleft()
            self._count[old] -= 1
            if self._count[old] <= 0:
                del self._count[old]
        k = self.key(msg)
        if self._count.get(k, 0) <= 0:
            return False
        self._count[k] -= 1
        return True


class FaultProxy:
    """`a` (controller side) and `b` (drives side) joined through `injector` (built with
    realize_node_faults=True to show node faults on the frames)."""

    def __init__(self, a: can.BusABC, b: can.BusABC, injector: FaultInjector) -> None:
        self.buses = {A2B: b, B2A: a}  # route -> the bus its frames go out on
        self.a, self.b = a, b
        self.injector = injector
        self.stats = ProxyStats()
        self._ledgers = {id(a): _Ledger(), id(b): _Ledger()}

    def _send(self, bus: can.BusABC, msg: can.Message) -> None:
        try:
            bus.send(msg)
        except can.CanError:
            self.stats.send_errors += 1
            return
        self._ledgers[id(bus)].add(msg, time.monotonic())
        if bus is self.a:
            self.stats.sent_a += 1
        else:
            self.stats.sent_b += 1

    def _release(self) -> bool:
        due = self.injector.due()
        for route, msg in due:
            for bus in (self.a, self.b) if route is None else (self.buses[route],):
                self._send(bus, msg)
        return bool(due)

    def _forward(self, msg: can.Message, route: str) -> None:
        self.injector.observe(msg)
        try:
            out = self.injector.process(msg, route, can_fail=True)
        except can.CanOperationError:
            self.stats.send_errors += 1  # an injected send error: the frame is lost
            return
        for m in out:
            self._send(self.buses[route], m)

    def _recv(self, bus: can.BusABC, timeout_s: float) -> can.Message | None:
        try:
            msg = bus.recv(timeout=timeout_s)
        except can.CanError:
            self.stats.recv_errors += 1
            return None
        if msg is not None and self._ledgers[id(bus)].take_echo(msg, time.monotonic()):
            self.stats.echoes += 1
            return None
        return msg

    def pump(self) -> bool:
        """Forward everything waiting on both sides now (no blocking), and what the faults
        release; True if anything was forwarded or released."""
        moved = self._release()
        for bus, route in ((self.a, A2B), (self.b, B2A)):
            while True:
                try:
                    msg = bus.recv(timeout=0.0)
                except can.CanError:
                    self.stats.recv_errors += 1
                    break
                if msg is None:
                    break
                if self._ledgers[id(bus)].take_echo(msg, time.monotonic()):
                    self.stats.echoes += 1
                    continue
                if route == A2B:
                    self.stats.forwarded_a2b += 1
                else:
                    self.stats.forwarded_b2a += 1
                self._forward(msg, route)
                moved = True
        return self._release() or moved

    def serve(
        self,
        duration_s: float | None = None,
        should_stop: Callable[[], bool] | None = None,
        poll_s: float = 0.0002,
    ) -> None:
        """Run until duration_s (wall clock) or should_stop(): pump, and when both sides
        are quiet, wait up to poll_s for side A (then B) so as not to spin."""
        for name, value in (("duration_s", duration_s), ("poll_s", poll_s)):
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name} must be finite and > 0 s, got {value!r}")
        end = None if duration_s is None else time.monotonic() + duration_s
        while (end is None or time.monotonic() < end) and not (
            should_stop is not None and should_stop()
        ):
            if self.pump():
                continue
            for bus, route in ((self.a, A2B), (self.b, B2A)):
                msg = self._recv(bus, poll_s / 2)
                if msg is not None:
                    if route == A2B:
                        self.stats.forwarded_a2b += 1
                    else:
                        self.stats.forwarded_b2a += 1
                    self._forward(msg, route)
