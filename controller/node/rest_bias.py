"""The platform gyro's bias learned while READY with the vehicle at rest (the node's shell
around controller.laws.gyro_bias.BiasAverage).

Three averages over the same window:

* the law's: the gyro's increments less the Earth rate of a configured latitude, resolved in
  the platform's attitude (the case taken level and north-aligned), which the inertial law
  removes from every increment after the arm (controller.laws.inertial);
* the cross-check's: the gyro's increments less the turn the case IMU and the encoders give
  the platform (the case IMU's rate in platform axes through the gimbal rotation, eq. 4 at
  rest), which controller.node.cross_check takes off the gyro's deltas.  The Earth's rate,
  which both sensors see, and the case IMU's own bias cancel in it: what is left is the
  gyro's bias relative to the case IMU.  So a turn-on bias beyond the preset's figures that
  the controller has learned is not judged a sensor error, with a latitude or without one
  and at any heading (the law's average keeps the part of the Earth's rate the latitude
  does not remove: all of it without one, the mis-resolved part on a case not heading
  north, where the check's does not).  A cycle without a trusted case-IMU rate adds
  nothing to the check's average; not full, it is zero: the check judges the raw gyro;
* the case IMU's: its delta angles less the Earth rate of a configured latitude (the case
  taken level and north-aligned), which the inertial law removes from the case IMU's rates
  (the indirect source, and the direct one's complementary filter).

At rest means three witnesses below REST_RATE_RAD_S: every encoder rate, the platform gyro's
own rate when it gave this cycle's delta (an exponential mean of its raw increments,
GYRO_REST_SAMPLES), and the case IMU's rate when one is trusted (a mean of the same time
constant over the cycles it is trusted in, its latest rate held).  The encoders alone cannot
say it: a gimbal braked, or dragged along by its friction and cables, turns the platform
with the vehicle and the encoders read still; the gyro, on the platform, senses that turn
whatever the case IMU says (stuck at zero from power-up: nothing in READY would find it;
distrusted: no longer asked), so no case-IMU fault lets a turn be learned as bias.  A case
IMU that is not trusted (none yet, older than its timeout, or distrusted) is simply not a
witness, nor is the gyro in a cycle without its delta (silent, refused, distrusted): its
mean, kept for its next delta, is not of now, and frozen at a turn's rate it would stop the
case IMU's average for good, the one the indirect fallback runs on without the gyro.  The
mean lags: a turn at r from rest passes the threshold T after
ceil(ln(1 - T/r) / ln(1 - 1/GYRO_REST_SAMPLES)) increments, and the restart then throws
away what entered the averages meanwhile.  What the threshold lets through, the same for
all three, is a vehicle turning slower than it (0.11 deg/s): arm after a genuine rest.
"""

from __future__ import annotations

from controller.laws import kinematics as kin
from controller.laws.common import Measurement
from controller.laws.gyro_bias import BiasAverage
from controller.laws.model import ZERO3, Vec3

REST_RATE_RAD_S = 2.0e-3
"""At rest for the bias average: every encoder rate, the platform gyro's mean rate and the
trusted case IMU's mean rate below this (0.11 deg/s), far below any motion of a vehicle
under way.  Not far enough above one sample's noise to take samples as they come: the
ADIS16495 case IMU's (0.09 deg/rt-h over 2 ms, 5.8e-4 rad/s) is 1/3.4 of it, so over 1500
axis samples a second a 10 s rest would almost never pass; hence the means."""
GYRO_REST_SAMPLES = 20
"""The time constant of the rest test's means, in control cycles (weight 1/GYRO_REST_SAMPLES
for the newest): the gyro's of its increments, the case IMU's of its latest trusted rate,
held between its samples.  One sample's noise on the industrial MEMS preset (0.15 deg/rt-h:
1.4e-3 rad/s a gyro increment at 1 kHz, 9.7e-4 a case sample over 2 ms) is about 2.2e-4
rad/s in either mean, a ninth of REST_RATE_RAD_S (the ADIS16495's about 1.3e-4); a turn at
twice the threshold passes it in 14 increments, one just above it later (the module
docstring).  Raw: a turn-on bias takes the mean towards the threshold (half of it still
learns on that preset's noise, tests/test_rest_bias.py)."""


def _toward(mean: Vec3, x: Vec3) -> Vec3:
    """The rest test's exponential mean moved one step toward `x`."""
    a = 1.0 / GYRO_REST_SAMPLES
    return (mean[0] + a * (x[0] - mean[0]), mean[1] + a * (x[1] - mean[1]),
            mean[2] + a * (x[2] - mean[2]))


