"""controller.node.rest_bias: the gyro's bias learned at rest for the law and for the
cross-check, on a platform at rest on a turning Earth (pure arithmetic, no bus)."""

from __future__ import annotations

import math

import pytest

from controller.laws import inertial
from controller.laws import kinematics as kin
from controller.laws.common import Measurement
from controller.laws.gyro_bias import BIAS_BLOCKS
from controller.node.rest_bias import GYRO_REST_SAMPLES, REST_RATE_RAD_S, RestBias, less_bias

PERIOD_S = 0.001
ANGLES_RAD = (0.2, -0.4, 1.0)
GYRO_BIAS = (2e-5, -1e-5, 4e-6)  # rad/s, platform axes
CASE_BIAS = (-3e-6, 5e-6, 1e-6)  # rad/s, case axes


def _close(a, b, tol):
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def _at_rest(latitude_deg: float | None, configured: bool, samples: int = 1000,
             case: bool = True) -> RestBias:
    """A window of 1 s at rest: the Earth's rate at `latitude_deg` (None: none) sensed by
    both sensors, removed by the law if `configured`."""
    earth = ZERO = (0.0, 0.0, 0.0)
    if latitude_deg is not None:
        earth = inertial.earth_rate_local_level(math.radians(latitude_deg))
    g = kin.gimbal_rotation(ANGLES_RAD)
    earth_platform = kin.rotate_inverse(g, earth)  # the case level, north-aligned: NED
    gyro = tuple((GYRO_BIAS[i] + earth_platform[i]) * PERIOD_S for i in range(3))
    case_rate = tuple(CASE_BIAS[i] + earth[i] for i in range(3))
    rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, earth if configured else ZERO)
    for _ in range(samples):
        rest.add(gyro, ANGLES_RAD, case_rate if case else None)
    return rest


@pytest.mark.parametrize(("latitude_deg", "configured"), [(None, False), (48.1, True),
                                                          (48.1, False)])
def test_the_checks_bias_is_the_gyros_relative_to_the_case_imu(latitude_deg, configured):
    """The cross-check's average is b_g - G^T b_c whatever the Earth does and whether the
    controller knows it; the law's is b_g with the Earth's rate configured, b_g plus the
    Earth's rate (platform axes) without it (15 deg/h: what the law then removes too)."""
    rest = _at_rest(latitude_deg, configured)
    g = kin.gimbal_rotation(ANGLES_RAD)
    case_in_platform = kin.rotate_inverse(g, CASE_BIAS)
    relative = tuple(GYRO_BIAS[i] - case_in_platform[i] for i in range(3))
    assert _close(rest.check_bias_rad_s(), relative, 1e-15)
    law = GYRO_BIAS
    if latitude_deg is not None and not configured:
        e = kin.rotate_inverse(g, inertial.earth_rate_local_level(math.radians(latitude_deg)))
        law = tuple(GYRO_BIAS[i] + e[i] for i in range(3))
        assert max(abs(x) for x in e) > 1e-5  # the Earth's rate is no small part of it
    assert _close(rest.law_bias_rad_s(), law, 1e-15)


def test_a_window_not_full_gives_zero_and_motion_starts_over():
    rest = _at_rest(None, False, samples=999)
    assert rest.law_bias_rad_s() == rest.check_bias_rad_s() == (0.0, 0.0, 0.0)
    rest = _at_rest(None, False)
    assert rest.law.ready and rest.check.ready and len(rest.check.blocks) == BIAS_BLOCKS
    rest.restart()
    assert rest.law.elapsed_s == rest.check.elapsed_s == 0.0
    assert rest.law_bias_rad_s() == rest.check_bias_rad_s() == (0.0, 0.0, 0.0)


def test_without_a_trusted_case_imu_the_check_learns_nothing():
    """No case-IMU rate: the law learns its bias, the check's stays zero (the raw gyro)."""
    rest = _at_rest(None, False, case=False)
    assert _close(rest.law_bias_rad_s(), GYRO_BIAS, 1e-15)
    assert rest.check.elapsed_s == 0.0 and rest.check_bias_rad_s() == (0.0, 0.0, 0.0)


