"""The controller's supervision: feedback plausibility, estimator and tracking checks, and
the bumpless transitions (setpoint envelope and ramp, torque slew limit, soft start).

Pure in the sense of the core: no bus, no clock (cycles count time), no I/O; it keeps the
little state the checks need (the last accepted sample, the frozen-run counters, the ramp
positions) and is driven once per cycle by :class:`controller.node.runtime.ControllerNode`.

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

from controller.laws.model import ZERO3, Vec3
from controller.node.supervision_config import SupervisionConfig
from controller.wire.samples import ControllerFault


@dataclass(frozen=True, slots=True)
class FeedbackVerdict:
    """rejected: hold this sample like a missing one; latch: faults to latch now."""

    rejected: bool
    latch: ControllerFault = ControllerFault(0)
    detail: str = ""
    axis: int | None = None  # the axis that failed (None: none, or not one axis)


_ACCEPT = FeedbackVerdict(False)
# the checks' results as prebuilt members: building or combining IntFlag values costs
# ~0.5 us per operation in CPython 3.11, and the checks run every cycle
_NO_FAULT = ControllerFault(0)
_ESTIMATOR_UNHEALTHY = ControllerFault.ESTIMATOR_UNHEALTHY
_FOLLOWING_ERROR = ControllerFault.FOLLOWING_ERROR
_TRAVEL_BIT = int(ControllerFault.TRAVEL_LIMIT)
_FROZEN_BIT = int(ControllerFault.FEEDBACK_FROZEN)
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_NO_RUN = [0, 0, 0]  # the stuck-encoder run counters after a cycle no axis repeats (never
# changed in place: a cycle that counts builds new lists)


def wrap_rad(x: float) -> float:
    """x wrapped to [-pi, pi)."""
    return (x + _PI) % _TWO_PI - _PI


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
        self.tripped_axis: int | None = None  # the axis of the last frozen trip
        self._same: tuple[Vec3, Vec3] | None = None
        # per axis the cycles its sample has repeated, and those of them with |T| above
        # the threshold
        self._same_run = list(_NO_RUN)
        self._pushed_run = list(_NO_RUN)
        self._setpoint: list[float] | None = None  # the ramped effective setpoint
        self._hold: Vec3 | None = None  # controlled stop: hold these angles
        self._stop_cycles = 1
        self._stop_left = 0
        self._since_arm = 0
        self._inside: Vec3 | None = None  # the last setpoint found inside the envelope
        # per axis (angle step bound rad, rate step bound rad/s) one period after the
        # reference: the bounds of nearly every cycle, computed once
        self._bounds_one_period = self._step_bounds(1)

    # ------------------------------------------------------------ plausibility
    def reset(self) -> None:
        """Forget the reference sample (after CLEAR_FAULTS: start the checks afresh; without a
        previous sample the next one restarts every stuck-encoder run)."""
        self._ref = None
        self._same = None

    def _ratio(self, name: str, value: float, bound: float) -> float:
        r = value / bound
        if r > self.margins[name]:
            self.margins[name] = r
        return r

    def _note(self, name: str, ratio: float) -> None:
        """Record a ratio measured/threshold of check `name` (the largest is kept)."""
        if ratio > self.margins[name]:
            self.margins[name] = ratio

    def _step_bounds(self, n: int) -> tuple[tuple[float, float], ...]:
        """Per axis (angle step bound rad, rate step bound rad/s) for a reference sample
        n cycles old (the module docstring's two bounds, dt = max(1, n) T)."""
        cfg = self.cfg
        dt = max(1, n) * self.period_s
        noise = 4.0 * cfg.rate_noise_rad_s
        return tuple(
            (
                a * dt * dt / 2 + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * dt + noise * dt,
                a * dt + 2 * cfg.rate_lsb_rad_s + 2 * noise,
            )
            for a in cfg.max_accel_rad_s2
        )

    def check_feedback(
        self, k: int, angle: Vec3, rate: Vec3, torque_nm: Vec3, *, active: bool,
        skip: tuple[bool, bool, bool] = (False, False, False),
    ) -> FeedbackVerdict:
        """Judge one finite sample of cycle k (angle rad, rate rad/s; torque_nm: the last
        command); the reference is the last accepted sample, n = k - k_ref cycles before
        (held or missing cycles in between widen the bounds). `skip`: axes not judged (their
        drives stop them: the controller does not use their readings)."""
        self.tripped_axis = None
        if skip[0] or skip[1] or skip[2]:
            angle, rate = self._skipped(angle, rate, skip)
        limit = self.cfg.travel_limit_rad
        # max() of the three written out (the first of equal ones, as max keeps)
        travel = abs(angle[0]) / limit[0]
        t1 = abs(angle[1]) / limit[1]
        if t1 > travel:
            travel = t1
        t2 = abs(angle[2]) / limit[2]
        if t2 > travel:
            travel = t2
        margins = self.margins
        if travel > margins["travel"]:
            margins["travel"] = travel
        latch = _TRAVEL_BIT if travel > 1.0 else 0
        self._frozen(angle, rate, torque_nm, active)
        if self.tripped_axis is not None:
            latch |= _FROZEN_BIT
        if self._ref is not None:
            k_ref, ref_angle, ref_rate = self._ref
            n = k - k_ref
            if n <= 1:  # dt = max(1, n) T
                dt, bounds = self.period_s, self._bounds_one_period
            else:
                dt, bounds = n * self.period_s, self._step_bounds(n)
            worst_step = worst_rate = 0.0  # the largest ratios of the axes judged
            for i in (0, 1, 2):
                step_bound, rate_bound = bounds[i]
                # |wrap_rad(angle - angle_ref) - rate_ref dt|, the wrap written out
                step = abs((angle[i] - ref_angle[i] + _PI) % _TWO_PI - _PI - ref_rate[i] * dt)
                rate_step = abs(rate[i] - ref_rate[i])
                rs, rr = step / step_bound, rate_step / rate_bound
                if rs > worst_step:
                    worst_step = rs
                if rs > 1.0:
                    rr = 0.0  # the axis failed on its angle: its rate step was not judged
                if rr > worst_rate:
                    worst_rate = rr
                if rs > 1.0 or rr > 1.0:
                    self._note("angle_step", worst_step)
                    self._note("rate_step", worst_rate)
                    return FeedbackVerdict(
                        True,
                        ControllerFault(latch),
                        f"axis {i}: step {step:.3g} rad "
                        f"(bound {step_bound:.3g}), rate step {rate_step:.3g} "
                        f"rad/s (bound {rate_bound:.3g})",
                        i,
                    )
            if worst_step > margins["angle_step"]:
                margins["angle_step"] = worst_step
            if worst_rate > margins["rate_step"]:
                margins["rate_step"] = worst_rate
        self._ref = (k, angle, rate)
        if not latch:
            return _ACCEPT
        return FeedbackVerdict(False, ControllerFault(latch), axis=self.tripped_axis)

    def _skipped(self, angle: Vec3, rate: Vec3, skip: tuple[bool, bool, bool]):
        """The sample with the skipped axes at the reference's angle, at rest, and the
        reference at rest there too: they pass every check and trip none."""
        ref = self._ref
        if ref is None:
            return angle, rate
        k_ref, ref_angle, ref_rate = ref
        self._ref = (k_ref, ref_angle, tuple(0.0 if skip[i] else ref_rate[i] for i in range(3)))
        a = tuple(ref_angle[i] if skip[i] else angle[i] for i in range(3))
        r = tuple(0.0 if skip[i] else rate[i] for i in range(3))
        return a, r

    def _frozen(self, angle: Vec3, rate: Vec3, torque_nm: Vec3, active: bool) -> None:
        """A stuck encoder: samples bit-identical (angle and rate) for n cycles while (a)
        their own rate says the angle moved by more than 4 angle LSBs, |rate| n T > 4 LSB
        (n >= 3), or (b) the last frozen_cycles torques commanded during the run all
        exceeded frozen_torque_nm (no plausible disturbance balances it: the axis must
        accelerate; a loop that winds up against a stuck reading gets there).
        A live axis held still (rate 0, angle within an LSB, a disturbance balanced)
        trips neither; the UDE's estimator check covers a stuck encoder at rest.
        A trip now sets tripped_axis (the last axis that trips)."""
        same = self._same
        self._same = (angle, rate)
        if not active or same is None:
            self._same_run = self._pushed_run = _NO_RUN  # every run restarts
            return
        same_angle, same_rate = same
        r0 = same_angle[0] == angle[0] and same_rate[0] == rate[0]
        r1 = same_angle[1] == angle[1] and same_rate[1] == rate[1]
        r2 = same_angle[2] == angle[2] and same_rate[2] == rate[2]
        if not (r0 or r1 or r2):
            # no axis repeats its sample (nearly every cycle): every run restarts, and a
            # run of 0 trips nothing (0 cycles moved no LSB; frozen_cycles >= 2)
            self._same_run = self._pushed_run = _NO_RUN
            return
        cfg = self.cfg
        runs, pushed_runs = self._same_run, self._pushed_run
        new_runs, new_pushed = [0, 0, 0], [0, 0, 0]
        for i, repeats in ((0, r0), (1, r1), (2, r2)):
            if not repeats:
                continue  # its runs restart (0)
            n = new_runs[i] = runs[i] + 1
            if abs(torque_nm[i]) > cfg.frozen_torque_nm[i]:
                new_pushed[i] = pushed_runs[i] + 1
            moved = abs(rate[i]) * n * self.period_s > 4 * cfg.angle_lsb_rad
            if (n >= 3 and moved) or new_pushed[i] >= cfg.frozen_cycles:
                self.tripped_axis = i
        self._same_run, self._pushed_run = new_runs, new_pushed

    def check_estimator(self, d_hat: Vec3) -> ControllerFault:
        """ESTIMATOR_UNHEALTHY when |d_hat| exceeds what actuator and disturbance explain
        (d_hat finite, rad/s^2)."""
        limit = self.cfg.estimator_limit_rad_s2
        worst = max(abs(d_hat[0]) / limit[0], abs(d_hat[1]) / limit[1], abs(d_hat[2]) / limit[2])
        self._note("estimator", worst)
        return _ESTIMATOR_UNHEALTHY if worst > 1 else _NO_FAULT

    def check_tracking(self, angle: Vec3, setpoint: Vec3) -> ControllerFault:
        """FOLLOWING_ERROR when |effective setpoint - angle| exceeds following_error_rad
        (ACTIVE). Armed only with a setpoint ramp (setpoint_rate_rad_s > 0): without one a
        step of the setpoint is a following error by construction (the bench arms at a
        3 deg error and takes steps), and travel limit and plausibility still watch."""
        if self.cfg.setpoint_rate_rad_s <= 0:
            return _NO_FAULT
        bad = False
        for i in range(3):
            err = abs(wrap_rad(setpoint[i] - angle[i]))
            if self._ratio("following", err, self.cfg.following_error_rad) > 1.0:
                bad = True
        return _FOLLOWING_ERROR if bad else _NO_FAULT

    # ------------------------------------------------------------ transitions
    def on_arm(self, angle: Vec3, torque_nm: Vec3) -> None:  # noqa: ARG002
        """An arm: the setpoint ramp starts at the measured angles, the soft start at 0."""
        self._since_arm = 0
        self._hold = None
        self._setpoint = list(angle) if self.cfg.setpoint_rate_rad_s > 0 else None

    def hold_at(self, angle: Vec3, stop_cycles: int) -> None:
        """A controlled stop: regulate to these angles, the torque limit ramping down to
        zero over stop_cycles, so the stop ends at zero torque (no step at its end)."""
        self._hold = angle
        self._stop_cycles = max(1, stop_cycles)
        self._stop_left = self._stop_cycles

    def setpoint(self, requested: Vec3, stopping: bool) -> tuple[Vec3, bool]:
        """The effective setpoint of this cycle and whether it was limited: clamped to the
        envelope, then rate-limited from the previous effective one (if configured)."""
        cfg = self.cfg
        target = self._hold if (stopping and self._hold is not None) else requested
        if cfg.setpoint_rate_rad_s <= 0 and type(target) is tuple:
            # no ramp: a target inside the envelope is the effective setpoint itself (the
            # same tuple as last cycle, usually: it is not compared again)
            if target is self._inside:
                return target, False
            env = cfg.setpoint_envelope_rad
            if (
                -env[0] <= target[0] <= env[0]
                and -env[1] <= target[1] <= env[1]
                and -env[2] <= target[2] <= env[2]
            ):
                self._inside = target
                return target, False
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

    def torque_bounds(self, previous_nm: Vec3, stopping: bool = False) -> tuple[Vec3, Vec3] | None:
        """This cycle's (lower, upper) torque bounds: the soft-start limit ramp, the
        controlled stop's ramp down to zero, and the slew window around the previous
        command; None when all are off (the laws' limits)."""
        cfg = self.cfg
        self._since_arm += 1
        if not stopping and cfg.soft_start_s <= 0 and cfg.torque_slew_nm_s <= 0:
            return None
        scale = 1.0
        if cfg.soft_start_s > 0:
            scale = min(1.0, self._since_arm * self.period_s / cfg.soft_start_s)
        if stopping:
            self._stop_left = max(0, self._stop_left - 1)
            scale = min(scale, self._stop_left / self._stop_cycles)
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
