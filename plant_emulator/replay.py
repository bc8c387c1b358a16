"""Controller-in-the-loop replay of a bus log, and the comparison of its output.

A log is cut into control cycles at the SYNC frames: cycle k is SYNC(k) and everything up
to the next SYNC.  Frames are classified by their DBC sender, never by timestamps or the
Rx/Tx flag (the controller's recorder restamps what it receives with the cycle's time):
frames sent by CTRL (SYNC, TORQUE_CMD, CTRL_STATUS, UDE_TELEMETRY) are the controller's
*outputs*; everything else (drives, IMU, operator, emulator truth) is *input*.  Inputs
recorded before the first SYNC belong to the first cycle.

The replay runs a real :class:`~controller.runtime.ControllerNode` in lockstep on
python-can's virtual bus.  Its ``peer_poll`` is a :class:`ReplayPeer`: when the controller
sends SYNC(k), the peer puts the recorded input frames of cycle k on the bus, byte for
byte, in their recorded order, exactly as the emulator answers in ``run_hil``.  The
controller's recorder collects what it sends; both frame lists are cut into cycles the
same way and compared message by message, signal by signal (decoded through the DBC).

Fidelity and its limits:

* A lockstep log replays exactly (the controller logs every input it accepted, in the
  order it handled them; frames it left on the bus at the end of a cycle are handled -
  and logged - in the next one, which the replay reproduces).  A real-time log replays
  exactly as long as the recorder saw what the controller saw.  Frames the controller
  *rejected* (bad CRC, out of range) are not in its logs, so a cycle whose behaviour
  depended on a rejection cannot be reproduced from such a log.
* Cycle numbers are the SYNC counter unwrapped (mod 256; a gap between SYNC timestamps of
  more than 256 periods is resolved from the timestamps); the first CTRL_STATUS's 24-bit
  CycleCount fixes the absolute cycle, so a log segment gets its true k.
* Segments: the E2E alive counters of CTRL_STATUS / UDE_TELEMETRY are seeded from the
  first recorded frame of each and the overrun count from the first CTRL_STATUS, and a
  controller that is ACTIVE in the log without an operator arm frame before it (a log
  segment, or ``gimbal-controller --arm``) is armed at the first cycle.  What cannot be
  resynced is the law's internal state (UDE integrator, previous error): a segment's
  torques converge to the recorded ones only after the law's transient.
* What-if: another design (``design``: every recorded OPERATOR_CMD is re-encoded with
  it) or other gains (``scenario``).  The inputs are the recorded ones, so this is an
  open-loop what-if: it shows what the changed controller would have commanded in the
  recorded situation; the plant does not react to it (for that, see
  :func:`closed_loop_whatif`, which drives the emulated plant with the log's vehicle
  motion and disturbances).
"""

from __future__ import annotations

import itertools
import math
import os
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import can

from controller import codec
from controller.clock import LockstepClock
from controller.codec import (
    ControllerFault,
    ControllerStatus,
    Decoder,
    OperatorCommand,
    Rejection,
    TorqueCommand,
    UdeTelemetry,
    make_frame,
)
from controller.enums import Design, LifecycleState
from controller.laws.design import make_law
from controller.loop_config import LoopConfig
from controller.model import ZERO3
from controller.runtime import ControllerNode
from controller.scenario import Scenario
from plant_emulator.log_io import BusLog, LogError, LogFrame, frame_counter

CTRL = "CTRL"
DEFAULT_MESSAGES = (codec.TORQUE_CMD, codec.CTRL_STATUS, codec.UDE_TELEMETRY)
_SYNC_ID = codec.frame_id(codec.SYNC)
_channels = itertools.count()


def controller_messages() -> tuple[str, ...]:
    """Names of the messages the controller (DBC node CTRL) sends."""
    return tuple(m.name for m in codec.load_database().messages if CTRL in m.senders)


