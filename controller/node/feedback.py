"""The node's measurement: the encoders' feedback validated and held, the vehicle's rates.

A cycle's three AXIS_FB samples (the codec has checked E2E with the implicit cycle
freshness) are judged on their flags, their finiteness, then by the plausibility checks of
:mod:`controller.node.supervisor`; a missing or rejected sample is replaced by the last
good one for at most max_hold_cycles cycles, then the loop latches FAULT
(FEEDBACK_TIMEOUT, or FEEDBACK_IMPLAUSIBLE if the samples were there but implausible).
The case IMU's rates (VEHICLE_RATES) are taken when finite; silent beyond imu_timeout_s,
they fall back to a still vehicle (zero) with the IMU_TIMEOUT warning.

A profile whose encoders skip cycles (inertial: AXIS_FB at 500 Hz, staggered: see
controller.wire.schedule) completes a cycle's feedback with each absent axis' sample of its
own last slot carried forward over the cycles since, with its rate's slope over its last
two samples (angle + rate dt + accel dt^2 / 2, rate + accel dt): the encoders serve the
kinematics and the supervision, the platform gyro closes the loop; in the indirect
mode the platform's rate is J qd + R^T w_case, where a rate merely held for a cycle is off
by the gimbal's acceleration times T (3.4e-3 rad/s under the +-5 deg, 1 Hz rocking) and the
UDE (tau 5 ms) would turn that, alternating between the axes, into torque noise.  An axis
missing in its own slot is missing, as in every profile.

With a model (SupervisionConfig.model) every sample also passes the model-based checks of
:mod:`controller.node.innovation` (the innovation gate: rejected like an implausible one;
the frozen check: FEEDBACK_FROZEN; an axis carried forward is not judged by the gate, nor
its reference); an axis that tripped FEEDBACK_FROZEN stays suspect, and
blocks arming, until it reports a changed sample. E2E CRC failures of AXIS_FB are counted
in a window of crc_window_s: crc_failure_limit of them latch FEEDBACK_TIMEOUT (a stream that
keeps failing is feedback lost, even when good frames come in between). DRIVE_STATUS's
AppliedTorque is checked against the commands (:mod:`controller.node.following`).
"""

from __future__ import annotations

from collections import deque
from math import isfinite

import can

from controller.enums import Axis
from controller.laws.common import Measurement
from controller.laws.model import ZERO3, Vec3
from controller.node.following import FollowingTorque
from controller.node.innovation import InnovationGate
from controller.node.lifecycle import ACTIVE, INIT, Lifecycle
from controller.node.loop_config import LoopConfig
from controller.node.outputs import Outputs
from controller.node.stats import CycleStats
from controller.node.stop_requests import AXES, TORQUE_VARIANT
from controller.node.supervisor import Supervisor
from controller.records import builder
from controller.wire.samples import AxisFeedback, ControllerFault, ControllerWarning, VehicleRates
from controller.wire.schedule import CycleSchedule, cycle_schedule

_measurement = builder(Measurement)  # Measurement(...) in half the time, every cycle

_PHI, _PSI, _THETA = Axis.PHI, Axis.PSI, Axis.THETA
_MEASURED = (False, False, False)


def k_of(f: AxisFeedback | None) -> int:
    return f.cycle if f is not None else 0


def stand_ins(feedback: dict[Axis, AxisFeedback], stopped: list[bool],
              last: Measurement | None) -> dict[Axis, AxisFeedback]:
    """`feedback` with each stopped axis' sample replaced by its last good angle `last` at
    rest (its drive's flags kept where it sent a frame)."""
    if last is None:
        return feedback
    out = dict(feedback)
    for axis in (_PHI, _PSI, _THETA):
        if stopped[axis]:
            f = feedback.get(axis)
            out[axis] = AxisFeedback(axis, last.angle_rad[axis], 0.0, k_of(f), True,
                                     f.drive_enabled if f else False,
                                     f.drive_fault if f else False)
    return out


