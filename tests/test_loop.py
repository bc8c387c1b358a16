"""The fixed-period loop and the emulator on python-can's virtual bus (lockstep)."""

import hashlib
from dataclasses import replace

import can
import numpy as np
import pytest
from bench_nodes import no_operator_supervision

from controller.enums import Design, DriveState, LifecycleState, OperatorCommandKind
from controller.laws.design import make_law
from controller.laws.model import ZERO3
from controller.node.clock import LockstepClock
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorEvent
from controller.node.runtime import ControllerNode
from controller.node.supervision_config import CRC_FAILURE_LIMIT
from controller.wire.codec import Decoder, Rejection
from controller.wire.samples import (
    ControllerFault,
    ControllerStatus,
    ControllerWarning,
    DriveFault,
    DriveStatus,
    TorqueCommand,
)
from controller.wire.specs import frame_id
from plant_emulator.bench.harness import MemoryRecorder, run_hil
from plant_emulator.bench.reference import simulate
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

TORQUE_ID = frame_id("TORQUE_CMD")


def _decoded(frames, cls):
    dec = Decoder()
    out = []
    for msg in frames:
        r = dec.decode(msg)
        if not isinstance(r, Rejection) and isinstance(r.sample, cls):
            out.append(r.sample)
    return out


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("ext", ["log", "blf", "csv"])
def test_lockstep_logs_are_byte_identical(paper, tmp_path, ext):
    a, b = tmp_path / f"a.{ext}", tmp_path / f"b.{ext}"
    run_hil(paper, Design.UDE, cycles=300, log_path=a)
    run_hil(paper, Design.UDE, cycles=300, log_path=b)
    assert a.stat().st_size > 10_000
    assert _sha(a) == _sha(b)


def test_asc_frames_identical(paper, tmp_path):
    """.asc carries the date it was written in its header; its frames are identical."""
    a, b = tmp_path / "a.asc", tmp_path / "b.asc"
    run_hil(paper, Design.FL, cycles=100, log_path=a)
    run_hil(paper, Design.FL, cycles=100, log_path=b)
    fa = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(a))]
    fb = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(b))]
    assert len(fa) > 500 and fa == fb


@pytest.mark.parametrize("design", list(Design))
def test_bus_run_matches_reference_within_quantization(paper, design):
    """2 s over the bus vs the in-process reference with the same actuation delay.

    Tolerance: the bus quantizes angles (1.5e-6 rad), rates (1e-4 rad/s) and torques
    (2 N m). For PD/FL the rate LSB is nothing against k2 (a 2e-3 rad/s^2 effect);
    for the UDE it enters d_hat through xd/tau (1e-4/0.005 = 0.02 rad/s^2 per sample
    against a 2 rad/s^2 disturbance), measured at ~0.5 % of the peak error. We allow
    0.2 % (PD/FL) and 1.5 % (UDE) plus two angle LSBs.
    """
    sc = replace(paper, duration_s=2.0)
    delay = 0.0002
    run = run_hil(
        sc,
        design,
        emulator=EmulatorConfig(
            actuation_delay_s=delay, torque_limit_nm=sc.control.torque_limit_nm
        ),
    )
    ref = simulate(sc, design, actuation_delay_s=delay)
    assert run.final_state is LifecycleState.ACTIVE
    assert run.controller.input_misses == 0 and run.emulator.late_commands == 0
    n = len(ref.t_s)
    assert run.trace.angle_rad.shape == (n, 3)
    w = ref.t_s >= 1.0
    bus_peak = np.max(np.abs(run.trace.angle_rad[w]), axis=0)
    ref_peak = np.max(np.abs(ref.angle_rad[w]), axis=0)
    rel = 0.015 if design is Design.UDE else 0.002
    np.testing.assert_allclose(bus_peak, ref_peak, rtol=rel, atol=2 * 1.5e-6)
    # the torque history agrees sample by sample within quantization-driven drift
    scale = np.max(np.abs(ref.torque_nm), axis=0)
    assert np.max(np.abs(run.trace.torque_nm - ref.torque_nm) / scale) < 0.02