def is_controller_frame(name: str) -> bool:
    """True for a message the DBC says the controller sends (an output of the cycle)."""
    return name in _ctrl_names()


@lru_cache(maxsize=1)
def _ctrl_names() -> frozenset[str]:
    return frozenset(controller_messages())


def decode_signals(msg: can.Message) -> dict[str, Any] | None:
    """Physical signal values of a frame through the DBC (None if it does not decode)."""
    try:
        definition = codec.load_database().get_message_by_frame_id(msg.arbitration_id)
        return dict(definition.decode(bytes(msg.data), decode_choices=False, scaling=True))
    except Exception:  # noqa: BLE001 - undecodable bytes are reported, not raised
        return None


# --------------------------------------------------------------------------- cycles


@dataclass
class Cycle:
    """One control cycle of a log: SYNC(k), the inputs and the controller's outputs."""

    k: int
    sync: LogFrame
    inputs: list[LogFrame] = field(default_factory=list)
    outputs: list[LogFrame] = field(default_factory=list)

    def output(self, name: str) -> list[LogFrame]:
        return [f for f in self.outputs if f.name == name]

    @property
    def complete(self) -> bool:
        """A whole cycle has its TORQUE_CMD (a crash or a cut may lose it)."""
        return any(f.name == codec.TORQUE_CMD for f in self.outputs)

    @property
    def looks_like_shutdown(self) -> bool:
        """ControllerNode.shutdown(): SYNC + a zero TORQUE_CMD, nothing read."""
        if self.inputs or [f.name for f in self.outputs] != [codec.TORQUE_CMD]:
            return False
        sig = decode_signals(self.outputs[0].msg) or {}
        return all(sig.get(f"Torque{a}") == 0 for a in ("Phi", "Psi", "Theta"))


@dataclass
class CycleSplit:
    cycles: list[Cycle]
    notes: list[str] = field(default_factory=list)


def split_cycles(frames: Sequence[LogFrame], period_s: float | None = None) -> CycleSplit:
    """Cut frames into cycles at SYNC (see the module docstring)."""
    cycles: list[Cycle] = []
    notes: list[str] = []
    early_inputs: list[LogFrame] = []
    early_outputs = 0
    prev_counter = prev_ts = None
    for f in frames:
        if f.name == codec.SYNC:
            counter = int(f.msg.data[0]) if f.msg.data else 0
            if not cycles:
                k = counter
            else:
                delta = (counter - prev_counter) % 256 or 256
                if period_s and prev_ts is not None and f.msg.timestamp >= prev_ts:
                    estimate = (f.msg.timestamp - prev_ts) / period_s
                    if estimate > delta + 128:
                        delta += 256 * round((estimate - delta) / 256)
                k = cycles[-1].k + delta
            prev_counter, prev_ts = counter, f.msg.timestamp
            cycles.append(Cycle(k, f, inputs=early_inputs if not cycles else []))
            early_inputs = []
        elif not cycles:
            if is_controller_frame(f.name):
                early_outputs += 1
            else:
                early_inputs.append(f)
        elif is_controller_frame(f.name):
            cycles[-1].outputs.append(f)
        else:
            cycles[-1].inputs.append(f)
    if early_outputs:
        notes.append(f"{early_outputs} controller frame(s) before the first SYNC ignored")
    _absolute_cycles(cycles, notes)
    return CycleSplit(cycles, notes)


def _absolute_cycles(cycles: list[Cycle], notes: list[str]) -> None:
    """Shift k so the first CTRL_STATUS's CycleCount is its cycle's k."""
    for c in cycles:
        status = c.output(codec.CTRL_STATUS)
        if not status:
            continue
        sig = decode_signals(status[0].msg)
        if sig is None:
            return
        count = int(sig["CycleCount"])
        if count % 256 != c.k % 256:
            notes.append(
                f"CTRL_STATUS at {status[0].where} counts cycle {count}, its SYNC "
                f"counter is {c.k % 256}: cycle numbers from SYNC only"
            )
            return
        shift = count - c.k
        if shift:
            for cc in cycles:
                cc.k += shift
        return