def completed(feedback: dict[Axis, AxisFeedback], k: int,
              latest: dict[Axis, tuple[AxisFeedback | None, AxisFeedback]], schedule: CycleSchedule,
              period: float) -> dict[Axis, AxisFeedback]:
    """This cycle's samples, and for each axis not due in cycle k (`schedule`) its sample of
    its last slot carried forward to k (see the module docstring); `latest` (per axis its
    last two samples) is updated."""
    for axis, sample in feedback.items():
        last = latest.get(axis)
        if last is not None and last[1].cycle != sample.cycle:
            latest[axis] = (last[1], sample)
        else:
            latest[axis] = (None, sample)
    full = dict(feedback)
    for axis in AXES:  # (a tuple: iterating the enum class costs a generator a cycle)
        if axis in full or schedule.feedback[axis].due(k):
            continue
        pair = latest.get(axis)
        if pair is None:
            continue
        prev, last = pair
        if not 0 < k - last.cycle < schedule.feedback_every(axis):
            continue  # none from its last slot: missing
        dt = (k - last.cycle) * period
        # the rate's slope over the axis' last two samples (its acceleration)
        accel = 0.0 if prev is None or not 0 < last.cycle - prev.cycle <= 2 * \
            schedule.feedback_every(axis) else \
            (last.rate_rad_s - prev.rate_rad_s) / ((last.cycle - prev.cycle) * period)
        full[axis] = AxisFeedback(
            axis, last.angle_rad + (last.rate_rad_s + 0.5 * accel * dt) * dt,
            last.rate_rad_s + accel * dt, k, last.encoder_valid, last.drive_enabled,
            last.drive_fault)
    return full