def test_less_bias_takes_the_bias_over_the_period_and_keeps_a_delta_without_one():
    d = (1e-4, -2e-4, 3e-4)
    assert less_bias(d, (0.0, 0.0, 0.0), PERIOD_S) is d
    assert less_bias(d, (1e-3, 2e-3, -1e-3), PERIOD_S) == pytest.approx(
        (1e-4 - 1e-6, -2e-4 - 2e-6, 3e-4 + 1e-6), rel=1e-12)


@pytest.mark.parametrize("configured", [True, False])
def test_the_case_imus_bias_is_learned_less_the_earths_rate_configured(configured):
    """READY cycles at rest: every second one brings a case-IMU delta over 2 ms; the case
    IMU's average is b_c with the Earth's rate configured (the case level and north-aligned),
    b_c plus the Earth's rate without it; motion starts every average over."""
    earth = inertial.earth_rate_local_level(math.radians(48.1))
    zero = (0.0, 0.0, 0.0)
    rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, earth if configured else zero)
    case_rate = tuple(CASE_BIAS[i] + earth[i] for i in range(3))
    case_delta = tuple(x * 2 * PERIOD_S for x in case_rate)
    still = Measurement(ANGLES_RAD, zero)
    gyro = tuple(x * PERIOD_S for x in GYRO_BIAS)
    for k in range(1000):
        rest.cycle(still, gyro, case_rate, case_delta if k % 2 else None)
    expected = CASE_BIAS if configured else case_rate
    assert rest.case.ready and _close(rest.case_bias_rad_s(), expected, 1e-15)
    assert rest.law.ready
    moving = Measurement(ANGLES_RAD, (0.0, 0.01, 0.0))
    rest.cycle(moving, gyro, case_rate, None)
    assert rest.case.elapsed_s == rest.law.elapsed_s == rest.check.elapsed_s == 0.0


def test_the_gyro_witnesses_a_turn_the_encoders_and_a_stuck_case_imu_miss():
    """READY, the gimbal braked: the encoders read still while the vehicle turns at
    (0.05, -0.02, 0.01) rad/s and the gyro, on the platform, senses it. Whatever the case
    IMU says -- stuck at zero and trusted (nothing in READY finds it), not trusted, or
    absent -- the gyro's own rate ends the rest within GYRO_REST_SAMPLES increments and the
    turn is never learned as its bias; a rest before it starts over. A turn that only the
    trusted case IMU sees (a gyro reading still: a free gimbal holding the platform, the
    encoders' rates shown as zero here) ends it too."""
    zero = (0.0, 0.0, 0.0)
    still = Measurement(ANGLES_RAD, zero)
    turn = (0.05, -0.02, 0.01)  # rad/s, the vehicle's, the platform's with it
    turning = tuple(x * PERIOD_S for x in turn)
    resting = tuple(x * PERIOD_S for x in GYRO_BIAS)
    for case_rate in (zero, None):  # stuck at zero and trusted; not trusted or absent
        rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, zero)
        for _ in range(999):
            rest.cycle(still, resting, zero, zero)
        assert rest.law.elapsed_s > 0.9 and rest.case.elapsed_s > 0.0  # a rest so far
        n = 0
        while rest.law.elapsed_s > 0.0 and n < 2000:
            rest.cycle(still, turning, case_rate, None)
            n += 1
        assert n <= GYRO_REST_SAMPLES, n  # the mean passes the threshold within that
        assert rest.law.elapsed_s == rest.check.elapsed_s == rest.case.elapsed_s == 0.0
        for _ in range(2000):
            rest.cycle(still, turning, case_rate, None)
        assert rest.law.elapsed_s == 0.0 and rest.law_bias_rad_s() == zero
    rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, zero)
    for _ in range(2000):
        rest.cycle(still, resting, turn, None)  # the trusted case IMU sees the turn
    assert rest.law.elapsed_s == 0.0 and rest.law_bias_rad_s() == zero


