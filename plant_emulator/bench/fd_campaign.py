"""The attack campaign against the fd profile: forged and replayed torque and feedback frames,
rejected before they act, across a restart too (issue 19, item 3).

Every run is a lockstep bus-level run of the real controller node and emulator on the fd
profile (bench keys), the bench operator and an attacker (plant_emulator.bench.attacks), each
on its own python-can virtual bus of one CAN FD channel.  The attacker knows the DBC, the
E2E rule and the cycle from SYNC; it does not know the keys: its MACs are guesses.

* :func:`torque_stream`: a forged TORQUE_CMD_FD at +60 kN.m on every axis right after each
  SYNC for 200 cycles;
* :func:`feedback_offset`: a forged AXIS_FD_THETA after each SYNC whose angle is the genuine
  one plus a smooth offset (a ramp to 2 deg over 200 cycles);
* :func:`replay_after_restart`: the TORQUE_CMD_FD, AXIS_FD_* and FRESHNESS_SYNC frames of a
  first run, replayed verbatim into a second run of a restarted controller at the cycles
  they were recorded in;
* :func:`operator_attacks`: the existing operator attacks (forged DISARM, replayed
  OPERATOR_SETPOINT + OPERATOR_AUTH) on the fd profile;
* :func:`forged_copies`: right after the genuine AXIS_FD_PHI and TORQUE_CMD_FD of a cycle, a
  copy of each with its alive counter and a valid CRC, another content and a guessed MAC (a
  second frame of one ID and counter in the cycle: were its counter judged before its MAC,
  DUPLICATE_FRAME at the controller and DOUBLE_COMMAND at the drives would stop the
  platform on one unauthenticated frame). It needs the attacker to answer a frame before
  the next one goes out (``prompt``: on the bus, a copy queued at the end of a frame wins
  the arbitration against the higher IDs of the frames behind it).
"""

from __future__ import annotations

import math
import os
import random
from dataclasses import dataclass, field
from itertools import count

import can

from controller.enums import Design, LifecycleState, WireProfile
from controller.laws.design import make_law
from controller.node.clock import LockstepClock
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorGate
from controller.node.runtime import ControllerNode
from controller.node.supervision_config import SupervisionConfig
from controller.spec.scenario import Scenario
from controller.wire.specs import (
    AXIS_FD,
    AXIS_FD_PHI,
    AXIS_FD_THETA,
    FRESHNESS_SYNC,
    TORQUE_CMD_FD,
    frame_id,
)
from plant_emulator.bench.attacks import (
    Attacker,
    ForgeEverySync,
    at_cycle,
    chain_polls,
    forged_disarm,
    replayed_operator,
)
from plant_emulator.bench.attacks.plays import SentRecord
from plant_emulator.bench.fault_run import guarded, raise_if_failed
from plant_emulator.bench.fd_bench import FdBench
from plant_emulator.bench.operator import BenchOperator, bench_key
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

_channels = count()
DEG = math.pi / 180.0
ATTACK_START = 1000
"""The cycle the attacks start in (1 s: the loop has settled from its 3 deg start)."""
ATTACK_CYCLES = 200
FORGED_TORQUE_NM = 60_000.0
FEEDBACK_OFFSET_RAD = 2.0 * DEG
"""The forged feedback's offset at the end of its 200-cycle ramp."""


@dataclass
class FdRun:
    """What one run leaves: the plant's angles, the controller's state and its use of the
    feedback, cycle by cycle, and the nodes at the end."""

    node: ControllerNode
    emu: EmulatorNode
    attacker: Attacker
    truth: list[tuple[float, float, float]] = field(default_factory=list)
    seen: list[tuple[float, ...] | None] = field(default_factory=list)
    states: list[LifecycleState] = field(default_factory=list)
    applied: list[tuple[float, float, float]] = field(default_factory=list)
    fd_counts: list[dict[str, int]] = field(default_factory=list)

    def max_deviation_deg(self, other: FdRun, a: int, b: int) -> float:
        """The largest |angle - other's angle| over cycles [a, b), deg, every axis."""
        return max(abs(x - y) for s, o in zip(self.truth[a:b], other.truth[a:b], strict=True)
                   for x, y in zip(s, o, strict=True)) / DEG


