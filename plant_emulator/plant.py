"""The true plant: exogenous inputs and a fixed-step RK4 integrator (pure, no I/O).

Time t is in seconds from the start of the run. Between two control samples the joint
torque is held constant (zero-order hold); the disturbance and the vehicle motion are
evaluated continuously inside the integrator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.model import GimbalParams, Vec3, joint_acceleration, mass_matrix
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
        s = math.sin(2.0 * math.pi * self.disturbance.frequency_hz * t_s + self.disturbance.phase_rad)
        a = self.disturbance.acceleration_amplitude_rad_s2()
        return (a[0] * s, a[1] * s, a[2] * s)

    def disturbance_nm(self, t_s: float) -> Vec3:
        """The disturbance amplitude_nm * sin(...) (mode "torque"), N m."""
        s = math.sin(2.0 * math.pi * self.disturbance.frequency_hz * t_s + self.disturbance.phase_rad)
        a = self.disturbance.amplitude_nm
        return (a[0] * s, a[1] * s, a[2] * s)

    def disturbance_torque_nm(self, params: GimbalParams, q_rad: Vec3, t_s: float) -> np.ndarray:
        """Generalized disturbance torque on the joints at time t, N m."""
        if self.disturbance.mode == "torque":
            return np.asarray(self.disturbance_nm(t_s))
        return mass_matrix(params, q_rad) @ np.asarray(self.disturbance_rad_s2(t_s))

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
    params: GimbalParams, exo: Exogenous, t_s: float, y: np.ndarray, torque_nm: Vec3
) -> np.ndarray:
    """d/dt [q, qd] for the state vector y = [q, qd] under actuator torque `torque_nm`."""
    q = (float(y[0]), float(y[1]), float(y[2]))
    qd = (float(y[3]), float(y[4]), float(y[5]))
    total = np.asarray(torque_nm, dtype=float) + exo.disturbance_torque_nm(params, q, t_s)
    qdd = joint_acceleration(
        params, q, qd, tuple(total), exo.vehicle_rate_rad_s(t_s), exo.vehicle_accel_rad_s2(t_s)
    )
    return np.concatenate((y[3:6], qdd))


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
    y = np.array(state.angle_rad + state.rate_rad_s, dtype=float)
    h = period_s / substeps
    t = t_s
    for _ in range(substeps):
        k1 = derivative(params, exo, t, y, torque_nm)
        k2 = derivative(params, exo, t + 0.5 * h, y + 0.5 * h * k1, torque_nm)
        k3 = derivative(params, exo, t + 0.5 * h, y + 0.5 * h * k2, torque_nm)
        k4 = derivative(params, exo, t + h, y + h * k3, torque_nm)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        t += h
    return PlantState(
        angle_rad=(float(y[0]), float(y[1]), float(y[2])),
        rate_rad_s=(float(y[3]), float(y[4]), float(y[5])),
    )


def joint_accel_now(
    params: GimbalParams, exo: Exogenous, state: PlantState, t_s: float, torque_nm: Vec3
) -> Vec3:
    """The plant's true joint acceleration at t under `torque_nm`, rad/s^2."""
    y = np.array(state.angle_rad + state.rate_rad_s, dtype=float)
    d = derivative(params, exo, t_s, y, torque_nm)
    return (float(d[3]), float(d[4]), float(d[5]))
