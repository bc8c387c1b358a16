"""The emulator's inertial truth and its inertial sensors, at each SYNC.

Truth (bench-only: the --truth file and the scoring, never an input of the controller):
at t_k the case's attitude relative to NED (from the motion profile, exact) and the
platform's, platform = case * Rx(phi) Rz(psi) Ry(theta) (plant_emulator.plant.attitude),
with NED's own attitude relative to inertial space (the Earth's rotation, identity when it
is excluded).

Sensors: a gyro triad (plant_emulator.plant.sensors.Gyro) is handed the exact rotation
increment of its body relative to inertial space since its previous sample,
log(q_prev* q_now) with q = (NED in inertial) * (body in NED): the case IMU on the case,
the platform gyro on the platform (inner body).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from controller.errors import ConfigError
from controller.laws.model import Vec3
from controller.spec.vehicle import SensorsSpec
from plant_emulator.plant.attitude import (
    Quat,
    platform_attitude,
    quat_mul,
    rotation_increment,
)
from plant_emulator.plant.sensors import Gyro, GyroSample, GyroSpec, preset


class TruthSample(NamedTuple):
    """The true state at t_s: gimbal angles (phi, psi, theta), rad; the case's attitude
    relative to NED; NED's attitude relative to inertial space (the frame that was NED at
    t = 0)."""

    t_s: float
    angle_rad: Vec3
    case: Quat
    reference: Quat

    @property
    def platform(self) -> Quat:
        """The platform's attitude relative to NED: case * Rx(phi) Rz(psi) Ry(theta)."""
        return platform_attitude(self.case, self.angle_rad)

    def platform_inertial(self) -> Quat:
        """The platform's attitude relative to inertial space."""
        return quat_mul(self.reference, self.platform)

    def case_inertial(self) -> Quat:
        return quat_mul(self.reference, self.case)


def truth_at(exo, t_s: float, angle_rad: Vec3) -> TruthSample:
    """The truth at t_s for the plant's angles `angle_rad`, from `exo`'s case motion (an
    Exogenous, or anything with case_attitude and reference_attitude)."""
    return TruthSample(t_s, angle_rad, exo.case_attitude(t_s), exo.reference_attitude(t_s))


class BodyGyro:
    """A gyro triad on a body: :meth:`sample` takes the body's attitude relative to inertial
    space at the sample instant and returns the gyro's output over the interval since the
    previous sample (the first interval starts at `start_s`, from `start_attitude`)."""

    __slots__ = ("gyro", "_q")

    def __init__(self, spec: GyroSpec, seed: int, start_s: float, start_attitude: Quat) -> None:
        self.gyro = Gyro(spec, seed, start_s=start_s)
        self._q = start_attitude

    def sample(self, t_s: float, attitude: Quat) -> GyroSample:
        increment = rotation_increment(self._q, attitude)
        self._q = attitude
        return self.gyro.sample(t_s, increment)


def running_case_gyro(spec: GyroSpec, seed: int, attitude) -> BodyGyro:
    """The case IMU's gyro model as a sensor that has run before t = 0 (the case's motion
    is defined there; `attitude(t)`: the case's attitude relative to inertial space): its
    next interval is [-period, 0], and a delayed preset has already emitted the samples its
    delay holds, so its output at t = 0 is the past motion delayed, not its delay line's
    start (zeros: a case at rest while it turns)."""
    period = spec.sample_period_s
    ahead = math.ceil(spec.delay_samples)
    start = -(1 + ahead) * period
    gyro = BodyGyro(spec, seed, start, attitude(start))
    for i in range(1, ahead + 1):
        t = start + i * period
        gyro.sample(t, attitude(t))
    return gyro


class PlatformGyro:
    """The gyro on the platform (inner body), started at its first sample."""

    __slots__ = ("spec", "seed", "body")

    def __init__(self, spec: GyroSpec, seed: int) -> None:
        self.spec, self.seed = spec, seed
        self.body: BodyGyro | None = None


def platform_gyro_sample(gyro: PlatformGyro, truth: TruthSample) -> GyroSample | None:
    """The platform gyro's output at truth.t_s: its delta angles (platform axes) since its
    previous sample, from the exact rotation increment of the platform's attitude relative
    to inertial space. None at the first sample (its interval starts there)."""
    q = truth.platform_inertial()
    if gyro.body is None:
        gyro.body = BodyGyro(gyro.spec, gyro.seed, truth.t_s, q)
        return None
    return gyro.body.sample(truth.t_s, q)


class CaseImu:
    """The vehicle IMU's rates for VEHICLE_RATES at t_s (rad/s, case axes, relative to
    inertial space).

    spec None: the true case rate at t_s (an ideal rate sensor: what the bench always sent).
    Otherwise the gyro model sampled every `period_s` (the VEHICLE_RATES period) from the
    case's exact rotation increment, its delta angles divided by the interval: the mean rate
    over the last sample period, with the preset's errors.

    Its first sample, at t = 0, covers [-period_s, 0] (the motion profile is defined
    before the run starts), so every output is one whole interval of the model, and a
    delayed preset's first outputs are the motion before t = 0 (running_case_gyro).
    """

    __slots__ = ("exo", "_gyro")

    def __init__(self, exo, spec: GyroSpec | None, seed: int, period_s: float) -> None:
        self.exo = exo
        self._gyro: BodyGyro | None = None
        if spec is not None:
            if not hasattr(exo, "case_attitude"):
                raise ConfigError(
                    "a case IMU model needs the case's attitude: replayed rates carry none"
                )
            self._gyro = running_case_gyro(spec.with_period(period_s), seed, self._attitude)

    def _attitude(self, t_s: float) -> Quat:
        exo = self.exo
        return quat_mul(exo.reference_attitude(t_s), exo.case_attitude(t_s))

    def rates_rad_s(self, t_s: float) -> Vec3:
        gyro = self._gyro
        if gyro is None:
            return self.exo.vehicle_rate_rad_s(t_s)
        dt = t_s - gyro.gyro.time_s
        d = gyro.sample(t_s, self._attitude(t_s)).delta_angle_rad
        return (d[0] / dt, d[1] / dt, d[2] / dt)


def scenario_sensors(
    sensors: SensorsSpec, exo, period_s: float, imu_period_s: float, *,
    delta_angles: bool = False,
) -> tuple[CaseImu, PlatformGyro]:
    """The emulator's case IMU (sampled every imu_period_s, its frame's period) and
    platform gyro (every period_s, on SYNC) from the scenario's [sensors].

    delta_angles: the case IMU's frame carries delta angles over its period (the fd
    profile's CASE_RATES_FD), so an absent case_imu is the ideal preset over that period
    (the interval's exact rotation: its mean rate, as on the inertial profile's CASE_RATES),
    not VEHICLE_RATES' true rate at the instant, which such a frame would state half a
    period early; motion without an attitude (replayed rates) keeps its recorded rates."""
    name = sensors.case_imu
    if name is None and delta_angles and hasattr(exo, "case_attitude"):
        name = "ideal"
    imu = None if name is None else preset(name, imu_period_s)
    return (
        CaseImu(exo, imu, sensors.case_imu_seed, imu_period_s),
        PlatformGyro(preset(sensors.platform_gyro, period_s), sensors.platform_gyro_seed),
    )