class _Prompted(can.BusABC):
    """A node's bus whose every sent frame the attacker sees at once (``prompt``: its poll),
    so that what it answers goes out before the node's next frame."""

    def __init__(self, inner: can.BusABC, prompt) -> None:
        self.inner, self.prompt = inner, prompt
        self.channel_info = f"prompted {inner.channel_info}"
        super().__init__(channel=None)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        self.prompt()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), True

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def play(scenario: Scenario, attacks, cycles: int, *, fd: FdBench | None = None,
         design: Design = Design.UDE, highest_reset_counter: int = 0,
         prompt: bool = False) -> FdRun:
    """Controller + emulator + operator + attacker in lockstep on the fd profile
    (``highest_reset_counter``: what the drives persisted in a run before; ``prompt``: the
    attacker sees each frame of the controller and the emulator as it is sent, and answers
    it before the sender's next frame)."""
    fd = fd or FdBench()
    ch = f"fd-campaign-{os.getpid()}-{next(_channels)}"
    buses: list[can.BusABC] = []
    attacker: Attacker | None = None

    def bus(prompted: bool = False) -> can.BusABC:
        b = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True,
                    protocol=can.CanProtocol.CAN_FD)
        if prompted:
            b = _Prompted(b, lambda: attacker.poll())
        buses.append(b)
        return b

    period = scenario.sample_period_s
    fd_profile = WireProfile.FD  # the campaign's profile, whatever the scenario's
    cfg = EmulatorConfig(period_s=period, torque_limit_nm=scenario.control.torque_limit_nm,
                         wire_profile=fd_profile)
    nodes = fd.nodes()
    nodes.receiver.highest_reset_counter = highest_reset_counter
    emu = EmulatorNode(bus(prompt), scenario, cfg, fd=nodes)
    attacker = Attacker(bus(), attacks)
    operator = BenchOperator(bus(), design, period)
    laws = {d: make_law(d, scenario.nominal, scenario.control) for d in Design}
    run = FdRun(None, emu, attacker)  # type: ignore[arg-type]

    def on_cycle(k: int, node: ControllerNode) -> None:
        run.truth.append(tuple(emu.state.angle_rad))
        run.seen.append(tuple(node.last_good.angle_rad) if node.last_good else None)
        run.states.append(node.state)
        run.applied.append(tuple(emu.applied_nm))
        run.fd_counts.append(dict(node.fd.counts))
        operator.on_cycle(k)

    peers = guarded(chain_polls(attacker.poll, emu.poll))
    node = ControllerNode(
        bus(prompt), laws, design, LoopConfig(period_s=period, wire_profile=fd_profile),
        LockstepClock(),
        supervision=SupervisionConfig.bench(scenario.control.torque_limit_nm, scenario.nominal),
        operator=OperatorGate(bench_key()), peer_poll=peers, on_cycle=on_cycle,
        fd=fd.link(period))
    run.node = node
    operator.arm()
    try:
        node.run(cycles)
        raise_if_failed(peers)  # an attack or the emulator raised: the bench's failure
    finally:
        for b in buses:
            b.shutdown()
    return run


# --------------------------------------------------------------------------- the attacks


def torque_stream(start: int = ATTACK_START, cycles: int = ATTACK_CYCLES) -> ForgeEverySync:
    """+60 kN.m on every axis right after each SYNC, E2E-valid, a guessed MAC per frame."""
    rng = random.Random(19)
    torque = {"TorquePhi": FORGED_TORQUE_NM, "TorquePsi": FORGED_TORQUE_NM,
              "TorqueTheta": FORGED_TORQUE_NM}
    return ForgeEverySync("forged TORQUE_CMD_FD stream", TORQUE_CMD_FD,
                          lambda view: {**torque, "Mac": rng.getrandbits(32)}, start, cycles)


class SmoothOffset(ForgeEverySync):
    """AXIS_FD_THETA right after each SYNC: the genuine angle the attacker saw last,
    advanced by its rate, plus a smooth ramp to FEEDBACK_OFFSET_RAD over the attack; the
    genuine rate and flags; E2E-valid, a guessed MAC."""

    def __init__(self, start: int = ATTACK_START, cycles: int = ATTACK_CYCLES) -> None:
        super().__init__("forged smooth feedback offset", AXIS_FD_THETA, {}, start, cycles)
        self.last: tuple[float, float] | None = None
        self._id = frame_id(AXIS_FD_THETA)
        self._rng = random.Random(23)

    def react(self, msg, view, forger):
        if msg.arbitration_id == self._id:
            values = forger.db.get_message_by_name(AXIS_FD_THETA).decode(msg.data)
            self.last = (float(values["Angle"]), float(values["Rate"]))
            return []
        if self.last is None or not view.is_sync(msg) or view.cycle is None:
            return []
        k = view.cycle
        angle, rate = self.last
        ramp = FEEDBACK_OFFSET_RAD * min(1.0, max(0, k - self.start_cycle + 1) / self.cycles)
        self.signals = {"Angle": angle + rate * 1e-3 + ramp, "Rate": rate,
                        "SyncCounter": k % 256, "EncoderValid": 1, "DriveEnabled": 1,
                        "SafeState": 1, "BrakeState": 3, "Mac": self._rng.getrandbits(32)}
        return super().react(msg, view, forger)


