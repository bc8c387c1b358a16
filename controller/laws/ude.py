"""Design-3: feedback linearization robustified by an Uncertainty and Disturbance
Estimator (paper eqs. 15-25).

Per axis i the plant is written xdd_i = d_i + b_ii T_i (eq. 17) with b_ii the diagonal of
the chosen constant g_o and d_i the lumped uncertainty (all of the real dynamics, the
coupling, (g - g_o) T and the external disturbance). The UDE is the first-order filter
G_f(s) = 1 / (1 + tau s) applied to d_i = xdd_i - b_ii T_i (eqs. 20-22):

    tau d_hat' + d_hat = xdd - b T_applied

Integrated once (eq. 24) with the state z_i = integral of (b_ii T_applied_i + d_hat_i):

    d_hat_i = (xd_i - z_i) / tau

Unsaturated, b T + d_hat = v, so z is the integral of v of eq. (24). Integrating the
torque actually applied (after saturation) instead of v keeps the estimate true when the
actuator saturates: no windup. The control is eq. (18): T_i = (v_i - d_hat_i) / b_ii.
The discrete form is forward Euler on z at the sample period; z is initialised to the
first measured rate so that d_hat starts at 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.errors import ConfigError
from controller.laws.common import LawOutput, Measurement, check_limits, saturate
from controller.laws.fl import outer_loop
from controller.laws.gains import OuterLoopGains
from controller.model import Vec3


@dataclass(frozen=True, slots=True)
class UdeParams:
    """b_per_kgm2: diagonal of g_o, 1/(kg m^2) (sign included).  tau_s: filter time
    constant of eq. (21), s.  anti_windup: integrate the applied torque (True, default)
    or the demanded v as in the paper's eq. (24) (False; kept to show the windup)."""

    b_per_kgm2: Vec3
    tau_s: float
    gains: OuterLoopGains
    torque_limit_nm: Vec3
    anti_windup: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "torque_limit_nm", check_limits("torque_limit_nm", self.torque_limit_nm)
        )
        b = tuple(float(v) for v in self.b_per_kgm2)
        if len(b) != 3 or not all(math.isfinite(v) and v != 0.0 for v in b):
            raise ConfigError(f"b_per_kgm2 must be three finite non-zero values, got {b!r}")
        object.__setattr__(self, "b_per_kgm2", b)
        if not (math.isfinite(self.tau_s) and self.tau_s > 0.0):
            raise ConfigError(f"tau_s must be finite and > 0, got {self.tau_s!r}")


@dataclass(frozen=True, slots=True)
class UdeState:
    """z_rad_s: integral of (b T_applied + d_hat), rad/s, per axis; None before the first
    sample (then z is set to the measured rate)."""

    z_rad_s: Vec3 | None = None


def step(
    params: UdeParams, state: UdeState, meas: Measurement, period_s: float
) -> tuple[UdeState, LawOutput]:
    """One sample of Design-3 at sample period `period_s` (s)."""
    xd = meas.rate_rad_s
    z = state.z_rad_s if state.z_rad_s is not None else xd
    tau, b = params.tau_s, params.b_per_kgm2
    d_hat = tuple((xd[i] - z[i]) / tau for i in range(3))
    v = outer_loop(params.gains, meas.error_rad(), xd)
    demand = tuple((v[i] - d_hat[i]) / b[i] for i in range(3))
    torque, sat = saturate(demand, params.torque_limit_nm, meas.torque_bounds_nm)  # type: ignore[arg-type]
    if params.anti_windup:
        integrand = tuple(b[i] * torque[i] + d_hat[i] for i in range(3))
    else:
        integrand = v
    z_next = tuple(z[i] + period_s * integrand[i] for i in range(3))
    return UdeState(z_rad_s=z_next), LawOutput(torque_nm=torque, saturated=sat, d_hat_rad_s2=d_hat)  # type: ignore[arg-type]
