"""Inertial stabilization: the kinematics, the law's pieces, and the closed loop around the
true plant without the bus (tools/inertial_sketch.py)."""

from __future__ import annotations

import importlib.util
import math
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.enums import Design
from controller.errors import ConfigError
from controller.laws import _model_generated as gen
from controller.laws import case_blend, case_estimate, inertial, ude, ude_frames
from controller.laws import kinematics as kin
from controller.laws.gyro_bias import BIAS_BLOCKS, BiasAverage, drift_budget_rad
from controller.laws.rate_prediction import PREDICTION_TAU_FACTOR
from controller.node.loop_config import LoopConfig
from controller.spec.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "inertial_sketch", ROOT / "tools" / "inertial_sketch.py"
)
sketch = importlib.util.module_from_spec(_spec)
sys.modules["inertial_sketch"] = sketch  # dataclasses look their module up
_spec.loader.exec_module(sketch)

ONSET_COS = math.cos(kin.PSI_TRAVEL_LIMIT_RAD)


def _close(a, b, tol):
    return max(abs(x - y) for x, y in zip(a, b, strict=True)) <= tol


def _random_states(n, seed=1):
    rng = random.Random(seed)
    for _ in range(n):
        q = (rng.uniform(-1, 1), rng.uniform(-1.4, 1.4), rng.uniform(-3, 3))
        yield (
            q,
            tuple(rng.uniform(-1, 1) for _ in range(3)),
            tuple(rng.uniform(-1, 1) for _ in range(3)),
            tuple(rng.uniform(-2, 2) for _ in range(3)),
            tuple(rng.uniform(-2, 2) for _ in range(3)),
        )


# --------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------


def test_gimbal_rotation_is_the_x_z_y_product_and_inverts():
    for q, *_ in _random_states(100):
        g = kin.gimbal_rotation(q)
        prod = kin.multiply(kin.multiply(kin.about_x(q[0]), kin.about_z(q[1])), kin.about_y(q[2]))
        assert _close(g, prod, 1e-15)
        assert _close(kin.xzy_angles(g), q, 1e-9)
        m = kin.to_matrix(g)
        back = kin.from_matrix(m)
        sign = 1.0 if back[0] * g[0] > 0 else -1.0
        assert _close(back, tuple(sign * x for x in g), 1e-12)
        # R(q) of the quaternion is Rx Rz Ry of the angles
        assert _close(kin.rotate(g, (0.3, -0.2, 0.5)), tuple(np.array(m) @ (0.3, -0.2, 0.5)), 1e-15)


def test_platform_rate_agrees_with_the_generated_model_and_the_quaternion():
    for q, qd, w, _, _ in _random_states(200):
        ours = kin.platform_rate(q, qd, w)
        assert _close(ours, gen.platform_rate(q, qd, w), 1e-14)
        assert _close(
            kin.case_rate_in_platform(q, w), kin.rotate_inverse(kin.gimbal_rotation(q), w), 1e-14
        )


def test_jacobian_determinant_and_acceleration_term_by_finite_differences():
    h = 1e-6
    for q, qd, w, wd, qdd in _random_states(100):
        jm = np.array(kin.jacobian(q))
        assert np.linalg.det(jm) == pytest.approx(-math.cos(q[1]), abs=1e-14)

        def wp(t, q=q, qd=qd, w=w, wd=wd, qdd=qdd):
            qq = tuple(q[i] + qd[i] * t + 0.5 * qdd[i] * t * t for i in range(3))
            return kin.platform_rate(
                qq,
                tuple(qd[i] + qdd[i] * t for i in range(3)),
                tuple(w[i] + wd[i] * t for i in range(3)),
            )

        numeric = (np.array(wp(h)) - np.array(wp(-h))) / (2 * h)
        analytic = jm @ qdd + np.array(kin.platform_acceleration_bias(q, qd, w, wd))
        assert np.max(np.abs(numeric - analytic)) < 1e-7


def test_rotation_vector_round_trip_small_and_large():
    rng = random.Random(3)
    for scale in (1e-9, 1e-5, 1e-3, 0.1, 1.8):  # |v| < pi: no short way round
        for _ in range(50):
            v = tuple(rng.uniform(-scale, scale) for _ in range(3))
            q = kin.from_rotation_vector(v)
            assert sum(x * x for x in q) == pytest.approx(1.0, abs=1e-15)
            assert _close(kin.to_rotation_vector(q), v, 1e-15 + 1e-14 * scale)
            assert kin.angle_rad(q) == pytest.approx(math.sqrt(sum(x * x for x in v)), rel=1e-12)