# --------------------------------------------------------------------------- the peer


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


# --------------------------------------------------------------------------- comparison


@dataclass(frozen=True, slots=True)
class Divergence:
    """One signal (or a whole frame) that differs between recording and replay."""

    cycle: int
    t_s: float
    message: str
    signal: str
    recorded: Any
    replayed: Any
    unit: str = ""
    where: str = ""  # line / frame of the recorded frame

    def describe(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        loc = f" [{self.where}]" if self.where else ""
        return (
            f"cycle {self.cycle} (t = {self.t_s:.3f} s) {self.message}.{self.signal}: "
            f"recorded {_fmt(self.message, self.signal, self.recorded)}{unit}, replayed "
            f"{_fmt(self.message, self.signal, self.replayed)}{unit}{loc}"
        )


@dataclass
class SignalSummary:
    """What-if statistics of one signal over all compared frames."""

    message: str
    signal: str
    unit: str
    frames: int = 0
    differing: int = 0
    first_cycle: int | None = None
    max_abs_diff: float = 0.0
    max_at_cycle: int | None = None


def _fmt(message: str, signal: str, value: Any) -> str:
    if value is None:
        return "absent"
    if isinstance(value, str):
        return value
    choices = _choices(message, signal)
    if choices and int(value) in choices:
        return f"{choices[int(value)]} ({int(value)})"
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value)) if signal in ("CRC", "AliveCounter") else f"{value:g}"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _choices(message: str, signal: str) -> dict[int, str]:
    try:
        sig = codec.load_database().get_message_by_name(message).get_signal_by_name(signal)
    except KeyError:
        return {}
    return {int(k): str(v) for k, v in (sig.choices or {}).items()}


def _signal_order(message: str) -> list[tuple[str, str]]:
    """(signal, unit) of a message, CRC last (a changed payload always changes the CRC)."""
    definition = codec.load_database().get_message_by_name(message)
    sigs = [(s.name, s.unit or "") for s in definition.signals]
    return [s for s in sigs if s[0] != "CRC"] + [s for s in sigs if s[0] == "CRC"]


@dataclass
class Comparison:
    messages: tuple[str, ...]
    divergences: list[Divergence] = field(default_factory=list)
    divergent_frames: int = 0
    compared: Counter[str] = field(default_factory=Counter)
    summary: dict[tuple[str, str], SignalSummary] = field(default_factory=dict)

    @property
    def identical(self) -> bool:
        return not self.divergences

    @property
    def first(self) -> Divergence | None:
        return self.divergences[0] if self.divergences else None


def compare_cycles(
    recorded: Sequence[Cycle], replayed: Sequence[Cycle], messages: Sequence[str], period_s: float
) -> Comparison:
    """Compare the controller frames of the recorded cycles with the replayed ones."""
    result = Comparison(tuple(messages))
    by_k = {c.k: c for c in replayed}
    for rec in recorded:
        rep = by_k.get(rec.k)
        t = rec.k * period_s
        for name in messages:
            a = rec.output(name) if name != codec.SYNC else [rec.sync]
            b = (rep.output(name) if name != codec.SYNC else [rep.sync]) if rep else []
            for j in range(max(len(a), len(b))):
                fa = a[j] if j < len(a) else None
                fb = b[j] if j < len(b) else None
                result.compared[name] += 1
                diffs = _compare_frames(name, fa, fb, rec.k, t, result)
                if diffs:
                    result.divergent_frames += 1
                    result.divergences.extend(diffs)
    return result


