"""The node's inertial stabilization: the sensor frames of the cycle, the mode and source in
force, and the pure inertial law (controller.laws.inertial) stepped on them.

Modes (CTRL_STATUS2.StabMode): RELATIVE runs the relative laws (controller.node.control);
INERTIAL holds the platform's attitude in space.  Sources (StabSource) in INERTIAL:

* DIRECT: the platform gyro (PLATFORM_RATES, the delta angle over the cycle that ends at
  SYNC(k)) closes the loop in platform axes; the encoders give the Jacobian, and with
  [control.inertial] case_blend_hz > 0 they and the case IMU bound the gyro's integral
  below that frequency (the law's complementary filter).
* INDIRECT: the case IMU (CASE_RATES: its delta angles over 2 ms, the mean rate valid at the
  middle of the interval less its preset's group delay and the latency stated beyond it:
  controller.laws.gyro_delays.case_imu_delay_s) and the encoders, with the law's
  latency prediction (its case rate filter from the case IMU's preset and the wire's LSB:
  case_rate_filter; the node runs it from its first case-IMU sample on and an engagement
  takes it over, or without the gyro waits for it to settle: controller.node.case_track).
  The fallback when the gyro is lost: a missing or unusable
  gyro frame is replaced by the last good one for at most max_hold_cycles cycles
  (GYRO_HELD), then the law runs indirect (GYRO_LOST latched in FaultBits2, FALLBACK
  warned, counted); it returns to DIRECT after RETURN_CYCLES good gyro frames in a row
  (hysteresis: a flickering gyro does not toggle the source).  Each switch is bumpless
  inside the law (the torque applied is its first demand, the UDE's estimate re-based).
* On the fd profile the same frames come MAC'd (PLATFORM_RATES_FD, CASE_RATES_FD: the same
  fields, the case IMU's over 1 ms), verified by the fd link before they reach here.  A gyro
  that has not answered since the node started (its first frame opens its interval and
  carries no angle) is not lost: an engagement before its first angle runs indirect for at
  most max_hold_cycles cycles and takes the gyro at its first good frame (``_opening``).
* ENCODERS: both inertial sensors lost: the relative hold (the relative law holds the
  measured gimbal angles of that instant), CASE_IMU_LOST latched.

Sensor faults (the rows of controller.node.reactions): a gyro frame at the gyro's range
(GYRO_SATURATED, or its own flag), its built-in test failed (GYRO_BIT), its deltas stuck or
its noise beyond its data sheet (GYRO_STUCK, GYRO_NOISY: controller.node.cross_check) make
the gyro distrusted: the law runs INDIRECT at once (no hold: a wrong sample is not a missing
one), visibly (FALLBACK, the bit latched), until CLEAR_FAULTS.  The cross-check of gyro,
encoders and case IMU blaming an encoder (CROSS_CHECK) is a feedback fault of that axis:
controller.node.sensor_health's feedback_suspect names it and the node's lifecycle reacts by
its row.
The case IMU at its range or stuck (the cross-check) is distrusted the same way: CASE_IMU_LOST
latched, its samples unused until CLEAR_FAULTS (the direct loop goes on without it; the
indirect one, the gyro gone too, becomes the relative hold).
The checks need the sensors' data-sheet figures (`sensors`: the bench scenario's or the
deployment's [sensors]); without them only loss, flags and the frame's range are checked.

The reference frame is the platform's own attitude at engagement, in inertial space
(CTRL_STATUS2 RefFrame SPACE_AT_ENGAGE) or, with a latitude configured, in the local-level
frame that turns with the Earth (EARTH_AT_ENGAGE: the hold is ground-fixed); with the
follow mode configured ([control.inertial] follow_hold_deg) its heading follows the case
beyond the hold band (HEADING_FOLLOW, with a latitude or without: pitch and roll are held
as that says).  The configuration decides it (InertialSpec.ref_frame), never whether the
heading is following at the moment: RefFrame states what the reference is defined
against, so it does not toggle as psi crosses the band.  A POINTING_SETPOINT asking for
another frame is never taken (controller.node.lifecycle: SETPOINT_KIND_REJECTED, the
pointing in force kept, an engagement under it at the attitude of the instant), while the
command it came with acts.  The pointing
(POINTING_SETPOINT's Z-Y-X angles, zeros by default) is held in it, so pointing zeros
holds the attitude the platform had when the loop engaged (an arm in inertial mode, a
switch to it), and a switch is bumpless in attitude as in torque.  With a
latitude configured, Earth's rate is resolved in that frame taking the case as level and
north-aligned at engagement (an assumption: the bench has no heading reference).  The
platform gyro's bias is averaged while READY with the vehicle at rest
(controller.node.rest_bias, [control.inertial] gyro_bias_window_s; the Earth rate of a
configured latitude removed, never learned as bias; at rest by the encoders, the gyro's
own mean rate and the case IMU's rate when trusted) and
removed from engagement on; the cross-check takes off the gyro its bias relative to the
case IMU, learned with it.
Mode switches come from the configuration (the mode a run starts in) and from the
authenticated operator's SELECT_MODE;
relative <-> inertial is bumpless (the last applied torque is the inertial law's first
demand; the UDE estimate maps between joint and platform axes, controller.laws.ude_frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from controller.enums import Design, StabilizationMode, StabSource, WireProfile
from controller.laws import case_estimate, inertial, ude, ude_frames
from controller.laws import kinematics as kin
from controller.laws.common import Measurement
from controller.laws.design import InertialSpec
from controller.laws.gyro_delays import case_imu_delay_s, platform_gyro_delay_samples
from controller.laws.gyro_figures import GYRO_FIGURES
from controller.laws.gyro_prediction import configured
from controller.laws.inertial import InertialParams, InertialState, Source
from controller.laws.model import ZERO3, Vec3
from controller.node.case_track import CaseTrack
from controller.node.cross_check import CheckFigures
from controller.node.loop_config import LoopConfig
from controller.node.rest_bias import RestBias, less_bias
from controller.node.sensor_health import SensorHealth
from controller.wire.contract import signal_range
from controller.wire.samples import (
    CaseRates,
    CaseRatesFd,
    FaultBits2,
    PlatformRates,
    PlatformRatesFd,
    PointingSetpoint,
    WarningBits2,
)
from controller.wire.schedule import cycle_schedule
from controller.wire.specs import CASE_RATES, CASE_RATES_FD

RETURN_CYCLES = 50
"""Good gyro frames in a row before INDIRECT returns to DIRECT: 50 ms, an eighth of the
outer loop's 0.4 s settling time (the hand-over transient has decayed to a few percent of
the previous one before the next can start)."""

CASE_IMU_TIMEOUT_CYCLES = 10
"""A case-IMU sample older than this many cycles (5 of its 2 ms samples) is not used: past
it the latency prediction extrapolates a 1 Hz rocking by more than the indirect budget.
Its age is counted from the cycle it answers (its SyncCounter's k), not its arrival."""

CASE_MOTION_RATE_RAD_S = 1.0
"""The stated case motion of the rate filter (controller.laws.case_estimate.CaseMotion): a
case rate up to 1 rad/s (57 deg/s) per axis, at frequencies up to the outer loop's natural
frequency sqrt(k1)."""

_isfinite = math.isfinite  # bound once: the rate frames' handlers run on every frame
_NONE = FaultBits2(0)
_NO_WARNING = WarningBits2(0)
_SOURCES = {Source.DIRECT: StabSource.DIRECT, Source.INDIRECT: StabSource.INDIRECT}


def case_rate_filter(case_imu: str | None, interval_s: float, profile: WireProfile,
                     k1_per_s2: float) -> case_estimate.RateFilter:
    """The indirect prediction's case rate filter: the noise of one sample from the case
    IMU's preset (None: the ideal case IMU, the wire's quantization alone) and the
    profile's CASE_RATES LSB (the DBC), the stated case motion up to CASE_MOTION_RATE_RAD_S
    at the outer loop's natural frequency sqrt(k1) (controller.laws.case_estimate)."""
    fig = GYRO_FIGURES[case_imu or "ideal"]
    message = CASE_RATES_FD if profile is WireProfile.FD else CASE_RATES
    _, _, wire_lsb, *_ = signal_range(message, "DeltaAngleP")
    lsb = math.hypot(wire_lsb, fig.delta_angle_lsb_rad or 0.0)
    noise = case_estimate.measurement_noise_rad_s(interval_s, fig.arw_rad_rt_s, lsb)
    motion = case_estimate.CaseMotion(CASE_MOTION_RATE_RAD_S, math.sqrt(k1_per_s2))
    return case_estimate.RateFilter(interval_s, noise, motion)


class Stabilization:
    """The mode, the source and the inertial law's state of one node (see the module
    docstring). laws: the inertial law of every design (None: no inertial mode)."""

    def __init__(self, laws: dict[Design, InertialParams] | None, spec: InertialSpec,
                 mode: str, config: LoopConfig, counts: dict[str, int],
                 sensors=None) -> None:
        self.laws = laws
        self.spec = spec
        self.mode = StabilizationMode.INERTIAL if mode == "inertial" else StabilizationMode.RELATIVE
        self.source = StabSource.NONE
        self.ref_frame = spec.ref_frame  # the configuration's (InertialSpec.ref_frame)
        self.law_state: InertialState | None = None
        self.fault_bits2 = _NONE
        self.warning_bits2 = _NO_WARNING  # since the last CTRL_STATUS2
        self.wait_k = -1  # the last cycle whose torque an engagement's wait held (CaseTrack)
        self.pointing = kin.IDENTITY
        self._pointing_sample: PointingSetpoint | None = None
        self._counts = counts
        self._period_s = config.period_s
        self._max_hold = config.max_hold_cycles
        self._use_gyro = spec.source == "direct"
        gyro_every, case_every = cycle_schedule(config.wire_profile).rate_periods
        # the profile carries the platform gyro and the case IMU's delta angles
        self.capable = laws is not None and gyro_every > 0 and case_every > 0
        self._case_interval_s = max(1, case_every) * config.period_s
        filt = None
        if self.capable:  # the case rate filter and the gyro's delay, in every design's law
            filt = case_rate_filter(None if sensors is None else sensors.case_imu,
                                    self._case_interval_s, config.wire_profile,
                                    next(iter(laws.values())).gains.k1_per_s2)
            delay = platform_gyro_delay_samples(sensors)
            self.laws = laws = {d: configured(replace(p, case_filter=filt), config.period_s,
                                              delay) for d, p in laws.items()}
        # its time of validity: the middle of its interval less this (the preset's group
        # delay when `sensors` names it, and the stated latency beyond it)
        self._case_delay_s = case_imu_delay_s(
            None if sensors is None else sensors.case_imu, self._case_interval_s,
            spec.case_imu_latency_s)
        figures = None if sensors is None or not self.capable else CheckFigures.of(
            sensors.platform_gyro, sensors.case_imu, config.period_s,
            case_every, spec.case_imu_latency_s)
        self.health = SensorHealth(figures, self._latch, counts)
        self._case_delta: Vec3 = ZERO3
        self._case_cycle = -1
        self._gyro: Vec3 | None = None  # this cycle's gyro delta
        self._gyro_k = -1
        self._gyro_missing = self._gyro_good = 0
        self._gyro_opening = False  # engaged before the gyro's first interval (_opening)
        self._fallen = False  # the direct loop runs indirect: the gyro lost or distrusted
        self._case_rate: Vec3 | None = None
        self._track = CaseTrack(filt, config.period_s, CASE_IMU_TIMEOUT_CYCLES, sensors)
        self._case_valid_s = 0.0
        self._case_k = -1
        self._case_new = False
        self._params: dict[Design, InertialParams] = {}  # the laws of this engagement
        ref = inertial.reference_from_spec(spec)
        self._earth = ref.earth_rate_ref_rad_s
        self._rest = RestBias(spec.gyro_bias_window_s, config.period_s, self._case_interval_s,
                              self._earth)

    @property
    def inertial(self) -> bool:
        return self.mode is StabilizationMode.INERTIAL

    @property
    def case_rate_rad_s(self) -> Vec3 | None:
        """The newest case-IMU rate (rad/s, case axes), or None (none, or distrusted)."""
        return None if self.health.case_distrusted else self._case_rate

    # ----------------------------------------------------------------- the frames
    def on_platform_rates(self, sample: PlatformRates | PlatformRatesFd, k: int) -> bool:
        """A decoded PLATFORM_RATES; True if it is this cycle's, usable."""
        d = sample.delta_angle_rad
        self.health.gyro_frame(d, sample.saturated, sample.bit_fail)
        if sample.cycle != k or not sample.valid or sample.bit_fail or sample.saturated \
                or sample.restart or self.health.gyro_distrusted:
            return False
        if not (_isfinite(d[0]) and _isfinite(d[1]) and _isfinite(d[2])):
            return False
        self._gyro, self._gyro_k = d, k
        return True

    def on_case_rates(self, sample: CaseRates | CaseRatesFd, k: int) -> None:
        """A decoded CASE_RATES: the mean rate over its interval, valid at its middle less
        the stated latency (absolute time of the node's cycles)."""
        x, y, z = d = sample.delta_angle_rad
        usable = sample.valid and not sample.saturated and not sample.bit_fail and (
            _isfinite(x) and _isfinite(y) and _isfinite(z))
        if not self.health.case_frame(d, usable, sample.restart):
            return
        self._case_delta, self._case_cycle = d, sample.cycle
        h = self._case_interval_s
        w = (x / h, y / h, z / h)
        valid_s = sample.cycle * self._period_s - 0.5 * h - self._case_delay_s
        # the node's own case estimate without the case IMU's bias learned at rest, as the
        # law's (it seeds the law's at the engagement)
        self._track.book(less_bias(w, self._rest.case_bias_rad_s(), 1.0), valid_s, h, k)
        self._case_rate, self._case_valid_s, self._case_k = w, valid_s, k
        self._case_new = True

    def _latch(self, bit: FaultBits2) -> None:
        if not self.fault_bits2 & bit:
            self._counts["fault_latches"] += 1
        self.fault_bits2 |= bit

    def clear(self) -> None:
        """CLEAR_FAULTS: the second fault word too; the gyro trusted again (its checks
        start over). A gyro distrusted until now had its frames refused, so it is not lost:
        it is waited for as at an engagement (``_opening``), and the law returns to DIRECT
        after RETURN_CYCLES good frames."""
        self.fault_bits2 = _NONE
        if self.health.gyro_distrusted:
            self._gyro_opening, self._gyro_missing = True, 0
        self.health.clear()

    # ----------------------------------------------------------------- READY
    def at_rest(self, meas: Measurement | None, k: int) -> None:
        """READY: the sensors' biases averaged at rest, cycle k's samples once (RestBias)."""
        if meas is not None:  # a case-IMU rate older than its timeout is none
            fresh = k - self._case_k <= CASE_IMU_TIMEOUT_CYCLES
            self._rest.cycle(meas, self._gyro if self._gyro_k == k else None,
                             self.case_rate_rad_s if fresh else None,
                             self._case_delta if self._case_k == k else None)

    def gyro_bias_rad_s(self) -> Vec3:
        """The bias the law removes: the average of a full window, else zero."""
        return self._rest.law_bias_rad_s()

    # ----------------------------------------------------------------- engagement
    def engage(self, design: Design, meas: Measurement, last_torque_nm: Vec3 | None,
               relative_state=None, pointing: PointingSetpoint | None = None) -> None:
        """Start (or take over) the inertial law from the measured state: the reference is
        the case's attitude now; `last_torque_nm` the torque applied last (None: from rest);
        `relative_state` the relative UDE's state (its estimate carries over)."""
        params = self._engaged(design, meas.angle_rad)
        rel = relative_state if isinstance(relative_state, ude.UdeState) else None
        self.set_pointing(pointing)
        # the reference frame is the platform's attitude now: the case's is its inverse
        case0 = kin.conjugate(kin.gimbal_rotation(meas.angle_rad))
        w, wd = self._case_motion()
        self.law_state = inertial.initial_state(
            params, meas.angle_rad, case0, last_torque_nm=last_torque_nm, relative_ude=rel,
            qd_rad_s=meas.rate_rad_s, w_case_rad_s=w, wd_case_rad_s2=wd,
            gyro_bias_rad_s=self.gyro_bias_rad_s(),
            case_bias_rad_s=self._rest.case_bias_rad_s(), period_s=self._period_s)
        self._track.engaged(last_torque_nm, rel)
        self._gyro_missing, self._fallen = 0, False
        self._gyro_good = RETURN_CYCLES
        self._gyro_opening = self._gyro is None  # no usable delta since the node started
        self._case_new = self._case_rate is not None
        self.health.reset()

    def _case_motion(self) -> tuple[Vec3, Vec3]:
        """The hand-over's case motion now (CaseTrack.motion: at the gyro's time, DIRECT)."""
        direct = self._use_gyro and self.source is not StabSource.INDIRECT
        return self._track.motion(max(self._gyro_k, self._case_k), direct and not
                                  self.health.gyro_distrusted, self.health.case_distrusted)

    def _engaged(self, design: Design, angle_rad: Vec3) -> InertialParams:
        """The law of `design` for this engagement: Earth's rate (if configured) resolved
        in the reference frame, the platform's attitude now (case level, north-aligned)."""
        params = self.laws[design]
        if params.has_earth_rate:
            e = kin.rotate_inverse(kin.gimbal_rotation(angle_rad), self._earth)
            params = replace(params, reference=replace(params.reference,
                                                       earth_rate_ref_rad_s=e))
        self._params[design] = params
        return params

    def set_pointing(self, pointing: PointingSetpoint | None) -> None:
        """The pointing attitude of an authenticated POINTING_SETPOINT (None: keep)."""
        if pointing is not None:
            self.pointing = inertial.pointing_from_euler(pointing.yaw_rad, pointing.pitch_rad,
                                                         pointing.roll_rad)

    def relative_state(self, design: Design, relative_law, meas: Measurement):
        """The relative law's state taking over from the inertial one (the UDE's estimate
        mapped back to joint axes; a fresh state for the other designs)."""
        params = self._params.get(design) or self.laws[design]
        st = self.law_state
        obs = params.observer
        if st is None or obs is None or not isinstance(relative_law.params, ude.UdeParams):
            return relative_law.initial_state()
        return ude_frames.to_joint(obs, st.ude, relative_law.params, meas.angle_rad,
                                   meas.rate_rad_s, *self._case_motion(), params.onset_cos,
                                   self._period_s)

    def _checked_gyro(self, k: int) -> Vec3 | None:
        """Cycle k's gyro delta as the cross-check judges it (None: none this cycle): less
        its bias relative to the case IMU learned at rest (controller.node.rest_bias)."""
        return None if self._gyro_k != k else less_bias(
            self._gyro, self._rest.check_bias_rad_s(), self._period_s)

    # ----------------------------------------------------------------- the cycle
    def step(self, design: Design, meas: Measurement, k: int,
             bounds: tuple[Vec3, Vec3] | None, pointing: PointingSetpoint | None = None,
             held: bool = False):
        """The inertial law on cycle k: (torque, d_hat, saturated) or None when neither
        inertial sensor answers (the caller runs the relative hold). `pointing`: the
        operator's latest authenticated one (taken when it changed). `held`: `meas` is the
        last good measurement held for a missing or rejected one (controller.node.feedback):
        the law runs on it, the cross-check does not take it for cycle k's encoders."""
        if pointing is not self._pointing_sample:
            self._pointing_sample = pointing
            self.set_pointing(pointing)
        self.health.cycle(k, None if held else meas, self._checked_gyro(k),
                          (self._case_cycle, self._case_delta) if self._case_new else None)
        dth = self._gyro_of(k)
        case = None if self.health.case_distrusted else self._case_rate
        # stale by the cycle it answers: a late or frozen-counter sample is not waited on
        if case is not None and k - self._case_cycle > CASE_IMU_TIMEOUT_CYCLES:
            case = None
        if dth is None and case is None:
            self._latch(FaultBits2.CASE_IMU_LOST)
            return None
        state = self.law_state
        if state is None:
            self.engage(design, meas, None)
            state = self.law_state
        if state.t_s == 0.0:  # the law's first step: wait, or seed (CaseTrack)
            held = self._track.hold(dth is None, self.laws[design].torque_limit_nm, bounds)
            if held is not None:  # inside this cycle's bounds, as a demand is
                self.wait_k = k
                return held[0], ZERO3, held[1]
            if self._track.resume is not None:  # engage now, from the torque held
                self.engage(design, meas, *self._track.resume)
                state = self.law_state
            if self._track.seed and case is not None:  # it holds every sample so far
                self._case_new = self._track.seed = False
                state = replace(state, case=self._track.seeded(state.case, k))
        params = self._params.get(design) or self._engaged(design, meas.angle_rad)
        age = k * self._period_s - self._case_valid_s if case is not None else 0.0
        m = inertial.InertialMeasurement(
            meas.angle_rad, meas.rate_rad_s, self.pointing, dth, case, age,
            self._case_new and case is not None, bounds, self._case_interval_s)
        self._case_new = False
        self.law_state, out = inertial.step(params, state, m, self._period_s)
        source = _SOURCES[out.source]
        fallen = source is StabSource.INDIRECT and self._use_gyro and (
            self.health.gyro_distrusted or not self._gyro_opening)  # not its first frame's wait
        if fallen and not self._fallen:  # the gyro lost or distrusted (DIRECT, an engagement)
            self.warning_bits2 |= WarningBits2.FALLBACK
        self.source, self._fallen = source, fallen
        return out.torque_nm, out.d_hat_rad_s2, out.saturated

    def _gyro_of(self, k: int) -> Vec3 | None:
        """This cycle's gyro delta, or the held one, or None (the law runs indirect)."""
        if not self._use_gyro or self.health.gyro_distrusted or self._opening(k):
            return None
        if self._gyro_k == k:
            dth = self._gyro
            self._gyro_missing = 0
            self._gyro_good += 1
            if self.source is StabSource.INDIRECT and self._gyro_good < RETURN_CYCLES:
                return None  # back to DIRECT only after RETURN_CYCLES good frames
            return dth
        self._gyro_good = 0
        self._gyro_missing += 1
        if self._gyro_missing <= self._max_hold and k - self._gyro_k <= self._max_hold \
                and self._gyro is not None and self.source is not StabSource.INDIRECT:
            self.warning_bits2 |= WarningBits2.GYRO_HELD  # the newest usable delta, at most
            return self._gyro  # max_hold cycles old (not one from before a relative spell)
        if not self.fault_bits2 & FaultBits2.GYRO_LOST:
            self._counts["fallbacks"] = self._counts.get("fallbacks", 0) + 1
        self._latch(FaultBits2.GYRO_LOST)
        return None

    def _opening(self, k: int) -> bool:
        """True while an engagement waits for the gyro's first interval: a gyro that has
        not answered since the node started (its first frame, the restart frame, opens the
        interval and carries no angle) is not lost; the law runs indirect for those cycles,
        at most max_hold_cycles of them, and takes the gyro at its first good frame without
        the return hysteresis (it was never lost). Past them it is lost as any other."""
        if not self._gyro_opening:
            return False
        if self._gyro_k == k or self._gyro_missing >= self._max_hold:
            self._gyro_opening = False
            return False
        self._gyro_missing += 1
        return True

    def disengage(self) -> None:
        """Out of ACTIVE (or back to relative): the law restarts at the next engagement."""
        self.law_state = None
        self.source = StabSource.NONE if not self.inertial else self.source

    def switch_design(self, old: Design, new: Design, angle_rad: Vec3) -> None:
        """A design switch in the inertial mode at gimbal angles `angle_rad` (the switching
        cycle's measurement): the attitude estimate and the reference stay; the UDE's
        estimate changes order, the torque applied last is the new law's first demand, the
        gyro rate's prediction starts from it (inertial.handed_over)."""
        st = self.law_state
        if st is None:
            return
        params = self.laws[new]
        if old in self._params:  # the same reference as the engagement's
            params = replace(params, reference=self._params[old].reference)
        old_law, self._params[new] = self._params.get(old) or self.laws[old], params
        self.law_state = inertial.handed_over(params, old_law, st, angle_rad, self._period_s)


@dataclass(frozen=True)
class InertialSetup:
    """What a node needs for the inertial mode: the inertial law of every design, the
    [control.inertial] settings, the mode it starts in and the sensors' presets."""

    laws: dict[Design, InertialParams]
    spec: InertialSpec
    mode: str = "relative"
    sensors: object | None = None  # a SensorsSpec: the presets the checks' gates use

    @classmethod
    def from_spec(cls, nominal, control, sensors=None) -> InertialSetup:
        """From the nominal model and the validated design specification (`sensors`: the
        inertial sensors' presets, controller.spec.vehicle.SensorsSpec; None: unknown)."""
        return cls(inertial.make_laws(nominal, control), control.inertial,
                   control.stabilization, sensors)

