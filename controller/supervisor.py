"""The controller's supervision: feedback plausibility, estimator and tracking checks, and
the bumpless transitions (setpoint envelope and ramp, torque slew limit, soft start).

Pure in the sense of the core: no bus, no clock (cycles count time), no I/O; it keeps the
little state the checks need (the last accepted sample, the frozen-run counters, the ramp
positions) and is driven once per cycle by :class:`controller.runtime.ControllerNode`.

Plausibility of one sample against the last accepted one, n cycles earlier (n T = dt):
the angle moves by the integral of the rate, and the rate by the integral of the
acceleration, |a| <= a_max (SupervisionConfig.max_accel_rad_s2), so

    |wrap(angle - angle_ref) - rate_ref dt| <= a_max dt^2 / 2 + 2 angle_lsb + rate_lsb dt
                                               + 4 sigma_rate dt
    |rate - rate_ref|                       <= a_max dt + 2 rate_lsb + 8 sigma_rate

(the LSB terms are the encoder's quantization, half an LSB on each of two samples, rounded
up; sigma_rate the rate noise).  A one-frame spike of +0.5 rad exceeds the first bound by
about 5000x at 1 kHz; normal operation of the paper's scenario stays below 1/3 of it
(:attr:`Supervisor.margins` records the largest ratio measured/threshold of each check).
A rejected sample does not move the reference, so the next good sample is checked over
dt = (n + 1) T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.codec import ControllerFault
from controller.model import ZERO3, Vec3
from controller.supervision_config import SupervisionConfig


@dataclass(frozen=True, slots=True)
class FeedbackVerdict:
    """rejected: hold this sample like a missing one; latch: faults to latch now."""

    rejected: bool
    latch: ControllerFault = ControllerFault(0)
    detail: str = ""


_ACCEPT = FeedbackVerdict(False)


def wrap_rad(x: float) -> float:
    """x wrapped to [-pi, pi)."""
    return (x + math.pi) % (2.0 * math.pi) - math.pi


class Supervisor:
    """Per-node supervision state; one call per check per cycle."""

    def __init__(self, cfg: SupervisionConfig, period_s: float) -> None:
        self.cfg = cfg
        self.period_s = period_s
        self.margins: dict[str, float] = {
            "angle_step": 0.0,
            "rate_step": 0.0,
            "estimator": 0.0,
            "following": 0.0,
            "travel": 0.0,
        }
        self._ref: tuple[int, Vec3, Vec3] | None = None  # last accepted (k, angle, rate)
        self._same: tuple[Vec3, Vec3] | None = None
        self._same_run = [0, 0, 0]
        self._torque_peak = [math.inf, math.inf, math.inf]  # min |T| over the run
        self._setpoint: list[float] | None = None  # the ramped effective setpoint
        self._hold: Vec3 | None = None  # controlled stop: hold these angles
        self._since_arm = 0

    # ------------------------------------------------------------ plausibility
    def reset(self) -> None:
        """Forget the reference sample (after CLEAR_FAULTS: start the checks afresh)."""
        self._ref = None
        self._same = None
        self._same_run = [0, 0, 0]
        self._torque_peak = [math.inf, math.inf, math.inf]

    def _ratio(self, name: str, value: float, bound: float) -> float:
        r = value / bound
        if r > self.margins[name]:
            self.margins[name] = r
        return r

    def check_feedback(
        self, k: int, angle: Vec3, rate: Vec3, torque_nm: Vec3, *, active: bool
    ) -> FeedbackVerdict:
        """Judge one finite sample of cycle k (angle rad, rate rad/s; torque_nm: the last
        command); the reference is the last accepted sample, n = k - k_ref cycles before
        (held or missing cycles in between widen the bounds)."""
        cfg = self.cfg
        latch = ControllerFault(0)
        for i in range(3):
            if self._ratio("travel", abs(angle[i]), cfg.travel_limit_rad[i]) > 1.0:
                latch |= ControllerFault.TRAVEL_LIMIT
        latch |= self._frozen(angle, rate, torque_nm, active)
        if self._ref is not None:
            k_ref, ref_angle, ref_rate = self._ref
            dt = max(1, k - k_ref) * self.period_s
            noise = 4.0 * cfg.rate_noise_rad_s
            for i in range(3):
                a = cfg.max_accel_rad_s2[i]
                step_bound = (
                    a * dt * dt / 2 + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * dt + noise * dt
                )
                step = abs(wrap_rad(angle[i] - ref_angle[i]) - ref_rate[i] * dt)
                rate_bound = a * dt + 2 * cfg.rate_lsb_rad_s + 2 * noise
                rate_step = abs(rate[i] - ref_rate[i])
                if (
                    self._ratio("angle_step", step, step_bound) > 1.0
                    or self._ratio("rate_step", rate_step, rate_bound) > 1.0
                ):
                    return FeedbackVerdict(
                        True,
                        latch,
                        f"axis {i}: step {step:.3g} rad "
                        f"(bound {step_bound:.3g}), rate step {rate_step:.3g} "
                        f"rad/s (bound {rate_bound:.3g})",
                    )
        self._ref = (k, angle, rate)
        return FeedbackVerdict(False, latch) if latch else _ACCEPT

    def _frozen(self, angle: Vec3, rate: Vec3, torque_nm: Vec3, active: bool) -> ControllerFault:
        """A stuck encoder: samples bit-identical (angle and rate) for n cycles while (a)
        their own rate says the angle moved by more than 4 angle LSBs, |rate| n T > 4 LSB
        (n >= 3), or (b) n >= frozen_cycles and every torque commanded meanwhile exceeded
        frozen_torque_nm (no plausible disturbance balances it: the axis must accelerate).
        A live axis held still (rate 0, angle within an LSB, a disturbance balanced)
        trips neither; the UDE's estimator check covers a stuck encoder at rest."""
        cfg = self.cfg
        same = self._same
        self._same = (angle, rate)
        tripped = False
        for i in range(3):
            if active and same is not None and same[0][i] == angle[i] and same[1][i] == rate[i]:
                self._same_run[i] += 1
                self._torque_peak[i] = min(self._torque_peak[i], abs(torque_nm[i]))
            else:
                self._same_run[i] = 0
                self._torque_peak[i] = math.inf
            n = self._same_run[i]
            moved = abs(rate[i]) * n * self.period_s > 4 * cfg.angle_lsb_rad
            pushed = n >= cfg.frozen_cycles and self._torque_peak[i] > cfg.frozen_torque_nm[i]
            if (n >= 3 and moved) or pushed:
                tripped = True
        return ControllerFault.FEEDBACK_FROZEN if tripped else ControllerFault(0)

    def check_estimator(self, d_hat: Vec3) -> ControllerFault:
        """ESTIMATOR_UNHEALTHY when |d_hat| exceeds what actuator and disturbance explain."""
        bad = False
        for i in range(3):
            if self._ratio("estimator", abs(d_hat[i]), self.cfg.estimator_limit_rad_s2[i]) > 1:
                bad = True
        return ControllerFault.ESTIMATOR_UNHEALTHY if bad else ControllerFault(0)

    def check_tracking(self, angle: Vec3, setpoint: Vec3) -> ControllerFault:
        """FOLLOWING_ERROR when |setpoint - angle| exceeds following_error_rad (ACTIVE)."""
        bad = False
        for i in range(3):
            err = abs(wrap_rad(setpoint[i] - angle[i]))
            if self._ratio("following", err, self.cfg.following_error_rad) > 1.0:
                bad = True
        return ControllerFault.FOLLOWING_ERROR if bad else ControllerFault(0)

    # ------------------------------------------------------------ transitions
    def on_arm(self, angle: Vec3, torque_nm: Vec3) -> None:  # noqa: ARG002
        """An arm: the setpoint ramp starts at the measured angles, the soft start at 0."""
        self._since_arm = 0
        self._hold = None
        self._setpoint = list(angle) if self.cfg.setpoint_rate_rad_s > 0 else None

    def hold_at(self, angle: Vec3) -> None:
        """A controlled stop: regulate to these angles until the stop ends."""
        self._hold = angle

    def setpoint(self, requested: Vec3, stopping: bool) -> tuple[Vec3, bool]:
        """The effective setpoint of this cycle and whether it was limited: clamped to the
        envelope, then rate-limited from the previous effective one (if configured)."""
        cfg = self.cfg
        target = self._hold if (stopping and self._hold is not None) else requested
        limited = False
        clamped = []
        for i in range(3):
            env = cfg.setpoint_envelope_rad[i]
            v = min(max(target[i], -env), env)
            limited |= v != target[i]
            clamped.append(v)
        if cfg.setpoint_rate_rad_s > 0:
            if self._setpoint is None:
                self._setpoint = clamped
            step = cfg.setpoint_rate_rad_s * self.period_s
            for i in range(3):
                d = clamped[i] - self._setpoint[i]
                if abs(d) > step:
                    self._setpoint[i] += math.copysign(step, d)
                    limited = True
                else:
                    self._setpoint[i] = clamped[i]
            clamped = list(self._setpoint)
        return (clamped[0], clamped[1], clamped[2]), limited

    def torque_bounds(self, previous_nm: Vec3) -> tuple[Vec3, Vec3] | None:
        """This cycle's (lower, upper) torque bounds: the soft-start limit ramp and the slew
        window around the previous command; None when both are off (the laws' limits)."""
        cfg = self.cfg
        self._since_arm += 1
        if cfg.soft_start_s <= 0 and cfg.torque_slew_nm_s <= 0:
            return None
        scale = 1.0
        if cfg.soft_start_s > 0:
            scale = min(1.0, self._since_arm * self.period_s / cfg.soft_start_s)
        lo, hi = [], []
        for i in range(3):
            limit = cfg.torque_limit_nm[i] * scale
            low, high = -limit, limit
            if cfg.torque_slew_nm_s > 0:
                step = cfg.torque_slew_nm_s * self.period_s
                low, high = max(low, previous_nm[i] - step), min(high, previous_nm[i] + step)
                if low > high:  # the soft-start limit fell below a slew window: meet it
                    low = high = min(max(previous_nm[i], -limit), limit)
            lo.append(low)
            hi.append(high)
        return (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])

    @staticmethod
    def slew_limited(torque_nm: Vec3, bounds: tuple[Vec3, Vec3]) -> bool:
        """True if a bound (not the full limit) held the torque this cycle."""
        return any(t in (bounds[0][i], bounds[1][i]) for i, t in enumerate(torque_nm))


__all__ = ["FeedbackVerdict", "Supervisor", "wrap_rad", "ZERO3"]