def _compare_frames(
    name: str, fa: LogFrame | None, fb: LogFrame | None, k: int, t: float, result: Comparison
) -> list[Divergence]:
    where = fa.where if fa is not None else ""
    if fa is None or fb is None:
        return [
            Divergence(
                k,
                t,
                name,
                "(frame)",
                "present" if fa else None,
                "present" if fb else None,
                "",
                where,
            )
        ]
    sa, sb = decode_signals(fa.msg), decode_signals(fb.msg)
    if sa is None or sb is None:
        ha, hb = bytes(fa.msg.data).hex(" ").upper(), bytes(fb.msg.data).hex(" ").upper()
        if ha == hb:
            return []
        return [Divergence(k, t, name, "(payload)", ha, hb, "", where)]
    out: list[Divergence] = []
    for signal, unit in _signal_order(name):
        va, vb = sa.get(signal), sb.get(signal)
        s = result.summary.setdefault((name, signal), SignalSummary(name, signal, unit))
        s.frames += 1
        if va == vb:
            continue
        s.differing += 1
        if s.first_cycle is None:
            s.first_cycle = k
        try:
            d = abs(float(va) - float(vb))
        except (TypeError, ValueError):
            d = math.inf
        if d > s.max_abs_diff:
            s.max_abs_diff, s.max_at_cycle = d, k
        out.append(Divergence(k, t, name, signal, va, vb, unit, where))
    if not out and bytes(fa.msg.data) != bytes(fb.msg.data):
        out.append(
            Divergence(
                k,
                t,
                name,
                "(payload)",
                bytes(fa.msg.data).hex(" ").upper(),
                bytes(fb.msg.data).hex(" ").upper(),
                "",
                where,
            )
        )
    return out


# --------------------------------------------------------------------------- the replay


@dataclass(frozen=True)
class ReplayOptions:
    """scenario: the controller's model and gains (make_law); design: override of the
    recorded design (None: as recorded); messages: controller messages to compare;
    period_s: control period (None: the scenario's); max_cycles: replay only the first N
    recorded cycles; arm: arm at the first cycle (None: automatic, see module docstring)."""

    scenario: Scenario
    design: Design | None = None
    messages: tuple[str, ...] = DEFAULT_MESSAGES
    period_s: float | None = None
    max_cycles: int | None = None
    arm: bool | None = None
    loop: LoopConfig | None = None


@dataclass
class ReplayResult:
    log: BusLog
    design: Design
    design_source: str
    recorded_design: Design | None
    period_s: float
    cycles: list[Cycle]  # the recorded cycles that were replayed (shutdown included)
    replayed: list[Cycle]
    comparison: Comparison
    notes: list[str]
    frames: list[can.Message]  # everything the replayed controller sent and received

    @property
    def identical(self) -> bool:
        return self.comparison.identical

    @property
    def first_k(self) -> int:
        return self.cycles[0].k if self.cycles else 0

    @property
    def last_k(self) -> int:
        return self.cycles[-1].k if self.cycles else 0


def _recorded_design(cycles: Sequence[Cycle]) -> tuple[Design | None, str]:
    for c in cycles:
        for f in c.output(codec.CTRL_STATUS):
            sig = decode_signals(f.msg)
            if sig is not None and int(sig["ActiveDesign"]) in iter(Design):
                return Design(int(sig["ActiveDesign"])), f"CTRL_STATUS at {f.where}"
    for c in cycles:
        for f in c.inputs:
            if f.name == codec.OPERATOR_CMD:
                sig = decode_signals(f.msg)
                if sig is not None and int(sig["Design"]) in iter(Design):
                    return Design(int(sig["Design"])), f"OPERATOR_CMD at {f.where}"
    return None, ""


def _needs_arm(cycles: Sequence[Cycle]) -> int | None:
    """k of the first recorded ACTIVE status if no operator arm came before it, else None."""
    armed = False
    for c in cycles:
        for f in c.inputs:
            if f.name == codec.OPERATOR_CMD:
                sig = decode_signals(f.msg)
                if sig is not None and sig.get("Arm"):
                    armed = True
        for f in c.output(codec.CTRL_STATUS):
            sig = decode_signals(f.msg)
            if sig is not None and int(sig["LifecycleState"]) == LifecycleState.ACTIVE:
                return None if armed else c.k
    return None


