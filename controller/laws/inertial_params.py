"""The inertial laws' parameters: the attitude reference, each design's InertialParams
and how they are made from the spec (pure). controller.laws.inertial runs them and
re-exports every name here; its module docstring is the law's description."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from controller.enums import Design
from controller.errors import ConfigError
from controller.laws import case_estimate, ude
from controller.laws import kinematics as kin
from controller.laws.common import check_limits, check_nonzero
from controller.laws.design import ControlSpec, InertialSpec, go_diagonal, ude_filter_order
from controller.laws.gains import OuterLoopGains, gains_from_spec
from controller.laws.kinematics import Quat
from controller.laws.model import ZERO3, GimbalParams, Vec3
from controller.laws.rate_prediction import (
    MAX_GYRO_DELAY_SAMPLES,
    PREDICTION_TAU_FACTOR,
    prediction_weights,
)

# Earth's rotation rate (WGS-84, NIMA TR8350.2 Sec. 3.2.4), rad/s.
EARTH_RATE_RAD_S = 7.292115e-5


class Source(IntEnum):
    """Where the platform's inertial rate comes from."""

    DIRECT = 0  # the platform gyro
    INDIRECT = 1  # the case IMU through the gimbal kinematics (encoders)


def earth_rate_local_level(latitude_rad: float) -> Vec3:
    """Earth's rate in local-level axes (x north, y east, z down), rad/s."""
    if not (math.isfinite(latitude_rad) and abs(latitude_rad) <= 0.5 * math.pi):
        raise ConfigError(f"latitude must be finite and in [-90, 90] deg, got {latitude_rad!r}")
    return (
        EARTH_RATE_RAD_S * math.cos(latitude_rad),
        0.0,
        -EARTH_RATE_RAD_S * math.sin(latitude_rad),
    )


def pointing_from_angles(angles_rad: Vec3) -> Quat:
    """The pointing attitude qx(a) * qz(b) * qy(c) for three commanded angles, rad: the
    gimbal's own order, so the angles equal the gimbal angles when the case is at the
    reference frame's axes."""
    return kin.gimbal_rotation(angles_rad)


@dataclass(frozen=True, slots=True)
class ReferenceParams:
    """The attitude reference and the kinematic guards.

    earth_rate_ref_rad_s: Earth's rate in reference axes, rad/s (earth_rate_local_level;
    zeros: no latitude configured, the reference is inertial).
    follow_hold_rad: |psi| up to which the reference holds in space, rad; None: always
    hold. follow_time_constant_s: the washout's time constant beyond it, s.
    lock_onset_rad: |psi| from which J's inverse is damped, rad (the travel limit).
    transfer_time_constant_s: decay of the bumpless-transfer offset, s; None: 2 / k2.
    """

    earth_rate_ref_rad_s: Vec3 = ZERO3
    follow_hold_rad: float | None = None
    follow_time_constant_s: float = 10.0
    lock_onset_rad: float = kin.PSI_TRAVEL_LIMIT_RAD
    transfer_time_constant_s: float | None = None

    def __post_init__(self) -> None:
        w = tuple(float(v) for v in self.earth_rate_ref_rad_s)
        if len(w) != 3 or not all(math.isfinite(v) for v in w):
            raise ConfigError(f"earth_rate_ref_rad_s must be three finite values, got {w!r}")
        object.__setattr__(self, "earth_rate_ref_rad_s", w)
        hold = self.follow_hold_rad
        if hold is not None and not (math.isfinite(hold) and 0.0 < hold < self.lock_onset_rad):
            raise ConfigError(
                f"follow_hold_rad must be in (0, lock_onset_rad = {self.lock_onset_rad}), "
                f"got {hold!r}"
            )
        if not (math.isfinite(self.follow_time_constant_s) and self.follow_time_constant_s > 0):
            raise ConfigError(
                f"follow_time_constant_s must be > 0, got {self.follow_time_constant_s!r}"
            )
        if not (math.isfinite(self.lock_onset_rad) and 0.0 < self.lock_onset_rad < 0.5 * math.pi):
            raise ConfigError(f"lock_onset_rad must be in (0, pi/2), got {self.lock_onset_rad!r}")
        tt = self.transfer_time_constant_s
        if tt is not None and not (math.isfinite(tt) and tt > 0.0):
            raise ConfigError(f"transfer_time_constant_s must be > 0, got {tt!r}")


