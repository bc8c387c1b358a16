"""One-process HIL run: the controller and the emulator on one in-process CAN bus.

Lockstep (default): one thread; the controller's input wait lets the emulator process
the bus (peer_poll), so the run is as fast as possible and bit-identical every time.
Real time: the same single thread, with the controller's cycle on wall-clock deadlines
(a cooperative HIL: two Python threads would hand the GIL over every 5 ms and miss
every 1 ms deadline). For a controller and an emulator in separate processes use
`gimbal-controller` and `gimbal-emulator` on a cross-process bus.
Every frame the controller sees (all of the bus) is recorded in memory and, with
`log_path`, in a python-can log file whose format follows the extension.  A streaming run
(``stream=``: `gimbal-hil run`, `compare`) keeps neither the frames nor the trace: the
frames go only to the log file (and are counted), the trace only into the stream's bounded
summaries, so its memory is flat in the run's duration.

The bus is any python-can interface that connects buses within one process: "inproc"
(default: plant_emulator.bench.inproc_bus, no copy of a frame) or "virtual" (python-can's,
a deep copy per frame and bus); both give the same frames.  The operator's bus sends its
arm frame and heartbeats and reads nothing: its acceptance filter passes no frame of the
run (RECEIVE_NOTHING; on "inproc" none is even queued for it).  The trace is built from
the samples the two nodes decoded during the run (their sample_sink hooks), in bus
order, as they come: no frame is decoded twice, no sample is kept.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can

from controller.deploy.rt_setup import SlackCollector, restore_gc, setup_gc
from controller.enums import Design, LifecycleState, WireProfile
from controller.errors import ConfigError
from controller.laws.design import make_law
from controller.node.clock import LockstepClock, RealtimeClock
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorGate
from controller.node.runtime import ControllerNode, CycleStats
from controller.node.stabilization import InertialSetup
from controller.node.supervision_config import SupervisionConfig
from controller.spec.scenario import Scenario
from controller.wire.fd_keys import check_fd_link
from controller.wire.samples import PointingSetpoint
from controller.wire.schedule import cycle_schedule
from plant_emulator.bench import fault_run
from plant_emulator.bench.bus_trace import StreamingTrace, TraceBuilder
from plant_emulator.bench.fd_bench import FdBench
from plant_emulator.bench.inertial_metrics import InertialMetrics, InertialScore
from plant_emulator.bench.inproc_bus import InProcessBus
from plant_emulator.bench.operator import BenchOperator, Command, bench_key, hold_at_engage
from plant_emulator.bench.reference import Trace
from plant_emulator.bench.truth_file import TruthWriter
from plant_emulator.faults import FaultPlan
from plant_emulator.log_io import LogError, open_writer
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode, EmulatorStats

_channel_ids = itertools.count()
# sleep() overshoots by up to ~0.6 ms here (p99): sleep until this long before a deadline,
# then spin
REALTIME_SPIN_S = 0.0006
# A real-time run without stream= keeps every frame in memory (RunResult.frames: ~5.5
# tracked objects a cycle), so the automatic collector's full collections grow with the
# run: 11.8 ms at 0.5 s of a 1 kHz run, an OVERRUN (torque held for more than
# max_hold_cycles) and FAULT in every 10 s run measured. As the vehicle's configuration
# does (configs/vehicle-can0.toml): freeze what set-up made, automatic collection off,
# generation 0 in the slack of every REALTIME_GC_EVERY_CYCLES-th cycle; restored after
# the run.
REALTIME_GC_EVERY_CYCLES = 100
PROGRESS_EVERY_CYCLES = 100
"""run_hil's progress callback comes every this many cycles (0.1 s of a 1 kHz run)."""
DEFAULT_INTERFACE = "inproc"
"""The python-can interface of run_hil's bus ("virtual" works the same, slower)."""
RECEIVE_NOTHING = [{"can_id": 0, "can_mask": 0x1FFFFFFF, "extended": True}]
"""An acceptance filter that passes no frame of the run (only the extended ID 0, and the
gimbal's frames are all standard): the bench operator's console reads nothing, so on an
``inproc`` bus no frame is even queued for it."""