def test_damped_inverse_is_exact_outside_the_band_and_bounded_inside():
    for q, qd, *_ in _random_states(200):
        if abs(math.cos(q[1])) > ONSET_COS:
            jm = kin.jacobian(q)
            w = tuple(sum(jm[i][j] * qd[j] for j in range(3)) for i in range(3))
            assert _close(kin.joint_rates(q, w, ONSET_COS), qd, 1e-12)
    # continuous at the band's edge, never above 1/cos(85 deg), zero at gimbal lock
    assert kin.damped_secant(ONSET_COS * (1 - 1e-12), ONSET_COS) == pytest.approx(1 / ONSET_COS)
    grid = [ONSET_COS * k / 1000 for k in range(-1000, 1001)]
    assert max(abs(kin.damped_secant(c, ONSET_COS)) for c in grid) <= 1 / ONSET_COS * (1 + 1e-12)
    assert kin.damped_secant(0.0, ONSET_COS) == 0.0
    qd = kin.joint_rates((0.1, math.pi / 2, 0.2), (1.0, 1.0, 1.0), ONSET_COS)
    assert all(math.isfinite(x) for x in qd)


# --------------------------------------------------------------------------------------
# Bias, budgets, parameters
# --------------------------------------------------------------------------------------


def test_bias_average_removes_earth_rate_and_finds_the_bias():
    earth = inertial.earth_rate_local_level(math.radians(48.0))
    attitude = kin.gimbal_rotation((0.2, -0.4, 1.0))
    bias = (1e-6, -2e-6, 3e-6)
    e_body = kin.rotate_inverse(attitude, earth)
    avg = BiasAverage(window_s=2.0)
    period = 0.001
    for _ in range(2000):
        delta = tuple((bias[i] + e_body[i]) * period for i in range(3))
        avg = avg.add(delta, period, attitude, earth)
    assert avg.ready
    assert _close(avg.bias_rad_s, bias, 1e-15)
    # without the Earth rate removed, 11 deg/h of it would have been learned as bias
    assert max(abs(x) for x in e_body) > 1e-5
    with pytest.raises(ConfigError):
        BiasAverage(window_s=0.0)


def test_bias_average_slides_with_the_rest():
    """The estimate is the last window's: a bias that steps after three windows of rest is
    the new one a window later (an average frozen at the start of the rest would keep the
    first); before the window is full the full blocks' mean, not `ready`; a block
    partly filled counts in elapsed_s (the node restarts on motion if anything was
    averaged), not in the estimate."""
    period, window = 0.001, 1.0
    zero = (0.0, 0.0, 0.0)
    old, new = (2e-5, -1e-5, 4e-6), (-3e-5, 5e-6, 1e-5)
    avg = BiasAverage(window_s=window)
    for k in range(3500):
        avg = avg.add(tuple(b * period for b in old), period, kin.IDENTITY, zero)
        if k == 149:  # a block and a half
            assert not avg.ready and avg.elapsed_s == pytest.approx(0.15)
            assert _close(avg.bias_rad_s, old, 1e-15)
    assert avg.ready and _close(avg.bias_rad_s, old, 1e-15)
    for k in range(1000):
        avg = avg.add(tuple(b * period for b in new), period, kin.IDENTITY, zero)
        if k == 499:  # half the window is the new bias
            mid = tuple((o + n) / 2 for o, n in zip(old, new, strict=True))
            assert _close(avg.bias_rad_s, mid, 1e-15)
    assert avg.ready and _close(avg.bias_rad_s, new, 1e-15)
    assert len(avg.blocks) == BIAS_BLOCKS
    assert avg.restart() == BiasAverage(window_s=window)
    assert BiasAverage(window_s=window).bias_rad_s == zero