def _rewrite_design(msg: can.Message, design: Design) -> can.Message:
    """The OPERATOR_CMD frame with its Design replaced (same alive counter, new CRC)."""
    result = Decoder().decode(msg)
    if isinstance(result, Rejection) or not isinstance(result.sample, OperatorCommand):
        return msg
    sample = replace(result.sample, design=design)
    counter = frame_counter(msg) or 0
    new = make_frame(sample, counter, timestamp_s=msg.timestamp).message
    new.channel = msg.channel
    return new


def _seed_encoder(node: ControllerNode, seeds: dict[str, int]) -> None:
    """Advance the node's alive counters (through its public encoder) to the seeds."""
    dummies = {
        codec.CTRL_STATUS: ControllerStatus(LifecycleState.INIT, Design.PD, 0, 0, 0),
        codec.UDE_TELEMETRY: UdeTelemetry(ZERO3),
    }
    for name, n in seeds.items():
        for _ in range(n % 16):
            node.encoder.encode(dummies[name])


def _initial_overruns(cycles: Sequence[Cycle]) -> int:
    """missed_deadlines before the first replayed cycle, so OverrunCount matches."""
    prev = None
    skips = 0
    for c in cycles:
        if prev is not None:
            skips += c.k - prev - 1
        prev = c.k
        for f in c.output(codec.CTRL_STATUS):
            sig = decode_signals(f.msg)
            if sig is not None:
                return max(0, int(sig["OverrunCount"]) - skips)
    return cycles[0].k if cycles else 0


def _drive(node: ControllerNode, clock: LockstepClock, ks: Sequence[int], period_s: float) -> None:
    """ControllerNode.run over the recorded cycle numbers (gaps are missed deadlines)."""
    prev = None
    for k in ks:
        if prev is not None and k > prev + 1:
            node.stats.missed_deadlines += k - prev - 1
        prev = k
        clock.sleep_until(k * period_s)
        node.stats.lateness_s.append(0.0)
        try:
            node.run_cycle(k)
        except Exception:  # noqa: BLE001 - mirror ControllerNode.run
            node._fault(ControllerFault.INTERNAL_ERROR)
            node._send(TorqueCommand(counter=k % 256, torque_nm=ZERO3))
    node.cycle = (ks[-1] + 1) if ks else 0


def replay_controller(log: BusLog, options: ReplayOptions) -> ReplayResult:
    """Drive a ControllerNode with the log's inputs; compare its output with the log's."""
    scenario = options.scenario
    period = options.period_s or scenario.sample_period_s
    split = split_cycles(log.frames, period)
    notes = list(split.notes)
    cycles = split.cycles
    if not cycles:
        raise LogError(f"{log.path}: no SYNC frame: nothing to replay")
    _check_period(cycles, period, notes)
    shutdown = None
    if len(cycles) > 1 and cycles[-1].looks_like_shutdown:
        shutdown = cycles.pop()
    if cycles and not cycles[-1].complete:
        # cut by a crash or a signal in the middle of its cycle
        dropped = cycles.pop()
        notes.append(
            f"cycle {dropped.k} is incomplete (no TORQUE_CMD recorded after its SYNC "
            f"at {dropped.sync.where}: the run was interrupted): not replayed"
        )
    if options.max_cycles is not None and len(cycles) > options.max_cycles:
        cycles = cycles[: options.max_cycles]
        shutdown = None
    if not cycles:
        raise LogError(f"{log.path}: no complete control cycle to replay")

    recorded_design, source = _recorded_design(cycles)
    if options.design is not None:
        design, design_source = options.design, "override"
    elif recorded_design is not None:
        design, design_source = recorded_design, source
    else:
        design, design_source = Design.UDE, "default (nothing in the log says)"
    inputs: dict[int, list[can.Message]] = {}
    for c in cycles:
        msgs = [f.msg for f in c.inputs]
        if options.design is not None:
            msgs = [
                _rewrite_design(m, design)
                if m.arbitration_id == codec.frame_id(codec.OPERATOR_CMD)
                else m
                for m in msgs
            ]
        inputs[c.k] = msgs
    run = _Pass(options, period, design, cycles, shutdown, inputs)
    seeds = _first_counters(cycles)
    replayed = run.once(seeds, notes)
    adjusted = _counter_offsets(cycles, replayed, seeds)
    if adjusted != seeds:  # the replay sent a frame more or less before the first recorded
        replayed = run.once(adjusted, [])
    run_cycles = cycles + ([shutdown] if shutdown else [])
    _drop_startup_status(cycles[0], replayed, notes)
    comparison = compare_cycles(run_cycles, replayed, options.messages, period)
    return ReplayResult(
        log,
        design,
        design_source,
        recorded_design,
        period,
        run_cycles,
        replayed,
        comparison,
        notes,
        run.frames,
    )