class MemoryRecorder(can.Listener):
    """Keeps every frame in a list (keep=False: only counts them) and forwards it to an
    optional python-can writer.

    The bus channel is dropped from recorded frames, so that a lockstep run's log is
    byte-identical from run to run (.log, .csv, .asc: log_io writes the lockstep ASC header
    with the virtual time origin; .blf: its header renders that origin in local time).
    """

    def __init__(self, writer: can.Listener | None = None, *, keep: bool = True) -> None:
        self.frames: list[can.Message] = []
        self.writer = writer
        self.keep = keep
        self.count = 0

    def on_message_received(self, msg: can.Message) -> None:
        if msg.channel is not None:
            # the virtual channel's name is per process; logs must not depend on it
            msg = can.Message(
                timestamp=msg.timestamp,
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                is_fd=msg.is_fd,
                bitrate_switch=msg.bitrate_switch,
                dlc=msg.dlc,
                data=msg.data,
                is_rx=msg.is_rx,
            )
        self.count += 1
        if self.keep:
            self.frames.append(msg)
        if self.writer is not None:
            self.writer(msg)

    __call__ = on_message_received  # the nodes call their recorder per frame: one call

    def stop(self) -> None:
        if self.writer is not None:
            self.writer.stop()
            self.writer = None


@dataclass
class RunResult:
    """Outcome of one HIL run.  A streaming run (run_hil's stream=) has no trace (None) and
    no frames (an empty list): its figures are in `stream`, `frames_logged` counts its
    frames."""

    design: Design
    trace: Trace | None
    controller: CycleStats
    emulator: EmulatorStats
    final_state: LifecycleState
    fault_bits: int
    frames: list[can.Message]
    faults: dict[str, int] = field(default_factory=dict)  # frames affected per fault
    drives: dict[str, dict] = field(default_factory=dict)  # per axis: state, fault bits
    # the controller's plausibility checks: the largest measured/threshold ratio of each
    # (normal operation keeps them below 1: controller.node.supervisor)
    margins: dict[str, float] = field(default_factory=dict)
    frames_logged: int = 0  # every frame of the bus, kept or not
    stream: StreamingTrace | None = None
    # the platform's inertial error (run_hil's inertial_from_s), or None
    inertial: InertialMetrics | None = None


def _open_bus(interface: str, channel: str, can_filters=None, fd: bool = False) -> can.BusABC:
    """One node's bus on `channel`.  "inproc" without its python-can entry point (an
    editable install made before pyproject.toml declared it: `make venv` reinstalls) is
    the same class, opened directly."""
    if interface == "inproc" and interface not in can.VALID_INTERFACES:
        return InProcessBus(channel=channel, can_filters=can_filters)
    extra = {"protocol": can.CanProtocol.CAN_FD} if fd and interface == "virtual" else {}
    return can.Bus(
        interface=interface, channel=channel, preserve_timestamps=True, can_filters=can_filters,
        **extra,
    )