def test_emulator_silenced_faults_controller_with_zero_torque(paper):
    silence_after = 200
    hold = 3
    run = run_hil(
        paper,
        Design.UDE,
        cycles=300,
        loop=LoopConfig(max_hold_cycles=hold),
        emulator=EmulatorConfig(
            silence_after_cycle=silence_after, torque_limit_nm=paper.control.torque_limit_nm
        ),
    )
    assert run.final_state is LifecycleState.FAULT
    assert run.fault_bits & ControllerFault.FEEDBACK_TIMEOUT
    torques = _decoded(run.frames, TorqueCommand)
    # cycles 201..203 are held, cycle 204 faults: every command from then on is zero
    first_fault = silence_after + hold + 1
    assert any(abs(v) > 100 for v in torques[first_fault - 1].torque_nm)
    assert all(t.torque_nm == (0.0, 0.0, 0.0) for t in torques[first_fault:])
    assert run.controller.fault_cycles == [first_fault]  # latched once, at that cycle
    statuses = _decoded(run.frames, ControllerStatus)
    assert statuses[-1].state is LifecycleState.FAULT
    assert statuses[-1].fault_bits & ControllerFault.FEEDBACK_TIMEOUT


class _DropTorque(can.BusABC):
    """A bus wrapper that stops forwarding TORQUE_CMD after `after` commands (a hung
    controller that still sends SYNC)."""

    def __init__(self, inner, after):
        self.inner, self.after, self.count = inner, after, 0
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        if msg.arbitration_id == TORQUE_ID:
            self.count += 1
            if self.count > self.after:
                return
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


def _pair(paper, design=Design.UDE, emu_cfg=None, ctrl_wrap=None, loop=None, channel=None):
    ch = channel or f"test-loop-{id(paper)}-{np.random.default_rng().integers(1 << 30)}"
    cbus = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    ebus = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    emu = EmulatorNode(ebus, paper, emu_cfg or EmulatorConfig())
    laws = {d: make_law(d, paper.nominal, paper.control) for d in Design}
    rec = MemoryRecorder()
    bus = ctrl_wrap(cbus) if ctrl_wrap else cbus
    node = ControllerNode(
        bus, laws, design, loop or LoopConfig(), LockstepClock(), recorder=rec,
        peer_poll=emu.poll, supervision=no_operator_supervision(paper),
    )
    return node, emu, rec, (bus, ebus)


def _arm(node, design=Design.UDE, clear=False, arm=True):
    """The bench's door (ControllerNode.request): the events a verified operator frame
    would give, without the frame."""
    if clear:
        node.request(OperatorEvent(OperatorCommandKind.CLEAR_FAULTS, design, ZERO3, 0))
    if design is not node.design:
        node.request(OperatorEvent(OperatorCommandKind.SELECT_DESIGN, design, ZERO3, 0))
    if arm:
        node.request(OperatorEvent(OperatorCommandKind.ARM, design, ZERO3, 0))


def test_drive_watchdog_removes_torque_when_commands_stop(paper):
    node, emu, rec, buses = _pair(
        paper,
        ctrl_wrap=lambda b: _DropTorque(b, after=100),
        emu_cfg=EmulatorConfig(command_timeout_s=0.005),
    )
    try:
        _arm(node)
        node.run(150)
        emu.poll()
    finally:
        for b in buses:
            b.shutdown()
    assert emu.stats.watchdog_trips == 3
    assert all(d.state is DriveState.FAULT for d in emu.drives.values())
    assert all(d.faults & DriveFault.WATCHDOG for d in emu.drives.values())
    assert emu.applied_nm == (0.0, 0.0, 0.0)
    # visible on the bus: drive status frames report FAULT with zero applied torque
    last = _decoded(rec.frames, DriveStatus)[-3:]
    assert all(s.state is DriveState.FAULT and s.applied_torque_nm == 0.0 for s in last)
    # and the controller sees drive_fault in the feedback: it faults too (zero torque)
    assert node.state is LifecycleState.FAULT


@pytest.mark.wallclock
def test_lost_controller_emulator_removes_torque(paper):
    node, emu, rec, buses = _pair(paper)
    try:
        _arm(node)
        node.run(100)
        assert any(abs(v) > 0 for v in emu.applied_nm)
        emu.serve(idle_timeout_s=0.05)  # nothing comes any more: the controller is gone
    finally:
        for b in buses:
            b.shutdown()
    assert emu.applied_nm == (0.0, 0.0, 0.0)
    assert emu.stats.watchdog_trips == 3


def test_not_armed_stays_ready_with_zero_torque(paper):
    node, emu, rec, buses = _pair(paper)
    try:
        node.run(50)
    finally:
        for b in buses:
            b.shutdown()
    assert node.state is LifecycleState.READY
    torques = _decoded(rec.frames, TorqueCommand)
    assert len(torques) == 50 and all(t.torque_nm == (0.0, 0.0, 0.0) for t in torques)


