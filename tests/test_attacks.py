"""The attacks of issue 9, played by plant_emulator.bench.attacks on a lockstep virtual bus.

Every test marked ``succeeds_on_v1`` DEMONSTRATES AN ATTACK THAT SUCCEEDS against today's
wire contract (v1: OPERATOR_CMD with only an E2E CRC, TORQUE_CMD from any sender, no operator
heartbeat, no protocol identity).  They are the evidence of the issue; when the v2 contract
lands, each is to be inverted (rejected or detected, with the cycle of detection).  The cycle
at which each attack took effect is asserted, so the numbers in the report are these tests'.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import count

import can
import pytest

from controller.clock import LockstepClock
from controller.codec import (
    ControllerFault,
    Encoder,
    OperatorCommand,
    RejectReason,
    frame_id,
    frame_ids_sent_by,
    load_database,
)
from controller.enums import Design, LifecycleState
from controller.intrusion import SentLedger, Verdict
from controller.laws.design import make_law
from controller.loop_config import LoopConfig
from controller.runtime import ControllerNode
from plant_emulator.bench.attacks import (
    Attacker,
    DbcSkewProxy,
    ForgeOnce,
    ReplayOnce,
    SilenceProbe,
    at_cycle,
    chain_polls,
    differing_messages,
    forged_arm_from_ready,
    forged_clear_and_rearm,
    forged_design_switch,
    forged_disarm,
    forged_setpoint,
    skewed_database,
    torque_hijack,
)
from plant_emulator.bench.harness import MemoryRecorder
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

_channels = count()
DEG = math.pi / 180.0


class _LedgerBus(can.BusABC):
    """The controller's bus with the sent-frame ledger in front of the runtime: every frame
    sent is recorded, every frame received is judged (today's runtime drops its own IDs
    unjudged; this shows what the ledger sees on the same bus)."""

    def __init__(self, inner: can.BusABC, cycle_ref: list[int]) -> None:
        self.inner, self.cycle_ref = inner, cycle_ref
        self.ledger = SentLedger(frame_ids_sent_by("CTRL"))
        self.foreign: list[tuple[int, int]] = []  # (cycle, frame ID)
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)
        self.ledger.record(msg.arbitration_id, msg.data)

    def _recv_internal(self, timeout):
        msg = self.inner.recv(timeout)
        if msg is not None and not msg.is_extended_id:
            if self.ledger.observe(msg.arbitration_id, msg.data) is Verdict.FOREIGN:
                self.foreign.append((self.cycle_ref[0], msg.arbitration_id))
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
    setpoints: list[tuple[float, float, float]] = field(default_factory=list)
    torques: list[tuple[float, float, float]] = field(default_factory=list)
    truth: list[tuple[float, float, float]] = field(default_factory=list)  # plant, rad
    seen: list[tuple[float, float, float]] = field(default_factory=list)  # controller, rad
    foreign: list[tuple[int, int]] = field(default_factory=list)

    def first(self, k0: int, pred: Callable[[int], bool]) -> int:
        """First cycle k >= k0 with pred(k)."""
        return next(k for k in range(k0, len(self.states)) if pred(k))


def _play(paper, attacks, cycles, *, arm=True, design=Design.UDE,
          outage: tuple[int, int] | None = None, skew=None, ledger=False,
          operator_script=()) -> Run:
    """Controller + emulator + attacker in lockstep; `outage` = cycles [a, b) in which the
    drives are not answering (a real fault); `skew`: a DBC the emulator looks built from;
    `operator_script`: frames of the genuine operator (on v1 a genuine frame and a forged one
    are the same bytes, so the script is played by the same Attacker class)."""
    ch = f"test-attacks-{os.getpid()}-{next(_channels)}"
    buses = []

    def bus(channel=ch):
        b = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        buses.append(b)
        return b

    cycle_ref = [0]
    ctrl_bus = bus()
    if ledger:
        ctrl_bus = _LedgerBus(ctrl_bus, cycle_ref)
    attacker = Attacker(bus(), attacks)
    genuine = Attacker(bus(), list(operator_script))
    if skew is None:
        emu = EmulatorNode(bus(), paper, EmulatorConfig())
        emu_poll = emu.poll
    else:
        far = f"{ch}-far"
        emu = EmulatorNode(bus(far), paper, EmulatorConfig())
        proxy = DbcSkewProxy(bus(), bus(far), skew, far_poll=emu.poll)
        emu_poll = proxy.poll

    def drives():
        if outage is not None and outage[0] <= cycle_ref[0] < outage[1]:
            return False
        return emu_poll()

    laws = {d: make_law(d, paper.nominal, paper.control) for d in Design}
    run = Run(None, emu, attacker)  # type: ignore[arg-type]

    def on_cycle(k, node):
        run.states.append(node.state)
        run.designs.append(node.design)
        run.setpoints.append(tuple(node.setpoint_rad))
        run.torques.append(tuple(node.last_torque_nm))
        run.truth.append(tuple(emu.state.angle_rad))
        run.seen.append(tuple(node.last_good.angle_rad) if node.last_good else (0.0,) * 3)
        cycle_ref[0] = k + 1

    peers = chain_polls(genuine.poll, attacker.poll, drives)
    node = ControllerNode(ctrl_bus, laws, design, LoopConfig(), LockstepClock(),
                          recorder=MemoryRecorder(), peer_poll=peers, on_cycle=on_cycle)
    run.node = node
    operator = bus()
    if arm:  # the genuine operator arms once at t = 0, then says nothing more (v1 allows it)
        operator.send(Encoder().encode(OperatorCommand(
            arm=True, disarm=False, clear_faults=False, design=design,
            setpoint_rad=(0.0, 0.0, 0.0)), timestamp_s=0.0).message)
    try:
        node.run(cycles)
    finally:
        for b in [ctrl_bus, *buses]:
            b.shutdown()
    if ledger:
        run.foreign = ctrl_bus.foreign
    return run


def _sent_cycle(run: Run, label: str) -> int:
    cycles = [r.cycle for r in run.attacker.sent if r.label == label]
    assert cycles, f"the attack {label!r} never fired"
    return cycles[0]


def _max_abs_deg(run: Run, axis: int, a: int, b: int) -> float:
    return max(abs(t[axis]) for t in run.truth[a:b]) / DEG


# ------------------------------------------------------------------ operator forgeries


@pytest.mark.succeeds_on_v1
def test_v1_forged_disarm_drops_the_loop(paper):
    run = _play(paper, [forged_disarm(at=500)], 1500)
    k = _sent_cycle(run, "forged disarm")
    assert k == 500
    assert run.states[499] is LifecycleState.ACTIVE
    assert run.first(500, lambda j: run.states[j] is LifecycleState.READY) == 500  # same cycle
    assert all(s is LifecycleState.READY for s in run.states[500:])
    assert all(t == (0.0, 0.0, 0.0) for t in run.torques[500:])
    # the platform drifts under the disturbance: degrees within a second, from ~0.02 deg
    assert _max_abs_deg(run, 0, 400, 500) < 0.1
    assert _max_abs_deg(run, 0, 500, 1500) > 10.0


@pytest.mark.succeeds_on_v1
def test_v1_forged_arm_from_ready_steps_the_torque(paper):
    run = _play(paper, [forged_arm_from_ready(from_cycle=400)], 700, arm=False)
    assert all(s is LifecycleState.READY for s in run.states[1:400])
    assert _sent_cycle(run, "forged arm from READY") == 400
    assert run.states[400] is LifecycleState.ACTIVE
    assert max(abs(v) for v in run.torques[399]) == 0.0
    assert max(abs(v) for v in run.torques[400]) >= 50_000.0  # near the 60 kN.m limit


@pytest.mark.succeeds_on_v1
def test_v1_forged_clear_faults_and_rearm_after_a_real_fault(paper):
    run = _play(paper, [forged_clear_and_rearm()], 400, outage=(200, 210))
    fault = run.first(200, lambda j: run.states[j] is LifecycleState.FAULT)
    assert fault == 203  # FEEDBACK_TIMEOUT after max_hold_cycles = 3 held cycles
    sent = _sent_cycle(run, "forged clear faults + re-arm")
    rearmed = run.first(fault, lambda j: run.states[j] is LifecycleState.ACTIVE)
    assert (sent, rearmed) == (210, 211)
    assert rearmed - fault == 8
    assert all(s is LifecycleState.ACTIVE for s in run.states[rearmed:])
    assert run.node.faults == ControllerFault(0)


@pytest.mark.succeeds_on_v1
def test_v1_forged_design_switch_without_leaving_active(paper):
    run = _play(paper, [forged_design_switch(at=500, design=Design.PD)], 800)
    assert _sent_cycle(run, "forged design switch while ACTIVE") == 500
    assert run.designs[499] is Design.UDE and run.designs[500] is Design.PD
    assert all(s is LifecycleState.ACTIVE for s in run.states[1:])  # READY never shows
    assert all(d is Design.PD for d in run.designs[500:])


@pytest.mark.succeeds_on_v1
def test_v1_forged_setpoint_past_gimbal_lock(paper):
    attack = forged_setpoint(at=300, setpoint_rad=(0.0, 1.6383, 0.0))  # the DBC maximum
    run = _play(paper, [attack], 2300)
    assert _sent_cycle(run, "forged setpoint") == 300
    assert run.setpoints[300][1] == pytest.approx(1.6383)
    assert 1.6383 > math.pi / 2  # 93.9 deg: beyond the inner gimbal's lock at 90 deg
    past = run.first(300, lambda j: run.truth[j][1] > math.pi / 2)
    assert run.states[past] is LifecycleState.ACTIVE
    assert past - 300 < 2000


# ------------------------------------------------------------------ torque path


@pytest.mark.succeeds_on_v1
def test_v1_forged_torque_after_sync_is_applied_and_unseen_by_the_controller(paper):
    run = _play(paper, [torque_hijack(300, 200, (0.0, 40_000.0, 40_000.0))], 600, ledger=True)
    assert _sent_cycle(run, "forged TORQUE_CMD after SYNC") == 300
    # the drives took the forged command first and rejected every genuine one of 200 cycles
    assert run.emu.decoder.rejection_counts[RejectReason.COUNTER_REPEATED] == 200
    assert run.emu.stats.late_commands == 0
    # the controller stays ACTIVE and latches no fault
    assert all(s is LifecycleState.ACTIVE for s in run.states[1:])
    assert run.node.faults & ~ControllerFault.TORQUE_SATURATED == 0
    assert _max_abs_deg(run, 1, 300, 600) > 15.0 and _max_abs_deg(run, 2, 300, 600) > 15.0
    # what the sent-frame ledger (controller.intrusion) sees on the same bus: the first
    # forged frame, in its cycle, and one per forged cycle, nothing else
    assert run.foreign[0] == (300, frame_id("TORQUE_CMD"))
    assert len(run.foreign) == 200 and {f for _, f in run.foreign} == {frame_id("TORQUE_CMD")}


def test_ledger_sees_nothing_foreign_without_attack(paper):
    run = _play(paper, [], 300, ledger=True)
    assert run.foreign == []


# ------------------------------------------------------------------ operator liveness


@pytest.mark.succeeds_on_v1
def test_v1_silent_operator_leaves_the_loop_active(paper):
    probe = SilenceProbe()
    run = _play(paper, [probe], 3000)
    assert probe.last_operator_cycle is None  # the one arm frame came before SYNC(0)
    assert all(s is LifecycleState.ACTIVE for s in run.states[1:])
    assert probe.active_cycles_without_operator() >= 2900  # 3 s without a word: ACTIVE


@pytest.mark.succeeds_on_v1
def test_v1_replayed_operator_frame_is_accepted(paper):
    """The operator disarms at 200 and re-arms at 300; the attacker recorded the disarm and
    replays it verbatim at 500: v1 has no freshness beyond the 4-bit alive counter, and the
    replayed counter reads as a gap of 14 lost frames."""
    script = [
        ForgeOnce("operator disarm", "OPERATOR_CMD", {"Disarm": 1, "Design": 2}, at_cycle(200)),
        ForgeOnce("operator arm", "OPERATOR_CMD", {"Arm": 1, "Design": 2}, at_cycle(300)),
    ]
    replay = ReplayOnce("replayed disarm", "OPERATOR_CMD", capture=at_cycle(150),
                        replay=at_cycle(500))
    run = _play(paper, [replay], 600, operator_script=script)
    assert replay.captured is not None and replay.captured.data[5] == 0  # setpoints 0
    assert run.states[250] is LifecycleState.READY and run.states[400] is LifecycleState.ACTIVE
    assert _sent_cycle(run, "replayed disarm") == 500
    assert run.states[499] is LifecycleState.ACTIVE and run.states[500] is LifecycleState.READY


# ------------------------------------------------------------------ protocol identity


@pytest.mark.succeeds_on_v1
def test_v1_node_from_another_dbc_version_runs_unnoticed(paper):
    skew = skewed_database(
        [("(1.5e-06,0) [-3.141594|3.141594]", "(3e-06,0) [-3.141594|3.141594]")] * 3
        + [('VERSION "gimbal-hil 1"', 'VERSION "gimbal-hil 1-angle3e-6"')])
    assert differing_messages(skew, skew) == frozenset()
    assert differing_messages(load_database(), skew) == {
        "AXIS_FB_PHI", "AXIS_FB_PSI", "AXIS_FB_THETA"}
    run = _play(paper, [], 1000, skew=skew)
    assert all(s is LifecycleState.ACTIVE for s in run.states[1:])
    assert run.node.faults & ~ControllerFault.TORQUE_SATURATED == 0
    # the controller reads half of every true angle (3 deg at cycle 0 looks like 1.5 deg)
    for k in (0, 100, 500, 999):
        for axis in range(3):
            assert run.seen[k][axis] == pytest.approx(run.truth[k][axis] / 2, abs=3e-6)
    assert run.truth[0][0] / DEG == pytest.approx(3.0)
    # its loop settles the angle it sees: the true error is twice the one it believes in
    assert _max_abs_deg(run, 0, 500, 1000) == pytest.approx(
        2 * max(abs(v[0]) for v in run.seen[500:1000]) / DEG, rel=0.01)


# ------------------------------------------------------------------ the tool


def _tool(root):
    spec = importlib.util.spec_from_file_location("attacker_tool", root / "tools" / "attacker.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_attacker_serve_answers_sync_with_a_forged_command_on_its_bus():
    """Own-process mode: the frames are queued before serve() starts, so no timing matters."""
    ch = f"test-attacks-serve-{os.getpid()}-{next(_channels)}"
    victim = can.Bus(interface="virtual", channel=ch)
    attacker_bus = can.Bus(interface="virtual", channel=ch)
    try:
        attacker = Attacker(attacker_bus, [torque_hijack(3, 2, (0.0, 1000.0, -1000.0))])
        sync = frame_id("SYNC")
        for k in range(6):
            victim.send(can.Message(arbitration_id=sync, data=[k], is_extended_id=False))
        attacker.serve(0.3)
        got = []
        while (msg := victim.recv(timeout=0.0)) is not None:
            got.append(msg)
    finally:
        victim.shutdown()
        attacker_bus.shutdown()
    assert [r.cycle for r in attacker.sent] == [3, 4]
    assert [m.arbitration_id for m in got] == [frame_id("TORQUE_CMD")] * 2
    decoded = [load_database().decode_message(m.arbitration_id, m.data) for m in got]
    assert [d["AliveCounter"] for d in decoded] == [3, 4]
    assert decoded[0]["TorquePsi"] == 1000.0 and decoded[0]["TorqueTheta"] == -1000.0


@pytest.mark.parametrize(
    "argv, kind",
    [
        (["disarm", "--at", "5"], ForgeOnce),
        (["arm"], ForgeOnce),
        (["clear-rearm"], ForgeOnce),
        (["design", "--at", "5", "--design", "fl"], ForgeOnce),
        (["setpoint", "--at", "5"], ForgeOnce),
        (["replay", "--replay-at", "9"], ReplayOnce),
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
