"""FaultBus: any python-can bus with a FaultInjector at its node's side of the wire.

The frames the node sends go through the injector on send() (a send_error fault raises
from send() as a driver would); the frames it receives go through it on recv() (a fault
on the wire in front of the node), except the node's own IDs (echoes; they are the
node's, not the wire's). Each frame thus meets the faults once. Delayed and babbled
frames come out on the next send() or recv() call at or after their time (in lockstep,
the node's next poll of the cycle that is due).
"""

from __future__ import annotations

import time
from collections import deque

import can

from plant_emulator.faults.injector import FaultInjector

TX, RX = "tx", "rx"


class FaultBus(can.BusABC):
    """`inner` with `injector` applied; own_ids: IDs this node sends (bypass on receive).
    rx_faults False: only the node's sends meet faults."""

    def __init__(
        self,
        inner: can.BusABC,
        injector: FaultInjector,
        own_ids: frozenset[int],
        *,
        rx_faults: bool = True,
    ) -> None:
        self.inner = inner
        self.injector = injector
        self.own_ids = own_ids
        self.rx_faults = rx_faults
        self._rx: deque[can.Message] = deque()
        self.channel_info = f"faults on {getattr(inner, 'channel_info', inner)}"
        super().__init__(channel=None)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send `msg` as the faults let it (raises can.CanOperationError on send_error)."""
        self.release(timeout)
        self.injector.observe(msg)
        for out in self.injector.process(msg, TX, can_fail=True):
            self.inner.send(out, timeout)

    def release(self, timeout: float | None = None) -> None:
        """Pass on the frames the injector releases now."""
        for route, out in self.injector.due():
            if route == RX:
                self._rx.append(out)
                continue
            try:
                self.inner.send(out, timeout)
            except can.CanError:
                self.injector.release_errors += 1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """python-can's recv; a poll (timeout 0: the lockstep node's every read) without its
        clock and logging layer around _recv_internal, where no receive filter is set (a
        frame it returns would pass: BusABC's recv returns the same frame, or None)."""
        if timeout is not None and timeout <= 0.0 and self._filters is None:
            return self._recv_internal(0.0)[0]
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if timeout is not None and timeout <= 0.0:
            return self._poll()
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            self.release()
            if self._rx:
                return self._rx.popleft(), False
            remaining = None if end is None else max(0.0, end - time.monotonic())
            msg = self.inner.recv(timeout=remaining)
            if msg is None:
                return None, False
            if not self.rx_faults or (
                msg.arbitration_id in self.own_ids and not msg.is_extended_id
            ):
                return msg, False
            self.injector.observe(msg)
            self._rx.extend(self.injector.process(msg, RX, can_fail=False))
            if self._rx:
                return self._rx.popleft(), False
            if end is not None and time.monotonic() >= end:
                return None, False

    def _poll(self) -> tuple[can.Message | None, bool]:
        """_recv_internal(0): the loop above without its clock (its deadline is now: a
        frame the faults take leaves nothing to return this time)."""
        self.release()
        rx = self._rx
        if rx:
            return rx.popleft(), False
        msg = self.inner.recv(timeout=0.0)
        if msg is None:
            return None, False
        if not self.rx_faults or (msg.arbitration_id in self.own_ids and not msg.is_extended_id):
            return msg, False
        injector = self.injector
        injector.observe(msg)
        rx.extend(injector.process(msg, RX, can_fail=False))
        if rx:
            return rx.popleft(), False
        return None, False

    def detach(self) -> can.BusABC:
        """Stop using this wrapper without closing the inner bus (returned)."""
        self._is_shutdown = True
        return self.inner

    def shutdown(self) -> None:
        if not self._is_shutdown:
            self.inner.shutdown()
        super().shutdown()