def run_hil(
    scenario: Scenario,
    design: Design,
    *,
    loop: LoopConfig | None = None,
    emulator: EmulatorConfig | None = None,
    realtime: bool = False,
    log_path: Path | None = None,
    cycles: int | None = None,
    exo=None,
    should_stop: Callable[[], bool] | None = None,
    supervision: SupervisionConfig | None = None,
    interface: str = DEFAULT_INTERFACE,
    faults: FaultPlan | None = None,
    stream: StreamingTrace | None = None,
    progress: Callable[[int], None] | None = None,
    inertial_from_s: float | None = None,
    truth_path: Path | None = None,
    fd: FdBench | None = None,
    operator_commands: Mapping[int, Command] | None = None,
    count_frames: bool = True,
    pointing: PointingSetpoint | None = None,
    arm: bool = True,
) -> RunResult:
    """Run `design` against the emulated plant for `cycles` (default: the scenario's);
    should_stop (polled every cycle) ends it early, cleanly (result.controller.stopped).
    interface: the python-can interface of the in-process bus ("inproc" or "virtual").
    faults: injected at the emulator, on the controller's sends, and as process kills
    (see bench.fault_run). inertial_from_s: score the platform's inertial error over
    [inertial_from_s, end] (result.inertial; bench.inertial_metrics). truth_path:
    write the emulator's true state of every cycle there (bench.truth_file), as it goes.
    stream: None keeps every frame (RunResult.frames) and the whole trace (.trace), as
    the tests and the golden logs need; a StreamingTrace keeps neither (see the module).
    progress: called with the cycles done every PROGRESS_EVERY_CYCLES cycles.
    fd: the fd profile's keys and reset counter (bench.fd_bench.FdBench) for a scenario
    whose [bus] wire_profile is fd (default: a new FdBench, the bench keys); the profile is
    the configuration's alone, an fd given to a classical one is refused (ConfigError).
    operator_commands: authenticated operator commands sent at the end of given cycles
    (cycle -> (command, its Design field): a SELECT_MODE's field is the mode's number; a
    third element, a POINTING_SETPOINT the console sends from then on).
    pointing: the console's POINTING_SETPOINT on the inertial profile (default: hold the
    attitude at engagement, in the frame the scenario's controller holds). arm False: the
    console sends no ARM before the first cycle (the node stays READY until an ARM of
    operator_commands).
    count_frames False: a streaming run without a log file gives the node no recorder at
    all (frames_logged 0): no received frame is copied and restamped only to be counted
    (a campaign run: 3.5 copies a cycle)."""
    profile = scenario.wire_profile
    if fd is None and profile is WireProfile.FD:
        fd = FdBench()
    loop = loop or LoopConfig(period_s=scenario.sample_period_s, wire_profile=profile)
    emulator = emulator or EmulatorConfig(
        period_s=loop.period_s, torque_limit_nm=scenario.control.torque_limit_nm,
        wire_profile=profile,
    )
    cycles = scenario.cycles if cycles is None else cycles
    check_fd_link(loop.wire_profile, fd, "bench")  # before any bus is opened
    channel = f"gimbal-hil-{os.getpid()}-{next(_channel_ids)}"
    laws = {d: make_law(d, scenario.nominal, scenario.control) for d in Design}
    truth_writer = TruthWriter(truth_path) if truth_path is not None else None  # may refuse
    writer = (
        open_writer(log_path, lockstep=not realtime, flush_period_s=loop.period_s)
        if log_path is not None
        else None
    )
    recorder = MemoryRecorder(writer, keep=stream is None)
    score = None if inertial_from_s is None else InertialScore(
        inertial_from_s, earth_fixed=scenario.control.inertial.ground_fixed)
    is_fd = loop.wire_profile is WireProfile.FD  # the fd profile: CAN FD buses
    ctrl_bus = _open_bus(interface, channel, fd=is_fd)
    emu_bus = _open_bus(interface, channel, fd=is_fd)
    op_bus = _open_bus(interface, channel, RECEIVE_NOTHING, fd=is_fd)
    faults = faults or FaultPlan()
    clock = RealtimeClock(spin_s=REALTIME_SPIN_S) if realtime else LockstepClock()
    try:  # a plant it cannot build (a recorded motion file it refuses): nothing left open
        emu = EmulatorNode(
            emu_bus, scenario, emulator, exo=exo, clock=clock if realtime else None,
            faults=faults, fd=fd.nodes() if fd is not None else None,
        )
        _check_recorded_span(emu.integrator.exo, (cycles - 1) * loop.period_s)
    except BaseException:
        _close(recorder, truth_writer, (ctrl_bus, emu_bus, op_bus))
        raise
    ctrl_side = fault_run.controller_bus(ctrl_bus, faults, loop.period_s, clock)
    peer_poll = fault_run.emulator_poll(emu, clock, faults)
    if pointing is None:  # the console asks for the frame the controller holds
        pointing = hold_at_engage(scenario.control.inertial.ref_frame)
    operator = BenchOperator(op_bus, design, loop.period_s, profile=loop.wire_profile,
                             pointing=pointing, commands=operator_commands)
    trace = stream if stream is not None else TraceBuilder()  # fed in bus order
    trace.hold_feedback = cycle_schedule(loop.wire_profile).staggered
    emu.sample_sink = trace.add
    emu.truth_sink = _fan_out([s for s in (truth_writer, score) if s is not None])
    if truth_writer is None and score is not None:  # the score reads its window alone
        emu.frames.truth_from_s = score.window_start_s
    on_cycle = _on_cycle(operator, realtime, progress)
    if realtime:
        setup_gc(freeze=True, collect_every_cycles=REALTIME_GC_EVERY_CYCLES)
    try:
        node = ControllerNode(
            ctrl_side,
            laws,
            design,
            loop,
            clock,
            supervision=supervision
            or SupervisionConfig.bench(scenario.control.torque_limit_nm, scenario.nominal),
            operator=OperatorGate(bench_key()),
            recorder=recorder if count_frames or writer is not None or stream is None
            else None,
            peer_poll=peer_poll,
            on_cycle=on_cycle,
            should_stop=should_stop,
            fd=fd.link(loop.period_s) if fd is not None else None,
            inertial=InertialSetup.from_spec(scenario.nominal, scenario.control,
                                             scenario.sensors),
        )
        node.sample_sink = trace.add
        if arm:
            operator.arm()
        alive = fault_run.controller_cycles(faults, loop.period_s, cycles)
        try:
            node.run(alive)
        finally:
            if alive == cycles:
                node.shutdown()
                if not peer_poll.failed:  # a peer that raised is not run again
                    peer_poll()
        fault_run.raise_if_failed(peer_poll)
        fault_run.run_on_without_controller(emu, clock, loop.period_s, alive, cycles)
    finally:
        if realtime:
            restore_gc()
        _close(recorder, truth_writer, (ctrl_side, emu.bus, op_bus))
    for failed in (writer, truth_writer):  # a full disk: the run went on, its file did not
        if failed is not None and failed.error is not None:
            raise (LogError if failed is writer else ConfigError)(failed.error)
    if stream is not None:
        stream.finish()
    return RunResult(
        design,
        trace.trace(loop.period_s, design) if stream is None else None,
        node.stats,
        emu.stats,
        node.state,
        int(node.faults),
        recorder.frames,
        faults=fault_run.fault_counts(emu, ctrl_side),
        drives={
            a.name.lower(): {"state": d.state.name, "fault_bits": int(d.faults)}
            for a, d in emu.drives.items()
        },
        margins={**node.supervisor.margins, **node.feedback.margins},
        frames_logged=recorder.count,
        stream=stream,
        inertial=score.metrics() if score is not None else None,
    )


