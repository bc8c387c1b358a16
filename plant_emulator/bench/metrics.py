"""Performance figures of a run (pure functions on sampled arrays).

Definitions (axis order phi, psi, theta; errors are angle - setpoint with setpoint 0):
* peak_ess: max |x| over the steady-state window [start, end of run]. A run is
  "unstable" when any |x| exceeds UNSTABLE_LIMIT_RAD or is non-finite.
* settling time: the first instant after which |x| stays within
  (peak_ess + 2 % of |x(0)|), i.e. the time the transient takes to die to 2 % of the
  initial error on top of the disturbance-driven steady-state oscillation.
* overshoot: the largest excursion past zero, opposite to the initial error, before the
  steady-state window, in % of |x(0)| (includes the disturbance response).
* peak torque: max |T| over the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

UNSTABLE_LIMIT_RAD = math.radians(45.0)


@dataclass(frozen=True, slots=True)
class AxisMetrics:
    """Figures of one axis; None where undefined (unstable run)."""

    peak_ess_deg: float | None
    settling_time_s: float | None
    overshoot_pct: float | None
    peak_torque_nm: float


def is_unstable(x_rad: np.ndarray) -> bool:
    """True when the error left the +/- 45 deg envelope or became non-finite."""
    return bool(not np.all(np.isfinite(x_rad)) or np.max(np.abs(x_rad)) > UNSTABLE_LIMIT_RAD)


def axis_metrics(
    t_s: np.ndarray, x_rad: np.ndarray, torque_nm: np.ndarray, window_start_s: float
) -> AxisMetrics:
    """Metrics of one axis from its error samples and torque samples."""
    peak_torque = (
        float(np.nanmax(np.abs(torque_nm))) if np.any(np.isfinite(torque_nm)) else math.inf
    )
    if is_unstable(x_rad):
        return AxisMetrics(None, None, None, peak_torque)
    in_window = t_s >= window_start_s
    peak_ess = float(np.max(np.abs(x_rad[in_window])))
    e0 = float(x_rad[0])
    band = peak_ess + 0.02 * abs(e0)
    outside = np.nonzero(np.abs(x_rad) > band)[0]
    settling = float(t_s[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t_s.size else 0.0
    if outside.size and outside[-1] + 1 >= t_s.size:
        settling = None  # never settled
    before = ~in_window
    sign = 1.0 if e0 >= 0 else -1.0
    excursion = float(np.max(-sign * x_rad[before])) if np.any(before) else 0.0
    overshoot = 100.0 * max(0.0, excursion) / abs(e0) if e0 != 0.0 else 0.0
    return AxisMetrics(math.degrees(peak_ess), settling, overshoot, peak_torque)


@dataclass(frozen=True, slots=True)
class EstimationMetrics:
    """UDE estimate d_hat vs the true lumped uncertainty d, rad/s^2, per axis,
    over the steady-state window: peak |d - d_hat|, RMS of it, and peak |d|."""

    peak_error_rad_s2: tuple[float, float, float]
    rms_error_rad_s2: tuple[float, float, float]
    peak_d_rad_s2: tuple[float, float, float]


def estimation_metrics(
    t_s: np.ndarray, d_true: np.ndarray, d_hat: np.ndarray, window_start_s: float
) -> EstimationMetrics:
    """UDE estimation error figures over the steady-state window, at the samples where
    both the estimate and the truth are known (finite)."""
    w = (
        (t_s >= window_start_s)
        & np.all(np.isfinite(d_true), axis=1)
        & np.all(np.isfinite(d_hat), axis=1)
    )
    err = d_true[w] - d_hat[w]
    return EstimationMetrics(
        tuple(float(v) for v in np.max(np.abs(err), axis=0)),  # type: ignore[arg-type]
        tuple(float(v) for v in np.sqrt(np.mean(err**2, axis=0))),  # type: ignore[arg-type]
        tuple(float(v) for v in np.max(np.abs(d_true[w]), axis=0)),  # type: ignore[arg-type]
    )
