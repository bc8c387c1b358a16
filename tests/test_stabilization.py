"""The node's stabilization shell (controller.node.stabilization) on its own: the gyro bias
averaged while READY at rest (and restarted when the vehicle moves), the hold of a missing
gyro frame and the fallback with its hysteresis."""

from __future__ import annotations

import math

import pytest

from controller.enums import Design, RefFrame, StabSource, WireProfile
from controller.laws import case_estimate, inertial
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


def _still_case(stab, k):
    """The case IMU's frame of a still case in the cycles it comes (every 2 ms)."""
    if k % 2 == 0:
        stab.on_case_rates(CaseRates(k, (0.0, 0.0, 0.0), True, False, False, False), k)


def test_gyro_bias_is_averaged_at_rest_and_restarted_on_motion():
    stab = _stab(window_s=0.5)
    for k in range(600, 900):  # the case IMU's first frames come with the gyro's
        _still_case(stab, k)
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL, k)
    assert stab.gyro_bias_rad_s() == (0.0, 0.0, 0.0)  # the window is not full yet
    _still_case(stab, 900)
    stab.on_platform_rates(_gyro(900), 900)
    stab.at_rest(MOVING, 900)  # the vehicle moved: the average starts over
    for k in range(901, 1400):
        _still_case(stab, k)
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL, k)
    assert stab.gyro_bias_rad_s() == (0.0, 0.0, 0.0)  # 499 cycles since the restart
    for k in range(1400, 1402):
        _still_case(stab, k)
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL, k)
    assert stab.gyro_bias_rad_s() == pytest.approx(BIAS_RAD_S, rel=1e-9)



def test_the_bias_average_takes_each_gyro_sample_once():
    """READY at rest: cycles without a usable gyro frame (the gyro silent, its frames
    refused or distrusted) add nothing to the bias average. The last sample taken is not
    averaged again every cycle: here one sample 1 mrad/s off (noise) before a 0.6 s
    silence would have filled the window by itself and set the bias 0.8 mrad/s off (40
    times the bias itself)."""
    stab = _stab(window_s=0.5)
    for k in range(100):
        _still_case(stab, k)
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL, k)
    stab.on_platform_rates(_gyro(100, rate=(1e-3, 0.0, 0.0)), 100)
    stab.at_rest(STILL, 100)
    for k in range(101, 700):  # the gyro silent
        _still_case(stab, k)
        stab.at_rest(STILL, k)
    assert stab.gyro_bias_rad_s() == (0.0, 0.0, 0.0)  # 101 samples: the window is not full
    for k in range(700, 1100):
        _still_case(stab, k)
        stab.on_platform_rates(_gyro(k), k)
        stab.at_rest(STILL, k)
    n = 500  # the samples averaged (101 + 399: the window's ten blocks; the 501st fills the next)
    expected = (BIAS_RAD_S[0] + 1e-3 / n, BIAS_RAD_S[1], BIAS_RAD_S[2])
    assert stab.gyro_bias_rad_s() == pytest.approx(expected, rel=1e-6)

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
    k = 10  # the engagement's sample is in the node's filter; the law books the next one
    for j in (k, k + 2):
        stab.on_platform_rates(_gyro(j), j)
        stab.on_case_rates(CaseRates(j, (0.0, 0.0, 0.0), True, False, False, False), j)
        stab.step(Design.UDE2, STILL, j, None)
    h = 2 * T
    fig = CheckFigures.of("tactical_fog", case_imu, T, 2, stated_s)
    assert ages == [pytest.approx(0.5 * h + GYRO_GROUP_DELAY_SAMPLES[case_imu] * h + stated_s)]
    assert ages[0] == pytest.approx(0.5 * h + fig.case_delay_cycles * T + fig.case_residual_s)