def test_fault_is_latched_until_cleared_and_rearmed(paper):
    node, emu, rec, buses = _pair(paper)
    try:
        _arm(node)
        node.run(20)
        assert node.state is LifecycleState.ACTIVE
        node.lifecycle.fault(ControllerFault.FEEDBACK_TIMEOUT)
        node.run_cycle(20)
        assert node.state is LifecycleState.FAULT and node.last_torque_nm == (0.0, 0.0, 0.0)
        _arm(node, arm=True)  # arming alone does not leave FAULT
        node.run_cycle(21)
        assert node.state is LifecycleState.FAULT
        _arm(node, clear=True, arm=True)
        node.run_cycle(22)  # cleared: READY; the drives, stopped by the fault's reaction,
        assert node.state is LifecycleState.READY  # enable once they see it leave FAULT
        for k in range(23, 26):  # the requested ARM waits for them (it is the bench's door)
            node.run_cycle(k)
        assert node.state is LifecycleState.ACTIVE and node.faults == ControllerFault(0)
        assert any(abs(v) > 0 for v in node.last_torque_nm)
    finally:
        for b in buses:
            b.shutdown()


class _CorruptFeedback(can.BusABC):
    """Flips one bit of every AXIS_FB_PSI frame received between cycles [a, b)."""

    def __init__(self, inner, node_ref, a, b):
        self.inner, self.node_ref, self.a, self.b = inner, node_ref, a, b
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        msg = self.inner.recv(timeout)
        k = self.node_ref[0].stats.cycles if self.node_ref else 0
        if (
            msg is not None
            and msg.arbitration_id == frame_id("AXIS_FB_PSI")
            and self.a <= k < self.b
        ):
            data = bytearray(msg.data)
            data[4] ^= 0x10
            msg = can.Message(
                arbitration_id=msg.arbitration_id,
                data=data,
                is_extended_id=False,
                timestamp=msg.timestamp,
            )
        return msg, False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


@pytest.mark.parametrize("bad_cycles, expect_fault", [(2, False), (6, True)])
def test_corrupt_feedback_is_held_then_faults(paper, bad_cycles, expect_fault):
    ref = []
    node, emu, rec, buses = _pair(
        paper,
        ctrl_wrap=lambda b: _CorruptFeedback(b, ref, 50, 50 + bad_cycles),
        loop=LoopConfig(max_hold_cycles=3),
    )
    ref.append(node)
    try:
        _arm(node)
        node.run(101)  # CTRL_STATUS at k = 100 reports the warning
    finally:
        for b in buses:
            b.shutdown()
    assert sum(node.stats.rejected.values()) == bad_cycles
    # held until the hold runs out or the crc_failure_limit-th CRC failure latches (3: one
    # cycle before the hold of max_hold_cycles = 3 would)
    assert node.stats.held_cycles == min(bad_cycles, 3, CRC_FAILURE_LIMIT - 1)
    # more than max_hold_cycles: FEEDBACK_TIMEOUT on psi, whose drive is stopped while phi
    # and theta hold (the reaction table's one-axis row; FAULT after the 0.5 s hold)
    assert node.state is LifecycleState.ACTIVE
    assert bool(node.faults & ControllerFault.FEEDBACK_TIMEOUT) == expect_fault
    assert node.lifecycle.stops.axes == [False, expect_fault, False]
    # a rejected sample is a warning (self-clearing), in the next CTRL_STATUS (k = 100 at
    # the latest)
    statuses = _decoded(rec.frames, ControllerStatus)
    warned = [bool(s.warning_bits & ControllerWarning.FEEDBACK_REJECTED) for s in statuses]
    assert any(warned) and not warned[0]


class _LateClock(LockstepClock):
    """Virtual clock that wakes 2.5 periods late once, at cycle 10."""

    def __init__(self, period):
        super().__init__()
        self.period = period

    def sleep_until(self, deadline_s):
        super().sleep_until(deadline_s)
        k = round(deadline_s / self.period)
        if k == 10:
            self._now_s = deadline_s + 2.5 * self.period
            return 2.5 * self.period
        return 0.0


