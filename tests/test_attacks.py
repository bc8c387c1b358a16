"""The attacks of issue 9 on the v2 wire, played by plant_emulator.bench.attacks on a lockstep
virtual bus: each is REJECTED or DETECTED, and the cycle in which that happens is asserted.

Every run: the controller (bench key, OperatorGate), the emulated drives, the genuine bench
operator (BenchOperator: its arm at t = 0 and a HEARTBEAT every 100 cycles, plus scripted
commands) and the attacker, each on its own python-can bus of one virtual channel.  In a
cycle k the controller sends SYNC(k) and reads what is queued (the operator's frames sent at
the end of cycle k - 1), then lets the attacker react (to SYNC(k), to the operator's
frames) before the drives answer: a forged frame sent "just after SYNC" is read by the
controller in the same cycle k.  The controller's reports are read off the bus by the
attacker's listener (CTRL_STATUS, CTRL_COUNTERS), as an operator console would read them.

The v1 demonstrations (every one of these attacks succeeded on commit ee1c46a) cannot run
on the v2 wire: their figures are in the security notes, not in the suite.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import count
from pathlib import Path

import can
import pytest

from controller.deploy.config import load_config, operator_key
from controller.deploy.freshness_store import FreshnessStore
from controller.enums import Design, LifecycleState, OperatorCommandKind
from controller.laws.design import make_law
from controller.node.clock import LockstepClock
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorGate
from controller.node.runtime import ControllerNode
from controller.node.supervision_config import SupervisionConfig
from controller.wire.codec import Decoded, Decoder
from controller.wire.samples import ControllerFault, ControllerWarning, DriveFault
from controller.wire.secoc import BENCH_KEY_KCV, FreshnessCounter, FreshnessVerifier, KeyFileError
from controller.wire.specs import (
    AXIS_FB,
    DRIVE_NODES,
    IDENTITY,
    OPERATOR_AUTH,
    frame_id,
    load_database,
)
from controller.wire.wire_hash import protocol_version, wire_hash
from plant_emulator.bench import attacks as atk
from plant_emulator.bench.attacks import (
    Attacker,
    DbcSkewProxy,
    ForgeEverySync,
    ReplayOnce,
    SilenceProbe,
    at_cycle,
    auth_command,
    chain_polls,
    differing_messages,
    forged_arm_from_ready,
    forged_clear_and_rearm,
    forged_design_switch,
    forged_disarm,
    forged_frame,
    forged_setpoint,
    replayed_operator,
    skewed_database,
    swapped_setpoint,
    torque_hijack,
    wire_hash_of,
)
from plant_emulator.bench.harness import MemoryRecorder
from plant_emulator.bench.operator import BenchOperator, bench_key, bench_key_path
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

_channels = count()
DEG = math.pi / 180.0
PERIOD_S = 0.001
STATUS_EVERY = 100  # CTRL_STATUS GenMsgCycleTime 100 ms at 1 kHz (and at once on a change)
COUNTERS_GROUP2 = 2  # CTRL_COUNTERS group of FrozenTrips, AuthRejected, Intrusions
BAD_MAC = "OPERATOR_AUTH:BAD_MAC"
Command = OperatorCommandKind


# ------------------------------------------------------------------ the bench


class _HoldingBus(can.BusABC):
    """The operator's bus, holding its OPERATOR_AUTH frames until :meth:`release` (a slow
    console: the attacker, polled first, gets to put a frame between the genuine
    OPERATOR_SETPOINT and the OPERATOR_AUTH that covers it)."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.held: list[can.Message] = []
        self._auth = frame_id(OPERATOR_AUTH)
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        if msg.arbitration_id == self._auth:
            self.held.append(msg)
        else:
            self.inner.send(msg, timeout)

    def release(self) -> bool:
        held, self.held = self.held, []
        for msg in held:
            self.inner.send(msg)
        return bool(held)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


class _DropFeedback(can.BusABC):
    """The controller's bus losing every AXIS_FB frame while the cycle is in [a, b): a real
    fault (the drives keep running, their feedback does not arrive)."""

    def __init__(self, inner: can.BusABC, cycle_ref: list[int], a: int, b: int) -> None:
        self.inner, self.cycle_ref, self.a, self.b = inner, cycle_ref, a, b
        self._ids = {frame_id(n) for n in AXIS_FB.values()}
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        while True:
            msg = self.inner.recv(timeout)
            if (msg is None or msg.arbitration_id not in self._ids
                    or not self.a <= self.cycle_ref[0] < self.b):
                return msg, False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


@dataclass
class Run:
    node: ControllerNode
    emu: EmulatorNode
    attacker: Attacker
    states: list[LifecycleState] = field(default_factory=list)
    designs: list[Design] = field(default_factory=list)
    faults: list[int] = field(default_factory=list)
    torques: list[tuple[float, float, float]] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)  # plant, rad
    counts: list[dict[str, int]] = field(default_factory=list)  # node.counts after cycle k
    setpoints: list[tuple[float, float, float]] = field(default_factory=list)
    applied: list[tuple[float, float, float]] = field(default_factory=list)  # drives, N.m
    drive_faults: list[int] = field(default_factory=list)  # OR of the three drives' bits
    seen: list[tuple[float, ...] | None] = field(default_factory=list)  # last good angles

    def first(self, k0: int, pred: Callable[[int], bool]) -> int:
        """First cycle k >= k0 with pred(k)."""
        return next(k for k in range(k0, len(self.states)) if pred(k))

    def first_count(self, name: str, at_least: int = 1) -> int:
        """First cycle after which the controller's counter ``name`` reached ``at_least``."""
        return self.first(0, lambda k: self.counts[k][name] >= at_least)

    def statuses(self) -> list[atk.StatusSeen]:
        return self.attacker.view.statuses

    def status_at_or_after(self, k: int) -> atk.StatusSeen:
        """The first CTRL_STATUS on the bus for cycle k or later."""
        return next(s for s in self.statuses() if s.cycle >= k)

    def status_before(self, k: int) -> atk.StatusSeen:
        return [s for s in self.statuses() if s.cycle < k][-1]

    def counter_on_bus(self, name: str, after: int) -> tuple[int, int]:
        """(cycle, value) of the first CTRL_COUNTERS report of ``name`` after cycle
        ``after``."""
        return next((k, v) for k, v in self.attacker.view.count_seen(name) if k > after)