def _case_accel_tool():
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "tools" / "case_accel.py"
    spec = importlib.util.spec_from_file_location("case_accel", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(("rocking", "noisy", "bound"), [
    (False, True, 0.09),   # the ADIS16495's noise: the quotient's 0.41-0.42 rad/s^2 RMS
    (True, False, 0.02),   # the 1 Hz rocking's lag: the quotient's 0.061 rad/s^2 RMS
])
def test_hand_over_case_acceleration_is_the_rate_filters(rocking, noisy, bound):
    """The case acceleration the mode hand-over maps the UDE's estimate with (ude_frames)
    is the node's case rate filter's at the current cycle, not the difference quotient of
    the last two samples: on the ADIS16495's per-sample noise (5.9e-4 rad/s) and on the
    +-5 deg, 1 Hz rocking (3.4 rad/s^2) its RMS error per axis against the true
    acceleration is a fraction of the quotient's (tools/case_accel.py prints both)."""
    r = _case_accel_tool().run("adis16495", 2.0, 1, rocking, noisy)
    assert max(r["filter"]) < bound
    assert max(r["filter"]) < 0.3 * min(r["quotient"])


def test_engagement_takes_the_nodes_case_filter_with_its_samples():
    """An engagement on a moving case (here 0.1 s of a 0.5 rad/s, 1 Hz case rate on x)
    starts the law's case estimate from the node's filter: settled, its acceleration the
    case's (not one sample and zero derivatives, from which the prediction starts over)."""
    stab = _stab(source="indirect")
    om = 2.0 * 3.141592653589793
    h = 2 * T
    for k in range(2, 102, 2):
        t1 = k * T
        w = 0.5 * (math.cos(om * (t1 - h)) - math.cos(om * t1)) / (om * h)
        stab.on_case_rates(CaseRates(k, (w * h, 0.0, 0.0), True, False, False, False), k)
    stab.engage(Design.UDE2, STILL, None)
    assert stab.step(Design.UDE2, STILL, 101, None) is not None
    case = stab.law_state.case
    assert case.samples == case_estimate.SETTLED_SAMPLES
    truth = 0.5 * om * math.cos(om * _case_time(case))
    assert case.pred_rate_dot_rad_s2[0] == pytest.approx(truth, abs=0.02)
    assert stab._case_motion()[1][0] == pytest.approx(0.5 * om * math.cos(om * 0.1), abs=0.02)


def _case_time(case):
    """The absolute time of the law's newest case sample (the law's time 0: cycle 101)."""
    return case.t_s + 101 * T


def test_an_engagement_before_the_case_filter_settles_holds_the_torque_then_engages():
    """Indirect, the case IMU's first sample only: the law waits (the torque applied held,
    zero from rest; no law state advanced) until the filter has SETTLED_SAMPLES samples,
    then engages bumplessly from that torque.  wait_k names each cycle the wait held
    (CTRL_STATUS2 EngageWait), and no cycle once the law runs."""
    stab = _stab(source="indirect")
    assert stab.wait_k == -1
    stab.on_case_rates(CaseRates(2, (1e-3, 0.0, 0.0), True, False, False, False), 2)
    stab.engage(Design.UDE2, STILL, None)
    out = stab.step(Design.UDE2, STILL, 2, None)
    assert out == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (False, False, False))
    assert stab.law_state.t_s == 0.0
    assert stab.wait_k == 2
    for k in (4, 6):
        stab.on_case_rates(CaseRates(k, (1e-3, 0.0, 0.0), True, False, False, False), k)
        assert stab.step(Design.UDE2, STILL, k, None)[0] == (0.0, 0.0, 0.0)
        assert stab.wait_k == k
    stab.on_case_rates(CaseRates(8, (1e-3, 0.0, 0.0), True, False, False, False), 8)
    torque, _, _ = stab.step(Design.UDE2, STILL, 8, None)
    assert torque == (0.0, 0.0, 0.0)  # bumpless: the first demand is the torque held
    assert stab.law_state.t_s == pytest.approx(T)
    assert stab.law_state.case.samples == case_estimate.SETTLED_SAMPLES
    assert stab.source is StabSource.INDIRECT
    assert stab.wait_k == 6  # cycle 8 held nothing: the law ran