def test_overrun_skips_missed_cycles_and_counts_them(paper):
    node, emu, rec, buses = _pair(paper)
    node.clock = _LateClock(node.config.period_s)
    try:
        _arm(node)
        node.run(30)
    finally:
        for b in buses:
            b.shutdown()
    assert node.stats.missed_deadlines == 2
    assert node.stats.cycles == 28  # two cycles skipped, not run as a burst
    syncs = [m for m in rec.frames if m.arbitration_id == frame_id("SYNC")]
    counters = [m.data[0] for m in syncs][:-1]  # the last is the shutdown cycle
    assert 10 not in counters and 11 not in counters and 12 in counters
    # the emulator held the torque through the skipped cycles; no late command
    assert emu.stats.late_commands == 0
    assert node.state is LifecycleState.ACTIVE


def test_law_exception_becomes_fault_with_zero_torque(paper):
    node, emu, rec, buses = _pair(paper)

    class Boom:
        design = Design.UDE

        def initial_state(self):
            return None

        def step(self, *a):
            raise RuntimeError("boom")

    node.laws = dict(node.laws)
    try:
        _arm(node)
        node.run(5)
        node.laws[Design.UDE] = Boom()
        node.run_cycle(5)
    finally:
        for b in buses:
            b.shutdown()
    assert node.state is LifecycleState.FAULT
    assert node.faults & ControllerFault.INTERNAL_ERROR
    assert _decoded(rec.frames, TorqueCommand)[-1].torque_nm == (0.0, 0.0, 0.0)


def test_operator_frame_over_the_bus_arms_and_selects_design(paper):
    run = run_hil(paper, Design.FL, cycles=20)
    statuses = _decoded(run.frames, ControllerStatus)
    assert statuses[0].state is LifecycleState.ACTIVE and statuses[0].design is Design.FL
    # the harness armed through authenticated operator frames on the bus
    assert any(m.arbitration_id == frame_id("OPERATOR_AUTH") for m in run.frames)


def _cycles_in_full(frames) -> list[bool]:
    """Per TORQUE_CMD the controller sent, in order: did its cycle run on time with its
    three AXIS_FB answering that cycle's SYNC (from the log alone: the SYNC counters the
    controller sent and the feedback it received before its TORQUE_CMD)?"""
    sync_id = frame_id("SYNC")
    fb_ids = {frame_id(f"AXIS_FB_{a}") for a in ("PHI", "PSI", "THETA")}
    out, counter, last, answered = [], None, None, set()
    for m in frames:
        if m.arbitration_id == sync_id and not m.is_rx:
            last, counter, answered = counter, m.data[0], set()
        elif (m.arbitration_id in fb_ids and m.is_rx
              and (int.from_bytes(m.data, "little") >> 15) & 0xFF == counter):  # SyncCounter
            answered.add(m.arbitration_id)
        elif m.arbitration_id == TORQUE_ID and not m.is_rx:
            skipped = last is not None and (counter - last) % 256 != 1
            out.append(len(answered) == 3 and not skipped)
    return out


@pytest.mark.wallclock
def test_realtime_run_equals_lockstep_up_to_its_first_miss(paper):
    """Same scenario against the wall clock and in lockstep: up to the first cycle that
    missed its deadline or an input, the torque frames are byte-identical (the plant's time
    is the SYNC counter, not the wall clock); a run without misses is identical throughout.
    What does not depend on the machine's load: where the first miss falls, read from the
    real-time run's own log (a relaxed 5 ms period keeps misses rare)."""
    sc = replace(paper, sample_period_s=0.005, duration_s=0.25)
    loop = LoopConfig(period_s=0.005, input_deadline_s=0.004)
    emu = EmulatorConfig(period_s=0.005, torque_limit_nm=sc.control.torque_limit_nm)
    rt = run_hil(sc, Design.UDE, loop=loop, emulator=emu, realtime=True)
    ls = run_hil(sc, Design.UDE, loop=loop, emulator=emu)
    t_rt = [bytes(m.data) for m in rt.frames if m.arbitration_id == TORQUE_ID]
    t_ls = [bytes(m.data) for m in ls.frames if m.arbitration_id == TORQUE_ID]
    assert len(t_ls) == sc.cycles + 1  # + the shutdown cycle's zero command
    full = _cycles_in_full(rt.frames)
    first_miss = full.index(False) if False in full[: len(t_rt) - 1] else len(t_rt) - 1
    if first_miss == len(t_rt) - 1:  # no miss at all: the whole run, shutdown included
        assert rt.controller.missed_deadlines == rt.controller.input_misses == 0
        assert t_rt == t_ls
    assert t_rt[:first_miss] == t_ls[:first_miss]
    # timestamps differ: real time stamps the wall clock, lockstep the cycle time
    assert [m.timestamp for m in rt.frames][:5] != [m.timestamp for m in ls.frames][:5]


