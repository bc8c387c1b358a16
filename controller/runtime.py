"""The controller's fixed-period cycle: read -> update -> write around the pure laws.

Cycle k (period T, t_k = k T on the injected clock):
1. wait until t_k (real time: absolute deadline; an overrun skips the missed cycles and
   counts them, it never runs a burst); send SYNC(k mod 256);
2. read frames until the three AXIS_FB answering SYNC(k) are in, or until the input
   deadline t_k + input_deadline_s; IMU rates and operator commands are taken on the way;
3. validate: missing, late, stale, rejected or non-finite feedback is replaced by the last
   good sample for at most max_hold_cycles cycles, then the loop latches FAULT;
4. lifecycle: INIT -> READY (first good feedback; zero torque) -> ACTIVE (operator arm;
   the law runs) -> FAULT (latched; zero torque until the operator clears faults and
   re-arms). Outside ACTIVE the law's state is reset so it starts clean when armed;
5. send TORQUE_CMD(k) (zero outside ACTIVE), then CTRL_STATUS / UDE_TELEMETRY at their
   rates; bookkeeping.
An exception inside a cycle becomes a latched FAULT with a zero-torque command.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from controller.codec import (
    AxisFeedback,
    ControllerFault,
    ControllerStatus,
    Decoder,
    Encoder,
    OperatorCommand,
    Rejection,
    Sync,
    TorqueCommand,
    UdeTelemetry,
    VehicleRates,
    every_cycles,
    frame_ids_sent_by,
)
from controller.enums import Axis, Design, LifecycleState
from controller.laws.common import Measurement
from controller.laws.design import Law
from controller.loop_config import LoopConfig
from controller.model import ZERO3, Vec3
from controller.stats import CycleStats, format_timing_us  # noqa: F401 (re-exported)

# Frames this node transmits (DBC sender CTRL): like an acceptance filter, their IDs are
# dropped on receive before decoding (udp_multicast echoes a node's own frames back).
OWN_IDS = frame_ids_sent_by("CTRL")


@dataclass
class _Inputs:
    feedback: dict[Axis, AxisFeedback] = field(default_factory=dict)
    bad: bool = False


class ControllerNode:
    """One controller on one bus. `laws` maps each selectable design to its law.

    peer_poll: in-process runs only, called while waiting for input to let the peer (the
    emulator) process what is on the bus, in this thread; it returns True if it sent
    anything. With a real-time clock the waits are still bounded by the wall-clock input
    deadline (a cooperative single-thread HIL: no GIL hand-over between threads).
    should_stop: polled before every cycle and at least every 0.1 s of a wait for a peer;
    True ends run() (a stop signal: see controller.rt_process.StopRequest), and
    shutdown() then sends the zero-torque cycle.
    recorder: a python-can Listener (e.g. can.Logger) that gets every frame this node sends
    or receives; in lockstep mode every recorded frame is stamped with the cycle's
    virtual time, so logs are reproducible byte for byte.
    """

    def __init__(
        self,
        bus: can.BusABC,
        laws: dict[Design, Law],
        design: Design,
        config: LoopConfig,
        clock,
        *,
        recorder: can.Listener | None = None,
        peer_poll: Callable[[], bool] | None = None,
        on_cycle: Callable[[int, ControllerNode], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        if design not in laws:
            raise ValueError(f"design {design!r} has no law")
        self.bus = bus
        self.laws = laws
        self.design = design
        self.config = config
        self.clock = clock
        self.recorder = recorder
        self.peer_poll = peer_poll
        self.on_cycle = on_cycle
        self.should_stop = should_stop
        self.encoder = Encoder()
        self.decoder = Decoder()
        self.stats = CycleStats()
        self.state = LifecycleState.INIT
        self._cycle = 0  # k of the cycle running (or last run)
        self.faults = ControllerFault(0)
        self.law_state = laws[design].initial_state()
        self.setpoint_rad: Vec3 = ZERO3
        self.vehicle_rate_rad_s: Vec3 = ZERO3
        self.last_good: Measurement | None = None
        self.hold_count = 0
        self.missed_in_row = 0  # consecutive cycles without a good measurement
        self.last_torque_nm: Vec3 = ZERO3
        self.last_d_hat: Vec3 = ZERO3
        self.pending_ops: list[OperatorCommand] = []
        self.cycle = 0
        self.free_running: dict[Axis, tuple[float, AxisFeedback]] = {}
        self._reported: tuple | None = None
        self.status_every = config.status_every or every_cycles("CTRL_STATUS", config.period_s)
        self.telemetry_every = config.telemetry_every or every_cycles(
            "UDE_TELEMETRY", config.period_s
        )

    # ----------------------------------------------------------------- bus I/O
    def _stamp(self) -> float:
        return self.clock.now_s()

    def _send(self, sample) -> None:
        encoded = self.encoder.encode(sample, timestamp_s=self._stamp())
        msg = encoded.message
        try:
            self.bus.send(msg)
        except can.CanError:
            self.stats.send_errors += 1
            return
        self.stats.frames_sent += 1
        if self.recorder is not None:
            msg.is_rx = False  # the bus has its own copy; in a log this frame is ours (Tx)
            self.recorder(msg)

    def _record_rx(self, msg: can.Message) -> None:
        """Record a received frame stamped with this node's clock (the cycle's virtual
        time in lockstep, now_s() in real time): own and received frames share one time
        base in every log (a bus's own rx stamps may be epoch time, or the sender's)."""
        if self.recorder is None:
            return
        self.recorder(
            can.Message(
                timestamp=self.clock.now_s(),
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                is_remote_frame=msg.is_remote_frame,
                is_error_frame=msg.is_error_frame,
                dlc=msg.dlc,
                data=msg.data,
                channel=msg.channel,
                is_rx=True,
            )
        )

    def _recv(self, deadline_s: float, wall_deadline_s: float) -> can.Message | None:
        """Next frame before the deadline (clock time; in lockstep with a peer in another
        process, wall_deadline_s of time.monotonic()), or None. A bus error is not a frame:
        it is counted (recv_errors) and the wait goes on until the deadline."""
        while True:
            try:
                return self._recv_unguarded(deadline_s, wall_deadline_s)
            except can.CanError:
                self.stats.recv_errors += 1
                if self._wait_over(deadline_s, wall_deadline_s):
                    return None
                time.sleep(0.0005)

    def _wait_over(self, deadline_s: float, wall_deadline_s: float) -> bool:
        if self.clock.realtime:
            return self.clock.now_s() >= deadline_s
        return time.monotonic() >= wall_deadline_s

    def _recv_unguarded(self, deadline_s: float, wall_deadline_s: float) -> can.Message | None:
        if self.clock.realtime:
            while self.peer_poll is not None and self.clock.now_s() < deadline_s:
                msg = self.bus.recv(timeout=0.0)
                if msg is not None:
                    return msg
                if not self.peer_poll():
                    break
            if self.config.busy_poll:
                return self._poll_until(deadline_s)
            return self.bus.recv(timeout=max(0.0, deadline_s - self.clock.now_s()))
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is not None:
                return msg
            if self.peer_poll is None:
                return self._wait_for_peer(wall_deadline_s)
            if not self.peer_poll():
                return None

    def _wait_for_peer(self, wall_deadline_s: float) -> can.Message | None:
        """Lockstep against another process: block until a frame or the wall deadline,
        looking at should_stop at least every 0.1 s."""
        while True:
            remaining = wall_deadline_s - time.monotonic()
            if remaining <= 0.0 or (self.should_stop is not None and self.should_stop()):
                return None
            msg = self.bus.recv(timeout=min(remaining, 0.1))
            if msg is not None:
                return msg

    def _poll_until(self, deadline_s: float) -> can.Message | None:
        """Busy-poll the bus (non-blocking reads) until a frame or the deadline."""
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is not None or self.clock.now_s() >= deadline_s:
                return msg

    # ----------------------------------------------------------------- inputs
    def _handle(self, msg: can.Message, k: int, inputs: _Inputs) -> None:
        if msg.arbitration_id in OWN_IDS and not msg.is_extended_id:
            return  # our own frame echoed back by the bus (or a conflicting node)
        result = self.decoder.decode(msg)
        if isinstance(result, Rejection):
            self._record_rx(msg)  # the log holds what the controller saw, rejected or not
            if result.check.name == "UNKNOWN_ID":
                self.stats.unknown_frames += 1
            else:
                key = f"{result.message_name}:{result.check.name}"
                self.stats.rejected[key] = self.stats.rejected.get(key, 0) + 1
                if result.message_name and result.message_name.startswith("AXIS_FB"):
                    inputs.bad = True
                    self.faults |= ControllerFault.FEEDBACK_REJECTED
            return
        sample = result.sample
        self.stats.frames_received += 1
        self._record_rx(msg)
        if isinstance(sample, AxisFeedback):
            if self.config.input_policy == "free_running":
                self.free_running[sample.axis] = (self.clock.now_s(), sample)
            elif sample.sync_counter == k % 256:
                inputs.feedback[sample.axis] = sample
            else:
                self.stats.stale_feedback += 1
        elif isinstance(sample, VehicleRates):
            rates = (sample.p_rad_s, sample.q_rad_s, sample.r_rad_s)
            if all(math.isfinite(v) for v in rates):
                self.vehicle_rate_rad_s = rates
        elif isinstance(sample, OperatorCommand):
            self.pending_ops.append(sample)

    def _collect(self, k: int, t_k: float) -> _Inputs:
        inputs = _Inputs()
        deadline = t_k + self.config.input_deadline_s
        # lockstep against another process: one wall-clock bound for the whole wait, so
        # that other nodes' frames do not keep a dead peer's cycle waiting; once the
        # feedback has been lost for good (FAULT latched on it), cycles no longer wait
        peer_lost = self.missed_in_row > self.config.max_hold_cycles and (
            self.faults & ControllerFault.FEEDBACK_TIMEOUT
        )
        wall_deadline = time.monotonic() + (0.0 if peer_lost else self.config.lockstep_wait_s)
        while len(inputs.feedback) < 3 or self.config.input_policy == "free_running":
            msg = self._recv(deadline, wall_deadline)
            if msg is None:
                if not (self.clock.realtime or peer_lost or self.peer_poll is not None):
                    self.stats.lockstep_timeouts += 1
                break
            self._handle(msg, k, inputs)
        if self.config.input_policy == "free_running":
            now = self.clock.now_s() if self.clock.realtime else t_k
            for axis, (t_rx, sample) in self.free_running.items():
                if now - t_rx <= self.config.max_sample_age_s:
                    inputs.feedback[axis] = sample
        return inputs

    def _measurement(self, inputs: _Inputs) -> Measurement | None:
        """A good measurement from this cycle's feedback, or None."""
        if len(inputs.feedback) < 3:
            return None
        fb = [inputs.feedback[a] for a in Axis]
        if not all(f.encoder_valid and not f.drive_fault for f in fb):
            return None
        angle = tuple(f.angle_rad for f in fb)
        rate = tuple(f.rate_rad_s for f in fb)
        if not all(math.isfinite(v) for v in angle + rate):
            self.faults |= ControllerFault.NONFINITE_INPUT
            return None
        return Measurement(angle, rate, self.vehicle_rate_rad_s, self.setpoint_rad)  # type: ignore[arg-type]

    # ----------------------------------------------------------------- lifecycle
    def _apply_operator(self) -> None:
        if self.state is LifecycleState.INIT:
            return  # nothing to act on before the first good feedback: keep them queued
        for op in self.pending_ops:
            if op.clear_faults and self.state is LifecycleState.FAULT:
                self.faults = ControllerFault(0)
                self.hold_count = 0
                self.state = LifecycleState.READY if self.last_good else LifecycleState.INIT
            if op.disarm and self.state is LifecycleState.ACTIVE:
                self.state = LifecycleState.READY
            if self.state is not LifecycleState.ACTIVE and op.design in self.laws:
                self.design = op.design
            self.setpoint_rad = tuple(op.setpoint_rad)  # type: ignore[assignment]
            if op.arm and self.state is LifecycleState.READY:
                self.state = LifecycleState.ACTIVE
        self.pending_ops.clear()

    def _fault(self, bit: ControllerFault) -> None:
        self.faults |= bit
        if self.state is not LifecycleState.FAULT:
            self.stats.fault_cycles.append(self._cycle)
        self.state = LifecycleState.FAULT

    # ----------------------------------------------------------------- the cycle
    def run_cycle(self, k: int) -> None:
        """One whole cycle k (the clock must already be at or past t_k)."""
        t_k = k * self.config.period_s
        self._cycle = k
        wall0 = time.perf_counter()
        self._send(Sync(counter=k % 256))
        inputs = self._collect(k, t_k)
        wall1 = time.perf_counter()
        meas = self._measurement(inputs)
        if meas is None:
            self.stats.input_misses += 1
            self.missed_in_row += 1
            if self.last_good is not None and self.hold_count < self.config.max_hold_cycles:
                self.hold_count += 1
                self.stats.held_cycles += 1
                meas = self.last_good
            elif self.state is not LifecycleState.INIT:
                self._fault(ControllerFault.FEEDBACK_TIMEOUT)
        else:
            self.hold_count = 0
            self.missed_in_row = 0
            self.last_good = meas
            if self.state is LifecycleState.INIT:
                self.state = LifecycleState.READY
        self._apply_operator()
        torque: Vec3 = ZERO3
        d_hat: Vec3 = ZERO3
        law = self.laws[self.design]
        if self.state is LifecycleState.ACTIVE and meas is not None:
            try:
                meas = Measurement(
                    meas.angle_rad, meas.rate_rad_s, self.vehicle_rate_rad_s, self.setpoint_rad
                )
                self.law_state, out = law.step(self.law_state, meas, self.config.period_s)
                if all(math.isfinite(v) for v in out.torque_nm):
                    torque, d_hat = out.torque_nm, out.d_hat_rad_s2
                    if any(out.saturated):
                        self.faults |= ControllerFault.TORQUE_SATURATED
                else:
                    self._fault(ControllerFault.NONFINITE_INPUT)
            except Exception:  # noqa: BLE001 - a law error must become a fault, not a crash
                self._fault(ControllerFault.INTERNAL_ERROR)
        if self.state is not LifecycleState.ACTIVE:
            self.law_state = law.initial_state()
            torque = ZERO3
        self.last_torque_nm, self.last_d_hat = torque, d_hat
        self._send(TorqueCommand(counter=k % 256, torque_nm=torque))
        wall2 = time.perf_counter()
        reported = (self.state, int(self.faults), self.design)
        if k % self.status_every == 0 or reported != self._reported:
            # periodic, and at once on a change of state, faults or design
            self._reported = reported
            self._send(
                ControllerStatus(
                    state=self.state,
                    design=self.design,
                    fault_bits=int(self.faults),
                    cycle_count=k,
                    overrun_count=self.stats.missed_deadlines,
                )
            )
        if self.design is Design.UDE and k % self.telemetry_every == 0:
            self._send(UdeTelemetry(d_hat_rad_s2=d_hat))
        self.stats.cycles += 1
        self.stats.input_wait_s.append(wall1 - wall0)
        self.stats.compute_s.append(wall2 - wall1)
        if self.on_cycle is not None:
            self.on_cycle(k, self)

    def run(self, cycles: int) -> CycleStats:
        """Run `cycles` cycles from k = 0 against the injected clock."""
        period = self.config.period_s
        start = getattr(self.clock, "start", None)
        if start is not None:
            start()  # t = 0 after all set-up: the first cycle is on time
        k = 0
        while k < cycles:
            if self.should_stop is not None and self.should_stop():
                self.stats.stopped = True
                break
            lateness = self.clock.sleep_until(k * period)
            if lateness >= period:
                skipped = int(lateness // period)
                self.stats.missed_deadlines += skipped
                k += skipped
                if k >= cycles:
                    break
                lateness = self.clock.sleep_until(k * period)
            self.stats.lateness_s.append(lateness)
            self.cycle = k + 1  # shutdown() continues from here, even after an interrupt
            try:
                self.run_cycle(k)
            except Exception:  # noqa: BLE001 - never leave the last torque applied
                self._fault(ControllerFault.INTERNAL_ERROR)
                self._send(TorqueCommand(counter=k % 256, torque_nm=ZERO3))
            k += 1
        self.cycle = k
        return self.stats

    def shutdown(self) -> None:
        """A last cycle that commands zero torque (called on every exit path)."""
        k = self.cycle
        self._send(Sync(counter=k % 256))
        self._send(TorqueCommand(counter=k % 256, torque_nm=ZERO3))
        self.last_torque_nm = ZERO3

    def final_status(self) -> None:
        """A last CTRL_STATUS after shutdown(), for a process that exits: the stop
        disarmed the loop (ACTIVE is reported as READY: torque is off), faults as latched."""
        if self.state is LifecycleState.ACTIVE:
            self.state = LifecycleState.READY
        self._send(
            ControllerStatus(
                state=self.state,
                design=self.design,
                fault_bits=int(self.faults),
                cycle_count=self.cycle,
                overrun_count=self.stats.missed_deadlines,
            )
        )
