"""A deterministic in-process CAN bus for lockstep runs: python-can interface ``inproc``.

``can.Bus(interface="inproc", channel="x")`` (registered through the ``can.interface``
entry point in pyproject.toml, so code that builds buses from configuration takes it
unchanged).  Buses opened on the same channel in one process see each other's frames, like
python-can's ``virtual`` bus, with what a single-threaded lockstep HIL does not need left
out:

* no copy: a sent :class:`can.Message` is put, as it is, into the receive queue of every
  other open bus of the channel (python-can's ``virtual`` deep-copies it once per bus, which
  was a fifth of a lockstep cycle).  So a frame is immutable once sent, as on a real bus;
  what a reader wants to change (its own timestamp, say) it copies first;
* timestamps are never rewritten (``virtual`` with ``preserve_timestamps=True``): the
  sender's stamp, the virtual time of its cycle in lockstep, arrives as it was sent;
* ``msg.channel`` is left as the sender set it (``virtual`` writes its channel id in);
* a closed bus gets nothing (a bus that only sends, like the bench operator, should be
  shut down once its frames are out, or its queue grows);
* ``recv(timeout=0)`` is a deque pop; a blocking ``recv`` (another thread sending) waits
  on a condition, notified only when someone waits.

Receive filters (``can_filters``, ``set_filters``) are honoured as by every python-can bus,
and applied on arrival, like a CAN controller's acceptance filter: a frame the filters pass
over never enters the queue (so a bus that only sends, with a filter that passes nothing,
costs nothing per frame), and ``set_filters`` drops what queued up that the new filters
reject, so a reader sees what filtering at ``recv`` would give it.  Whom a bus's ``send``
delivers to is wired when a bus of the channel opens, closes or changes its filters, not
looked up per frame; a filtered receiver's verdict, and the filtered receivers a sender's
frames of an ID go to, are memoised per frame ID.
Order is global per channel: frames arrive in the order they were sent.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Hashable
from typing import Any

import can
from can import CanOperationError
from can.bus import CanProtocol

_channels: dict[Hashable, list[InProcessBus]] = {}
_channels_lock = threading.Lock()


class InProcessBus(can.BusABC):
    """One node's connection to an in-process channel (see the module docstring).

    channel: any hashable name; receive_own_messages: also queue this bus's own frames;
    preserve_timestamps: accepted for compatibility with ``virtual`` (True only: this bus
    never restamps a frame).
    """

    def __init__(
        self,
        channel: Hashable = "inproc-0",
        receive_own_messages: bool = False,
        preserve_timestamps: bool = True,
        can_filters: can.typechecking.CanFilters | None = None,
        **kwargs: Any,
    ) -> None:
        if not preserve_timestamps:
            raise ValueError("inproc bus: frames keep the sender's timestamp "
                             "(preserve_timestamps=False is not supported)")
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel_id = channel
        self.channel_info = f"in-process bus channel {channel!r}"
        self.receive_own_messages = receive_own_messages
        self._can_protocol = CanProtocol.CAN_20
        self._queue: deque[can.Message] = deque()
        self._waiters = 0
        self._ready = threading.Condition(threading.Lock())
        self._open = True
        # whom send() delivers to, by kind (see _rewire): peers without filters take every
        # frame; a filtered peer's verdict per frame ID and kind is memoised in its _passes
        # (python-can's _matches_filters reads nothing else of a frame)
        self._takers: tuple[InProcessBus, ...] = ()
        self._filtered: tuple[InProcessBus, ...] = ()
        self._passes: dict[tuple[int, bool], bool] = {}
        # per frame key, the filtered peers its frames go to (rewired: forgotten)
        self._routes: dict[tuple[int, bool], tuple[InProcessBus, ...]] = {}
        with _channels_lock:
            self._peers = _channels.setdefault(channel, [])
            self._peers.append(self)
            _rewire(self._peers)

    # ---------------------------------------------------------------- sending
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Queue `msg` (the object itself) for every other open bus of the channel whose
        filters pass it."""
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        for bus in self._takers:
            bus._queue.append(msg)
            if bus._waiters:
                bus._notify()
        if not self._filtered:
            return
        key = (msg.arbitration_id, msg.is_extended_id)  # all that filters read of a frame
        route = self._routes.get(key)
        if route is None:  # the filtered peers that take frames of this key
            route = self._routes[key] = tuple(b for b in self._filtered if b._takes(key, msg))
        for bus in route:
            bus._queue.append(msg)
            if bus._waiters:
                bus._notify()

    def _takes(self, key: tuple[int, bool], msg: can.Message) -> bool:
        """Whether this bus's filters pass frames of `key` (msg one of them), memoised."""
        passes = self._passes.get(key)
        if passes is None:
            passes = self._passes[key] = self._matches_filters(msg)
        return passes

    def _notify(self) -> None:
        """Wake a recv() waiting on this bus (another thread's)."""
        with self._ready:
            self._ready.notify_all()

    # ---------------------------------------------------------------- receiving
    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame (filtered on arrival), or None after `timeout` s (None: wait).
        Frames already queued are read without a clock or a lock (the lockstep path)."""
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        queue = self._queue
        if queue:
            return queue.popleft()
        if timeout is not None and timeout <= 0.0:
            return None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        queue = self._queue
        try:
            return queue.popleft(), True  # filtered on arrival
        except IndexError:
            pass
        if timeout is not None and timeout <= 0.0:
            return None, False
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._ready:
            self._waiters += 1
            try:
                while not queue and self._open:
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0.0:
                        return None, False
                    self._ready.wait(remaining)
            finally:
                self._waiters -= 1
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        return queue.popleft(), True

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """New filters (set_filters): frames queued that they reject are dropped, as
        filtering at recv would have passed over them."""
        queue: deque[can.Message] | None = getattr(self, "_queue", None)
        if queue is None:  # constructing: __init__ wires the channel
            return
        self._passes = {}
        with _channels_lock:
            _rewire(self._peers)
        if filters is None:  # everything passes now
            return
        for _ in range(len(queue)):  # in place: a frame another thread sends meanwhile stays
            msg = queue.popleft()
            if self._matches_filters(msg):
                queue.append(msg)

    # ---------------------------------------------------------------- lifecycle
    def shutdown(self) -> None:
        """Leave the channel (idempotent); a waiting recv() raises CanOperationError."""
        super().shutdown()
        if not self._open:
            return
        self._open = False
        with _channels_lock:
            self._peers.remove(self)
            if not self._peers:
                del _channels[self.channel_id]
            _rewire(self._peers)
            self._takers = self._filtered = ()
        with self._ready:
            self._ready.notify_all()
        self._queue.clear()

    @property
    def pending(self) -> int:
        """Frames queued for this bus and not read yet."""
        return len(self._queue)

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        with _channels_lock:
            return [{"interface": "inproc", "channel": c} for c in _channels]


def _rewire(peers: list[InProcessBus]) -> None:
    """Each bus of a channel (`peers`, under _channels_lock) gets whom its send() delivers
    to: the other open buses (itself too with receive_own_messages), split into those
    without filters and those with (checked per frame)."""
    for sender in peers:
        receivers = [b for b in peers if b is not sender or sender.receive_own_messages]
        sender._takers = tuple(b for b in receivers if b._filters is None)
        sender._filtered = tuple(b for b in receivers if b._filters is not None)
        sender._routes = {}