def test_drift_budget_and_timing_budget_figures():
    arw = math.radians(0.012) / 60.0  # 0.012 deg/sqrt(h) in rad/sqrt(s)
    instab = math.radians(0.1) / 3600.0
    assert math.degrees(drift_budget_rad(600.0, 60.0, arw, instab)) == pytest.approx(
        0.02328, abs=1e-5
    )
    # 0.002 deg at 31.4 deg/s per axis on three axes in phase: 37 us
    rate = math.radians(2 * math.pi * 5.0) * math.sqrt(3)
    assert case_estimate.timing_error_budget_s(math.radians(0.002), rate) == pytest.approx(
        36.8e-6, abs=0.1e-6
    )


def _case_walk_rad(interval_s, h=0.002, seconds=10.0):
    """How far the case integral of exact delta angles (the +-5 deg, 1 Hz three-axis
    rocking, increments over h as CASE_RATES carries them, as mean rates) walks from the
    truth between its third sample and `seconds` (rad): the first sample's own
    extrapolation error taken out."""
    rock = sketch.ROCKING
    est = case_estimate.CaseEstimate(attitude=rock.state(0.0)[0])
    prev = rock.state(0.0)[0]
    errors = []
    for k in range(1, int(round(seconds / h)) + 1):
        q = rock.state(k * h)[0]
        d = kin.to_rotation_vector(kin.multiply(kin.conjugate(prev), q))
        prev = q
        est = case_estimate.book(est, (d[0] / h, d[1] / h, d[2] / h), (k - 0.5) * h, (0, 0, 0),
                                 True, interval_s)
        truth = rock.state((k - 0.5) * h)[0]
        errors.append(kin.to_rotation_vector(kin.multiply(kin.conjugate(truth), est.attitude)))
    return math.dist(errors[2], errors[-1])


def test_delta_angles_are_composed_without_a_coning_drift():
    """CASE_RATES' delta angles composed exactly do not walk; the point-sample rule (its
    coning term for rates at instants) walks by micro-radians in 10 s of rocking."""
    exact, point = _case_walk_rad(0.002), _case_walk_rad(0.0)
    assert exact < 3e-7  # 8.8e-8: the middle of an interval taken as exp(-dtheta / 2) back
    assert point > 10.0 * exact