_SEEDED = (codec.CTRL_STATUS, codec.UDE_TELEMETRY)


def _is_segment(cycles: Sequence[Cycle]) -> bool:
    """A log cut from a longer run: the controller reports CTRL_STATUS (counter 0) in its
    very first cycle, so a log whose first cycle has none (or a later one) is a segment."""
    status = cycles[0].output(codec.CTRL_STATUS) if cycles else []
    return not status or (frame_counter(status[0].msg) or 0) != 0


def _first_counters(cycles: Sequence[Cycle]) -> dict[str, int]:
    """Alive counter of the first recorded frame of each seeded message."""
    seeds: dict[str, int] = {}
    for name in _SEEDED:
        first = next((f for c in cycles for f in c.output(name)), None)
        if first is not None:
            seeds[name] = frame_counter(first.msg) or 0
    return seeds


def _counter_offsets(
    cycles: Sequence[Cycle], replayed: Sequence[Cycle], seeds: dict[str, int]
) -> dict[str, int]:
    """Seeds corrected so the replay's frame at the first recorded one's cycle matches."""
    by_k = {c.k: c for c in replayed}
    out = dict(seeds)
    for name in seeds:
        rec = next(((c.k, f) for c in cycles for f in c.output(name)), None)
        if rec is None or rec[0] not in by_k or not by_k[rec[0]].output(name):
            continue
        a = frame_counter(rec[1].msg) or 0
        b = frame_counter(by_k[rec[0]].output(name)[0].msg) or 0
        out[name] = (seeds[name] + a - b) % 16
    return out


def _drop_startup_status(first: Cycle, replayed: Sequence[Cycle], notes: list[str]) -> None:
    """A controller started mid-run reports its state at once (event-triggered status);
    the recorded one had nothing new to report: that first-cycle frame is not compared."""
    if first.output(codec.CTRL_STATUS) or not replayed or replayed[0].k != first.k:
        return
    extra = replayed[0].output(codec.CTRL_STATUS)
    if extra:
        replayed[0].outputs = [f for f in replayed[0].outputs if f.name != codec.CTRL_STATUS]
        notes.append(
            f"the replay's start-up CTRL_STATUS at cycle {first.k} (none recorded "
            f"there: a log segment) is not compared"
        )