def test_the_gyros_first_frame_ends_the_wait_with_a_fresh_engagement():
    """Direct source, engaged before the gyro's first interval and on one case sample: the
    wait holds zero torque; the gyro's first good frame engages the law there (its state
    stepped once from that cycle, bumpless from the torque held, the source DIRECT)
    without waiting for the case filter."""
    stab = _stab(source="direct")
    stab.on_case_rates(CaseRates(2, (1e-3, 0.0, 0.0), True, False, False, False), 2)
    stab.engage(Design.UDE2, STILL, None)
    assert stab.step(Design.UDE2, STILL, 2, None)[0] == (0.0, 0.0, 0.0)
    assert stab.law_state.t_s == 0.0
    assert stab.wait_k == 2  # no gyro yet
    stab.on_platform_rates(_gyro(3), 3)
    torque, _, _ = stab.step(Design.UDE2, STILL, 3, None)
    assert torque == (0.0, 0.0, 0.0)  # bumpless from the torque held (the gyro reads its bias)
    assert stab.law_state.t_s == pytest.approx(T)
    assert stab.wait_k == 2  # cycle 3 held nothing: the law ran on the gyro
    stab.on_platform_rates(_gyro(4), 4)
    assert max(abs(x) for x in stab.step(Design.UDE2, STILL, 4, None)[0]) > 0.0
    assert stab.source is StabSource.DIRECT


def test_the_wait_holds_the_torque_inside_this_cycles_bounds():
    """The wait's held torque obeys the cycle's bounds as the law's demand does (the
    travel limit's full braking, the drives' stops, the slew and soft-start windows:
    controller.node.control): here 40 N.m held from the relative law and the x axis's
    bounds +-5 N.m (braking towards -5) give -5 N.m, saturated on x only, and the law
    engages from the torque applied, not the one held before."""
    stab = _stab(source="indirect")
    stab.on_case_rates(CaseRates(2, (1e-3, 0.0, 0.0), True, False, False, False), 2)
    stab.engage(Design.UDE2, STILL, (40.0, 3.0, -2.0))
    bounds = ((-5.0, -50.0, -50.0), (-5.0, 50.0, 50.0))
    torque, d_hat, sat = stab.step(Design.UDE2, STILL, 2, bounds)
    assert torque == (-5.0, 3.0, -2.0)
    assert d_hat == (0.0, 0.0, 0.0)
    assert sat == (True, False, False)
    assert stab.law_state.t_s == 0.0
    for k in (4, 6):
        stab.on_case_rates(CaseRates(k, (1e-3, 0.0, 0.0), True, False, False, False), k)
        assert stab.step(Design.UDE2, STILL, k, bounds)[0] == (-5.0, 3.0, -2.0)
    stab.on_case_rates(CaseRates(8, (1e-3, 0.0, 0.0), True, False, False, False), 8)
    wide = ((-50.0,) * 3, (50.0,) * 3)
    torque, _, _ = stab.step(Design.UDE2, STILL, 8, wide)
    assert stab.law_state.t_s == pytest.approx(T)
    assert torque[0] == pytest.approx(-5.0, abs=1.0)  # from the torque applied, not 40 N.m