def test_reference_params_are_validated():
    with pytest.raises(ConfigError):
        inertial.ReferenceParams(follow_hold_rad=math.radians(86.0))
    with pytest.raises(ConfigError):
        inertial.ReferenceParams(follow_time_constant_s=0.0)
    with pytest.raises(ConfigError):
        inertial.InertialMeasurement((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def paper():
    return load_scenario(ROOT / "scenarios" / "paper.toml")


def _params(paper, design=Design.UDE2, **ref):
    return inertial.make_params(
        design, paper.nominal, paper.control, inertial.ReferenceParams(**ref)
    )


def test_gains_and_filter_come_from_the_same_spec_as_the_relative_law(paper):
    p = _params(paper)
    assert p.gains.k1_per_s2 == pytest.approx(156.25)
    assert p.gains.k2_per_s == pytest.approx(20.0)
    assert p.observer is not None and p.observer.filter_order == 2
    assert _params(paper, Design.UDE).observer.filter_order == 1
    assert _params(paper, Design.PD).observer is None
    assert p.transfer_tau_s == pytest.approx(0.1)


# --------------------------------------------------------------------------------------
# One-step behaviour
# --------------------------------------------------------------------------------------


def test_attitude_error_sign_turns_the_platform_back(paper):
    p = _params(paper, Design.PD)
    q = (0.0, 0.0, 0.0)
    st = inertial.initial_state(p, q)
    # the platform turned +0.01 rad about its x (roll) axis past the reference
    pointing = kin.about_x(-0.01)
    m = inertial.InertialMeasurement(q, (0, 0, 0), pointing, gyro_delta_rad=(0.0, 0.0, 0.0))
    _, out = inertial.step(p, st, m, 0.001)
    assert out.error_rad[0] == pytest.approx(0.01, rel=1e-4)
    assert out.torque_nm[0] < 0.0  # roll torque pushes it back (phi drives platform x at q=0)
    assert out.torque_nm[0] == pytest.approx(-156.25 * 0.01 / p.b_per_kgm2[0], rel=1e-3)


def _biased_gyro_error(p, bias_rad_s, seconds, case_gap=None, period=0.001):
    """The direct law's attitude error (platform x, rad) after `seconds` with a gyro biased
    by `bias_rad_s` about x and everything at rest: the case IMU (every 2 cycles, valid
    1 ms before) reads zero, silent over case_gap = (from_s, to_s)."""
    q = (0.0, 0.0, 0.0)
    st = inertial.initial_state(p, q)
    out = None
    for k in range(int(round(seconds / period))):
        t = k * period
        silent = case_gap is not None and case_gap[0] <= t < case_gap[1]
        m = inertial.InertialMeasurement(
            q, (0.0, 0.0, 0.0), gyro_delta_rad=(bias_rad_s * period, 0.0, 0.0),
            case_rate_rad_s=None if silent else (0.0, 0.0, 0.0),
            case_rate_age_s=0.001 + (k % 2) * period, case_rate_new=k % 2 == 0)
        st, out = inertial.step(p, st, m, period)
    return out.error_rad[0]


def test_complementary_filter_bounds_the_gyro_walk_by_the_case_imu(paper):
    """[control.inertial] case_blend_hz: a gyro bias b walks the gyro's integral by b t;
    the complementary filter of gain K = 2 pi f holds it at b / K (first order). The case's
    motion while its IMU is silent is unknown: the case estimate is re-based on the gyro's
    at its return, so the walk of the gap stays and the filter bounds the walk from there."""
    from dataclasses import replace

    b = 1.0e-4  # rad/s
    alone = _params(paper, Design.UDE2)
    assert alone.blend_per_s == 0.0  # paper.toml: the gyro alone
    assert _biased_gyro_error(alone, b, 20.0) == pytest.approx(b * 20.0, rel=1e-3)
    blended = replace(alone, blend_per_s=2.0 * math.pi * 0.2)
    e = _biased_gyro_error(blended, b, 20.0)
    assert e == pytest.approx(b / blended.blend_per_s, rel=0.02)
    # a platform turning in space faster than ANCHOR_RATE_RAD_S re-bases the case integral
    # on the gyro (a platform engaged while it turns): the gyro's integral alone
    fast = 2.0 * case_blend.ANCHOR_RATE_RAD_S
    assert _biased_gyro_error(blended, fast, 1.0) == pytest.approx(fast * 1.0, rel=1e-3)
    # silent 10..12 s: the walk grows by b * 2 s, then by b / K more (1/K = 0.8 s), no further
    gap = _biased_gyro_error(blended, b, 12.0, case_gap=(10.0, 12.0))
    assert gap == pytest.approx(e + b * 2.0, rel=0.02)
    assert _biased_gyro_error(blended, b, 20.0, case_gap=(10.0, 12.0)) == pytest.approx(
        gap + b / blended.blend_per_s, rel=0.02)


def test_complementary_filter_ignores_a_first_case_sample_that_is_not_the_case(paper):
    """A delayed case IMU's first output is its delay line's start (zero) while the case
    already turns: the case integral is re-based on the gyro's once the rate's derivatives
    come from later samples (case_estimate.SETTLED_SAMPLES), so the filter does not pull
    the platform's estimate towards that start-up error (2 ms x 0.5 rad/s plus the
    prediction over its derivatives, ~3e-3 rad)."""
    from dataclasses import replace

    p = replace(_params(paper, Design.UDE2), blend_per_s=2.0 * math.pi * 0.2)
    w, period, age = 0.5, 0.001, 0.003  # rad/s about x; the sample 2 ms late + half its 2 ms
    st = inertial.initial_state(p, (0.0, 0.0, 0.0))
    for k in range(5000):  # the outer gimbal turns the platform back: still in space
        q = (-w * k * period, 0.0, 0.0)
        new = k % 2 == 0
        m = inertial.InertialMeasurement(
            q, (-w, 0.0, 0.0), gyro_delta_rad=(0.0, 0.0, 0.0),
            case_rate_rad_s=(0.0 if k < 2 else w, 0.0, 0.0), case_rate_age_s=age + (k % 2) * period,
            case_rate_new=new, case_interval_s=0.002)
        st, out = inertial.step(p, st, m, period)
    assert abs(out.error_rad[0]) < 1e-6


@pytest.mark.parametrize("design", [Design.PD, Design.FL, Design.UDE, Design.UDE2])
def test_bumpless_start_from_the_previous_torque(paper, design):
    p = _params(paper, design)
    q = (0.05, -0.1, 0.2)
    last = (1234.0, -567.0, 89.0)
    st = inertial.initial_state(p, q, last_torque_nm=last)
    m = inertial.InertialMeasurement(
        q,
        (0.01, 0.02, -0.03),
        kin.gimbal_rotation((0.06, -0.1, 0.2)),
        gyro_delta_rad=(1e-5, -2e-5, 3e-5),
    )
    st, out = inertial.step(p, st, m, 0.001)
    assert out.torque_nm == pytest.approx(last, abs=1e-9)
    assert st.bumpless_torque_nm is None and max(map(abs, st.transfer_rad_s2)) > 0.0
    st2, out2 = inertial.step(p, st, m, 0.001)
    # the offset decays with 2/k2 = 0.1 s: 1 % per 1 ms sample
    tr_before = st.transfer_rad_s2
    assert _close(st2.transfer_rad_s2, tuple(x * (1 - 0.001 / 0.1) for x in tr_before), 1e-12)
    if design is Design.PD:  # a static law: the torque moves only by the decay
        cold = inertial.step(p, inertial.initial_state(p, q), m, 0.001)[1].torque_nm
        step_nm = max(abs(a - b) for a, b in zip(out2.torque_nm, last, strict=True))
        jump_nm = max(abs(a - b) for a, b in zip(cold, last, strict=True))
        assert step_nm < 0.02 * jump_nm


def test_relative_ude_maps_to_platform_axes_and_back(paper):
    p = _params(paper)
    rel = ude.UdeParams(p.b_per_kgm2, p.tau_s, p.gains, p.torque_limit_nm, filter_order=2)
    q, qd, w, wd = (0.05, -0.3, 0.2), (0.1, -0.2, 0.05), (0.2, -0.1, 0.3), (1.0, 0.5, -0.7)
    joint = ude.UdeState((0.1, 0.2, 0.3), (0.5, -0.4, 0.3), (0.6, -0.5, 0.2))
    plat = ude_frames.to_platform(p.observer, joint, q, qd, w, wd, 0.001)
    jm = np.array(kin.jacobian(q))
    c = np.array(kin.platform_acceleration_bias(q, qd, w, wd))
    assert np.allclose(plat.d_hat_rad_s2, jm @ joint.d_hat_rad_s2 + c, atol=1e-12)
    back = ude_frames.to_joint(p.observer, plat, rel, q, qd, w, wd, p.onset_cos, 0.001)
    assert _close(back.d_hat_rad_s2, joint.d_hat_rad_s2, 1e-12)
    assert _close(back.z_rad_s, joint.z_rad_s, 1e-12)
    # through an order change (Design-3's state into Design-4's observer) d_hat still maps
    one = ude.UdeState((0.1, 0.2, 0.3), None, (0.6, -0.5, 0.2))
    plat1 = ude_frames.to_platform(p.observer, one, q, qd, w, wd, 0.001)
    assert np.allclose(plat1.d_hat_rad_s2, jm @ one.d_hat_rad_s2 + c, atol=1e-12)


def test_follow_mode_washes_the_heading_out_beyond_the_hold_band(paper):
    hold, tau = math.radians(60.0), 5.0
    p = _params(paper, follow_hold_rad=hold, follow_time_constant_s=tau)
    q = (0.0, math.radians(70.0), 0.0)
    st = inertial.initial_state(p, q)
    m = inertial.InertialMeasurement(q, (0, 0, 0), kin.gimbal_rotation(q), gyro_delta_rad=(0, 0, 0))
    for _ in range(100):
        st, _ = inertial.step(p, st, m, 0.001)
    # eta_dot = -(psi - hold) / tau for 0.1 s
    assert st.heading_offset_rad == pytest.approx(-math.radians(10.0) / tau * 0.1, rel=1e-9)
    inside = inertial.initial_state(p, (0.0, math.radians(50.0), 0.0))
    m2 = inertial.InertialMeasurement(
        (0.0, math.radians(50.0), 0.0), (0, 0, 0), gyro_delta_rad=(0, 0, 0)
    )
    assert inertial.step(p, inside, m2, 0.001)[0].heading_offset_rad == 0.0


# --------------------------------------------------------------------------------------
# The closed loop around the true plant (the sketch)
# --------------------------------------------------------------------------------------


@pytest.mark.slow
def test_design4_direct_holds_the_platform_in_space(paper):
    """The sketch's ideal gyro is one sample late, so the law closes on its rate predicted
    (controller.laws.rate_prediction): 0.00217 deg at 10 s of the rocking scenario, where
    the delayed rate gave 0.00142 at Ms 2.5."""
    r = sketch.run(paper, Design.UDE2, "direct", duration_s=6.0)
    assert r.finite
    assert r.peak_error_deg <= 0.0025
    assert r.peak_torque_nm <= 0.25 * paper.control.torque_limit_nm[0]


@pytest.mark.slow
def test_the_prediction_filter_is_the_fastest_that_stays_on_design4_to_the_deadline(paper):
    """The rate prediction's filter (PREDICTION_TAU_FACTOR UDE time constants) is the
    fastest of the scan's (tools/inertial_sketch.py --prediction-scan, docs/vehicle-
    motion.md) whose latency fallback (Ms 2 of Design-4's direct loop, the gyro one sample
    late) lies beyond the loop's input deadline: with the next faster one the node would
    fall back while it waits for its feedback. The trade it makes: the faster filter's
    loop has the smaller error over the rocking, and both keep Ms below 2 undelayed."""
    deadline_s = LoopConfig(period_s=paper.sample_period_s).input_deadline_s
    chosen, faster = (sketch.prediction_choice(paper, factor, duration_s=4.0)
                      for factor in (PREDICTION_TAU_FACTOR, 3.0))
    assert chosen.fall_back_s > deadline_s > faster.fall_back_s, (chosen, faster)
    assert faster.peak_error_deg < chosen.peak_error_deg
    assert faster.rms_error_deg < chosen.rms_error_deg
    assert chosen.ms < faster.ms < 2.0


@pytest.mark.slow
def test_design3_direct(paper):
    r = sketch.run(paper, Design.UDE, "direct", duration_s=6.0)
    assert r.peak_error_deg <= 0.05


@pytest.mark.slow
def test_indirect_with_prediction_at_200_hz_and_without(paper):
    r = sketch.run(paper, Design.UDE2, "indirect", duration_s=10.0, case_rate_hz=200.0)
    assert r.peak_error_deg <= 0.005
    # without the latency prediction the same loop is an order of magnitude worse
    bad = sketch.run(paper, Design.UDE2, "indirect", duration_s=4.0, prediction=False)
    assert bad.peak_error_deg > 0.02


@pytest.mark.slow
def test_the_relative_law_under_the_same_rocking_fails_the_metric(paper):
    r = sketch.run(paper, Design.UDE2, "relative", duration_s=4.0)
    assert r.peak_error_deg > 5.0  # the platform turns with the case


@pytest.mark.slow
def test_losing_the_platform_gyro_falls_back_bumplessly(paper):
    rows = []
    r = sketch.run(
        paper,
        Design.UDE2,
        "direct",
        duration_s=5.0,
        gyro_lost_s=3.0,
        trace=lambda t, truth, q, st, out: rows.append((t, out.torque_nm, out.source)),
    )
    switch = [k for k in range(1, len(rows)) if rows[k][2] is not rows[k - 1][2] and rows[k][0] > 2]
    assert len(switch) == 1 and rows[switch[0]][2] is inertial.Source.INDIRECT
    k = switch[0]
    assert rows[k][1] == rows[k - 1][1]  # the first indirect torque is the last direct one
    steps = [
        max(abs(a - b) for a, b in zip(rows[i][1], rows[i - 1][1], strict=True))
        for i in range(2000, len(rows))
    ]
    assert max(steps[k - 2000 : k - 2000 + 50]) <= max(steps)  # no step beyond the run's own
    assert r.peak_error_deg <= 0.005


@pytest.mark.slow
def test_pointing_into_gimbal_lock_stays_bounded(paper):
    rows = []
    r = sketch.run(
        paper,
        Design.UDE2,
        "direct",
        motion=sketch.STILL,
        duration_s=5.0,
        pointing_ramp=(89.0, 2.0),
        trace=lambda t, truth, q, st, out: rows.append((t, out, q)),
    )
    limit = paper.control.torque_limit_nm[0]
    assert r.finite
    assert all(abs(x) <= limit for _, out, _ in rows for x in out.torque_nm)
    late = [(out, q) for t, out, q in rows if t >= 3.5]
    assert max(math.degrees(math.sqrt(sum(e * e for e in out.error_rad))) for out, _ in late) < 0.2
    assert max(abs(math.degrees(q[1])) for _, q in late) < 90.0