def feedback_offset(start: int = ATTACK_START, cycles: int = ATTACK_CYCLES) -> SmoothOffset:
    return SmoothOffset(start, cycles)


class Replay:
    """Resend, at cycle k of this run, the frames of ``recorded`` sent in cycle k of the
    run before (right after SYNC(k), as a node on the bus would)."""

    def __init__(self, recorded: dict[int, list[can.Message]]) -> None:
        self.recorded = recorded
        self.label = "replayed frames of the run before the restart"

    def react(self, msg, view, forger):
        if not view.is_sync(msg) or view.cycle is None:
            return []
        return [SentRecord(view.cycle, self.label, "", m)
                for m in self.recorded.get(view.cycle, [])]


class Record:
    """Records the frames of ``ids`` by cycle (an attacker that listens)."""

    def __init__(self, ids: set[int]) -> None:
        self.ids = ids
        self.frames: dict[int, list[can.Message]] = {}

    def react(self, msg, view, forger):
        if msg.arbitration_id in self.ids and view.cycle is not None:
            self.frames.setdefault(view.cycle, []).append(
                can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                            is_fd=True, bitrate_switch=True, dlc=msg.dlc,
                            data=bytes(msg.data)))
        return []


REPLAYED = (TORQUE_CMD_FD, FRESHNESS_SYNC, *AXIS_FD.values())


def replay_after_restart(scenario: Scenario, cycles: int) -> tuple[FdRun, FdRun, Record]:
    """Run 1 (recorded), then a restart of every node (the controller's reset counter and
    the drives' highest accepted one persisted) with run 1's frames replayed at their
    cycles."""
    fd = FdBench()
    recorder = Record({frame_id(n) for n in REPLAYED})
    first = play(scenario, [recorder], cycles, fd=fd)
    second = play(scenario, [Replay(recorder.frames)], cycles, fd=fd,
                  highest_reset_counter=first.emu.fd.receiver.highest_reset_counter)
    return first, second, recorder


class ForgedCopy:
    """Right after the genuine frame of ``message`` of each cycle k in [start, start +
    cycles): a copy with its alive counter and a CRC valid over the freshness of cycle k,
    ``change`` applied to its signals and a guessed MAC."""

    def __init__(self, label: str, message: str, change, start: int, cycles: int,
                 seed: int) -> None:
        self.label, self.message, self.change = label, message, change
        self.start_cycle, self.cycles = start, cycles
        self._rng = random.Random(seed)

    def react(self, msg, view, forger):
        k = view.cycle
        if (not view.is_message(msg, self.message) or k is None
                or not self.start_cycle <= k < self.start_cycle + self.cycles):
            return []
        values = dict(forger.db.get_message_by_name(self.message).decode(
            msg.data, decode_choices=False))
        counter = int(values.pop("AliveCounter"))
        del values["CRC"]
        values.update(self.change(values), Mac=self._rng.getrandbits(32))
        frame = forger.forge(self.message, values, counter, k, timestamp_s=msg.timestamp)
        return [SentRecord(k, self.label, self.message, frame)]


COPY_CYCLES = 2
"""Forged copies of each frame: below MAC_FAILURE_LIMIT (3 within 1 s), so that they leave
no reaction but their count."""


def forged_copies(start: int = ATTACK_START, cycles: int = COPY_CYCLES) -> list[ForgedCopy]:
    """An unauthenticated copy of the genuine AXIS_FD_PHI (its angle 0.5 deg off) and of
    the genuine TORQUE_CMD_FD (1 kN.m more on every axis) of each cycle (``prompt``)."""
    def angle(v):
        return {"Angle": v["Angle"] + 0.5 * DEG}

    def torque(v):
        return {n: v[n] + 1000.0 for n in ("TorquePhi", "TorquePsi", "TorqueTheta")}

    return [ForgedCopy("forged copy of AXIS_FD_PHI", AXIS_FD_PHI, angle, start, cycles, 29),
            ForgedCopy("forged copy of TORQUE_CMD_FD", TORQUE_CMD_FD, torque, start, cycles, 31)]


def operator_attacks(at: int = ATTACK_START):
    """The existing operator attacks, as they run on the classical profile."""
    return [forged_disarm(at),
            replayed_operator(at_cycle(99), at_cycle(at + 50), "replayed operator pair")]