class Feedback:
    """This cycle's measurement, or the last good one held, or None (see the module
    docstring).

    last_good: the last good measurement; hold_count: cycles it has been held in a row;
    repeated: the measurement is last_good again (free-running drives sent no newer one);
    missed_in_row: consecutive cycles without a good measurement; implausible_in_row: of
    those, cycles whose samples were implausible.
    gate: the model-based checks (None: no model); following: the following-torque check;
    frozen_axes: the axes that tripped FEEDBACK_FROZEN and have not changed their sample
    since. (The cross-check of the platform gyro, the encoders and the case IMU runs in
    controller.node.sensor_health, fed by the inertial modes.)
    """

    def __init__(
        self,
        life: Lifecycle,
        outputs: Outputs,
        supervisor: Supervisor,
        clock,
        config: LoopConfig,
        imu_timeout_s: float,
        stats: CycleStats,
        counts: dict[str, int],
        *,
        gate: InnovationGate | None = None,
        following: FollowingTorque | None = None,
        crc_limit: tuple[int, int] = (3, 1000),
    ) -> None:
        self.clock = clock
        self.gate = gate
        self.following = following
        self.frozen_axes: set[int] = set()
        self._crc_limit, self._crc_window = crc_limit
        self._crc_failures: deque[tuple[int, Axis | None]] = deque()
        self._last_sample: tuple[Vec3, Vec3] | None = None  # the last finite sample
        self.last_good: Measurement | None = None
        self.hold_count = 0
        self.repeated = False  # the last good measurement again (free-running: no newer)
        self.missed_in_row = 0
        self.implausible_in_row = 0
        self.unpowered_in_row = 0  # of those, rejected by the gate as unpowered (one axis)
        self.vehicle_rate_rad_s: Vec3 = ZERO3
        self.last_imu_s: float | None = None
        self.imu_lost = False
        self._last_feedback: tuple[int, ...] = ()
        self.bad_axes: set[Axis] = set()  # the axes that made the last measurement None
        self.watch = None  # the DriveWatch (controller.node.drive_watch), set by the inputs
        self._free_running = config.input_policy == "free_running"
        self._max_hold_cycles = config.max_hold_cycles
        self._imu_timeout_s = imu_timeout_s
        self._life = life
        self._outputs = outputs
        self._supervisor = supervisor
        self._stats = stats
        self._counts = counts
        self._fault = life.fault
        self._drive_ok = life.drive_ok
        self._drive_bad = life.drive_bad
        self._period_s = config.period_s
        schedule = cycle_schedule(config.wire_profile)
        self._schedule = schedule if schedule.staggered else None
        # staggered: each axis' last two samples (the one before, None at first; the last)
        self._latest: dict[Axis, tuple[AxisFeedback | None, AxisFeedback]] = {}
        self._carried = _MEASURED  # this cycle's axes carried forward (staggered)

    def step(self, feedback: dict[Axis, AxisFeedback], k: int) -> Measurement | None:
        """The measurement of cycle k from its AXIS_FB samples per axis: good, held, or None
        (then FAULT, or still INIT)."""
        if self._schedule is not None:
            # the axes completed from their last slot: not measured this cycle
            self._carried = (_PHI not in feedback, _PSI not in feedback,
                             _THETA not in feedback)
            feedback = completed(feedback, k, self._latest, self._schedule, self._period_s)
        if self.following is not None:
            self.following.record(k - 1, self._outputs.last_torque_nm)
        meas = self.measurement(feedback, k)
        if meas is not None:
            self.hold_count = 0
            self.missed_in_row = 0
            self.last_good = meas
            if self._life.state is INIT:
                self._life.on_first_feedback()
            return meas
        self._stats.input_misses += 1
        self._counts["input_misses"] += 1
        self.missed_in_row += 1
        if self.last_good is not None and self.hold_count < self._max_hold_cycles:
            self.hold_count += 1
            self._stats.held_cycles += 1
            self._counts["samples_held"] += 1
            self._life.warnings |= ControllerWarning.SAMPLE_HELD
            return self.last_good
        if self._life.state is not INIT:
            implausible = self.implausible_in_row > self._max_hold_cycles
            # feedback lost or implausible: the reaction table's row, on the axis at fault
            # where it is one axis
            bad = self.bad_axes
            if implausible and self.unpowered_in_row == self.implausible_in_row:
                # every rejected sample of the run moved as with none of its axis' torque:
                # that drive applies none, its axis cannot run SS1 (STO and its brake)
                self._counts["drive_fault_events"] += 1
                self._fault(ControllerFault.DRIVE_FAULT, next(iter(bad)),
                            variant=TORQUE_VARIANT)
            else:
                self._fault(
                    ControllerFault.FEEDBACK_IMPLAUSIBLE
                    if implausible
                    else ControllerFault.FEEDBACK_TIMEOUT,
                    next(iter(bad)) if len(bad) == 1 else None,
                )
            if self._life.stops.any and self.last_good is not None:
                return self.measurement_without_stopped(feedback, k)
        return None

    def measurement_without_stopped(
        self, feedback: dict[Axis, AxisFeedback], k: int
    ) -> Measurement | None:
        """After a fault on an axis its drive stops: this cycle's measurement of the others
        (None if they are not good either)."""
        meas = self.measurement(feedback, k)
        if meas is not None:
            self.hold_count = 0
            self.missed_in_row = 0
            self.last_good = meas
        return meas
    def measurement(self, feedback: dict[Axis, AxisFeedback], k: int) -> Measurement | None:
        """A good measurement from this cycle's feedback, or None (then held or FAULT).
        While the others hold, an axis whose drive the controller stops is not read: its
        last good angle stands in for it, at rest. bad_axes: the axes that made it None."""
        stops = self._life.stops
        if stops.any and not stops.all_stopped and self._life.state is ACTIVE:
            feedback = stand_ins(feedback, stops.axes, self.last_good)
        if len(feedback) < 3:
            self.bad_axes = {a for a in (_PHI, _PSI, _THETA) if a not in feedback}
            return None
        fb = (feedback[_PHI], feedback[_PSI], feedback[_THETA])
        self.repeated = False
        if self._free_running:
            key = (id(fb[0]), id(fb[1]), id(fb[2]))
            if key == self._last_feedback and self.last_good is not None:
                # free-running drives: the latest samples again (no newer one yet); they
                # were judged when they arrived
                self.repeated = True
                return self.last_good
            self._last_feedback = key
        if self._life.stops.any:
            self.watch.on_feedback(fb)
        drive_ok = self._drive_ok
        for f in fb:
            if f.drive_enabled and not f.drive_fault:
                drive_ok[f.axis] = True
            else:
                self._drive_bad(f.axis, faulted=f.drive_fault)
        f0, f1, f2 = fb
        if not (f0.encoder_valid and f1.encoder_valid and f2.encoder_valid):
            self.bad_axes = {f.axis for f in fb if not f.encoder_valid}
            return None
        angle = (f0.angle_rad, f1.angle_rad, f2.angle_rad)
        rate = (f0.rate_rad_s, f1.rate_rad_s, f2.rate_rad_s)
        if not (
            isfinite(angle[0]) and isfinite(angle[1]) and isfinite(angle[2])
            and isfinite(rate[0]) and isfinite(rate[1]) and isfinite(rate[2])
        ):
            self._fault(ControllerFault.NONFINITE_INPUT)
            return None
        life = self._life
        prev, self._last_sample = self._last_sample, (angle, rate)
        if self.frozen_axes:
            self._unfreeze(prev, angle, rate)
        gate = self.gate
        if gate is not None:
            judged = gate.judge(k, angle, rate, self._outputs.last_torque_nm, life.stops.bits,
                                self._carried)
            if judged.frozen and life.state is ACTIVE:
                self._frozen_trip(prev, angle, rate)
            if judged.rejected:
                self.bad_axes = {Axis(judged.axis)} if judged.axis is not None else set()
                return self._implausible(judged.unpowered and judged.axis is not None)
        verdict = self._supervisor.check_feedback(
            k, angle, rate, self._outputs.last_torque_nm, active=life.state is ACTIVE,
            skip=life.stops.bits,
        )
        if verdict.latch:
            axis = Axis(verdict.axis) if verdict.axis is not None else None
            if verdict.latch & ControllerFault.FEEDBACK_FROZEN:
                self._frozen_trip(prev, angle, rate, axis)
            self._fault(verdict.latch, axis)
        if verdict.rejected:
            self.bad_axes = {Axis(verdict.axis)} if verdict.axis is not None else set()
            return self._implausible()
        if gate is not None:
            gate.accepted(k, angle, rate, self._carried)
        self.implausible_in_row = 0
        self.unpowered_in_row = 0
        return _measurement(angle, rate, self.vehicle_rate_rad_s, life.setpoint_rad)

    @property
    def margins(self) -> dict[str, float]:
        """The largest ratio measured / threshold of the model-based checks (innovation gate
        and following torque; absent where off)."""
        out = dict(self.gate.margins) if self.gate is not None else {}
        if self.following is not None:
            out["following_torque"] = self.following.margin
        return out

    def restart_checks(self) -> None:
        """After CLEAR_FAULTS: the model-based checks start afresh (a frozen axis stays
        suspect until its sample changes; the CRC window is kept: it is time, not state)."""
        if self.gate is not None:
            self.gate.reset()
        if self.following is not None:
            self.following.reset()

    def _implausible(self, unpowered: bool = False) -> None:
        """A sample rejected by a plausibility check: held like a missing one (unpowered:
        the gate found it moving as with none of its axis' torque)."""
        self._counts["implausible_samples"] += 1
        self._life.warnings |= ControllerWarning.FEEDBACK_REJECTED
        self.implausible_in_row += 1
        self.unpowered_in_row = self.unpowered_in_row + 1 if unpowered else 0
        return None

    def _frozen_trip(self, last: tuple[Vec3, Vec3] | None, angle: Vec3, rate: Vec3,
                     axis: Axis | None = None) -> None:
        """FEEDBACK_FROZEN (counted once per latch; `axis`: the one frozen axis, if known);
        the axes whose sample repeats the last one stay suspect until they change."""
        if not self._life.faults & ControllerFault.FEEDBACK_FROZEN:
            self._counts["frozen_trips"] += 1
        self._fault(ControllerFault.FEEDBACK_FROZEN, axis)
        for i in (0, 1, 2):
            if last is None or (last[0][i] == angle[i] and last[1][i] == rate[i]):
                self.frozen_axes.add(i)

    def _unfreeze(self, last: tuple[Vec3, Vec3] | None, angle: Vec3, rate: Vec3) -> None:
        """A suspect axis whose sample changed is live again."""
        if last is None:
            return
        for i in list(self.frozen_axes):
            if last[0][i] != angle[i] or last[1][i] != rate[i]:
                self.frozen_axes.discard(i)

    # ------------------------------------------------------------------ frame checks
    def on_feedback_crc(self, k: int, axis: Axis | None = None) -> None:
        """An AXIS_FB (of `axis`) failed its E2E CRC in cycle k: crc_limit failures within
        the window latch FEEDBACK_TIMEOUT (the stream is not to be trusted), on that axis
        when they all came from one."""
        failures = self._crc_failures
        failures.append((k, axis))
        while failures and failures[0][0] <= k - self._crc_window:
            failures.popleft()
        if len(failures) >= self._crc_limit and self._life.state is not INIT:
            axes = {a for _, a in failures}
            self._fault(ControllerFault.FEEDBACK_TIMEOUT,
                        axes.pop() if len(axes) == 1 else None)

    def on_applied_torque(self, k: int, axis: Axis, applied_nm: float) -> None:
        """An ENABLED drive's AppliedTorque read in cycle k: DRIVE_FAULT on its axis if it
        does not follow the commands while ACTIVE (its row: it cannot run SS1)."""
        following = self.following
        if following is None or self._life.state is not ACTIVE:
            return
        following.record(k - 1, self._outputs.last_torque_nm)
        if following.check(k, int(axis), applied_nm) is not None:
            self._counts["drive_fault_events"] += 1
            self._fault(ControllerFault.DRIVE_FAULT, axis, variant=TORQUE_VARIANT)

    def on_vehicle_rates(
        self, msg: can.Message, sample: VehicleRates, inputs: object
    ) -> None:
        """IMU case rates (rad/s): taken when all three are finite (a frame handler)."""
        p, q, r = sample.p_rad_s, sample.q_rad_s, sample.r_rad_s
        if isfinite(p) and isfinite(q) and isfinite(r):
            self.vehicle_rate_rad_s = (p, q, r)
            self.last_imu_s = self.clock.now_s()

    def on_case_rate(self, rate_rad_s: Vec3) -> None:
        """The case IMU's rate from CASE_RATES (the inertial profile's vehicle rates)."""
        self.vehicle_rate_rad_s = rate_rad_s
        self.last_imu_s = self.clock.now_s()

    def imu_timeout(self, now_s: float, started_s: float) -> None:
        """The IMU silent beyond its timeout (the node's clock): a still vehicle."""
        imu_silent = now_s - (self.last_imu_s if self.last_imu_s is not None else started_s)
        if imu_silent > self._imu_timeout_s:
            if not self.imu_lost:
                self._counts["imu_timeouts"] += 1
            self.imu_lost = True
            self.vehicle_rate_rad_s = ZERO3  # documented fallback: a still vehicle
        else:
            self.imu_lost = False
        if self.imu_lost:
            self._life.warnings |= ControllerWarning.IMU_TIMEOUT