def test_bus_trace_aligns_telemetry_with_truth(paper):
    """UDE_TELEMETRY and TRUTH_DISTURBANCE run at 10 ms: the bus trace compares them only
    in the cycles where both were sent. The estimate follows the external disturbance
    (2 rad/s^2) within the part of d that is not external (model error, (g - g_o) T):
    about 0.21 rad/s^2 here; a misalignment of the two would give ~2 rad/s^2."""
    from plant_emulator.bench.report import design_report

    run = run_hil(replace(paper, duration_s=2.0), Design.UDE)
    est = design_report(run.trace, 1.0, estimation_key="est")["est"]
    assert all(0.05 < e < 0.3 for e in est["peak_error_rad_s2"])
    assert all(abs(d - 2.0) < 0.01 for d in est["peak_d_rad_s2"])


def _frames_with_look_ahead(paper, look_ahead, ctrl_wrap=None, cycles=300):
    node, emu, rec, buses = _pair(
        paper, ctrl_wrap=ctrl_wrap, emu_cfg=EmulatorConfig(look_ahead=look_ahead)
    )
    try:
        _arm(node)
        node.run(cycles)
        emu.poll()
    finally:
        for b in buses:
            b.shutdown()
    return [(m.arbitration_id, bytes(m.data)) for m in rec.frames], emu.stats


@pytest.mark.parametrize("drop_after", [None, 100])
def test_look_ahead_integration_gives_the_same_frames(paper, drop_after):
    """The emulator integrates a period when its command arrives (before the next SYNC):
    an optimisation of the answer latency, which must not change a bit on the bus; where
    the torque differs at the SYNC (no command: the watchdog holds or removes torque) it
    integrates again."""
    wrap = None if drop_after is None else (lambda b: _DropTorque(b, after=drop_after))
    eager, eager_stats = _frames_with_look_ahead(paper, True, wrap)
    lazy, lazy_stats = _frames_with_look_ahead(paper, False, wrap)
    assert eager == lazy
    assert lazy_stats.look_ahead_used == 0
    assert eager_stats.look_ahead_used == eager_stats.commands_applied > 0
    if drop_after is not None:
        assert eager_stats.missing_commands > 0 and eager_stats.watchdog_trips == 3


@pytest.mark.wallclock
@pytest.mark.parametrize("busy_poll", [False, True])
def test_serve_times_out_on_sync_only(paper, busy_poll):
    """Another node keeps talking, the controller is gone: the emulator still removes
    torque idle_timeout_s after the last SYNC (a fake clock, no sleeping)."""
    node, emu, rec, buses = _pair(paper, channel="test-serve-sync-only")
    other = can.Bus(interface="virtual", channel="test-serve-sync-only")
    clock = iter(i * 0.01 for i in range(10_000))
    try:
        _arm(node)
        node.run(50)
        for _ in range(100):  # a frame of an ID the DBC does not define, every "10 ms"
            other.send(can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False))
        emu.serve(idle_timeout_s=0.3, now_s=lambda: next(clock), busy_poll=busy_poll)
        assert emu.applied_nm == (0.0, 0.0, 0.0)
        assert emu.stats.watchdog_trips == 3
        # it stopped after 0.3 s of fake time: frames of the other node are left unread
        assert emu.bus.recv(timeout=0.0) is not None
    finally:
        other.shutdown()
        for b in buses:
            b.shutdown()


def _lockstep_controller(paper, bus, loop):
    """A UDE controller in lockstep with no in-process peer_poll: it waits on the bus,
    as against a peer in another process."""
    laws = {d: make_law(d, paper.nominal, paper.control) for d in Design}
    return ControllerNode(
        bus, laws, Design.UDE, loop, LockstepClock(), supervision=no_operator_supervision(paper)
    )