def test_a_case_imu_not_trusted_is_no_witness_and_the_rest_goes_on():
    """A case IMU that is not trusted (none yet, stale, distrusted and latched until
    CLEAR_FAULTS) is simply not asked: with the encoders and the gyro still the averages
    learn, and a window learned with it trusted is kept when it goes."""
    zero = (0.0, 0.0, 0.0)
    still = Measurement(ANGLES_RAD, zero)
    resting = tuple(x * PERIOD_S for x in GYRO_BIAS)
    rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, zero)
    for _ in range(1000):
        rest.cycle(still, resting, zero, None)
    assert rest.law.ready and _close(rest.law_bias_rad_s(), GYRO_BIAS, 1e-15)
    for _ in range(1500):
        rest.cycle(still, resting, None, None)
    assert rest.law.ready and _close(rest.law_bias_rad_s(), GYRO_BIAS, 1e-15)


def test_a_noisy_gyro_at_rest_is_at_rest():
    """The industrial MEMS preset's angle random walk (the noisiest preset) on a gyro at
    rest: its mean rate stays far below the threshold, the window fills."""
    import random

    from controller.laws.gyro_figures import GYRO_FIGURES

    sigma = math.radians(GYRO_FIGURES["industrial_mems"].arw_deg_rt_h / 60.0) / math.sqrt(
        PERIOD_S)  # rad/s of one sample
    rng = random.Random(5)
    zero = (0.0, 0.0, 0.0)
    rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, zero)
    peak = 0.0
    for _ in range(1000):
        rest.cycle(Measurement(ANGLES_RAD, zero),
                   tuple((GYRO_BIAS[i] + rng.gauss(0.0, sigma)) * PERIOD_S for i in range(3)),
                   None, None)
        peak = max(peak, *map(abs, rest.gyro_rate_rad_s))
    assert rest.law.ready
    assert peak < 0.5 * REST_RATE_RAD_S, peak


def test_a_gyro_gone_is_no_witness_its_last_mean_blocks_nothing():
    """READY: the vehicle turns at 0.05 rad/s, the gyro senses it, then its frames stop
    (distrusted: saturated in a faster turn, latched until CLEAR_FAULTS; or silent) and the
    vehicle comes to rest. The trusted case IMU and the encoders still witness the rest:
    the case IMU's average learns its bias (the indirect fallback's, the law that runs
    without the gyro). The gyro's mean frozen at the turn's rate would start it over on
    every case frame for good. With the gyro back, its mean goes on from where it was: a
    turn it still shows ends the rest at its first delta."""
    zero = (0.0, 0.0, 0.0)
    still = Measurement(ANGLES_RAD, zero)
    turn = (0.05, -0.02, 0.01)
    rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, zero)
    for _ in range(200):  # the turn, seen by the gyro and the case IMU
        rest.cycle(still, tuple(x * PERIOD_S for x in turn), turn, None)
    assert rest.law.elapsed_s == rest.case.elapsed_s == 0.0
    assert max(map(abs, rest.gyro_rate_rad_s)) > REST_RATE_RAD_S
    case_delta = tuple(x * 2 * PERIOD_S for x in CASE_BIAS)
    for k in range(2000):  # at rest, the gyro gone; a case frame every 2 ms
        rest.cycle(still, None, CASE_BIAS, case_delta if k % 2 == 0 else None)
    assert rest.case.ready and _close(rest.case_bias_rad_s(), CASE_BIAS, 1e-15)
    assert rest.law.elapsed_s == 0.0  # no gyro delta: nothing for the law's average
    rest.cycle(still, tuple(x * PERIOD_S for x in turn), CASE_BIAS, None)  # back, turning
    assert rest.case.elapsed_s == rest.law.elapsed_s == 0.0


