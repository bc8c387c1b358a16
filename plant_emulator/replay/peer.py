"""The controller's lockstep peer in a replay: answers SYNC(k) with the recorded inputs."""

from __future__ import annotations

from collections.abc import Sequence

import can

from plant_emulator.replay.frames import _SYNC_ID


class ReplayPeer:
    """The controller's lockstep peer: answers SYNC(k) with the recorded inputs of cycle k.

    ``inputs`` maps k to the frames to put on the bus; a SYNC whose k (matched by its 8-bit
    counter against the next recorded cycles) has none gets no answer.
    """

    def __init__(
        self, bus: can.BusABC, inputs: dict[int, list[can.Message]], order: Sequence[int]
    ) -> None:
        self.bus = bus
        self.inputs = inputs
        self.order = list(order)
        self._next = 0
        self.unexpected_syncs = 0
        self.frames_sent = 0

    def _cycle_of(self, counter: int) -> int | None:
        for i in range(self._next, len(self.order)):
            if self.order[i] % 256 == counter:
                self._next = i + 1
                return self.order[i]
        return None

    def poll(self) -> bool:
        sent = False
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            if msg.arbitration_id != _SYNC_ID or len(msg.data) != 1:
                continue
            k = self._cycle_of(int(msg.data[0]))
            if k is None:
                self.unexpected_syncs += 1
                continue
            for frame in self.inputs.pop(k, ()):
                self.bus.send(frame)
                self.frames_sent += 1
                sent = True
        return sent


class _Collector(can.Listener):
    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)
