"""The true plant: exogenous inputs and a fixed-step RK4 integrator (pure, no I/O).

Time t is in seconds from the start of the run. Between two control samples the joint
torque is held constant (zero-order hold); the disturbance and the vehicle motion are
evaluated continuously inside the integrator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.model import GimbalParams, Vec3, joint_acceleration
from controller.scenario import DisturbanceSpec, VehicleMotionSpec


@dataclass(frozen=True, slots=True)
class PlantState:
    """Joint angles (rad) and rates (rad/s), order (phi, psi, theta)."""

    angle_rad: Vec3
    rate_rad_s: Vec3


@dataclass(frozen=True, slots=True)
class Exogenous:
    """The plant's exogenous inputs as functions of time (pure)."""

    disturbance: DisturbanceSpec
    vehicle: VehicleMotionSpec

    def disturbance_rad_s2(self, t_s: float) -> Vec3:
        """The disturbance as joint acceleration (mode "acceleration"), rad/s^2."""
        s = math.sin(
            2.0 * math.pi * self.disturbance.frequency_hz * t_s + self.disturbance.phase_rad
        )
        a = self.disturbance.acceleration_amplitude_rad_s2()
        return (a[0] * s, a[1] * s, a[2] * s)

    def disturbance_nm(self, t_s: float) -> Vec3:
        """The disturbance amplitude_nm * sin(...) (mode "torque"), N m."""
        s = math.sin(
            2.0 * math.pi * self.disturbance.frequency_hz * t_s + self.disturbance.phase_rad
        )
        a = self.disturbance.amplitude_nm
        return (a[0] * s, a[1] * s, a[2] * s)

    def vehicle_rate_rad_s(self, t_s: float) -> Vec3:
        """Case rates (p, q, r), rad/s."""
        v = self.vehicle
        return tuple(  # type: ignore[return-value]
            a * math.sin(2.0 * math.pi * f * t_s)
            for a, f in zip(v.rate_amplitude_rad_s, v.rate_frequency_hz, strict=True)
        )

    def vehicle_accel_rad_s2(self, t_s: float) -> Vec3:
        """Time derivative of the case rates, rad/s^2."""
        v = self.vehicle
        return tuple(  # type: ignore[return-value]
            a * 2.0 * math.pi * f * math.cos(2.0 * math.pi * f * t_s)
            for a, f in zip(v.rate_amplitude_rad_s, v.rate_frequency_hz, strict=True)
        )


def derivative(
    params: GimbalParams, exo: Exogenous, t_s: float, y: tuple[float, ...], torque_nm: Vec3
) -> tuple[float, ...]:
    """d/dt of the state y = (q, qd) under actuator torque `torque_nm` (pure Python tuples:
    this is the emulator's hot path)."""
    q = (y[0], y[1], y[2])
    qd = (y[3], y[4], y[5])
    w, wd = exo.vehicle_rate_rad_s(t_s), exo.vehicle_accel_rad_s2(t_s)
    if exo.disturbance.mode == "torque":
        dist = exo.disturbance_nm(t_s)
        total = (torque_nm[0] + dist[0], torque_nm[1] + dist[1], torque_nm[2] + dist[2])
        qdd = joint_acceleration(params, q, qd, total, w, wd)
    else:
        # M^-1 (M a) = a: the imposed acceleration disturbance adds directly.
        a = exo.disturbance_rad_s2(t_s)
        qdd = joint_acceleration(params, q, qd, torque_nm, w, wd)
        qdd = (qdd[0] + a[0], qdd[1] + a[1], qdd[2] + a[2])
    return (qd[0], qd[1], qd[2], qdd[0], qdd[1], qdd[2])


def _axpy(y: tuple[float, ...], h: float, k: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(yi + h * ki for yi, ki in zip(y, k, strict=True))


def rk4_step(
    params: GimbalParams,
    exo: Exogenous,
    state: PlantState,
    t_s: float,
    torque_nm: Vec3,
    period_s: float,
    substeps: int,
) -> PlantState:
    """Advance the plant by `period_s` with the torque held, `substeps` RK4 steps."""
    y = state.angle_rad + state.rate_rad_s
    h = period_s / substeps
    t = t_s
    for _ in range(substeps):
        k1 = derivative(params, exo, t, y, torque_nm)
        k2 = derivative(params, exo, t + 0.5 * h, _axpy(y, 0.5 * h, k1), torque_nm)
        k3 = derivative(params, exo, t + 0.5 * h, _axpy(y, 0.5 * h, k2), torque_nm)
        k4 = derivative(params, exo, t + h, _axpy(y, h, k3), torque_nm)
        y = tuple(
            yi + (h / 6.0) * (a + 2.0 * b + 2.0 * c + d)
            for yi, a, b, c, d in zip(y, k1, k2, k3, k4, strict=True)
        )
        t += h
    return PlantState(angle_rad=(y[0], y[1], y[2]), rate_rad_s=(y[3], y[4], y[5]))


def joint_accel_now(
    params: GimbalParams, exo: Exogenous, state: PlantState, t_s: float, torque_nm: Vec3
) -> Vec3:
    """The plant's true joint acceleration at t under `torque_nm`, rad/s^2."""
    d = derivative(params, exo, t_s, state.angle_rad + state.rate_rad_s, torque_nm)
    return (float(d[3]), float(d[4]), float(d[5]))