@dataclass(frozen=True, slots=True)
class InertialParams:
    """One inertial law. design: PD, FL, UDE or UDE2. b_per_kgm2: the g_o diagonal,
    1/(kg m^2). gains: the outer loop. torque_limit_nm: per joint, N m. nominal: the
    controller's model (FL). tau_s, filter_order: the UDE filter (UDE designs).
    observer: the UDE's parameters, derived (None for PD and FL). blend_per_s: the direct
    source's complementary-filter gain K (rad/s, 2 pi times [control.inertial]
    case_blend_hz; 0: the gyro's integral alone). case_filter: the case IMU's rate filter
    the latency prediction takes the case rate and its derivatives from
    (controller.laws.case_estimate.RateFilter, built by the node from the case IMU's
    preset and the wire; None: the quadratic through the last three samples).
    gyro_delay_samples: the platform gyro's group delay in control samples beyond the half
    sample of its delta angle (controller.laws.gyro_delays), which the direct source's rate
    prediction compensates (UDE designs; see "Gyro latency" below); None: no prediction
    (controller.laws.gyro_prediction decides, as the node does). prediction_tau_s: the
    time constant of the estimate's filter in it (None: PREDICTION_TAU_FACTOR times tau_s).
    predict_weights: derived, the weights of the last torque increments in it."""

    design: Design
    b_per_kgm2: Vec3
    gains: OuterLoopGains
    torque_limit_nm: Vec3
    nominal: GimbalParams
    tau_s: float
    filter_order: int
    reference: ReferenceParams = field(default_factory=ReferenceParams)
    blend_per_s: float = 0.0
    case_filter: case_estimate.RateFilter | None = None
    gyro_delay_samples: float | None = None
    prediction_tau_s: float | None = None
    observer: ude.UdeParams | None = field(init=False, repr=False, compare=False)
    predict_weights: tuple[float, ...] = field(init=False, repr=False, compare=False)
    onset_cos: float = field(init=False, repr=False, compare=False)
    transfer_tau_s: float = field(init=False, repr=False, compare=False)
    has_earth_rate: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "torque_limit_nm", check_limits("torque_limit_nm", self.torque_limit_nm)
        )
        object.__setattr__(self, "b_per_kgm2", check_nonzero("b_per_kgm2", self.b_per_kgm2))
        observer = None
        if self.design in (Design.UDE, Design.UDE2):  # the relative UDE's observer
            observer = ude.UdeParams(
                self.b_per_kgm2,
                self.tau_s,
                self.gains,
                self.torque_limit_nm,
                filter_order=self.filter_order,
            )
        object.__setattr__(self, "observer", observer)
        delay = self.gyro_delay_samples
        if delay is not None and not (isinstance(delay, int | float) and math.isfinite(delay)
                                      and 0.0 <= delay <= MAX_GYRO_DELAY_SAMPLES):
            raise ConfigError(f"gyro_delay_samples must be in [0, {MAX_GYRO_DELAY_SAMPLES}], "
                              f"got {delay!r}")
        object.__setattr__(self, "predict_weights", prediction_weights(delay)
                           if observer is not None and delay is not None else ())
        tp = self.prediction_tau_s
        if tp is None:
            object.__setattr__(self, "prediction_tau_s", PREDICTION_TAU_FACTOR * self.tau_s)
        elif not (math.isfinite(tp) and tp > 0.0):
            raise ConfigError(f"prediction_tau_s must be > 0, got {tp!r}")
        object.__setattr__(
            self, "onset_cos", kin.check_onset_cos(math.cos(self.reference.lock_onset_rad))
        )
        tt = self.reference.transfer_time_constant_s
        tau_tr = 2.0 / self.gains.k2_per_s if tt is None else tt
        object.__setattr__(self, "transfer_tau_s", tau_tr)
        object.__setattr__(
            self, "has_earth_rate", any(v != 0.0 for v in self.reference.earth_rate_ref_rad_s)
        )


def pointing_from_euler(yaw_rad: float, pitch_rad: float, roll_rad: float) -> Quat:
    """The pointing attitude of POINTING_SETPOINT: Z-Y-X Euler angles in the reference frame,
    qz(yaw) * qy(pitch) * qx(roll) (zeros: the reference frame's own axes)."""
    return kin.multiply(kin.multiply(kin.about_z(yaw_rad), kin.about_y(pitch_rad)),
                        kin.about_x(roll_rad))


def reference_from_spec(spec: InertialSpec) -> ReferenceParams:
    """The attitude reference of [control.inertial]: Earth's rate of its latitude (none
    without one), its follow mode."""
    lat = spec.latitude_deg
    return ReferenceParams(
        earth_rate_ref_rad_s=ZERO3 if lat is None else earth_rate_local_level(math.radians(lat)),
        follow_hold_rad=None if spec.follow_hold_deg is None else math.radians(
            spec.follow_hold_deg),
        follow_time_constant_s=spec.follow_time_constant_s,
    )


def make_laws(nominal: GimbalParams, control: ControlSpec) -> dict[Design, InertialParams]:
    """The inertial law of every design, from the spec and its [control.inertial] (no rate
    prediction: the node configures it, controller.laws.gyro_prediction)."""
    reference = reference_from_spec(control.inertial)
    return {d: make_params(d, nominal, control, reference) for d in Design}


def make_params(
    design: Design,
    nominal: GimbalParams,
    control: ControlSpec,
    reference: ReferenceParams | None = None,
    *,
    gyro_delay_samples: float | None = None,
) -> InertialParams:
    """The inertial law of `design` from the same nominal model and spec as the relative
    laws (gains from ts and zeta, g_o, the UDE filter of the design), its gyro latency's
    prediction for `gyro_delay_samples` (the platform gyro preset's group delay; None: no
    prediction. controller.laws.gyro_prediction.configured decides as the node does)."""
    order = ude_filter_order(design, control) if design in (Design.UDE, Design.UDE2) else 1
    return InertialParams(
        design=design,
        b_per_kgm2=go_diagonal(nominal, control),
        gains=gains_from_spec(control.settling_time_s, control.damping_ratio),
        torque_limit_nm=control.torque_limit_nm,
        nominal=nominal,
        tau_s=control.ude_tau_s,
        filter_order=order,
        reference=ReferenceParams() if reference is None else reference,
        blend_per_s=2.0 * math.pi * control.inertial.case_blend_hz,
        gyro_delay_samples=gyro_delay_samples,
    )
