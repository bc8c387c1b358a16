"""Controller-in-the-loop replay of a bus log, and the comparison of its output.

A log is cut into control cycles at the SYNC frames: cycle k is SYNC(k) and everything up
to the next SYNC.  Frames are classified by their DBC sender, never by timestamps or the
Rx/Tx flag (the controller's recorder restamps what it receives with the cycle's time):
frames sent by CTRL (SYNC, TORQUE_CMD, CTRL_STATUS, UDE_TELEMETRY) are the controller's
*outputs*; everything else (drives, IMU, operator, emulator truth) is *input*.  Inputs
recorded before the first SYNC belong to the first cycle.

The replay runs a real :class:`~controller.node.runtime.ControllerNode` in lockstep on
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
* Operator frames are authenticated (OPERATOR_AUTH): the replayed controller verifies
  them with the key that signed them (``key``: the bench key by default, as golden logs
  and bench runs use it; a vehicle log needs the vehicle key).
* What-if: another design (``design``: every verified operator command is taken as if it
  named that design; the frames themselves are replayed unchanged, their MAC intact) or
  other gains (``scenario``).  The inputs are the recorded ones, so this is an
  open-loop what-if: it shows what the changed controller would have commanded in the
  recorded situation; the plant does not react to it (for that, see
  :func:`closed_loop_whatif`, which drives the emulated plant with the log's vehicle
  motion and disturbances).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import can

from controller.enums import Design, LifecycleState, OperatorCommandKind
from controller.laws.design import make_law
from controller.laws.model import ZERO3
from controller.node.clock import LockstepClock
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorEvent, OperatorGate
from controller.node.runtime import ControllerNode
from controller.node.supervision_config import SupervisionConfig
from controller.spec.scenario import Scenario
from controller.wire.samples import (
    ControllerCounters,
    ControllerStatus,
    Identity,
    UdeTelemetry,
)
from controller.wire.secoc import AuthReject, OperatorKey
from controller.wire.specs import (
    CTRL_COUNTERS,
    CTRL_STATUS,
    DRIVE_NODES,
    IDENTITY,
    IDENTITY_CTRL,
    OPERATOR_AUTH,
    UDE_TELEMETRY,
    load_database,
)
from controller.wire.wire_hash import identity_key
from plant_emulator.bench.operator import bench_key
from plant_emulator.log_io import BusLog, LogError, LogFrame, frame_counter
from plant_emulator.replay.compare import Comparison, compare_cycles
from plant_emulator.replay.cycles import Cycle, split_cycles
from plant_emulator.replay.frames import DEFAULT_MESSAGES, _channels, decode_signals
from plant_emulator.replay.peer import ReplayPeer, _Collector


@dataclass(frozen=True)
class ReplayOptions:
    """scenario: the controller's model and gains (make_law); design: override of the
    recorded design (None: as recorded); messages: controller messages to compare;
    period_s: control period (None: the scenario's); max_cycles: replay only the first N
    recorded cycles; arm: arm at the first cycle (None: automatic, see module docstring);
    key: the operator key that signed the log's OPERATOR_AUTH frames (None: the bench key);
    supervision: the controller's supervision settings (None: the bench's, as run_hil);
    progress: called with (cycles done, cycles) every PROGRESS_EVERY_CYCLES cycles of a
    pass over the log (a replay makes one or two passes)."""

    scenario: Scenario
    design: Design | None = None
    messages: tuple[str, ...] = DEFAULT_MESSAGES
    period_s: float | None = None
    max_cycles: int | None = None
    arm: bool | None = None
    loop: LoopConfig | None = None
    key: OperatorKey | None = None
    supervision: SupervisionConfig | None = None
    progress: Callable[[int, int], None] | None = None


PROGRESS_EVERY_CYCLES = 100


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
        for f in c.output(CTRL_STATUS):
            sig = decode_signals(f.msg)
            if sig is not None and int(sig["ActiveDesign"]) in iter(Design):
                return Design(int(sig["ActiveDesign"])), f"CTRL_STATUS at {f.where}"
    for c in cycles:
        for f in c.inputs:
            sig = decode_signals(f.msg) if f.name == OPERATOR_AUTH else None
            if sig is not None and int(sig["Command"]) in (
                OperatorCommandKind.ARM, OperatorCommandKind.SELECT_DESIGN
            ) and int(sig["Design"]) in iter(Design):
                return Design(int(sig["Design"])), f"OPERATOR_AUTH at {f.where}"
    return None, ""


def _needs_arm(cycles: Sequence[Cycle]) -> int | None:
    """k of the first recorded ACTIVE status if no operator arm came before it, else None."""
    armed = False
    for c in cycles:
        for f in c.inputs:
            sig = decode_signals(f.msg) if f.name == OPERATOR_AUTH else None
            if sig is not None and int(sig["Command"]) == OperatorCommandKind.ARM:
                armed = True
        for f in c.output(CTRL_STATUS):
            sig = decode_signals(f.msg)
            if sig is not None and int(sig["LifecycleState"]) == LifecycleState.ACTIVE:
                return None if armed else c.k
    return None


class _DesignOverride(OperatorGate):
    """A gate whose verified events name ``design`` (the what-if of another design)."""

    def __init__(self, key: OperatorKey, design: Design) -> None:
        super().__init__(key)
        self._design = design

    def on_auth(self, data, sample, now_s, clock_ticks=None) -> OperatorEvent | AuthReject:
        event = super().on_auth(data, sample, now_s, clock_ticks)
        return replace(event, design=self._design) if isinstance(event, OperatorEvent) else event


def _seed_encoder(node: ControllerNode, seeds: dict[str, int]) -> None:
    """Advance the node's alive counters (through its public encoder) to the seeds."""
    dummies = {
        CTRL_STATUS: ControllerStatus(LifecycleState.INIT, Design.PD, 0, 0, 0),
        CTRL_COUNTERS: ControllerCounters(0, (0, 0, 0)),
        UDE_TELEMETRY: UdeTelemetry(ZERO3),
        IDENTITY_CTRL: Identity("CTRL", 0, 0, 0),
    }
    for name, n in seeds.items():
        for _ in range(n % 16):
            node.encoder.encode(dummies[name])