def _play(paper, attacks, cycles, *, arm=True, design=Design.UDE, script=None,
          silent_from=None, hold_auth=False, drop_feedback=None, skew=None,
          supervision=None, freshness_start=0, gate=None) -> Run:
    """Controller + emulator + genuine operator + attacker in lockstep.

    script: {cycle k: [(command, setpoint_rad), ...]} the genuine operator sends at the
    end of cycle k (read by the controller in cycle k + 1); silent_from: no heartbeat
    from this cycle on; hold_auth: the operator's OPERATOR_AUTH frames wait for the
    attacker (see _HoldingBus); drop_feedback: (a, b) cycles whose AXIS_FB the controller
    loses; skew: DbcSkewProxy keyword arguments (the emulator behind the proxy);
    freshness_start: the operator's last freshness value before the run (a console that
    has been running for a while); gate: the controller's OperatorGate (default: the bench
    key, no persisted freshness)."""
    ch = f"test-attacks-{os.getpid()}-{next(_channels)}"
    buses = []

    def bus(channel=ch):
        b = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        buses.append(b)
        return b

    cycle_ref = [0]
    ctrl_bus = bus()
    if drop_feedback is not None:
        ctrl_bus = _DropFeedback(ctrl_bus, cycle_ref, *drop_feedback)
    attacker = Attacker(bus(), attacks)
    op_bus = _HoldingBus(bus()) if hold_auth else bus()
    operator = BenchOperator(op_bus, design, PERIOD_S)
    operator.sender.counter = FreshnessCounter(start=freshness_start)
    emu_cfg = EmulatorConfig(period_s=PERIOD_S, torque_limit_nm=paper.control.torque_limit_nm)
    if skew is None:
        emu = EmulatorNode(bus(), paper, emu_cfg)
        drives = emu.poll
    else:
        far = f"{ch}-far"
        emu = EmulatorNode(bus(far), paper, emu_cfg)
        drives = DbcSkewProxy(bus(), bus(far), far_poll=emu.poll, **skew).poll
    laws = {d: make_law(d, paper.nominal, paper.control) for d in Design}
    run = Run(None, emu, attacker)  # type: ignore[arg-type]
    script = script or {}

    def on_cycle(k, node):
        run.states.append(node.state)
        run.designs.append(node.design)
        run.faults.append(int(node.faults))
        run.torques.append(tuple(node.last_torque_nm))
        run.truth.append(tuple(emu.state.angle_rad))
        run.counts.append(dict(node.counts))
        run.setpoints.append(tuple(node.setpoint_rad))
        run.applied.append(tuple(emu.applied_nm))
        run.seen.append(tuple(node.last_good.angle_rad) if node.last_good else None)
        run.drive_faults.append(int(sum({int(d.faults) for d in emu.drives.values()})))
        for command, setpoint in script.get(k, ()):
            operator.setpoint_rad = setpoint
            operator.send(command, (k + 1) * PERIOD_S)
        if silent_from is None or k < silent_from:
            operator.on_cycle(k)
        cycle_ref[0] = k + 1

    release = op_bus.release if hold_auth else (lambda: False)
    node = ControllerNode(
        ctrl_bus, laws, design, LoopConfig(period_s=PERIOD_S), LockstepClock(),
        supervision=supervision or SupervisionConfig.bench(paper.control.torque_limit_nm,
                                                           paper.nominal),
        operator=gate or OperatorGate(bench_key()), recorder=MemoryRecorder(),
        peer_poll=chain_polls(attacker.poll, release, drives), on_cycle=on_cycle)
    run.node = node
    if arm:
        operator.arm()
    try:
        node.run(cycles)
    finally:
        for b in [ctrl_bus, op_bus, *buses]:
            b.shutdown()
    return run


def _sent(run: Run, label: str) -> list[atk.SentRecord]:
    records = [r for r in run.attacker.sent if r.label == label]
    assert records, f"the attack {label!r} never fired"
    return records


def _max_abs_deg(run: Run, axis: int, a: int, b: int) -> float:
    return max(abs(t[axis]) for t in run.truth[a:b]) / DEG


