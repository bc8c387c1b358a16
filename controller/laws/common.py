"""Types shared by the control laws."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.errors import ConfigError
from controller.model import ZERO3, Vec3


@dataclass(frozen=True, slots=True)
class Measurement:
    """What the loop hands a law each cycle.

    angle_rad / rate_rad_s: joint angles and rates (phi, psi, theta) from the encoders.
    vehicle_rate_rad_s: case rates (p, q, r) from the IMU, case axes.
    setpoint_rad: the commanded joint angles.
    torque_bounds_nm: this cycle's (lower, upper) torque bounds per axis, N m, inside
    +/- the law's limit (the loop's slew limit and soft start), or None for +/- the limit.
    A law saturates into them, so its anti-windup integrates the torque really commanded.
    """

    angle_rad: Vec3
    rate_rad_s: Vec3
    vehicle_rate_rad_s: Vec3 = ZERO3
    setpoint_rad: Vec3 = ZERO3
    torque_bounds_nm: tuple[Vec3, Vec3] | None = None

    def error_rad(self) -> Vec3:
        """Regulation error x = angle - setpoint, rad."""
        a, s = self.angle_rad, self.setpoint_rad
        return (a[0] - s[0], a[1] - s[1], a[2] - s[2])


@dataclass(frozen=True, slots=True)
class LawOutput:
    """Torque actually commanded (after saturation) and telemetry.

    torque_nm: commanded joint torques, N m, already inside the limits.
    saturated: per axis, whether the unsaturated demand exceeded the limit.
    d_hat_rad_s2: the UDE's estimate of the lumped uncertainty (zeros for PD and FL).
    """

    torque_nm: Vec3
    saturated: tuple[bool, bool, bool]
    d_hat_rad_s2: Vec3 = ZERO3


def check_limits(name: str, limits_nm: Vec3) -> Vec3:
    """Validate a per-axis torque limit triple (finite, > 0)."""
    values = tuple(float(v) for v in limits_nm)
    if len(values) != 3 or not all(math.isfinite(v) and v > 0.0 for v in values):
        raise ConfigError(f"{name} must be three finite values > 0, got {limits_nm!r}")
    return values  # type: ignore[return-value]


def saturate(
    demand_nm: Vec3, limits_nm: Vec3, bounds_nm: tuple[Vec3, Vec3] | None = None
) -> tuple[Vec3, tuple[bool, bool, bool]]:
    """Clamp each axis torque to +/- its limit, and into ``bounds_nm`` (lower, upper) when
    given; report which axes were clamped."""
    out = []
    sat = []
    lower, upper = bounds_nm if bounds_nm is not None else (limits_nm, limits_nm)
    for i, (value, limit) in enumerate(zip(demand_nm, limits_nm, strict=True)):
        lo = -limit if bounds_nm is None else max(-limit, lower[i])
        hi = limit if bounds_nm is None else min(limit, upper[i])
        clamped = min(max(value, lo), hi)
        out.append(clamped)
        sat.append(clamped != value)
    return (out[0], out[1], out[2]), (sat[0], sat[1], sat[2])
