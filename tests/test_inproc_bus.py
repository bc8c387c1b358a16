"""The in-process lockstep bus (python-can interface "inproc") and run_hil over both it and
python-can's virtual bus: the same frames, the same trace."""

from __future__ import annotations

import dataclasses
import threading
import time

import can
import numpy as np
import pytest

from controller.enums import Design
from plant_emulator.bench import inproc_bus
from plant_emulator.bench.bus_trace import trace_from_frames
from plant_emulator.bench.harness import run_hil
from plant_emulator.bench.inproc_bus import InProcessBus


@pytest.fixture
def channel(request):
    name = f"test-inproc-{request.node.name}"
    yield name
    assert name not in inproc_bus._channels, "a test left a bus open"


def _msg(i: int, t: float = 0.0) -> can.Message:
    return can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False,
                       timestamp=t)


def test_registered_as_a_python_can_interface(channel):
    with can.Bus(interface="inproc", channel=channel) as bus:
        assert isinstance(bus, InProcessBus)
        assert "inproc" in can.interfaces.VALID_INTERFACES


def test_frames_go_to_every_other_bus_uncopied_in_order(channel):
    a, b, c = (InProcessBus(channel) for _ in range(3))
    try:
        sent = [_msg(i, t=10.0 + i) for i in range(5)]
        for m in sent:
            a.send(m)
        for bus in (b, c):
            got = [bus.recv(timeout=0.0) for _ in range(5)]
            assert all(g is m for g, m in zip(got, sent, strict=True))  # the objects
            assert [g.timestamp for g in got] == [10.0, 11.0, 12.0, 13.0, 14.0]
            assert bus.recv(timeout=0.0) is None
        assert a.recv(timeout=0.0) is None  # no echo of its own frames by default
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_own_messages_filters_and_other_channels(channel):
    own = InProcessBus(channel, receive_own_messages=True)
    filtered = InProcessBus(channel, can_filters=[{"can_id": 0x101, "can_mask": 0x7FF}])
    elsewhere = InProcessBus(channel + "-other")
    try:
        for i in range(3):
            own.send(_msg(i))
        assert [own.recv(0.0).arbitration_id for _ in range(3)] == [0x100, 0x101, 0x102]
        assert filtered.recv(timeout=0.0).arbitration_id == 0x101  # 0x100 passed over
        assert filtered.recv(timeout=0.0) is None
        assert elsewhere.recv(timeout=0.0) is None
    finally:
        for bus in (own, filtered, elsewhere):
            bus.shutdown()


def test_a_closed_bus_gets_nothing_and_cannot_be_used(channel):
    tx, rx = InProcessBus(channel), InProcessBus(channel)
    rx.shutdown()
    rx.shutdown()  # idempotent
    tx.send(_msg(1))  # nobody left to read: nothing queued anywhere
    assert rx.pending == 0
    with pytest.raises(can.CanOperationError):
        rx.recv(timeout=0.0)
    with pytest.raises(can.CanOperationError):
        rx.send(_msg(2))
    tx.shutdown()
    with pytest.raises(ValueError, match="preserve_timestamps"):
        InProcessBus(channel, preserve_timestamps=False)


@pytest.mark.wallclock  # a thread's frame within 4 s of wall time, a 0.05 s wait measured
def test_blocking_receive_wakes_on_a_frame_from_another_thread(channel):
    tx, rx = InProcessBus(channel), InProcessBus(channel)
    try:
        sender = threading.Timer(0.05, tx.send, args=(_msg(3),))
        t0 = time.monotonic()
        sender.start()
        got = rx.recv(timeout=5.0)
        waited = time.monotonic() - t0
        sender.join()
        assert got is not None and got.arbitration_id == 0x103
        assert waited < 4.0  # woken by the frame, not by the timeout
        t0 = time.monotonic()
        assert rx.recv(timeout=0.05) is None
        assert time.monotonic() - t0 >= 0.04
    finally:
        tx.shutdown()
        rx.shutdown()


def _frames(result):
    return [
        (m.arbitration_id, bytes(m.data), m.timestamp, m.is_rx) for m in result.frames
    ]


@pytest.mark.parametrize("interface", ["inproc", "virtual"])
def test_run_hil_on_either_bus(paper, interface):
    """Both interfaces carry the run; the trace (built from the samples the nodes decoded)
    is the one a decode of the recorded frames gives."""
    run = run_hil(paper, Design.UDE, cycles=400, interface=interface)
    assert run.final_state.name == "ACTIVE" and run.controller.cycles == 400
    assert run.controller.lockstep_timeouts == 0 and run.emulator.commands_applied == 400
    again = trace_from_frames(run.frames, paper.sample_period_s, Design.UDE)
    for f in dataclasses.fields(again):
        if f.name != "design":
            assert np.array_equal(getattr(run.trace, f.name), getattr(again, f.name),
                                  equal_nan=True), f.name
    assert run.trace.angle_rad.shape == (400, 3)
    assert np.isfinite(run.trace.torque_nm).all()


def test_inproc_and_virtual_runs_are_frame_identical(paper):
    """The bus is transport only: every frame, byte, stamp and direction the same."""
    a = run_hil(paper, Design.FL, cycles=300, interface="inproc")
    b = run_hil(paper, Design.FL, cycles=300, interface="virtual")
    assert _frames(a) == _frames(b)
    assert len(a.frames) > 1500