class _Pass:
    """One run of a fresh ControllerNode over the recorded cycles."""

    def __init__(
        self,
        options: ReplayOptions,
        period: float,
        design: Design,
        cycles: list[Cycle],
        shutdown: Cycle | None,
        inputs: dict[int, list[can.Message]],
    ) -> None:
        self.options, self.period, self.design = options, period, design
        self.cycles, self.shutdown, self.inputs = cycles, shutdown, inputs
        self.frames: list[can.Message] = []

    def once(self, seeds: dict[str, int], notes: list[str]) -> list[Cycle]:
        options, period, design, cycles = self.options, self.period, self.design, self.cycles
        shutdown = self.shutdown
        scenario = options.scenario
        ks = [c.k for c in cycles]
        order = ks + ([shutdown.k] if shutdown else [])
        laws = {d: make_law(d, scenario.nominal, scenario.control) for d in Design}
        loop = options.loop or LoopConfig(period_s=period, input_deadline_s=0.6 * period)
        channel = f"gimbal-replay-{os.getpid()}-{next(_channels)}"
        ctrl_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        peer_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        collector = _Collector()
        clock = LockstepClock(start_s=ks[0] * period)
        peer = ReplayPeer(peer_bus, {k: list(v) for k, v in self.inputs.items()}, order)
        try:
            node = ControllerNode(
                ctrl_bus, laws, design, loop, clock, recorder=collector, peer_poll=peer.poll
            )
            _seed_encoder(node, seeds)
            node.stats.missed_deadlines = _initial_overruns(cycles)
            arm_at = _needs_arm(cycles) if options.arm is None else (ks[0] if options.arm else None)
            if arm_at is not None:
                node.pending_ops.append(
                    OperatorCommand(
                        arm=True,
                        disarm=False,
                        clear_faults=False,
                        design=design,
                        setpoint_rad=ZERO3,
                    )
                )
                if options.arm is None:
                    notes.append(
                        f"the recorded controller is ACTIVE at cycle {arm_at} without "
                        f"an operator arm frame before it (gimbal-controller --arm, "
                        f"or a log segment): armed at cycle {ks[0]}"
                    )
            if _is_segment(cycles):
                notes.append(
                    f"the log starts at cycle {ks[0]}, not 0: alive counters and the "
                    f"overrun count are resynced, the law's state is not (a UDE "
                    f"transient is expected; PD and FL have no state)"
                )
            _drive(node, clock, ks, period)
            if shutdown is not None:
                clock.sleep_until(shutdown.k * period)
                node.cycle = shutdown.k
                node.shutdown()
        finally:
            ctrl_bus.shutdown()
            peer_bus.shutdown()
        if peer.unexpected_syncs:
            notes.append(f"{peer.unexpected_syncs} SYNC(s) of the replay matched no recorded cycle")
        self.frames = collector.frames
        frames = [LogFrame(m, _name(m), i, None) for i, m in enumerate(collector.frames)]
        replayed = split_cycles(frames, period).cycles
        # the replay's SYNCs carry the recorded ks (mod 256); its CTRL_STATUS fixes them
        offset = ks[0] - replayed[0].k if replayed else 0
        for c in replayed:
            c.k += offset
        return replayed


def _name(msg: can.Message) -> str:
    try:
        return codec.load_database().get_message_by_frame_id(msg.arbitration_id).name
    except KeyError:
        return f"0x{msg.arbitration_id:03X}"