def less_bias(delta_rad: Vec3, bias_rad_s: Vec3, period_s: float) -> Vec3:
    """A gyro delta less `bias_rad_s` over `period_s` (the delta itself for a zero bias)."""
    if bias_rad_s == ZERO3:
        return delta_rad
    b, p = bias_rad_s, period_s
    return (delta_rad[0] - b[0] * p, delta_rad[1] - b[1] * p, delta_rad[2] - b[2] * p)


class RestBias:
    """The law's, the cross-check's and the case IMU's averages (the module docstring)."""

    __slots__ = ("law", "check", "case", "period_s", "case_interval_s", "earth_rad_s",
                 "gyro_rate_rad_s", "case_rate_rad_s")

    def __init__(self, window_s: float, period_s: float, case_interval_s: float,
                 earth_rad_s: Vec3) -> None:
        self.law = BiasAverage(window_s)
        self.check = BiasAverage(window_s)
        self.case = BiasAverage(window_s)
        # the control period, the case IMU's interval, the Earth's rate in the reference frame
        self.period_s, self.case_interval_s, self.earth_rad_s = period_s, case_interval_s, \
            earth_rad_s
        self.gyro_rate_rad_s: Vec3 = ZERO3  # the gyro's mean rate (GYRO_REST_SAMPLES)
        self.case_rate_rad_s: Vec3 = ZERO3  # the trusted case IMU's, over the cycles

    def cycle(self, meas: Measurement, gyro_rad: Vec3 | None,
              trusted_case_rate_rad_s: Vec3 | None, case_rad: Vec3 | None) -> None:
        """One READY cycle: `meas` the encoders; this cycle's gyro delta (None: none); the
        case IMU's latest rate if trusted (None: none, stale or distrusted); its delta if
        it came this cycle (None: none). At rest (the module docstring) the samples enter
        the averages; else they start over. The gyro's mean moves with its deltas only,
        the case IMU's with the cycles it is trusted in."""
        w = ZERO3  # a case IMU not trusted: no witness (its mean kept)
        if trusted_case_rate_rad_s is not None:  # its latest rate, held between its samples
            w = self.case_rate_rad_s = _toward(self.case_rate_rad_s, trusted_case_rate_rad_s)
        new_case = case_rad is not None and trusted_case_rate_rad_s is not None
        if gyro_rad is None and not new_case:
            return
        m = ZERO3  # no gyro delta this cycle: no witness (its mean kept for its next one)
        if gyro_rad is not None:  # the mean from zero: one sample's noise never ends a rest
            p = self.period_s
            m = self.gyro_rate_rad_s = _toward(
                self.gyro_rate_rad_s, (gyro_rad[0] / p, gyro_rad[1] / p, gyro_rad[2] / p))
        if max(abs(x) for x in (*meas.rate_rad_s, *w, *m)) >= REST_RATE_RAD_S:
            self.restart()  # not at rest
            return
        if gyro_rad is not None:
            self.add(gyro_rad, meas.angle_rad, trusted_case_rate_rad_s)
        if new_case:
            self.add_case(case_rad)

    def add(self, gyro_rad: Vec3, angle_rad: Vec3, case_rate_rad_s: Vec3 | None) -> None:
        """One gyro delta over the control period at rest: the gimbal at `angle_rad`, the
        case IMU's rate (case axes; None: none trusted)."""
        g, p = kin.gimbal_rotation(angle_rad), self.period_s
        self.law = self.law.add(gyro_rad, p, g, self.earth_rad_s)
        if case_rate_rad_s is not None:
            w = kin.rotate_inverse(g, case_rate_rad_s)
            self.check = self.check.add(less_bias(gyro_rad, w, p), p, kin.IDENTITY, ZERO3)

    def add_case(self, case_rad: Vec3) -> None:
        """One case-IMU delta over its interval at rest (case axes)."""
        self.case = self.case.add(case_rad, self.case_interval_s, kin.IDENTITY,
                                  self.earth_rad_s)

    def restart(self) -> None:
        """The vehicle moved: every average starts over (nothing to do if all are empty)."""
        if self.law.elapsed_s or self.check.elapsed_s or self.case.elapsed_s:
            self.law, self.check = self.law.restart(), self.check.restart()
            self.case = self.case.restart()

    def law_bias_rad_s(self) -> Vec3:
        """The bias the law removes: the average of a full window, else zero."""
        return self.law.bias_rad_s if self.law.ready else ZERO3

    def case_bias_rad_s(self) -> Vec3:
        """The case IMU's bias the law removes: of a full window, else zero."""
        return self.case.bias_rad_s if self.case.ready else ZERO3

    def check_bias_rad_s(self) -> Vec3:
        """The bias the cross-check takes off the gyro: of a full window, else zero."""
        return self.check.bias_rad_s if self.check.ready else ZERO3