def test_a_case_sample_is_stale_by_its_own_cycle_not_its_arrival():
    """CASE_IMU_TIMEOUT_CYCLES bounds the age of the sample, the cycle it answers (the
    rebuilt k' <= k of its SyncCounter), not the cycle it arrived in: a case IMU whose
    counter is frozen at cycle 2 while its frames keep coming does not keep the indirect
    arm's wait holding the torque (its samples never advance, the filter never settles),
    and a sample 20 cycles late is not extrapolated over 20 ms: with no gyro both end in
    the relative hold (None, CASE_IMU_LOST latched) once the sample is 11 cycles old."""
    stab = _stab(source="indirect")
    stab.engage(Design.UDE2, STILL, (4.0, 0.0, 0.0))
    outs = {}
    for k in range(2, 16):
        stab.on_case_rates(CaseRates(2, (1e-3, 0.0, 0.0), True, False, False, False), k)
        outs[k] = stab.step(Design.UDE2, STILL, k, None)
        if outs[k] is None:
            break
    assert outs[12] == ((4.0, 0.0, 0.0), (0.0, 0.0, 0.0), (False, False, False))
    assert outs[13] is None
    assert stab.fault_bits2 & FaultBits2.CASE_IMU_LOST
    late = _stab(source="indirect")
    late.on_case_rates(CaseRates(80, (1e-3, 0.0, 0.0), True, False, False, False), 100)
    assert late.step(Design.UDE2, STILL, 100, None) is None


@pytest.mark.parametrize(("follow_hold_deg", "latitude_deg", "frame"), [
    (None, None, RefFrame.SPACE_AT_ENGAGE), (None, 48.1, RefFrame.EARTH_AT_ENGAGE),
    (30.0, None, RefFrame.HEADING_FOLLOW), (30.0, 48.1, RefFrame.HEADING_FOLLOW)])
def test_the_reference_frame_is_the_configurations(follow_hold_deg, latitude_deg, frame):
    """CTRL_STATUS2.RefFrame (stab.ref_frame) states what the reference is defined against,
    from the configuration: the follow mode configured is HEADING_FOLLOW (the heading
    follows the case beyond the hold band, with or without a latitude), else
    EARTH_AT_ENGAGE with a latitude, SPACE_AT_ENGAGE without; it does not change with psi
    inside or beyond the band."""
    sc = load_scenario("paper")
    laws = inertial.make_laws(sc.nominal, sc.control)
    spec = InertialSpec(follow_hold_deg=follow_hold_deg, latitude_deg=latitude_deg)
    stab = Stabilization(laws, spec, "inertial", LoopConfig(wire_profile=WireProfile.INERTIAL),
                         {"fault_latches": 0})
    assert stab.ref_frame is frame
    assert spec.ref_frame is frame


def test_a_gyro_distrusted_in_a_ready_turn_leaves_the_case_imus_bias_learned():
    """READY: the vehicle turns at 0.05 rad/s (gyro and case IMU see it), then faster: the
    gyro saturates, distrusted and latched, its frames refused from then on. The vehicle
    comes to rest: the encoders and the trusted case IMU witness it, so the case IMU's
    bias is learned over the window and the engagement (indirect: the gyro distrusted)
    carries it. The gyro's mean, frozen at the turn's rate, is no witness."""
    stab = _stab(window_s=0.5)
    case_bias = (3e-5, -2e-5, 1e-5)  # rad/s
    turn = (0.05, 0.0, 0.0)
    for k in range(100):
        if k % 2 == 0:
            stab.on_case_rates(CaseRates(k, tuple(x * 2 * T for x in turn), True, False,
                                         False, False), k)
        stab.on_platform_rates(_gyro(k, turn), k)
        stab.at_rest(STILL, k)
    stab.on_platform_rates(PlatformRates(100, (0.0016, 0.0, 0.0), True, True, False, False),
                           100)  # saturated
    assert stab.health.gyro_distrusted
    for k in range(100, 800):
        if k % 2 == 0:
            stab.on_case_rates(CaseRates(k, tuple(x * 2 * T for x in case_bias), True,
                                         False, False, False), k)
        assert not stab.on_platform_rates(_gyro(k), k)  # refused: distrusted
        stab.at_rest(STILL, k)
    stab.engage(Design.UDE, STILL, None)
    assert stab.law_state is not None
    assert stab.law_state.case_bias_rad_s == pytest.approx(case_bias, rel=1e-9)
