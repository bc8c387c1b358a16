"""The controller's fixed-period cycle: read -> supervise -> control -> write.

Cycle k (period T, t_k = k T on the injected clock), in the manner of ros2_control's
read / update / write:
1. wait until t_k (real time: absolute deadline; an overrun skips the missed cycles and
   counts them, it never runs a burst; skipping more than max_hold_cycles periods latches
   OVERRUN);
2. read (:mod:`controller.node.inputs`): SYNC(k) out, then the frames of cycle k in, each
   to its handler;
3. supervise: the feedback validated or held (:mod:`controller.node.feedback`), the IMU
   and operator heartbeat timeouts, the operator's commands on the lifecycle
   (:mod:`controller.node.lifecycle`);
4. control (:mod:`controller.node.control`): the selected law, zero torque outside ACTIVE;
5. write (:mod:`controller.node.outputs`): TORQUE_CMD(k), then CTRL_STATUS /
   CTRL_COUNTERS / UDE_TELEMETRY at their rates; bookkeeping.
An exception inside a cycle becomes a latched FAULT with a zero-torque command.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from controller.enums import Axis, Design
from controller.errors import ConfigError
from controller.laws.common import Measurement
from controller.laws.design import InertialSpec, Law
from controller.laws.model import ZERO3
from controller.node.control import Control
from controller.node.fd_link import FdLink
from controller.node.feedback import Feedback
from controller.node.following import FollowingTorque
from controller.node.innovation import InnovationGate, gate_limits
from controller.node.inputs import LOCKSTEP_GIVE_UP, CycleInputs, Inputs
from controller.node.lifecycle import ACTIVE, Lifecycle
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorEvent, OperatorGate
from controller.node.outputs import Outputs
from controller.node.stabilization import InertialSetup, Stabilization
from controller.node.stats import CycleStats, format_timing_us  # noqa: F401 (re-exported)
from controller.node.supervision_config import SupervisionConfig
from controller.node.supervisor import Supervisor
from controller.wire.fd_keys import check_fd_link
from controller.wire.samples import ControllerFault, ControllerWarning, Sync
from controller.wire.specs import COUNTER_GROUPS, COUNTER_GROUPS2, TORQUE_CMD, load_database
from controller.wire.wire_hash import identity_key

_perf_counter = time.perf_counter


class _Part:
    """An attribute of the node that lives in one of its parts (tests, tools and the
    bench read it on the node); `writable` ones may be set there too."""

    def __init__(self, part: str, *, writable: bool = False) -> None:
        self.part = part
        self.writable = writable

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, node, owner=None):
        if node is None:
            return self
        return getattr(getattr(node, self.part), self.name)

    def __set__(self, node, value) -> None:
        if not self.writable:
            raise AttributeError(f"{self.name} is the {self.part}'s: read-only on the node")
        setattr(getattr(node, self.part), self.name, value)


class ControllerNode:
    """One controller on one bus. `laws` maps each selectable design to its law.

    supervision: thresholds, limits and timeouts (controller.node.supervision_config); None
    takes SupervisionConfig.bench() for the laws' torque limit.
    fd: the fd profile's link (controller.node.fd_link.FdLink: its keys and persisted reset
    counter), given exactly when config.wire_profile is fd (ConfigError otherwise).
    operator: the gate that verifies authenticated operator frames (None: a gate without a
    key, so nothing can arm the loop but :meth:`request`, the in-process bench's door).
    peer_poll: in-process runs only, called while waiting for input to let the peer (the
    emulator) process what is on the bus, in this thread; it returns True if it sent
    anything. With a real-time clock the waits are still bounded by the wall-clock input
    deadline (a cooperative single-thread HIL: no GIL hand-over between threads).
    inertial: the inertial laws, settings and start mode (controller.node.stabilization's
    InertialSetup); None: relative only.
    should_stop: polled before every cycle and at least every 0.1 s of a wait for a peer;
    True ends run() (a stop signal: see controller.deploy.rt_process.StopRequest), and
    shutdown() then sends the zero-torque cycle.
    recorder: a python-can Listener (e.g. can.Logger) that gets every frame this node sends
    or receives; in lockstep mode every recorded frame is stamped with the cycle's
    virtual time, so logs are reproducible byte for byte.
    sample_sink: set it to a callable to be handed every sample the decoder accepts, in
    decode order (the bench's trace; the emulator has the same hook).

    The parts: `inputs` (the read), `feedback` (the measurement), `lifecycle` (the state
    machine and the operator's commands), `control` (the law), `outputs` (the write).
    """

    def __init__(
        self,
        bus: can.BusABC,
        laws: dict[Design, Law],
        design: Design,
        config: LoopConfig,
        clock,
        *,
        supervision: SupervisionConfig | None = None,
        operator: OperatorGate | None = None,
        recorder: can.Listener | None = None,
        peer_poll: Callable[[], bool] | None = None,
        on_cycle: Callable[[int, ControllerNode], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
        fd: FdLink | None = None,
        inertial: InertialSetup | None = None,
    ) -> None:
        if design not in laws:
            raise ConfigError(f"design {design!r} has no law")
        check_fd_link(config.wire_profile, fd, "controller")
        _check_torque_limits(laws)
        self.bus = bus
        self.config = config
        self.on_cycle = on_cycle
        self.should_stop = should_stop
        limit = laws[design].params.torque_limit_nm
        self.supervision = cfg = supervision or SupervisionConfig.bench(torque_limit_nm=limit)
        self.supervisor = supervisor = Supervisor(cfg, config.period_s)
        self.operator = operator = operator if operator is not None else OperatorGate(None)
        self.stats = stats = CycleStats()
        groups = (*COUNTER_GROUPS, *COUNTER_GROUPS2.values())
        self.counts: dict[str, int] = {n: 0 for g in groups for n in g}
        self.counts["travel_braking_cycles"] = 0  # not on the wire (CTRL_COUNTERS is full)
        counts = self.counts
        self.cycle = 0  # the next cycle: shutdown() continues from here
        self._clock = clock
        self.started_s = clock.now_s()  # the origin of the IMU and heartbeat timeouts
        stop_cycles = max(1, round(cfg.controlled_stop_s / config.period_s))
        self.lifecycle = life = Lifecycle(
            design, supervisor, operator, cfg.operator_timeout_s, stop_cycles, stats, counts,
            identity=identity_key(config.wire_profile),
        )
        self.outputs = out = Outputs(bus, clock, recorder, life, config, stats, counts)
        self.fd = fd
        if fd is not None:  # the reset counter persisted before any MAC'd frame
            out.fd = fd
            fd.start(life, clock.now_s)
        model = cfg.model  # None: the model-based checks are off
        self.feedback = fb = Feedback(
            life, out, supervisor, clock, config, cfg.imu_timeout_s, stats, counts,
            gate=(InnovationGate(gate_limits(cfg), model, config.period_s)
                  if model is not None else None),
            following=FollowingTorque(cfg.following_torque_nm),
            crc_limit=(cfg.crc_failure_limit, max(1, round(cfg.crc_window_s / config.period_s))),
        )
        self.stabilization = stab = Stabilization(
            inertial.laws if inertial else None, inertial.spec if inertial else InertialSpec(),
            inertial.mode if inertial else "relative", config, counts,
            inertial.sensors if inertial else None)
        self.control = ctl = Control(laws, life, fb, out, supervisor, config.period_s, counts,
                                     stab)
        out.stabilization = stab
        life.attach(fb, ctl)
        self.inputs = Inputs(
            bus, clock, life, fb, out, operator, config, stats, counts,
            peer_poll=peer_poll, should_stop=should_stop, fd=fd,
        )
        self.inputs.stabilization = stab
        # the cycle's steps, bound once (a bound method built per call costs per cycle)
        self._read = self.inputs.read
        self._measure = fb.step
        self._imu_timeout = fb.imu_timeout
        self._operator_timeout = life.operator_timeout
        self._apply_operator = life.apply_operator
        self._update = ctl.step
        self._command = out.command
        self._status = out.status
        self._timed = config.cycle_timing

    # what the parts hold, on the node (read by tests, tools and the bench)
    state = _Part("lifecycle")
    design = _Part("lifecycle")
    faults = _Part("lifecycle")
    warnings = _Part("lifecycle")
    stop_until_k = _Part("lifecycle")
    setpoint_rad = _Part("lifecycle")
    identities = _Part("lifecycle")
    last_good = _Part("feedback")
    vehicle_rate_rad_s = _Part("feedback")
    laws = _Part("control", writable=True)
    law_state = _Part("control", writable=True)
    last_torque_nm = _Part("outputs")
    last_d_hat = _Part("outputs")
    encoder = _Part("outputs")
    recorder = _Part("outputs")
    status_every = _Part("outputs")
    decoder = _Part("inputs", writable=True)
    sample_sink = _Part("inputs", writable=True)
    peer_poll = _Part("inputs")

    @property
    def clock(self):
        """The injected clock (LockstepClock or RealtimeClock)."""
        return self._clock

    @clock.setter
    def clock(self, clock) -> None:
        self._clock = clock
        self.inputs.clock = self.feedback.clock = self.outputs.clock = clock

    # ----------------------------------------------------------------- the cycle
    def run_cycle(self, k: int) -> None:
        """One whole cycle k (the clock must already be at or past t_k)."""
        self.lifecycle.k = k
        timed = self._timed
        wall0 = _perf_counter() if timed else 0.0
        inputs = self._read(k)  # SYNC(k) out, the frames of cycle k in
        wall1 = _perf_counter() if timed else 0.0
        meas = self._supervise(inputs, k)  # feedback, timeouts, operator commands
        torque, d_hat = self._update(meas, k)  # the law (zero outside ACTIVE)
        self._command(k, torque, d_hat)  # TORQUE_CMD(k)
        wall2 = _perf_counter() if timed else 0.0
        self._status(k, d_hat)  # CTRL_STATUS, CTRL_COUNTERS, UDE_TELEMETRY at their rates
        stats = self.stats
        stats.cycles += 1
        if timed:  # LoopConfig.cycle_timing
            stats.record_cycle(wall1 - wall0, wall2 - wall1)
        if self.on_cycle is not None:
            self.on_cycle(k, self)

    def _supervise(self, inputs: CycleInputs, k: int) -> Measurement | None:
        """This cycle's measurement (good, held, or None), after the timeouts and the
        operator's commands have acted on the lifecycle."""
        if inputs.events:
            self.lifecycle.pending_events.extend(inputs.events)
        meas = self._measure(inputs.feedback, k)
        now_s = self._clock.now_s()
        self._imu_timeout(now_s, self.started_s)
        self._operator_timeout(now_s, self.started_s)
        self._apply_operator(meas)
        return meas

    def run(self, cycles: int) -> CycleStats:
        """Run `cycles` cycles from k = 0 against the injected clock."""
        period = self.config.period_s
        life = self.lifecycle
        start = getattr(self._clock, "start", None)
        if start is not None:
            start()  # t = 0 after all set-up: the first cycle is on time
        k = 0
        inputs = self.inputs
        watch_peer = not self._clock.realtime and inputs.peer_poll is None  # another process
        while k < cycles:
            if self.should_stop is not None and self.should_stop():
                self.stats.stopped = True
                break
            if watch_peer and inputs.silent_waits >= LOCKSTEP_GIVE_UP:
                self.stats.peer_absent = True  # no peer ever answered: the run ends here
                break
            lateness = self._clock.sleep_until(k * period)
            if lateness >= period:
                skipped = int(lateness // period)
                self.stats.missed_deadlines += skipped
                self.counts["deadline_misses"] += skipped
                life.warnings |= ControllerWarning.DEADLINE_MISSED
                self.outputs.status_now()  # a CTRL_STATUS now: followers resync the cycle
                if skipped > self.config.max_hold_cycles and life.state is ACTIVE:
                    # torque held longer than any sample may be: the loop was not in control
                    life.fault(ControllerFault.OVERRUN)
                k += skipped
                if k >= cycles:
                    break
                lateness = self._clock.sleep_until(k * period)
            self.stats.record_lateness(lateness)
            self.cycle = k + 1  # shutdown() continues from here, even after an interrupt
            try:
                self.run_cycle(k)
            except Exception:  # noqa: BLE001 - never leave the last torque applied
                self.cycle_failed(k)
            k += 1
        self.cycle = k
        return self.stats

    def cycle_failed(self, k: int) -> None:
        """An exception escaped cycle k: INTERNAL_ERROR latched (FAULT at once) and a
        zero-torque TORQUE_CMD(k), so that the last torque is never left applied."""
        self.lifecycle.fault(ControllerFault.INTERNAL_ERROR)
        self.outputs.zero_torque(k)

    def shutdown(self) -> None:
        """A last cycle that commands zero torque (called on every exit path)."""
        k = self.cycle
        self.outputs.send(Sync(counter=k % 256))
        self.outputs.zero_torque(k)
        self.outputs.last_torque_nm = ZERO3

    def final_status(self) -> None:
        """A last CTRL_STATUS after shutdown(), for a process that exits: the stop
        disarmed the loop (ACTIVE is reported as READY: torque is off), faults as latched."""
        self.lifecycle.torque_off()
        self.outputs.status_frame(self.cycle)

    # ----------------------------------------------------------------- operator
    def request(self, event: OperatorEvent) -> None:
        """Queue an operator event without a frame: the bench's door (``--arm``, a replay
        that arms a log segment); on the bus only verified frames reach here. Unlike an
        operator's frame, a requested ARM waits until the loop can arm (READY, every
        drive enabled and identified) instead of being refused."""
        self.lifecycle.request(event)

    def arm_blocker(self) -> str | None:
        """Why the loop cannot arm now (None: it can)."""
        return self.lifecycle.arm_blocker()


def _check_torque_limits(laws: dict[Design, Law]) -> None:
    """A law's torque limit above what TORQUE_CMD can carry is a configuration error (the
    codec would clamp silently and the UDE would integrate torque never applied)."""
    spec = load_database().get_message_by_name(TORQUE_CMD)
    for design, law in laws.items():
        for axis, name in zip(Axis, ("TorquePhi", "TorquePsi", "TorqueTheta"), strict=True):
            wire_max = float(spec.get_signal_by_name(name).maximum)
            limit = law.params.torque_limit_nm[axis]
            if limit > wire_max:
                raise ConfigError(
                    f"{design.name} torque_limit_nm[{axis.name.lower()}] = {limit} N m exceeds "
                    f"the wire range of TORQUE_CMD.{name} ({wire_max} N m)"
                )