def _drive(
    node: ControllerNode,
    clock: LockstepClock,
    ks: Sequence[int],
    period_s: float,
    progress: Callable[[int, int], None] | None = None,
) -> None:
    """ControllerNode.run over the recorded cycle numbers (gaps are missed deadlines)."""
    prev = None
    for i, k in enumerate(ks):
        if progress is not None and i % PROGRESS_EVERY_CYCLES == 0:
            progress(i, len(ks))
        if prev is not None and k > prev + 1:
            node.stats.missed_deadlines += k - prev - 1
        prev = k
        clock.sleep_until(k * period_s)
        node.stats.record_lateness(0.0)
        try:
            node.run_cycle(k)
        except Exception:  # noqa: BLE001 - mirror ControllerNode.run
            node.cycle_failed(k)
    node.cycle = (ks[-1] + 1) if ks else 0
    if progress is not None:
        progress(len(ks), len(ks))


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
    inputs: dict[int, list[can.Message]] = {c.k: [f.msg for f in c.inputs] for c in cycles}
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


_SEEDED = (CTRL_STATUS, CTRL_COUNTERS, UDE_TELEMETRY, IDENTITY_CTRL)


def _is_segment(cycles: Sequence[Cycle]) -> bool:
    """A log cut from a longer run: the controller reports CTRL_STATUS (counter 0) in its
    very first cycle, so a log whose first cycle has none (or a later one) is a segment."""
    status = cycles[0].output(CTRL_STATUS) if cycles else []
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
    if first.output(CTRL_STATUS) or not replayed or replayed[0].k != first.k:
        return
    extra = replayed[0].output(CTRL_STATUS)
    if extra:
        replayed[0].outputs = [f for f in replayed[0].outputs if f.name != CTRL_STATUS]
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
        key = options.key or bench_key()
        gate = (
            _DesignOverride(key, options.design)
            if options.design is not None
            else OperatorGate(key)
        )
        supervision = options.supervision or SupervisionConfig.bench(
            scenario.control.torque_limit_nm, scenario.nominal
        )
        try:
            node = ControllerNode(
                ctrl_bus, laws, design, loop, clock, supervision=supervision, operator=gate,
                recorder=collector, peer_poll=peer.poll,
            )
            node.started_s = clock.now_s()
            _seed_encoder(node, seeds)
            arm_at = _needs_arm(cycles) if options.arm is None else (ks[0] if options.arm else None)
            if arm_at is not None:
                node.request(OperatorEvent(OperatorCommandKind.ARM, design, ZERO3, 0))
                # the recorded controller was ACTIVE: it had seen the drives' identities
                for axis_node in DRIVE_NODES.values():
                    node.identities[IDENTITY[axis_node]] = identity_key()
                # ... and no holding brake applied nor unreported (a segment may start
                # before the drives' next DRIVE_SAFETY)
                node.lifecycle.brake_applied[:] = [False, False, False]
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
            _drive(node, clock, ks, period, options.progress)
            if shutdown is not None:
                clock.sleep_until(shutdown.k * period)
                node.cycle = shutdown.k
                node.shutdown()
                if shutdown.has_final_status:
                    node.final_status()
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
        return load_database().get_message_by_frame_id(msg.arbitration_id).name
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