def _check_recorded_span(exo, last_s: float) -> None:
    """A recorded case motion ([vehicle.file], or --exo's recording) covers the run's
    cycles, t = 0 .. last_s: past its ends its rates hold and its attitudes extrapolate
    linearly, a motion nobody recorded (ConfigError naming the file and both spans)."""
    coverage_error = getattr(exo, "coverage_error", None)  # a recording (--exo)
    if coverage_error is not None and (line := coverage_error(last_s)) is not None:
        raise ConfigError(line)
    profile = getattr(getattr(exo, "case", None), "profile", None)
    span = getattr(profile, "span_s", None)
    if span is not None and not (span[0] <= 0.0 and span[1] >= last_s):
        raise ConfigError(f"{profile.source}: the recorded motion covers t = {span[0]!r} .. "
                          f"{span[1]!r} s, the run t = 0 .. {last_s:.6g} s: past its ends it "
                          f"would be made up (shorten the run, --duration or "
                          f"scenario.duration_s, or record from t = 0 to its end)")


def _close(recorder: MemoryRecorder, truth_writer: TruthWriter | None, buses) -> None:
    """The run's files closed and its buses shut down, whatever ended it."""
    recorder.stop()
    if truth_writer is not None:
        truth_writer.close()
    for bus in buses:
        bus.shutdown()


def _on_cycle(
    operator: BenchOperator, realtime: bool, progress: Callable[[int], None] | None
) -> Callable[[int, ControllerNode], None]:
    """The controller's per-cycle hook: the bench operator's heartbeats, and in real time
    the garbage collector's slot, and the progress report every PROGRESS_EVERY_CYCLES."""
    collector = SlackCollector(REALTIME_GC_EVERY_CYCLES) if realtime else None
    if collector is None and progress is None:
        return operator.on_cycle

    def on_cycle(k: int, node: ControllerNode) -> None:
        operator.on_cycle(k, node)
        if collector is not None:
            collector.cycle()
        if progress is not None and k % PROGRESS_EVERY_CYCLES == 0:
            progress(k)

    return on_cycle


def _fan_out(sinks: list[Callable]) -> Callable | None:
    """One callable for the emulator's truth_sink: None, the one sink, or each in turn."""
    if not sinks:
        return None
    if len(sinks) == 1:
        return sinks[0]

    def each(sample) -> None:
        for sink in sinks:
            sink(sample)

    return each
