"""The node's stabilization shell (controller.node.stabilization) on its own: the gyro bias
averaged while READY at rest (and restarted when the vehicle moves), the hold of a missing
gyro frame and the fallback with its hysteresis."""

from __future__ import annotations

import pytest

from controller.enums import Design, StabSource, WireProfile
from controller.laws import inertial
from controller.laws.common import Measurement
from controller.laws.design import InertialSpec
from controller.laws.gyro_delays import GYRO_GROUP_DELAY_SAMPLES
from controller.node.cross_check import CheckFigures
from controller.node.loop_config import LoopConfig
from controller.node.stabilization import RETURN_CYCLES, Stabilization
from controller.spec.scenario import load_scenario
from controller.spec.vehicle import SensorsSpec
from controller.wire.samples import CaseRates, FaultBits2, PlatformRates, WarningBits2

BIAS_RAD_S = (2e-5, -1e-5, 5e-6)  # ~4 deg/h: a MEMS-class turn-on bias
T = 0.001


def _stab(window_s=0.5, source="direct"):
    sc = load_scenario("paper")
    laws = inertial.make_laws(sc.nominal, sc.control)
    counts = {"fault_latches": 0}
    return Stabilization(laws, InertialSpec(source=source, gyro_bias_window_s=window_s),
                         "inertial", LoopConfig(wire_profile=WireProfile.INERTIAL), counts)


def _gyro(k, rate=(0.0, 0.0, 0.0)):
    d = tuple((b + w) * T for b, w in zip(BIAS_RAD_S, rate, strict=True))
    return PlatformRates(k, d, True, False, False, False)


STILL = Measurement((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
MOVING = Measurement((0.0, 0.0, 0.0), (0.05, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_gyro_bias_is_averaged_at_rest_and_restarted_on_motion():
    stab = _stab(window_s=0.5)
    for k in range(300):
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL)
    assert stab.gyro_bias_rad_s() == (0.0, 0.0, 0.0)  # the window is not full yet
    stab.on_platform_rates(_gyro(300), 300)
    stab.at_rest(MOVING)  # the vehicle moved: the average starts over
    for k in range(301, 800):
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL)
    assert stab.gyro_bias_rad_s() == (0.0, 0.0, 0.0)  # 499 cycles since the restart
    for k in range(800, 802):
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL)
    assert stab.gyro_bias_rad_s() == pytest.approx(BIAS_RAD_S, rel=1e-9)


def test_missing_gyro_is_held_then_falls_back_and_returns_after_the_hysteresis():
    stab = _stab()
    meas = STILL
    for k in range(10):
        stab.on_platform_rates(_gyro(k), k)
        stab.on_case_rates(CaseRates(k, (0.0, 0.0, 0.0), True, False, False, False), k)
        assert stab.step(Design.UDE2, meas, k, None) is not None
    assert stab.source is StabSource.DIRECT
    k = 10
    for _ in range(3):  # held (max_hold_cycles = 3)
        stab.step(Design.UDE2, meas, k, None)
        k += 1
    assert stab.source is StabSource.DIRECT and stab.warning_bits2 & WarningBits2.GYRO_HELD
    stab.on_case_rates(CaseRates(k, (0.0, 0.0, 0.0), True, False, False, False), k)
    stab.step(Design.UDE2, meas, k, None)
    assert stab.source is StabSource.INDIRECT and stab.fault_bits2 & FaultBits2.GYRO_LOST
    for i in range(RETURN_CYCLES):
        k += 1
        stab.on_platform_rates(_gyro(k), k)
        stab.on_case_rates(CaseRates(k, (0.0, 0.0, 0.0), True, False, False, False), k)
        stab.step(Design.UDE2, meas, k, None)
        expected = StabSource.DIRECT if i == RETURN_CYCLES - 1 else StabSource.INDIRECT
        assert stab.source is expected, i


def test_a_restart_or_invalid_gyro_frame_is_not_used():
    stab = _stab()
    assert not stab.on_platform_rates(PlatformRates(5, (1e-5,) * 3, True, False, False, True), 5)
    assert not stab.on_platform_rates(PlatformRates(5, (1e-5,) * 3, False, False, False, False),
                                      5)
    assert not stab.on_platform_rates(PlatformRates(4, (1e-5,) * 3, True, False, False, False),
                                      5)  # another cycle's
    assert not stab.on_platform_rates(PlatformRates(5, (1e-5,) * 3, True, True, False, False), 5)
    assert stab.fault_bits2 & FaultBits2.GYRO_SATURATED


@pytest.mark.parametrize("case_imu", ["ideal", "tactical_fog", "adis16495"])
@pytest.mark.parametrize("stated_s", [0.0, 0.0005])
def test_case_sample_time_of_validity_is_the_cross_checks(monkeypatch, case_imu, stated_s):
    """A CASE_RATES sample (2 ms of delta angle ending at SYNC(k)) is valid at the middle of
    its interval less its preset's group delay (one 2 ms sample for a real preset) and the
    latency stated beyond it: the law's age of the sample is the one the cross-check puts
    its integral at (its end on the cycle grid, the remainder beside it)."""
    sc = load_scenario("paper")
    laws = inertial.make_laws(sc.nominal, sc.control)
    sensors = SensorsSpec(case_imu=case_imu, platform_gyro="tactical_fog")
    stab = Stabilization(laws, InertialSpec(source="direct", case_imu_latency_s=stated_s),
                         "inertial", LoopConfig(wire_profile=WireProfile.INERTIAL),
                         {"fault_latches": 0}, sensors)
    ages = []
    real_step = inertial.step

    def step(params, state, m, period_s):
        if m.case_rate_new:
            ages.append(m.case_rate_age_s)
        return real_step(params, state, m, period_s)

    monkeypatch.setattr(inertial, "step", step)
    k = 10
    stab.on_platform_rates(_gyro(k), k)
    stab.on_case_rates(CaseRates(k, (0.0, 0.0, 0.0), True, False, False, False), k)
    stab.step(Design.UDE2, STILL, k, None)
    h = 2 * T
    fig = CheckFigures.of("tactical_fog", case_imu, T, 2, stated_s)
    assert ages == [pytest.approx(0.5 * h + GYRO_GROUP_DELAY_SAMPLES[case_imu] * h + stated_s)]
    assert ages[0] == pytest.approx(0.5 * h + fig.case_delay_cycles * T + fig.case_residual_s)