@pytest.mark.parametrize("ratio", [1.1, 2.0, 25.0])
def test_a_turn_above_the_threshold_ends_the_rest_after_the_means_lag(ratio):
    """From a rest, a turn at `ratio` times the threshold on one axis, the gimbal braked
    (encoders still), no case IMU: the gyro's mean passes the threshold after
    ceil(ln(1 - 1/ratio) / ln(1 - 1/GYRO_REST_SAMPLES)) increments (14 at twice it); the
    ones before entered the averages, and the restart throws them away with the rest."""
    zero = (0.0, 0.0, 0.0)
    still = Measurement(ANGLES_RAD, zero)
    rest = RestBias(1.0, PERIOD_S, 2 * PERIOD_S, zero)
    for _ in range(500):
        rest.cycle(still, zero, None, None)
    lag = math.ceil(math.log(1.0 - 1.0 / ratio) / math.log(1.0 - 1.0 / GYRO_REST_SAMPLES))
    delta = (ratio * REST_RATE_RAD_S * PERIOD_S, 0.0, 0.0)
    for _ in range(lag - 1):
        rest.cycle(still, delta, None, None)
    assert rest.law.elapsed_s == pytest.approx((500 + lag - 1) * PERIOD_S)  # not seen yet
    rest.cycle(still, delta, None, None)
    assert rest.law.elapsed_s == rest.check.elapsed_s == rest.case.elapsed_s == 0.0
    if ratio == 2.0:
        assert lag == 14


def test_a_turn_on_bias_of_half_the_threshold_still_learns_on_the_noisiest_preset():
    """The gyro's mean is raw: its turn-on bias sits in it. Half the threshold (206 deg/h)
    on every axis with the industrial MEMS preset's angle random walk: no rest ends, the
    10 s window fills in its 10 s and the bias learned is the gyro's within its noise."""
    import random

    from controller.laws.gyro_figures import GYRO_FIGURES

    sigma = math.radians(GYRO_FIGURES["industrial_mems"].arw_deg_rt_h / 60.0) / math.sqrt(
        PERIOD_S)
    bias = 0.5 * REST_RATE_RAD_S
    rng = random.Random(3)
    zero = (0.0, 0.0, 0.0)
    rest = RestBias(10.0, PERIOD_S, 2 * PERIOD_S, zero)
    for _ in range(10000):
        rest.cycle(Measurement(ANGLES_RAD, zero),
                   tuple((bias + rng.gauss(0.0, sigma)) * PERIOD_S for _ in range(3)),
                   None, None)
    assert rest.law.ready
    assert _close(rest.law_bias_rad_s(), (bias,) * 3, 5 * sigma / math.sqrt(10000))


@pytest.mark.parametrize("preset", ["adis16495", "industrial_mems"])
def test_a_noisy_case_imu_at_rest_is_at_rest(preset):
    """A healthy case IMU at rest, its angle random walk over its 2 ms interval (ADIS16495:
    5.8e-4 rad/s a sample, the threshold 3.4 sigma of it; the industrial MEMS preset 2.1
    sigma): one sample's noise must not end a rest, or across its 1500 axis samples a
    second the 10 s window (the configuration's example) never fills. Its rate's mean, as
    the gyro's, stays far below the threshold: the window fills in its 10 s."""
    import random

    from controller.laws.gyro_figures import GYRO_FIGURES

    interval_s = 2 * PERIOD_S
    sigma = math.radians(GYRO_FIGURES[preset].arw_deg_rt_h / 60.0) / math.sqrt(interval_s)
    rng = random.Random(7)
    zero = (0.0, 0.0, 0.0)
    still = Measurement(ANGLES_RAD, zero)
    rest = RestBias(10.0, PERIOD_S, interval_s, zero)
    gyro = tuple(x * PERIOD_S for x in GYRO_BIAS)
    rate = zero
    peak = 0.0
    for k in range(10002):
        case_delta = None
        if k % 2 == 0:
            rate = tuple(CASE_BIAS[i] + rng.gauss(0.0, sigma) for i in range(3))
            case_delta = tuple(x * interval_s for x in rate)
        rest.cycle(still, gyro, rate, case_delta)
        peak = max(peak, *map(abs, rest.case_rate_rad_s))
    assert peak < 0.6 * REST_RATE_RAD_S, peak
    assert rest.law.ready and rest.case.ready
    assert _close(rest.law_bias_rad_s(), GYRO_BIAS, 1e-15)
    assert _close(rest.case_bias_rad_s(), CASE_BIAS, 5 * sigma / math.sqrt(5000))