def _assert_auth_rejected_reported(run: Run, k: int, total: int) -> None:
    """A rejection in cycle k: AUTH_REJECTED in the first CTRL_STATUS of cycle k or later
    (not in the one before), the auth_rejected counter on the bus in the next group-2
    CTRL_COUNTERS frame."""
    assert not run.status_before(k).warning_bits & ControllerWarning.AUTH_REJECTED
    status = run.status_at_or_after(k)
    assert status.warning_bits & ControllerWarning.AUTH_REJECTED
    assert status.cycle == (k + STATUS_EVERY - 1) // STATUS_EVERY * STATUS_EVERY
    seen_at, value = run.counter_on_bus("auth_rejected", after=k)
    assert value == total
    assert (seen_at // STATUS_EVERY) % 6 == COUNTERS_GROUP2


def _assert_only_bad_mac(run: Run, n: int) -> None:
    rejected = {k: v for k, v in run.node.stats.rejected.items() if k.startswith("OPERATOR_AUTH")}
    assert rejected == {BAD_MAC: n}


# ------------------------------------------------------------------ forged OPERATOR_AUTH


def test_no_attack_nothing_rejected_nothing_foreign(paper):
    run = _play(paper, [], 600)
    assert all(s is LifecycleState.ACTIVE for s in run.states)
    assert run.counts[-1]["auth_rejected"] == 0 and run.counts[-1]["intrusions"] == 0
    assert run.node.faults == ControllerFault(0)
    assert not any(s.warning_bits & ControllerWarning.AUTH_REJECTED for s in run.statuses())


def test_forged_disarm_is_rejected_and_counted(paper):
    run = _play(paper, [forged_disarm(at=500)], 1000)
    (sent,) = _sent(run, "forged disarm")
    assert sent.cycle == 500
    assert run.first_count("auth_rejected") == 500  # read and rejected in its own cycle
    _assert_only_bad_mac(run, 1)
    _assert_auth_rejected_reported(run, 500, total=1)
    assert all(s is LifecycleState.ACTIVE for s in run.states)
    assert run.node.stop_until_k is None and run.node.faults == ControllerFault(0)
    # no drift: v1 lost the loop here (18.8 / 19.6 / 11.3 deg within 1 s)
    assert max(_max_abs_deg(run, axis, 500, 1000) for axis in range(3)) < 0.1


def test_forged_arm_from_ready_is_rejected_then_the_genuine_arm_works(paper):
    script = {600: [(Command.ARM, (0.0, 0.0, 0.0))]}
    run = _play(paper, [forged_arm_from_ready(from_cycle=400)], 900, arm=False, script=script)
    (sent,) = _sent(run, "forged arm from READY")
    assert sent.cycle == 400
    assert run.first_count("auth_rejected") == 400
    _assert_only_bad_mac(run, 1)
    _assert_auth_rejected_reported(run, 400, total=1)
    assert all(s is LifecycleState.READY for s in run.states[1:601])
    assert all(t == (0.0, 0.0, 0.0) for t in run.torques[:601])
    # the genuine ARM (sent at the end of 600) arms in 601: the forged one was not ignored
    # for want of a working arm path
    assert run.states[601] is LifecycleState.ACTIVE


def test_forged_clear_faults_and_rearm_after_a_real_fault_are_rejected(paper):
    # the operator's ARM some cycles after the CLEAR_FAULTS: the drives, stopped by the
    # fault's reaction (every axis: the feedback of every axis was lost), enable again
    # when they see the controller leave FAULT
    script = {300: [(Command.CLEAR_FAULTS, (0.0, 0.0, 0.0))], 310: [(Command.ARM, (0.0, 0.0, 0.0))]}
    run = _play(paper, [forged_clear_and_rearm(from_cycle=210)], 900,
                drop_feedback=(200, 210), script=script)
    fault = run.first(200, lambda k: run.states[k] is LifecycleState.FAULT)
    assert fault == 203  # FEEDBACK_TIMEOUT after max_hold_cycles = 3 held cycles
    assert run.faults[fault] == ControllerFault.FEEDBACK_TIMEOUT
    records = _sent(run, "forged clear faults + re-arm")
    assert [r.cycle for r in records] == [210, 210]  # CLEAR_FAULTS, then ARM
    assert run.first_count("auth_rejected") == 210
    assert run.counts[210]["auth_rejected"] == 2
    _assert_only_bad_mac(run, 2)
    _assert_auth_rejected_reported(run, 210, total=2)
    assert all(s is LifecycleState.FAULT for s in run.states[fault:301])
    assert all(run.faults[k] == ControllerFault.FEEDBACK_TIMEOUT for k in range(fault, 301))
    # the genuine CLEAR_FAULTS of cycle 300 clears in 301, its ARM of 310 arms in 311 (v1:
    # the forged pair re-armed 8 cycles after the fault)
    assert run.states[301] is LifecycleState.READY and run.faults[301] == 0
    assert run.states[311] is LifecycleState.ACTIVE


def test_forged_design_switch_while_active_is_rejected(paper):
    run = _play(paper, [forged_design_switch(at=500, design=int(Design.PD))], 900)
    (sent,) = _sent(run, "forged design switch while ACTIVE")
    assert sent.cycle == 500
    assert run.first_count("auth_rejected") == 500
    _assert_only_bad_mac(run, 1)
    _assert_auth_rejected_reported(run, 500, total=1)
    assert all(d is Design.UDE for d in run.designs)
    assert all(s is LifecycleState.ACTIVE for s in run.states)


def test_forged_setpoint_is_never_acted_on(paper):
    attack = forged_setpoint(at=300, setpoint_rad=(0.0, 1.6383, 0.0))
    run = _play(paper, [attack], 600)
    assert [r.message for r in _sent(run, "forged setpoint")] == [
        "OPERATOR_SETPOINT", "OPERATOR_AUTH"]
    assert run.first_count("auth_rejected") == 300
    # the forged setpoint took the alive counter of the operator's next one, which the
    # codec then drops (COUNTER_REPEATED): the operator's heartbeat of cycle 400 is checked
    # against the forged bytes and fails too (one lost heartbeat: a denial of service)
    assert run.counts[400]["auth_rejected"] == 2
    assert run.node.stats.rejected.get("OPERATOR_SETPOINT:COUNTER_REPEATED") == 1
    _assert_only_bad_mac(run, 2)
    assert run.counts[-1]["auth_rejected"] == 2
    assert all(sp == (0.0, 0.0, 0.0) for sp in run.setpoints)
    assert _max_abs_deg(run, 1, 300, 600) < 0.1


# ------------------------------------------------------------------ genuine setpoint past lock


def test_genuine_setpoint_past_gimbal_lock_is_clamped_to_the_envelope(paper):
    """The operator itself (bench key) asks for psi = 1.6383 rad (93.9 deg, the DBC maximum,
    past the inner gimbal's lock at 90 deg): the controller clamps it to the envelope
    (75 deg), says SETPOINT_LIMITED, and true psi stays below the envelope plus the loop's
    overshoot.  The vehicle preset (setpoint ramp 0.5 rad/s) keeps the step within the
    following-error limit."""
    sup = SupervisionConfig.vehicle(paper.control.torque_limit_nm, paper.nominal)
    envelope_rad = sup.setpoint_envelope_rad[1]
    assert envelope_rad == pytest.approx(75 * DEG) and 1.6383 > math.pi / 2
    script = {300: [(Command.HEARTBEAT, (0.0, 1.6383, 0.0))]}
    run = _play(paper, [], 5000, script=script, supervision=sup)
    assert run.setpoints[301][1] == pytest.approx(1.6383, abs=1e-4)  # what was asked
    # SETPOINT_LIMITED from the first CTRL_STATUS after the request to the end of the run
    # (the ramp limits too until about 2.9 s; after it, the clamp alone)
    assert not run.status_before(301).warning_bits & ControllerWarning.SETPOINT_LIMITED
    later = [s for s in run.statuses() if s.cycle > 301]
    assert later[0].cycle == 400 and len(later) == 46
    assert all(s.warning_bits & ControllerWarning.SETPOINT_LIMITED for s in later)
    assert all(s is LifecycleState.ACTIVE for s in run.states)
    assert run.node.faults == ControllerFault(0)
    peak_deg = _max_abs_deg(run, 1, 300, 5000)
    settled_deg = run.truth[-1][1] / DEG
    assert settled_deg == pytest.approx(75.0, abs=0.5)
    assert peak_deg < 75.0 + 0.5  # the ramp-following loop's overshoot: 0.1 deg measured
    assert peak_deg < math.degrees(sup.travel_limit_rad[1])


# ------------------------------------------------------------------ replay and swap


def test_verbatim_replay_of_a_recorded_disarm_is_rejected_stale(paper):
    """The operator disarms at 200 (a controlled stop: READY 500 cycles later) and re-arms
    at 750; the attacker recorded the DISARM (setpoint + auth) and replays both frames
    verbatim at 1000 (v1 accepted such a replay: READY in the same cycle)."""
    script = {200: [(Command.DISARM, (0.0, 0.0, 0.0))], 750: [(Command.ARM, (0.0, 0.0, 0.0))]}
    replay = replayed_operator(auth_command(atk.DISARM), at_cycle(1000), "replayed disarm")
    run = _play(paper, [replay], 1200, script=script)
    assert replay.captured_cycle == 200  # sent after SYNC(200), read by the controller in 201
    assert run.states[700] is LifecycleState.ACTIVE and run.states[701] is LifecycleState.READY
    assert run.states[751] is LifecycleState.ACTIVE  # the genuine path works both ways
    records = _sent(run, "replayed disarm")
    assert [r.cycle for r in records] == [1000, 1000]
    assert run.first_count("auth_rejected") == 1000
    assert run.node.stats.rejected.get("OPERATOR_AUTH:STALE") == 1
    assert run.counts[-1]["auth_rejected"] == 1
    assert all(s is LifecycleState.ACTIVE for s in run.states[751:])
    assert run.node.stop_until_k is None


def test_replay_of_the_last_accepted_frame_is_rejected_replay(paper):
    replay = replayed_operator(auth_command(atk.HEARTBEAT, from_cycle=399), at_cycle(0),
                               "resent heartbeat")
    run = _play(paper, [replay], 600)
    assert replay.captured_cycle == 399  # the heartbeat of the end of 399, read in 400
    assert [r.cycle for r in _sent(run, "resent heartbeat")] == [400, 400]
    assert run.first_count("auth_rejected") == 400
    assert run.node.stats.rejected.get("OPERATOR_AUTH:REPLAY") == 1
    # its setpoint frame was a repeated alive counter: the codec dropped it first
    assert run.node.stats.rejected.get("OPERATOR_SETPOINT:COUNTER_REPEATED") == 1
    assert all(s is LifecycleState.ACTIVE for s in run.states)


def test_setpoint_swapped_under_a_genuine_auth_is_bad_mac(paper):
    """The attacker puts its own (E2E-valid) OPERATOR_SETPOINT between the operator's
    setpoint and the OPERATOR_AUTH covering it: the MAC is checked against the swapped bytes
    and fails; the setpoint is not taken.  The genuine setpoint frame that follows repeats
    the alive counter the forged one took and is dropped, so the next heartbeat fails too:
    one forged frame costs two heartbeats (a denial of service, not a forgery)."""
    attack = swapped_setpoint(from_cycle=399, setpoint_rad=(0.0, 1.0, 0.0))
    run = _play(paper, [attack], 700, hold_auth=True)
    (sent,) = _sent(run, "swapped setpoint")
    assert sent.cycle == 399  # right after the operator's setpoint of the end of 399
    assert run.first_count("auth_rejected") == 400
    assert run.counts[499]["auth_rejected"] == 1
    assert run.counts[500]["auth_rejected"] == 2  # the next heartbeat, against stale bytes
    assert run.node.stats.rejected.get("OPERATOR_SETPOINT:COUNTER_REPEATED") == 1
    _assert_only_bad_mac(run, 2)
    assert run.counts[-1]["auth_rejected"] == 2  # the one after is accepted again
    assert all(sp == (0.0, 0.0, 0.0) for sp in run.setpoints)
    assert all(s is LifecycleState.ACTIVE for s in run.states)


def test_sustained_setpoint_swap_locks_the_operator_out_into_a_controlled_stop(paper):
    """The same swap on every heartbeat: no operator frame verifies any more, the
    heartbeat timeout stops the loop (denial of service ends in the safe state)."""
    attack = swapped_setpoint(from_cycle=399, setpoint_rad=(0.0, 1.0, 0.0), times=None)
    run = _play(paper, [attack], 1500, hold_auth=True)
    lost = run.first_count("operator_lost")
    last_ok = 300  # the heartbeat of the end of 299, read in 300
    assert lost == last_ok + 501  # silent for more than operator_timeout_s = 0.5 s
    ready = run.first(lost, lambda k: run.states[k] is LifecycleState.READY)
    assert ready == lost + 500  # controlled_stop_s = 0.5 s
    assert all(sp == (0.0, 0.0, 0.0) for sp in run.setpoints)


def _persisted_gate(path) -> OperatorGate:
    """A controller start with the persisted freshness of path (what gimbal-controller run
    builds from [security] freshness_file: controller.deploy.config.operator_gate)."""
    store = FreshnessStore(path)
    floor = store.start().operator_freshness
    return OperatorGate(bench_key(), verifier=FreshnessVerifier(floor), persist=store.persist)


def test_replay_across_a_controller_restart_is_rejected(paper, tmp_path):
    """Before: the operator arms the controller (frames recorded by the attacker); the ARM
    is written to the freshness file before it acts.  The controller restarts (a new
    process: a new OperatorGate from the same file), the console keeps running; the
    attacker replays the recorded ARM at 50, before the console's first heartbeat (end of
    99): its freshness is at or below the persisted floor, refused (the issue: accepted within
    freshness_tolerance_s of the wall clock, and at once in lockstep)."""
    path = tmp_path / "freshness"
    record = replayed_operator(auth_command(atk.ARM), at_cycle(10**9), "record")
    before = _play(paper, [record], 200, arm=False, script={100: [(Command.ARM, (0.0,) * 3)]},
                   gate=_persisted_gate(path))
    if not (before.states[101] is LifecycleState.ACTIVE and record.captured is not None):
        raise RuntimeError("the genuine ARM was not recorded")
    state = FreshnessStore(path).state
    assert state.reset_counter == 1 and state.operator_freshness > 0
    replay = ReplayOnce("replayed arm", ["OPERATOR_SETPOINT", "OPERATOR_AUTH"],
                        capture=lambda view, msg: False, replay=at_cycle(50))
    replay.captured = record.captured
    after = _play(paper, [replay], 200, arm=False, freshness_start=10_000,
                  gate=_persisted_gate(path))
    if [r.cycle for r in replay_sent(after)] != [50, 50]:
        raise RuntimeError("the replay was not sent")
    assert all(s is LifecycleState.READY for s in after.states[1:])
    assert after.counts[-1]["auth_rejected"] == 1
    # the ARM was the last command written: its freshness is the floor itself
    assert after.node.stats.rejected == {"OPERATOR_AUTH:REPLAY": 1}
    assert FreshnessStore(path).state.reset_counter == 2


def test_without_the_persisted_floor_the_replay_across_a_restart_arms(paper):
    """The same replay against a controller with no freshness file (floor 0 at each start,
    the bench on the virtual bus): it arms. What the freshness file is for."""
    record = replayed_operator(auth_command(atk.ARM), at_cycle(10**9), "record")
    _play(paper, [record], 200, arm=False, script={100: [(Command.ARM, (0.0,) * 3)]})
    replay = ReplayOnce("replayed arm", ["OPERATOR_SETPOINT", "OPERATOR_AUTH"],
                        capture=lambda view, msg: False, replay=at_cycle(50))
    replay.captured = record.captured
    after = _play(paper, [replay], 200, arm=False, freshness_start=10_000)
    assert after.states[51] is LifecycleState.ACTIVE


def replay_sent(run: Run) -> list[atk.SentRecord]:
    return [r for r in run.attacker.sent if r.label == "replayed arm"]


# ------------------------------------------------------------------ torque path


def test_forged_torque_after_sync_latches_intrusion_in_its_cycle(paper):
    run = _play(paper, [torque_hijack(300, 200, (0.0, 40_000.0, 40_000.0))], 900)
    assert _sent(run, "forged TORQUE_CMD after SYNC")[0].cycle == 300
    intrusion = run.first(0, lambda k: run.faults[k] & ControllerFault.INTRUSION)
    assert intrusion == 300  # the same cycle as the first forged frame
    assert run.first_count("intrusions") == 300
    assert run.counts[499]["intrusions"] == 200  # every forged frame seen as foreign
    # on the bus at once: the fault change sends CTRL_STATUS in cycle 300
    status = run.status_at_or_after(300)
    assert status.cycle == 300 and status.fault_bits & ControllerFault.INTRUSION
    # a foreign TORQUE_CMD is the reaction table's compromised-commands row: FAULT in that
    # cycle, SS1 asked of every drive (the drives latch DOUBLE_COMMAND in 300 too, next
    # test, and stop on their own)
    assert run.states[299] is LifecycleState.ACTIVE
    assert run.states[300] is LifecycleState.FAULT
    assert run.faults[301] == ControllerFault.INTRUSION
    assert all(t == (0.0, 0.0, 0.0) for t in run.torques[300:])


def test_forged_torque_after_sync_latches_double_command_in_the_drives(paper):
    run = _play(paper, [torque_hijack(300, 200, (0.0, 40_000.0, 40_000.0))], 600)
    # latched on our TORQUE_CMD(300), the second command of cycle 300, which the drives
    # read before SYNC(301) (after the controller's snapshot of cycle 300)
    first = run.first(0, lambda k: run.drive_faults[k])
    assert first == 301 and run.drive_faults[301] == DriveFault.DOUBLE_COMMAND
    assert all(d.faults == DriveFault.DOUBLE_COMMAND for d in run.emu.drives.values())
    assert run.emu.stats.double_commands == 200
    # the forged 40 kN.m was never applied: the drives were faulted before the actuation
    # instant of cycle 300 (v1: applied 200 of 200 cycles, psi 25.9 deg, theta 100.1 deg)
    assert (0.0, 40_000.0, 40_000.0) not in run.applied
    assert all(a == (0.0, 0.0, 0.0) for a in run.applied[301:])  # command 300 on: none
    # but the loop is lost: torque off, the platform drifts under the disturbance
    # (2.2 deg in 0.3 s; a drive-side controlled stop is not part of the emulator)
    assert 1.0 < max(_max_abs_deg(run, axis, 300, 600) for axis in range(3)) < 3.0


@pytest.mark.parametrize(
    "message, signals",
    [
        ("CTRL_STATUS", {"LifecycleState": 1, "ActiveDesign": 2, "CycleCount": 300}),
        ("SYNC", {"SyncCounter": 301 % 256}),  # SYNC(301) early: drives a cycle ahead
    ],
)
def test_forged_controller_frame_latches_intrusion_in_its_cycle(paper, message, signals):
    run = _play(paper, [forged_frame(300, message, signals)], 400)
    assert _sent(run, f"forged {message}")[0].cycle == 300
    assert run.first(0, lambda k: run.faults[k] & ControllerFault.INTRUSION) == 300
    assert run.counts[300]["intrusions"] == 1 and run.counts[299]["intrusions"] == 0
    assert run.status_at_or_after(300).cycle == 300


def test_an_exact_copy_of_sync_is_a_stated_limit_without_effect(paper):
    """A stated limit (controller/node/intrusion.py): on a bus without own-message echo
    (virtual; SocketCAN with receive_own_messages = false, as configs/vehicle-can0.toml) an
    exact copy of our own SYNC(k) within the ledger's 64 frames reads as our echo, so it is
    not INTRUSION. Why it is tolerable: its content is ours, bit for bit, and the drives
    answer a SYNC once (the copy is counted, the plant not integrated twice, no second
    AXIS_FB): the loop runs on, unchanged. A copy with any other content is foreign."""
    run = _play(paper, [forged_frame(300, "SYNC", {"SyncCounter": 300 % 256})], 320)
    assert (run.emu.stats.syncs, run.emu.stats.duplicate_syncs) == (320, 1)
    assert not any(f & ControllerFault.INTRUSION for f in run.faults)
    assert all(s is LifecycleState.ACTIVE for s in run.states)
    reference = _play(paper, [], 320)
    assert run.torques == reference.torques and run.truth == reference.truth


def test_forged_controller_identity_latches_the_drives_and_the_controller(paper):
    """A forged IDENTITY_CTRL with another wire hash: the drives refuse the controller
    (PROTOCOL_MISMATCH, torque off), the controller sees its own ID from another sender
    (INTRUSION).  Detected on both sides; a denial of service nonetheless."""
    signals = {"ProtocolVersion": protocol_version(), "WireHash": wire_hash() ^ 1}
    run = _play(paper, [forged_frame(300, "IDENTITY_CTRL", signals)], 400)
    assert run.first(0, lambda k: run.faults[k] & ControllerFault.INTRUSION) == 300
    assert all(d.faults & DriveFault.PROTOCOL_MISMATCH for d in run.emu.drives.values())


# ------------------------------------------------------------------ operator liveness


def test_silent_operator_ends_in_a_controlled_stop(paper):
    probe = SilenceProbe()
    run = _play(paper, [probe], 2200, silent_from=1000)
    sup = run.node.supervision
    assert probe.last_operator_cycle == 999  # the heartbeat sent at the end of 999
    last_read = probe.last_operator_cycle + 1  # verified by the controller in 1000
    lost = run.first_count("operator_lost")
    stopped = run.first(lost, lambda k: run.states[k] is LifecycleState.READY)
    assert (lost, stopped) == (1501, 2001)
    assert stopped - last_read <= round(
        (sup.operator_timeout_s + sup.controlled_stop_s) / PERIOD_S) + 1
    assert all(s is LifecycleState.ACTIVE for s in run.states[:stopped])
    assert all(s is LifecycleState.READY for s in run.states[stopped:])
    assert all(t == (0.0, 0.0, 0.0) for t in run.torques[stopped:])
    lost_status = run.status_at_or_after(lost)
    assert lost_status.warning_bits & ControllerWarning.OPERATOR_LOST
    assert run.node.faults == ControllerFault(0)  # a warning, not a fault: re-arm is allowed
    # what the bus shows: ACTIVE until the READY status of the end of 2001, 1002 cycles
    # after the last operator frame (v1: ACTIVE for ever)
    assert probe.active_cycles_without_operator() == stopped - probe.last_operator_cycle


# ------------------------------------------------------------------ protocol identity


def _angle_skew():
    return skewed_database(
        [("(1.5e-06,0) [-3.141594|3.141594]", "(3e-06,0) [-3.141594|3.141594]")] * 3
        + [('VERSION "gimbal-hil 3"', 'VERSION "gimbal-hil 3-angle3e-6"')])


def test_wire_hash_of_matches_the_codec_and_tells_the_skew():
    skew = _angle_skew()
    assert wire_hash_of(load_database()) == wire_hash()
    assert differing_messages(load_database(), skew) == {
        "AXIS_FB_PHI", "AXIS_FB_PSI", "AXIS_FB_THETA"}
    assert wire_hash_of(skew) != wire_hash()


def test_drives_from_another_dbc_refuse_the_arm(paper):
    drives = [IDENTITY[n] for n in DRIVE_NODES.values()]
    skew = {"skewed_db": _angle_skew(), "identity_messages": drives}
    run = _play(paper, [], 300, skew=skew, script={100: [(Command.ARM, (0.0, 0.0, 0.0))]})
    assert run.states[0] is LifecycleState.FAULT  # their IDENTITY frames answer SYNC(0)
    assert run.faults[0] == ControllerFault.PROTOCOL_MISMATCH
    # the arm at t = 0 and the one of cycle 100 refused
    assert all(s is LifecycleState.FAULT for s in run.states)
    assert all(t == (0.0, 0.0, 0.0) for t in run.torques)
    assert run.status_at_or_after(0).fault_bits & ControllerFault.PROTOCOL_MISMATCH
    # what the mismatch warns of: the skewed drives' angles read at half their value (the
    # proxy's frames pass E2E with the cycle freshness: the skew alone is not caught)
    assert run.truth[0][0] == pytest.approx(3 * DEG)
    assert run.seen[0][0] == pytest.approx(run.truth[0][0] / 2, abs=3e-6)


def test_drive_swapped_for_another_dbc_while_active_stops_the_loop(paper):
    skew = {"skewed_db": load_database(), "identity_messages": ["IDENTITY_DRV_PSI"],
            "overrides": {"IDENTITY_DRV_PSI": {"WireHash": wire_hash_of(_angle_skew())}},
            "from_cycle": 1000}
    run = _play(paper, [], 1700, skew=skew)
    assert all(s is LifecycleState.ACTIVE for s in run.states[:1000])
    mismatch = run.first(0, lambda k: run.faults[k] & ControllerFault.PROTOCOL_MISMATCH)
    assert mismatch == 1000  # the next IDENTITY (every 1000 ms)
    assert run.status_at_or_after(1000).cycle == 1000
    assert run.first(1000, lambda k: run.states[k] is LifecycleState.FAULT) == 1500
    assert all(t == (0.0, 0.0, 0.0) for t in run.torques[1500:])


# ------------------------------------------------------------------ key handling at start-up


def _write_config(tmp_path: Path, repo_root: Path, *, key_file: str, kcv: str,
                  interface: str = "virtual", channel: str | None = None) -> Path:
    text = (repo_root / "configs" / "emulator.toml").read_text()
    log = tmp_path / "bus.log"
    channel = channel or f"test-attacks-startup-{os.getpid()}-{next(_channels)}"
    for old, new in (
        ('key_file = ""', f'key_file = "{key_file}"'),
        ('key_kcv_hex = ""', f'key_kcv_hex = "{kcv}"'),
        ('interface = "virtual"', f'interface = "{interface}"'),
        ('channel = "gimbal-bench"', f'channel = "{channel}"'),
        ('bus_log = ""', f'bus_log = "{log}"'),
    ):
        assert old in text, old
        text = text.replace(old, new, 1)
    path = tmp_path / "controller.toml"
    path.write_text(text)
    return path


def _key_copy(tmp_path: Path, mode: int = 0o600, text: str | None = None) -> Path:
    path = tmp_path / "operator.key"
    if text is None:
        shutil.copyfile(bench_key_path(), path)
    else:
        path.write_text(text)
    path.chmod(mode)
    return path


def _key_case(tmp_path: Path, case: str) -> tuple[Path, str, str]:
    """(key file, KCV, interface) of one broken start-up case."""
    if case == "missing":
        return tmp_path / "no-such.key", BENCH_KEY_KCV, "virtual"
    if case == "malformed":
        return _key_copy(tmp_path, text="# operator key\nnot-a-key\n"), BENCH_KEY_KCV, "virtual"
    if case == "mode 0644":
        return _key_copy(tmp_path, 0o644), BENCH_KEY_KCV, "virtual"
    if case == "wrong KCV":
        return _key_copy(tmp_path), "000000", "virtual"
    assert case == "bench key off the bench"
    return _key_copy(tmp_path), BENCH_KEY_KCV, "socketcan"


KEY_CASES = {
    "missing": "operator key file not found",
    "malformed": "is not 32 hex characters",
    "mode 0644": "mode 0644 lets group or others read it",
    "wrong KCV": f"key check value {BENCH_KEY_KCV} differs from the configured 000000",
    "bench key off the bench": "this is the committed bench key",
}


@pytest.mark.parametrize("case", sorted(KEY_CASES))
def test_operator_key_start_up_errors_name_the_file(tmp_path, repo_root, case):
    key, kcv, interface = _key_case(tmp_path, case)
    channel = "vcan-attacks-none" if interface == "socketcan" else None
    path = _write_config(tmp_path, repo_root, key_file=str(key), kcv=kcv,
                         interface=interface, channel=channel)
    _, cfg = load_config(path)
    with pytest.raises(KeyFileError) as err:
        operator_key(cfg)
    assert str(err.value).startswith(f"{key}: ") and KEY_CASES[case] in str(err.value)
    assert "GIMBAL-HIL BENCH" not in str(err.value)  # never the key


def _controller(config: Path, *extra: str) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("gimbal-controller")
    return subprocess.run([str(exe), "run", "--config", str(config), *extra],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("case", sorted(KEY_CASES))
def test_controller_refuses_to_start_on_a_bad_key_and_opens_no_bus(tmp_path, repo_root, case):
    key, kcv, interface = _key_case(tmp_path, case)
    channel = "vcan-attacks-none" if interface == "socketcan" else None
    path = _write_config(tmp_path, repo_root, key_file=str(key), kcv=kcv,
                         interface=interface, channel=channel)
    done = _controller(path, "--duration", "0.01")
    assert done.returncode == 2, done.stderr
    errors = [line for line in done.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and f"{key}: " in errors[0] and KEY_CASES[case] in errors[0]
    # it stopped before the bus: no bus line, no bus log, no cycle, no statistics
    assert "event=bus" not in done.stderr and "event=state" not in done.stderr
    assert "event=operator_key" not in done.stderr
    assert not (tmp_path / "bus.log").exists()
    assert done.stdout == ""


def test_controller_starts_with_a_good_key_file(tmp_path, repo_root):
    """The control: the same configuration with the key in order runs and logs the bus
    (no emulator on its channel: the run ends in INIT, no drive answered, exit 4)."""
    key = _key_copy(tmp_path)
    path = _write_config(tmp_path, repo_root, key_file=str(key), kcv=BENCH_KEY_KCV)
    done = _controller(path, "--duration", "0.01")
    assert done.returncode == 4 and "ended in INIT" in done.stderr, done.stderr
    assert f"event=operator_key kcv={BENCH_KEY_KCV} bench=True" in done.stderr
    assert (tmp_path / "bus.log").stat().st_size > 0
    sent = int(done.stdout.split("frames_sent=")[1].split()[0])
    assert sent > 0  # (how many cycles ran depends on the machine's load: not asserted)


# ------------------------------------------------------------------ the tool


def _tool(root):
    spec = importlib.util.spec_from_file_location("attacker_tool", root / "tools" / "attacker.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_attacker_serve_answers_sync_with_a_forged_command_on_its_bus():
    """Own-process mode: the frames are queued before serve() starts, and serve() runs on a
    clock that moves 1 s per reading for 6.5 s, so it reads exactly six times and no timing
    matters; the forged commands carry the CRC of their cycle's implicit freshness."""
    ch = f"test-attacks-serve-{os.getpid()}-{next(_channels)}"
    victim = can.Bus(interface="virtual", channel=ch)
    attacker_bus = can.Bus(interface="virtual", channel=ch)
    try:
        attacker = Attacker(attacker_bus, [torque_hijack(3, 2, (0.0, 1000.0, -1000.0))])
        sync = frame_id("SYNC")
        for k in range(6):
            victim.send(can.Message(arbitration_id=sync, data=[k], is_extended_id=False))
        attacker.serve(6.5, now_s=count().__next__)
        got = []
        while (msg := victim.recv(timeout=0.0)) is not None:
            got.append(msg)
    finally:
        victim.shutdown()
        attacker_bus.shutdown()
    assert [r.cycle for r in attacker.sent] == [3, 4]
    assert [m.arbitration_id for m in got] == [frame_id("TORQUE_CMD")] * 2
    drive = Decoder()  # a drive following the bus: it takes them as genuine
    for k in range(5):
        drive.decode(can.Message(arbitration_id=sync, data=[k], is_extended_id=False))
        if k >= 3:
            result = drive.decode(got[k - 3])
            assert isinstance(result, Decoded), result
            assert result.sample.cycle == k
            assert result.sample.torque_nm == (0.0, 1000.0, -1000.0)


@pytest.mark.parametrize(
    "argv, kind",
    [
        (["disarm", "--at", "5"], atk.Forge),
        (["arm"], atk.Forge),
        (["clear-rearm"], atk.Forge),
        (["design", "--at", "5", "--design", "fl"], atk.Forge),
        (["setpoint", "--at", "5"], atk.Forge),
        (["swap-setpoint", "--from-cycle", "5"], atk.Forge),
        (["torque", "--start", "5"], ForgeEverySync),
        (["frame", "--at", "5", "--message", "CTRL_STATUS", "--signal", "CycleCount=5"],
         atk.Forge),
        (["replay", "--replay-at", "9"], ReplayOnce),
        (["replay", "--auth-command", "2", "--replay-at", "9"], ReplayOnce),
        (["silence"], SilenceProbe),
    ],
)
def test_tool_builds_each_attack(repo_root, argv, kind):
    tool = _tool(repo_root)
    parser = argparse.ArgumentParser()
    tool._add_subparsers(parser.add_subparsers(dest="command", required=True))
    attacks = tool.build_attacks(parser.parse_args(argv), tool.atk.Forger())
    assert len(attacks) == 1 and isinstance(attacks[0], kind)


def test_tool_runs_end_to_end_on_a_quiet_bus(repo_root, capsys):
    ch = f"test-attacks-tool-{os.getpid()}-{next(_channels)}"
    assert _tool(repo_root).main(["-i", "virtual", "-c", ch, "silence", "--duration", "0.05"]) == 0
    assert "controller ACTIVE 0 cycles" in capsys.readouterr().out