def test_lockstep_wait_bounds_the_cycle_not_each_frame(paper):
    """Lockstep against a peer in another process that is gone, while another node keeps
    sending: each cycle still ends lockstep_wait_s after it began (frames of other nodes
    do not restart the wait), so the loop goes on (and would FAULT after max_hold)."""
    import threading

    channel = "test-lockstep-wait-chatter"
    ctrl_bus = can.Bus(interface="virtual", channel=channel)
    other = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    sent = []

    def chatter():
        while not stop.wait(0.01) and len(sent) < 3000:  # at most ~30 s
            other.send(can.Message(arbitration_id=0x7FF, data=b"\x01", is_extended_id=False))
            sent.append(1)

    node = _lockstep_controller(paper, ctrl_bus, LoopConfig(lockstep_wait_s=0.2))
    thread = threading.Thread(target=chatter, daemon=True)
    thread.start()
    try:
        stats = node.run(5)
    finally:
        stop.set()
        thread.join()
        ctrl_bus.shutdown()
        other.shutdown()
    assert stats.cycles == 5 and stats.input_misses == 5
    assert stats.unknown_frames > 0  # the chatter did reach the controller ...
    assert len(sent) < 3000  # ... and the run ended while it was still going on


class _FlakyRecv(can.BusABC):
    """A bus wrapper whose recv raises can.CanError `n` times, from its `start`-th call on
    (a transient bus error: a driver hiccup, an error frame flood)."""

    def __init__(self, inner, start, n):
        self.inner, self.start, self.n, self.calls = inner, start, n, 0
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        self.calls += 1
        if self.start <= self.calls < self.start + self.n:
            raise can.CanOperationError("transient receive error (test)")
        return self.inner.recv(timeout), False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


def _torques(paper, ctrl_wrap=None, cycles=120):
    node, emu, rec, buses = _pair(paper, ctrl_wrap=ctrl_wrap)
    try:
        _arm(node)
        stats = node.run(cycles)
    finally:
        for b in buses:
            b.shutdown()
    return [t.torque_nm for t in _decoded(rec.frames, TorqueCommand)], node, stats


def test_transient_receive_errors_are_counted_and_lose_nothing(paper):
    """Three CanErrors from recv in the middle of a lockstep run: counted, and the cycle
    waits on for its feedback, so every torque frame is that of the clean run."""
    clean, _, _ = _torques(paper)
    flaky, node, stats = _torques(paper, ctrl_wrap=lambda b: _FlakyRecv(b, start=400, n=3))
    assert stats.recv_errors == 3
    assert node.state is LifecycleState.ACTIVE and stats.input_misses == 0
    assert flaky == clean


@pytest.mark.wallclock
def test_emulator_serve_survives_receive_errors(paper):
    """The emulator's own-process loop: a bus that only raises is no SYNC, so the idle
    timeout runs out and torque is removed (a lost bus ends like a lost controller)."""
    node, emu, rec, buses = _pair(paper)
    try:
        _arm(node)
        node.run(30)
        emu.bus = _FlakyRecv(emu.bus, start=1, n=10**9)
        clock = iter(i * 0.01 for i in range(10_000))
        emu.serve(idle_timeout_s=0.2, now_s=lambda: next(clock))
    finally:
        for b in (*buses, emu.bus):
            b.shutdown()
    assert emu.stats.bus_errors > 0
    assert emu.applied_nm == (0.0, 0.0, 0.0) and emu.stats.watchdog_trips == 3


def test_lockstep_stops_waiting_for_a_peer_once_feedback_is_lost(paper):
    """Lockstep against an emulator in another thread (its own serve() loop, as in another
    process) that answers 20 SYNCs and stops: cycles 20..23 each wait lockstep_wait_s
    (20..22 on held feedback, 23 latches FAULT); from then on cycles only poll."""
    import threading

    channel = "test-lockstep-peer-lost"
    ctrl_bus = can.Bus(interface="virtual", channel=channel)
    emu_bus = can.Bus(interface="virtual", channel=channel)
    limits = EmulatorConfig(torque_limit_nm=paper.control.torque_limit_nm)
    emu = EmulatorNode(emu_bus, paper, limits)
    node = _lockstep_controller(paper, ctrl_bus, LoopConfig(lockstep_wait_s=0.2, max_hold_cycles=3))
    _arm(node)
    peer = threading.Thread(target=emu.serve, args=(5.0, 20), daemon=True)
    peer.start()
    try:
        stats = node.run(60)
    finally:
        peer.join()
        ctrl_bus.shutdown()
        emu_bus.shutdown()
    assert emu.stats.syncs == 20
    assert stats.fault_cycles == [23]
    assert stats.lockstep_timeouts == 4  # cycles 20..23, none after the fault
    assert stats.input_misses == 40