def _check_period(cycles: Sequence[Cycle], period: float, notes: list[str]) -> None:
    spans = [
        (b.sync.msg.timestamp - a.sync.msg.timestamp) / (b.k - a.k)
        for a, b in itertools.pairwise(cycles[:200])
        if b.k > a.k
    ]
    if len(spans) < 3:
        return
    spans.sort()
    median = spans[len(spans) // 2]
    if median > 0 and abs(median / period - 1.0) > 0.2:
        notes.append(
            f"SYNC frames are {median * 1e3:.3g} ms apart in the log, the replay "
            f"period is {period * 1e3:.3g} ms (--period?)"
        )


# --------------------------------------------------------------------------- closed loop


@dataclass
class ClosedLoopResult:
    design: Design
    comparison: Comparison
    frames: list[can.Message]
    peak_angle_deg: tuple[float, float, float]
    recorded_peak_angle_deg: tuple[float, float, float]
    cycles: int


def closed_loop_whatif(
    log: BusLog, options: ReplayOptions, run: Callable[..., Any] | None = None
) -> ClosedLoopResult:
    """The changed controller against the emulated plant driven by the log's recorded
    vehicle motion and disturbances (plant replay), compared with the recording."""
    from plant_emulator.exo_replay import ReplayedExogenous
    from plant_emulator.harness import run_hil

    run = run or run_hil
    scenario = options.scenario
    period = options.period_s or scenario.sample_period_s
    recorded = split_cycles(log.frames, period).cycles
    if recorded and recorded[-1].looks_like_shutdown:
        recorded = recorded[:-1]
    if options.max_cycles is not None:
        recorded = recorded[: options.max_cycles]
    if not recorded:
        raise LogError(f"{log.path}: no control cycle to compare with")
    rec_design, _ = _recorded_design(recorded)
    design = next((d for d in (options.design, rec_design) if d is not None), Design.UDE)
    exo = ReplayedExogenous.from_log(log, period_s=period)
    loop = options.loop or LoopConfig(period_s=period, input_deadline_s=0.6 * period)
    result = run(scenario, design, loop=loop, cycles=recorded[-1].k + 1, exo=exo)
    frames = [LogFrame(m, _name(m), i, None) for i, m in enumerate(result.frames)]
    replayed = split_cycles(frames, period).cycles
    comparison = compare_cycles(recorded, replayed, options.messages, period)
    return ClosedLoopResult(
        design,
        comparison,
        result.frames,
        _peak_angles(replayed),
        _peak_angles(recorded),
        len(recorded),
    )


def _peak_angles(cycles: Sequence[Cycle]) -> tuple[float, float, float]:
    """max |encoder angle| (deg) per axis over the second half of the cycles (after the
    initial transient, like the paper's steady-state window)."""
    peak = [0.0, 0.0, 0.0]
    names = (codec.AXIS_FB_PHI, codec.AXIS_FB_PSI, codec.AXIS_FB_THETA)
    for c in cycles[len(cycles) // 2 :]:
        for f in c.inputs:
            if f.name in names:
                sig = decode_signals(f.msg)
                if sig is not None:
                    i = names.index(f.name)
                    peak[i] = max(peak[i], abs(math.degrees(float(sig["Angle"]))))
    return (peak[0], peak[1], peak[2])


# --------------------------------------------------------------------------- live replay


def select_frames(
    log: BusLog, *, senders: Iterable[str] | None = None, messages: Iterable[str] | None = None
) -> list[can.Message]:
    """The log's frames sent by the given DBC nodes and/or with the given names (what
    python-can's player cannot filter by)."""
    db = codec.load_database()
    nodes = set(senders) if senders else None
    names = set(messages) if messages else None
    known_nodes = {n.name for n in db.nodes}
    if nodes and not nodes <= known_nodes:
        raise LogError(
            f"unknown DBC node(s) {sorted(nodes - known_nodes)}; the DBC has {sorted(known_nodes)}"
        )
    known_names = {m.name for m in db.messages}
    if names and not names <= known_names:
        raise LogError(f"unknown message(s) {sorted(names - known_names)}")
    out = []
    for f in log.frames:
        definition = db.get_message_by_name(f.name)
        if nodes is not None and not nodes & set(definition.senders):
            continue
        if names is not None and f.name not in names:
            continue
        out.append(f.msg)
    return out


def play_live(
    frames: Sequence[can.Message],
    bus: can.BusABC,
    *,
    timestamps: bool = True,
    gap_s: float = 0.0001,
) -> int:
    """Send frames onto a bus at their recorded timing (python-can's MessageSync);
    returns the number sent."""
    sent = 0
    for msg in can.MessageSync(frames, timestamps=timestamps, gap=gap_s):
        out = can.Message(
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame,
            dlc=msg.dlc,
            data=msg.data,
        )
        bus.send(out)
        sent += 1
    return sent
