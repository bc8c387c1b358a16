"""The supervision's pure helpers, call by call (controller.node.innovation, following,
travel, supervisor): the boundaries of each gate and bound, on values derived from the
paper's model. Fast (no bus): the test set `make mutation` runs each mutant against."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest

from controller.laws.model import ZERO3, Vec3, mass_matrix, solve3
from controller.node.following import FollowingTorque
from controller.node.innovation import MAX_GATE_CYCLES, InnovationGate, gate_limits
from controller.node.supervision_config import SupervisionConfig
from controller.node.supervisor import Supervisor, wrap_rad
from controller.node.travel import braking_bounds
from controller.spec.scenario import load_scenario
from controller.wire.samples import ControllerFault

T = 0.001
F = ControllerFault
PAPER = load_scenario("paper")


def cfg(**changes) -> SupervisionConfig:
    base = SupervisionConfig.bench(PAPER.control.torque_limit_nm, PAPER.nominal)
    return replace(base, **changes)


def gate(**changes) -> InnovationGate:
    return InnovationGate(gate_limits(cfg(**changes)), PAPER.nominal, T)


def quiet_run(g: InnovationGate, cycles: int) -> InnovationGate:
    """`cycles` accepted cycles at rest (0 .. cycles - 1), each judged first."""
    for k in range(cycles):
        g.judge(k, ZERO3, ZERO3, ZERO3)
        g.accepted(k, ZERO3, ZERO3)
    return g


# --------------------------------------------------------------------------- the model


def test_the_gate_s_acceleration_is_the_model_s():
    g = gate()
    q, qd, torque = (0.1, 0.4, -0.2), (0.3, -0.2, 0.1), (1000.0, -2000.0, 3000.0)
    m = mass_matrix(PAPER.nominal, q)
    d = PAPER.nominal.friction_nms_rad
    expected = solve3(tuple(map(tuple, m)), tuple(t - d[i] * qd[i] for i, t in enumerate(torque)))
    assert g.acceleration(q, qd, torque) == pytest.approx(expected, rel=1e-12)


def test_the_mass_matrix_is_recomputed_only_beyond_remass():
    g = gate()
    g.acceleration((0.0, 0.0, 0.0), ZERO3, (1.0, 1.0, 1.0))
    first = g._minv
    g.acceleration((0.0, 0.0099, 0.0), ZERO3, (1.0, 1.0, 1.0))
    assert g._minv is first
    g.acceleration((0.0, 0.0, -0.0101), ZERO3, (1.0, 1.0, 1.0))
    assert g._minv is not first


# --------------------------------------------------------------------------- the gate


def _rate_gate(c: SupervisionConfig, a_abs: float, axis: int = 1, n: int = 1) -> float:
    u = c.disturbance_rad_s2[axis] + c.model_error_fraction * a_abs
    return n * u * T + 2 * c.rate_lsb_rad_s + 8 * c.rate_noise_rad_s


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_rate_step_just_inside_the_gate_passes_and_just_outside_fails(sign):
    c = cfg()
    limit = _rate_gate(c, 0.0)
    for factor, rejected in ((0.99, False), (1.01, True)):
        g = gate()
        assert not g.judge(0, ZERO3, ZERO3, ZERO3).rejected
        g.accepted(0, ZERO3, ZERO3)
        rate = sign * factor * limit
        # the angle consistent with the rate (its own gate is far wider than this step)
        v = g.judge(1, (0.0, rate * T / 2, 0.0), (0.0, rate, 0.0), ZERO3)
        assert v.rejected is rejected, factor
        if rejected:
            assert "axis 1" in v.detail and "rate innovation" in v.detail


def test_the_gate_follows_the_torque():
    """With 60 kN.m applied on psi the predicted rate change is a_T T (17.9 rad/s^2); the
    sample that does exactly that passes, one that does nothing fails (the missing
    acceleration is beyond the allowance + 20 % of it: 10 + 3.6 rad/s^2)."""
    torque = (0.0, 60_000.0, 0.0)
    g = gate()
    a_t = g.acceleration(ZERO3, ZERO3, torque)[1]
    assert abs(a_t) * T > _rate_gate(cfg(), abs(a_t))
    g.judge(0, ZERO3, ZERO3, torque)
    g.accepted(0, ZERO3, ZERO3)
    assert not g.judge(1, (0.0, a_t * T * T / 2, 0.0), (0.0, a_t * T, 0.0), torque).rejected
    g2 = gate()
    g2.judge(0, ZERO3, ZERO3, torque)
    g2.accepted(0, ZERO3, ZERO3)
    assert g2.judge(1, ZERO3, ZERO3, torque).rejected


def test_the_angle_gate_rejects_a_jump_the_rate_does_not_explain():
    c = cfg()
    g = gate()
    g.judge(0, ZERO3, ZERO3, ZERO3)
    g.accepted(0, ZERO3, ZERO3)
    a_gate = c.disturbance_rad_s2[1] * T * T / 2 + 2 * c.angle_lsb_rad + c.rate_lsb_rad_s * T
    assert not g.judge(1, (0.0, 0.99 * a_gate, 0.0), ZERO3, ZERO3).rejected
    v = g.judge(1, (0.0, 1.01 * a_gate, 0.0), ZERO3, ZERO3)
    assert v.rejected and "angle innovation" in v.detail


def test_a_carried_forward_axis_is_neither_judged_nor_the_reference():
    """A staggered profile: psi measured at k = 0 and 2, carried forward at 1 (the node's
    extrapolation of its sample at 0). A carried value off the model by 10 angle gates is
    not judged and does not become psi's reference: the measured sample at 2 is judged
    against the one at 0 (n = 2), so an exact one passes and one 1.01 two-cycle angle gates
    off is rejected; taken as the reference, the carried value would have rejected the
    exact sample (the indirect source's held cycles with the ADIS16495 case IMU)."""
    c = cfg()
    a_gate = c.disturbance_rad_s2[1] * T * T / 2 + 2 * c.angle_lsb_rad + c.rate_lsb_rad_s * T
    a_gate2 = (c.disturbance_rad_s2[1] * T * T * 2 + 2 * c.angle_lsb_rad
               + c.rate_lsb_rad_s * 2 * T)
    carried = (False, True, False)
    off = (0.0, 10 * a_gate, 0.0)
    for k2_angle, rejected in ((0.0, False), (1.01 * a_gate2, True)):
        g = _ref_gate()
        assert not g.judge(1, off, ZERO3, ZERO3, carried=carried).rejected
        g.accepted(1, off, ZERO3, carried=carried)
        v = g.judge(2, (0.0, k2_angle, 0.0), ZERO3, ZERO3)
        assert v.rejected is rejected, k2_angle
    g = _ref_gate()
    g.judge(1, off, ZERO3, ZERO3)
    g.accepted(1, off, ZERO3)  # the same value as a measurement: the reference
    assert g.judge(2, ZERO3, ZERO3, ZERO3).rejected


def test_the_angle_prediction_uses_the_reference_rate_over_n_cycles():
    g = gate()
    rate = (0.0, 0.5, 0.0)
    g.judge(0, ZERO3, rate, ZERO3)
    g.accepted(0, ZERO3, rate)
    for k in (1, 2, 3):
        g.judge(k, (0.0, 0.5 * k * T, 0.0), rate, ZERO3)  # judged, not accepted: n grows
    v = g.judge(4, (0.0, 0.5 * 4 * T, 0.0), rate, ZERO3)
    assert not v.rejected
    assert g.judge(5, (0.0, 0.5 * 5 * T + 3e-4, 0.0), rate, ZERO3).rejected


def test_beyond_max_gate_cycles_the_gate_does_not_judge():
    g = gate()
    g.judge(0, ZERO3, ZERO3, ZERO3)
    g.accepted(0, ZERO3, ZERO3)
    for k in range(1, MAX_GATE_CYCLES + 1):
        g.judge(k, ZERO3, ZERO3, ZERO3)
    far = (0.0, 1.0, 0.0)
    assert g.judge(MAX_GATE_CYCLES, far, ZERO3, ZERO3).rejected
    assert not g.judge(MAX_GATE_CYCLES + 1, far, ZERO3, ZERO3).rejected


def test_without_a_reference_or_after_reset_everything_passes():
    g = gate()
    assert not g.judge(5, (0.0, 3.0, 0.0), (0.0, 9.0, 0.0), ZERO3).rejected
    g.accepted(5, ZERO3, ZERO3)
    assert g.judge(6, (0.0, 3.0, 0.0), ZERO3, ZERO3).rejected
    g.reset()
    assert not g.judge(7, (0.0, 3.0, 0.0), ZERO3, ZERO3).rejected


def test_a_gap_in_the_torque_history_skips_the_gate():
    g = gate()
    g.judge(0, ZERO3, ZERO3, ZERO3)
    g.accepted(0, ZERO3, ZERO3)
    # cycle 1 never judged: the command of cycle 1 unknown at cycle 3
    assert not g.judge(3, (0.0, 1.0, 0.0), ZERO3, ZERO3).rejected


def test_the_gate_wraps_the_angle_at_pi():
    g = gate()
    g.judge(0, (0.0, 0.0, math.pi - 1e-7), ZERO3, ZERO3)
    g.accepted(0, (0.0, 0.0, math.pi - 1e-7), ZERO3)
    assert not g.judge(1, (0.0, 0.0, -math.pi + 1e-7), ZERO3, ZERO3).rejected


def test_margins_record_the_largest_accepted_ratio():
    c = cfg()
    g = gate()
    g.judge(0, ZERO3, ZERO3, ZERO3)
    g.accepted(0, ZERO3, ZERO3)
    step = 0.5 * _rate_gate(c, 0.0)
    g.judge(1, (0.0, step * T / 2, 0.0), (0.0, step, 0.0), ZERO3)
    assert g.margins["rate_innovation"] == pytest.approx(0.5, rel=1e-6)
    assert 0.0 < g.margins["angle_innovation"] < 0.5


def test_the_interval_between_two_commands_is_the_prediction():
    """A torque step between cycles: any acceleration between the two commands' is
    predicted (an actuation delay of up to one period)."""
    torque_a, torque_b = (0.0, 0.0, 0.0), (0.0, 60_000.0, 0.0)
    g = gate()
    g.judge(0, ZERO3, ZERO3, torque_a)  # the command of cycle -1
    g.accepted(0, ZERO3, ZERO3)
    a_b = g.acceleration(ZERO3, ZERO3, torque_b)[1]
    mid = 0.5 * a_b
    v = g.judge(1, (0.0, mid * T * T / 2, 0.0), (0.0, mid * T, 0.0), torque_b)
    assert not v.rejected


# --------------------------------------------------------------------------- frozen, model


def _frozen_n(torque_nm: float, axis: int = 1) -> int | None:
    g = gate()
    torque = tuple(torque_nm if i == axis else 0.0 for i in range(3))
    trips = [g.judge(k, ZERO3, ZERO3, torque).frozen for k in range(60)]
    return trips.index(True) if True in trips else None


def test_frozen_trips_only_past_the_allowance():
    c = cfg()
    m_psi = mass_matrix(PAPER.nominal, ZERO3)[1, 1]
    edge = c.disturbance_rad_s2[1] / (1 - c.model_error_fraction) * m_psi
    assert _frozen_n(0.999 * edge) is None
    assert _frozen_n(-0.999 * edge) is None
    assert _frozen_n(1.01 * edge) is not None
    assert _frozen_n(-1.01 * edge) == _frozen_n(1.01 * edge)
    # the larger the excess, the sooner: at the full torque the first repeat already (its
    # rate would have changed by 20 LSB in one cycle)
    assert _frozen_n(60_000.0) == 1 < _frozen_n(1.01 * edge)


def _edge_nm() -> float:
    c = cfg()
    m_psi = mass_matrix(PAPER.nominal, ZERO3)[1, 1]
    return c.disturbance_rad_s2[1] / (1 - c.model_error_fraction) * m_psi


def test_a_changing_sample_restarts_the_frozen_run():
    g = gate()
    torque = (0.0, 1.01 * _edge_nm(), 0.0)
    n = _frozen_n(torque[1])
    assert n is not None and n >= 2
    for k in range(60):
        angle = (0.0, 1e-6 * (k % 2), 0.0)  # alternates: never repeats
        assert not g.judge(k, angle, ZERO3, torque).frozen


def test_frozen_runs_are_per_axis():
    g = gate()
    torque = (0.0, 60_000.0, 0.0)
    n = _frozen_n(60_000.0) + 5
    for k in range(n + 3):
        # psi changes every cycle, phi and theta repeat with no torque on them
        v = g.judge(k, (0.0, 1e-6 * k, 0.0), ZERO3, torque)
        assert not v.frozen


def test_frozen_trips_on_the_rate_lsb_too():
    """On theta (673 kg m^2) the full torque's excess is large: the rate LSB bound (2 x 1e-4
    rad/s) or the angle bound, whichever first; the trip comes within 2 cycles."""
    assert _frozen_n(60_000.0, axis=2) <= 2


# --------------------------------------------------------------------------- following


def test_following_torque_window_edges():
    f = FollowingTorque((100.0, 200.0, 300.0))
    for k, t in ((1, (0.0, 1000.0, 0.0)), (2, (0.0, 1500.0, 0.0)), (3, (0.0, 1200.0, 0.0))):
        f.record(k, t)
    assert f.check(4, 1, 1000.0 - 199.0) is None
    assert f.check(4, 1, 1500.0 + 199.0) is None
    assert f.check(4, 1, 1000.0 - 201.0) is not None
    msg = f.check(4, 1, 1500.0 + 201.0)
    assert msg is not None and "axis 1" in msg and "window 200" in msg
    assert f.margin == pytest.approx(201.0 / 200.0)
    assert f.check(4, 0, 99.0) is None and f.check(4, 0, 101.0) is not None


def test_following_needs_all_three_commands_and_forgets_old_ones():
    f = FollowingTorque((100.0, 100.0, 100.0))
    f.record(2, (0.0, 0.0, 0.0))
    f.record(3, (0.0, 0.0, 0.0))
    assert f.check(4, 0, 1e6) is None  # cycle 1 unknown
    f.record(1, (0.0, 0.0, 0.0))
    assert f.check(4, 0, 1e6) is not None
    f.record(5, (0.0, 0.0, 0.0))  # cycle 1 drops out (4 kept: 2, 3, 5 and any 4)
    assert 1 not in f._commands
    f.reset()
    assert f.check(6, 0, 1e6) is None


# --------------------------------------------------------------------------- travel


def test_braking_releases_once_the_stopping_point_is_back_inside():
    limit, a, t = (math.pi, 1.4, math.pi), (0.0, 5.0, 0.0), (60.0, 60.0, 60.0)
    v = 2.0
    edge = 1.4 - v * v / (2 * 5.0)
    assert braking_bounds((0.0, edge + 1e-9, 0.0), (0.0, v, 0.0), limit, a, t, None)[1]
    assert not braking_bounds((0.0, edge - 1e-9, 0.0), (0.0, v, 0.0), limit, a, t, None)[1]
    assert not braking_bounds((0.0, 1.0, 0.0), ZERO3, limit, a, t, None)[1]  # at rest
    # a full-turn axis is never braked, however fast
    assert not braking_bounds((3.0, 0.0, 3.0), (50.0, 0.0, 50.0), limit, (5.0, 5.0, 5.0), t,
                              None)[1]
    # no assured deceleration: off
    assert not braking_bounds((0.0, 1.39, 0.0), (0.0, v, 0.0), limit, (0.0, 0.0, 0.0), t,
                              None)[1]


def test_braking_keeps_the_other_axes_bounds():
    limit, a, t = (1.0, 1.0, 1.0), (5.0, 5.0, 5.0), (60.0, 70.0, 80.0)
    bounds = ((-10.0, -20.0, -30.0), (10.0, 20.0, 30.0))
    out, braking = braking_bounds((0.0, 0.0, 0.99), (0.0, 0.0, 1.0), limit, a, t, bounds)
    assert braking and out == ((-10.0, -20.0, -80.0), (10.0, 20.0, -80.0))
    out, braking = braking_bounds((-0.99, 0.0, 0.0), (-1.0, 0.0, 0.0), limit, a, t, None)
    assert braking and out == ((60.0, -70.0, -80.0), (60.0, 70.0, 80.0))


def test_the_derived_braking_deceleration():
    c = cfg()
    m = [mass_matrix(PAPER.nominal, ZERO3)[i, i] for i in range(3)]
    for i in range(3):
        expected = c.torque_limit_nm[i] / ((1 + c.model_error_fraction) * m[i]) - 10.0
        assert c.travel_decel_rad_s2[i] == pytest.approx(max(0.0, expected))
    assert SupervisionConfig.bench((60000.0,) * 3).travel_decel_rad_s2 == (0.0, 0.0, 0.0)


def test_a_reset_gate_restarts_the_frozen_runs():
    """Half a run before the reset and half after trip no sooner than a whole run after."""
    torque = (0.0, 1.01 * _edge_nm(), 0.0)
    n = _frozen_n(torque[1])
    g = gate()
    for k in range(n - 1):
        assert not g.judge(k, ZERO3, ZERO3, torque).frozen
    g.reset()
    trips = [g.judge(k, ZERO3, ZERO3, torque).frozen for k in range(n - 1, n - 1 + n + 2)]
    assert trips.index(True) == n


# --------------------------------------------------------------------------- supervisor


def test_the_travel_latch_at_its_limit():
    c = cfg()
    s = Supervisor(c, T)
    lim = c.travel_limit_rad[1]
    assert not s.check_feedback(0, (0.0, lim, 0.0), ZERO3, ZERO3, active=True).latch
    s2 = Supervisor(c, T)
    v = s2.check_feedback(0, (0.0, -lim * 1.0001, 0.0), ZERO3, ZERO3, active=True)
    assert v.latch == F.TRAVEL_LIMIT and not v.rejected
    assert s2.margins["travel"] == pytest.approx(1.0001)


def test_the_step_bounds_widen_with_the_cycles_since_the_reference():
    c = cfg()
    s = Supervisor(c, T)
    s.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True)
    a = c.max_accel_rad_s2[1]
    for n in (1, 2, 5):
        bound = a * (n * T) ** 2 / 2 + 2 * c.angle_lsb_rad + c.rate_lsb_rad_s * n * T
        s_ok = Supervisor(c, T)
        s_ok.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True)
        assert not s_ok.check_feedback(n, (0.0, 0.99 * bound, 0.0), ZERO3, ZERO3,
                                       active=True).rejected
        s_bad = Supervisor(c, T)
        s_bad.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True)
        assert s_bad.check_feedback(n, (0.0, 1.01 * bound, 0.0), ZERO3, ZERO3,
                                    active=True).rejected
    rate_bound = a * 3 * T + 2 * c.rate_lsb_rad_s
    s3 = Supervisor(c, T)
    s3.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True)
    assert not s3.check_feedback(3, ZERO3, (0.0, 0.99 * rate_bound, 0.0), ZERO3,
                                 active=True).rejected


def test_a_rejected_sample_does_not_move_the_reference():
    c = cfg()
    s = Supervisor(c, T)
    s.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True)
    assert s.check_feedback(1, (0.0, 0.5, 0.0), ZERO3, ZERO3, active=True).rejected
    assert not s.check_feedback(2, ZERO3, ZERO3, ZERO3, active=True).rejected
    s.reset()
    assert not s.check_feedback(3, (0.0, 0.5, 0.0), ZERO3, ZERO3, active=True).rejected


def test_frozen_needs_active_and_the_pushed_run_needs_every_torque():
    c = cfg(frozen_cycles=5, frozen_torque_nm=(100.0, 100.0, 100.0))
    s = Supervisor(c, T)
    assert not any(s.check_feedback(k, ZERO3, ZERO3, (0.0, 1e6, 0.0), active=False).latch
                   for k in range(20))
    s = Supervisor(c, T)
    torques = [(0.0, 1e6, 0.0)] * 3 + [(0.0, 50.0, 0.0)] + [(0.0, 1e6, 0.0)] * 10
    latches = [bool(s.check_feedback(k, ZERO3, ZERO3, t, active=True).latch)
               for k, t in enumerate(torques)]
    # repeats from k = 1; the weak torque at k = 3 restarts the pushed run: 5 more from 4
    assert latches.index(True) == 4 + 5 - 1


def test_estimator_and_tracking_limits():
    c = cfg(setpoint_rate_rad_s=0.5)
    s = Supervisor(c, T)
    lim = c.estimator_limit_rad_s2
    assert s.check_estimator((lim[0], -lim[1], lim[2])) == F(0)
    assert s.check_estimator((0.0, -lim[1] * 1.001, 0.0)) == F.ESTIMATOR_UNHEALTHY
    e = c.following_error_rad
    assert s.check_tracking((0.0, 0.0, 0.0), (0.0, e * 0.999, 0.0)) == F(0)
    assert s.check_tracking((0.0, 0.0, 0.0), (0.0, 0.0, -e * 1.001)) == F.FOLLOWING_ERROR
    assert Supervisor(cfg(), T).check_tracking(ZERO3, (1.0, 1.0, 1.0)) == F(0)  # no ramp: off


def test_the_setpoint_envelope_and_ramp():
    c = cfg(setpoint_rate_rad_s=0.5)
    s = Supervisor(c, T)
    s.on_arm((0.0, 0.0, 0.0), ZERO3)
    sp, limited = s.setpoint((0.0, 2.0, 0.0), False)
    assert limited and sp == pytest.approx((0.0, 0.5 * T, 0.0))
    env = Supervisor(cfg(), T).setpoint((0.0, 2.0, -2.0), False)
    assert env == ((0.0, c.setpoint_envelope_rad[1], -c.setpoint_envelope_rad[2]), True)
    inside = (0.1, 0.2, 0.3)
    assert Supervisor(cfg(), T).setpoint(inside, False) == (inside, False)


def test_torque_bounds_soft_start_slew_and_stop():
    c = cfg(soft_start_s=0.01, torque_slew_nm_s=1e6)
    s = Supervisor(c, T)
    s.on_arm(ZERO3, ZERO3)
    lo, hi = s.torque_bounds((0.0, 0.0, 0.0))
    assert hi == pytest.approx((min(6000.0, 1000.0),) * 3)  # soft start 10 %, slew 1 kN.m
    assert lo == pytest.approx((-1000.0,) * 3)
    assert Supervisor(cfg(), T).torque_bounds(ZERO3) is None
    s2 = Supervisor(cfg(), T)
    s2.hold_at(ZERO3, 4)
    scales = [s2.torque_bounds(ZERO3, stopping=True)[1][0] for _ in range(4)]
    assert scales == pytest.approx([45000.0, 30000.0, 15000.0, 0.0])
    bounds = ((-5.0, -6.0, -7.0), (5.0, 6.0, 7.0))
    assert Supervisor.slew_limited((5.0, 0.0, 0.0), bounds)
    assert Supervisor.slew_limited((0.0, -6.0, 0.0), bounds)
    assert not Supervisor.slew_limited((4.0, 5.0, -6.0), bounds)


def test_a_controlled_stop_holds_the_angles_it_was_given():
    s = Supervisor(cfg(), T)
    held = (0.1, -0.2, 0.3)
    s.hold_at(held, 10)
    assert s.setpoint((1.0, 1.0, 1.0), True) == (held, False)
    assert s.setpoint((0.5, 0.5, 0.5), False) == ((0.5, 0.5, 0.5), False)
    one = Supervisor(cfg(), T)
    one.hold_at(held, 1)  # a one-cycle stop: zero torque from its first cycle
    assert one.torque_bounds(ZERO3, stopping=True) == (ZERO3, ZERO3)


def test_wrap_rad():
    assert wrap_rad(math.pi) == pytest.approx(-math.pi)
    assert wrap_rad(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)
    assert wrap_rad(0.3) == pytest.approx(0.3)


# --------------------------------------------------------------------------- from the mutants


def _ref_gate(torque_prev=ZERO3, torque_ref=ZERO3) -> InnovationGate:
    """A gate with its reference at k = 0 (at rest), the command of cycle -1 torque_prev."""
    g = gate()
    g.judge(0, ZERO3, ZERO3, torque_prev)
    g.accepted(0, ZERO3, ZERO3)
    return g


def test_every_axis_is_gated():
    c = cfg()
    for axis in range(3):
        g = _ref_gate()
        r = [0.0, 0.0, 0.0]
        r[axis] = 1.5 * _rate_gate(c, 0.0, axis)
        assert g.judge(1, ZERO3, tuple(r), ZERO3).rejected, axis


@pytest.mark.parametrize("step", ["up", "down"])
def test_any_acceleration_between_the_two_commands_is_plausible(step):
    """A torque step between cycle -1 and 0 (0 <-> 60 kN.m on psi): the sample that moved
    with either command's acceleration, or anything between, passes."""
    big, none = (0.0, 60_000.0, 0.0), ZERO3
    prev, new = (none, big) if step == "up" else (big, none)
    a_big = gate().acceleration(ZERO3, ZERO3, big)[1]
    for a in (0.0, a_big):
        g = _ref_gate(torque_prev=prev)
        v = g.judge(1, (0.0, a * T * T / 2, 0.0), (0.0, a * T, 0.0), new)
        assert not v.rejected, (step, a)


def test_the_gate_widens_by_the_model_error_of_the_torque():
    c = cfg()
    torque = (0.0, 60_000.0, 0.0)
    g = gate()
    a = g.acceleration(ZERO3, ZERO3, torque)[1]
    g.judge(0, ZERO3, ZERO3, torque)
    g.accepted(0, ZERO3, ZERO3)
    extra = 0.95 * (_rate_gate(c, abs(a)) - 2 * c.rate_lsb_rad_s)
    rate = a * T + extra
    assert not g.judge(1, (0.0, rate * T / 2, 0.0), (0.0, rate, 0.0), torque).rejected


def test_a_reference_without_its_command_is_not_gated():
    g = gate()
    g.accepted(0, ZERO3, ZERO3)  # no judge at 0: the command of cycle -1 is unknown
    assert not g.judge(1, (0.0, 1.0, 0.0), ZERO3, ZERO3).rejected


def test_the_gate_still_judges_after_a_long_run_and_a_held_stretch():
    """20 accepted cycles (the history pruned as it goes), then 7 rejected: the 8th sample
    after the reference is still judged (the commands it needs are kept)."""
    g = quiet_run(gate(), 20)
    far = (0.0, 1.0, 0.0)
    for k in range(20, 20 + MAX_GATE_CYCLES):
        assert g.judge(k, far, ZERO3, ZERO3).rejected, k


def test_a_frozen_trip_is_reported_whether_or_not_the_gate_rejects():
    torque = (0.0, 60_000.0, 0.0)
    g = gate()
    g.judge(0, ZERO3, ZERO3, torque)
    g.accepted(0, ZERO3, ZERO3)
    v = g.judge(1, ZERO3, ZERO3, torque)  # nothing moved under 60 kN.m: both
    assert v.rejected and v.frozen
    edge = (0.0, 1.01 * _edge_nm(), 0.0)
    g2 = gate()
    verdicts = []
    for k in range(60):
        v = g2.judge(k, ZERO3, ZERO3, edge)
        if not v.rejected:
            g2.accepted(k, ZERO3, ZERO3)
        verdicts.append(v)
    tripped = next(v for v in verdicts if v.frozen)
    assert tripped == type(tripped)(False, True, "model-based frozen check")


def test_tracking_compares_setpoint_and_angle_at_the_limit():
    c = cfg(setpoint_rate_rad_s=0.5)
    s = Supervisor(c, T)
    assert s.check_tracking((0.3, -0.3, 0.3), (0.3, -0.3, 0.3)) == F(0)
    e = 0.25  # exact in binary: wrap_rad keeps it exact
    s2 = Supervisor(cfg(setpoint_rate_rad_s=0.5, following_error_rad=e), T)
    assert wrap_rad(e) == e
    assert s2.check_tracking(ZERO3, (0.0, e, 0.0)) == F(0)  # at the limit: not beyond it


def test_the_following_margin_starts_at_zero_and_counts_only_errors():
    f = FollowingTorque((200.0, 200.0, 200.0))
    assert f.margin == 0.0
    for k in (1, 2, 3):
        f.record(k, (1000.0, 1000.0 + 500.0 * (k == 2), 1000.0))
    assert f.check(4, 1, 1200.0) is None and f.margin == 0.0  # inside the commands
    assert f.check(4, 1, 1700.0) is None and f.margin == 1.0  # exactly one window: not beyond
    assert f.check(4, 1, 1700.5) is not None


def test_braking_boundaries_and_the_first_axis_not_stopping_the_scan():
    t = (60.0, 70.0, 80.0)
    limit, a = (1.0, 1.0, 1.0), (2.0, 2.0, 2.0)
    # reach exactly at +limit / -limit (0.75 + 1 / 4 = 1.0 in binary): brake
    assert braking_bounds((0.0, 0.75, 0.0), (0.0, 1.0, 0.0), limit, a, t, None)[1]
    assert braking_bounds((0.0, -0.75, 0.0), (0.0, -1.0, 0.0), limit, a, t, None)[1]
    # axis 0 moving but inside, axis 2 beyond: axis 2 brakes
    out, braking = braking_bounds((0.0, 0.0, 0.9), (0.1, 0.0, 1.0), limit, a, t, None)
    assert braking and out[1][2] == -80.0 and out[0][0] == -60.0 and out[1][0] == 60.0
    # an assured deceleration below 1 rad/s^2 still brakes
    assert braking_bounds((0.0, 0.9, 0.0), (0.0, 1.0, 0.0), limit, (0.5, 0.5, 0.5), t, None)[1]


def test_torque_bounds_cycle_by_cycle():
    """Soft start over 0.5 s (500 cycles) and a slew of 0.5 N m/s (below 1: the checks are
    > 0, not > 1), per-axis limits and previous torques all different."""
    c = cfg(torque_limit_nm=(600.0, 500.0, 400.0), soft_start_s=0.5, torque_slew_nm_s=0.5)
    s = Supervisor(c, T)
    s.on_arm(ZERO3, ZERO3)
    prev = (10.0, -20.0, 30.0)
    step = 0.5 * T
    lo, hi = s.torque_bounds(prev)  # cycle 1 of the soft start: limits x 1/500
    for i, limit in enumerate((600.0, 500.0, 400.0)):
        lim = limit / 500
        exp_lo, exp_hi = max(-lim, prev[i] - step), min(lim, prev[i] + step)
        if exp_lo > exp_hi:  # the window is outside the ramped limit: meet it
            exp_lo = exp_hi = min(max(prev[i], -lim), lim)
        assert (lo[i], hi[i]) == pytest.approx((exp_lo, exp_hi)), i
    assert lo == pytest.approx((1.2, -1.0, 0.8)) and hi == pytest.approx((1.2, -1.0, 0.8))
    for _ in range(600):  # past the soft start: the full limits, the slew window
        lo, hi = s.torque_bounds(ZERO3)
    assert lo == pytest.approx((-step,) * 3) and hi == pytest.approx((step,) * 3)
    soft = Supervisor(cfg(torque_limit_nm=(600.0, 500.0, 400.0), soft_start_s=0.5), T)
    soft.on_arm(ZERO3, ZERO3)
    for n in range(1, 4):
        assert soft.torque_bounds(ZERO3)[1] == pytest.approx(
            tuple(x * n / 500 for x in (600.0, 500.0, 400.0)))
    for _ in range(600):
        hi = soft.torque_bounds(ZERO3)[1]
    assert hi == pytest.approx((600.0, 500.0, 400.0))  # capped at 1
    slew_only = Supervisor(cfg(torque_slew_nm_s=0.5), T)
    assert slew_only.torque_bounds((7.0, 8.0, 9.0)) == (
        pytest.approx((7.0 - step, 8.0 - step, 9.0 - step)),
        pytest.approx((7.0 + step, 8.0 + step, 9.0 + step)))


def test_a_frozen_run_under_a_torque_of_changing_sign_does_not_add_up():
    """Excess acceleration of alternating sign cancels in the integrated rate: no trip,
    where one sign alone would trip within a few cycles."""
    torque = 1.01 * _edge_nm()  # an excess of ~0.1 rad/s^2: 1e-4 rad/s a cycle
    g = gate()
    for k in range(40):
        sign = 1.0 if k % 2 else -1.0
        assert not g.judge(k, ZERO3, ZERO3, (0.0, sign * torque, 0.0)).frozen, k
    assert _frozen_n(torque) is not None and _frozen_n(-torque) is not None


def test_a_tiny_excess_trips_on_the_angle_before_the_rate():
    """Excess e: the rate bound (2 rate LSB) needs n > 2e-4 / (e T) cycles, the angle bound
    (2 angle LSB) n(n+1)/2 e T^2 > 3e-6; for e = 0.002 rad/s^2 the angle's comes first."""
    c = cfg()
    m_psi = mass_matrix(PAPER.nominal, ZERO3)[1, 1]
    e = 0.002
    torque = (c.disturbance_rad_s2[1] + e) / (1 - c.model_error_fraction) * m_psi
    a_t = gate().acceleration(ZERO3, ZERO3, (0.0, torque, 0.0))[1]
    excess = (1 - c.model_error_fraction) * a_t - c.disturbance_rad_s2[1]
    v = x = 0.0
    n = 0
    while True:
        n += 1
        v += excess * T
        x += v * T
        if x > 2 * c.angle_lsb_rad or v > 2 * c.rate_lsb_rad_s:
            break
    assert x > 2 * c.angle_lsb_rad and v <= 2 * c.rate_lsb_rad_s
    assert _frozen_n(torque) == n


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_mass_matrix_is_recomputed_for_a_move_of_any_one_axis(axis):
    g = gate()
    q0 = (0.2, 0.3, 0.4)
    g.acceleration(q0, ZERO3, (1.0, 1.0, 1.0))
    first = g._minv
    near = tuple(v + (0.0099 if i == axis else 0.0) for i, v in enumerate(q0))
    g.acceleration(near, ZERO3, (1.0, 1.0, 1.0))
    assert g._minv is first
    far = tuple(v + (0.0101 if i == axis else 0.0) for i, v in enumerate(q0))
    g.acceleration(far, ZERO3, (1.0, 1.0, 1.0))
    assert g._minv is not first
    back = tuple(v - (0.0101 if i == axis else 0.0) for i, v in enumerate(far))
    g.acceleration(back, ZERO3, (1.0, 1.0, 1.0))  # from the new point: beyond again
    assert g._minv is not first


def test_friction_enters_per_axis():
    params = replace(PAPER.nominal, friction_nms_rad=(100.0, 200.0, 300.0))
    g = InnovationGate(gate_limits(cfg()), params, T)
    rate = (1.0, 2.0, 3.0)
    got = g.acceleration(ZERO3, rate, ZERO3)
    m = mass_matrix(params, ZERO3)
    expected = solve3(tuple(map(tuple, m)), (-100.0, -400.0, -900.0))
    assert got == pytest.approx(expected, rel=1e-12)


def test_the_gate_sums_over_several_cycles_under_torque():
    """A reference 3 cycles back, 20 kN.m on psi throughout: the prediction is the sum of
    the three cycles' accelerations (rate and angle), the gate the sum of their
    uncertainties; the sample that followed the model passes, one 1.2 gates off fails."""
    torque = (0.0, 20_000.0, 0.0)
    c = cfg(rate_noise_rad_s=1e-4)
    g = InnovationGate(gate_limits(c), PAPER.nominal, T)
    ref_angle, ref_rate = (0.1, 0.2, 0.3), (0.0, 0.05, 0.0)
    g.judge(0, ref_angle, ref_rate, torque)
    g.accepted(0, ref_angle, ref_rate)
    a = g.acceleration(ref_angle, ref_rate, torque)[1]
    n = 3
    for k in (1, 2):
        g.judge(k, (0.0, 9.0, 0.0), ref_rate, torque)  # rejected: n grows
    rate = ref_rate[1] + n * a * T
    angle = ref_angle[1] + ref_rate[1] * n * T + a * (n * T) ** 2 / 2
    assert not g.judge(n, (0.1, angle, 0.3), (0.0, rate, 0.0), torque).rejected
    u = c.disturbance_rad_s2[1] + c.model_error_fraction * abs(a)
    r_gate = n * u * T + 2 * c.rate_lsb_rad_s + 8 * c.rate_noise_rad_s
    a_gate = (u * (n * T) ** 2 / 2 + 2 * c.angle_lsb_rad
              + (c.rate_lsb_rad_s + 4 * c.rate_noise_rad_s) * n * T)
    assert g.judge(n, (0.1, angle, 0.3), (0.0, rate + 1.2 * r_gate, 0.0), torque).rejected
    assert not g.judge(n, (0.1, angle, 0.3), (0.0, rate + 0.95 * r_gate, 0.0),
                       torque).rejected
    assert g.judge(n, (0.1, angle + 1.2 * a_gate, 0.3), (0.0, rate, 0.0), torque).rejected
    assert g.judge(n, (0.1, angle - 1.2 * a_gate, 0.3), (0.0, rate, 0.0), torque).rejected
    assert not g.judge(n, (0.1, angle - 0.95 * a_gate, 0.3), (0.0, rate, 0.0),
                       torque).rejected
    assert not g.judge(n, (0.1, angle + 0.95 * a_gate, 0.3), (0.0, rate, 0.0),
                       torque).rejected


def repeats_to_trip(excess_rad_s2: float, c=None) -> int:
    """The repeats after which the frozen check trips for an acceleration `excess_rad_s2`
    beyond what the allowances balance (the innovation module's double integral)."""
    c = c or cfg()
    v = x = 0.0
    n = 0
    while not (x > 2 * c.angle_lsb_rad or v > 2 * c.rate_lsb_rad_s):
        n += 1
        v += excess_rad_s2 * T
        x += v * T
    return n


def test_frozen_trips_exactly_where_the_rate_would_have_changed_by_2_lsb():
    c = cfg()
    torque = 1.01 * _edge_nm()
    a_t = gate().acceleration(ZERO3, ZERO3, (0.0, torque, 0.0))[1]
    excess = (1 - c.model_error_fraction) * a_t - c.disturbance_rad_s2[1]
    assert _frozen_n(torque) == repeats_to_trip(excess, c)


def test_a_frozen_axis_after_a_live_one_and_at_a_nonzero_angle():
    """Axis 0 changes every cycle, psi repeats (0.3 rad, rate 0) under 60 kN.m: the trip
    comes from psi (the scan goes on past the live axis; angle and rate compared as such)."""
    g = gate()
    torque = (0.0, 60_000.0, 0.0)
    trips = [g.judge(k, (1e-6 * k, 0.3, 0.0), ZERO3, torque).frozen for k in range(5)]
    assert trips == [False, True, True, True, True]


def test_slew_bounds_without_soft_start_stay_within_the_limit():
    c = cfg(torque_slew_nm_s=1e6)
    s = Supervisor(c, T)
    lim = c.torque_limit_nm
    lo, hi = s.torque_bounds(lim)
    assert hi == pytest.approx(lim) and lo == pytest.approx(tuple(x - 1000.0 for x in lim))


def _wild_rate(axis: int, n: int = 1) -> Vec3:
    """A rate 1.5 gates (of a sample n cycles after the reference, at rest) off on `axis`
    alone, the others at rest: rejected where judged."""
    r = [0.0, 0.0, 0.0]
    r[axis] = 1.5 * _rate_gate(cfg(), 0.0, axis, n)
    return tuple(r)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_an_axis_skipped_or_carried_alone_is_not_judged_and_neither_is_judged(axis):
    """A wild sample on `axis` with only skip[axis] set passes, with only carried[axis] set
    passes, with neither set is rejected on that axis: each axis' skip and carried flag
    reaches that axis and no other. The flags are built fresh so that judge merges them
    (the default carried is an identity-checked constant it skips the merge for)."""
    only = tuple(j == axis for j in range(3))
    none = tuple(False for _ in range(3))
    for skip, carried, rejected in ((only, none, False), (none, only, False),
                                    (none, none, True)):
        g = _ref_gate()
        v = g.judge(1, ZERO3, _wild_rate(axis), ZERO3, skip=skip, carried=carried)
        assert v.rejected is rejected, (axis, skip, carried)
        if rejected:
            assert v.axis == axis and f"axis {axis}" in v.detail


_PHI_CARRIED = (True, False, False)


def _phi_stale_gate(cycles: int, gap: bool) -> tuple[InnovationGate, int]:
    """Every axis' reference at k = 0, then `cycles` cycles with phi carried forward (psi's
    and theta's references move on, phi's stays at 0); with `gap`, cycle 1 is never judged
    (its command unknown: phi's reference cannot be gated, psi's and theta's, taken after
    it, can). Returns the gate and the next cycle."""
    g = _ref_gate()
    for k in range(1, cycles + 1):
        if gap and k == 1:
            continue
        assert not g.judge(k, ZERO3, ZERO3, ZERO3, carried=_PHI_CARRIED).rejected, k
        g.accepted(k, ZERO3, ZERO3, carried=_PHI_CARRIED)
    return g, cycles + 1


@pytest.mark.parametrize(("cycles", "gap"), [(MAX_GATE_CYCLES + 1, False), (2, True)])
def test_an_axis_it_cannot_gate_does_not_stop_the_others_being_gated(cycles, gap):
    """phi's reference out of the gate's reach (older than MAX_GATE_CYCLES, or with a
    command since it not seen) while psi's and theta's are fresh: phi measured again is not
    judged (a wild phi passes), but a wild psi or theta is still rejected on its axis."""
    g, k = _phi_stale_gate(cycles, gap)
    assert not g.judge(k, ZERO3, _wild_rate(0), ZERO3).rejected
    for axis in (1, 2):
        g, k = _phi_stale_gate(cycles, gap)
        v = g.judge(k, ZERO3, _wild_rate(axis), ZERO3)
        assert v.rejected and v.axis == axis, (cycles, gap, axis)


@pytest.mark.parametrize("k_ref", [0, 1, 2, 5])
def test_a_reference_with_an_unseen_command_after_it_is_not_gated(k_ref):
    """A reference at k_ref, the two cycles after it never judged (their commands unknown):
    a wild sample at k_ref + 3 passes (it cannot be predicted), where the same sample with
    every cycle judged is rejected."""
    for gap, rejected in ((True, False), (False, True)):
        g = gate()
        g.judge(k_ref, ZERO3, ZERO3, ZERO3)
        g.accepted(k_ref, ZERO3, ZERO3)
        if not gap:
            for k in (k_ref + 1, k_ref + 2):
                g.judge(k, ZERO3, ZERO3, ZERO3)  # judged, not accepted: n grows
        v = g.judge(k_ref + 3, ZERO3, _wild_rate(1, n=3), ZERO3)
        assert v.rejected is rejected, (k_ref, gap)


def test_a_reference_at_cycle_minus_one_with_an_unseen_command_after_it_is_not_gated():
    """As test_a_reference_with_an_unseen_command_after_it_is_not_gated, at k_ref = -1 (a
    replay numbers the cycles of a log that starts before the controller's cycle 0 below 0:
    plant_emulator.replay.cycles)."""
    g = gate()
    g.judge(-1, ZERO3, ZERO3, ZERO3)
    g.accepted(-1, ZERO3, ZERO3)
    assert not g.judge(2, ZERO3, _wild_rate(1, n=3), ZERO3).rejected


# ------------------------------------------------------------------ stuck encoder, axis by axis


_LIVE = (0.11, 0.22, 0.33)


def _stuck_sample(axis: int, k: int, value: float, rate: float = 0.0) -> tuple[Vec3, Vec3]:
    """`axis` at angle `value` and rate `rate`, the others at rest moving by 1e-7 rad a
    cycle (inside every step bound: they never repeat)."""
    angle = tuple(value if i == axis else _LIVE[i] + 1e-7 * k for i in range(3))
    return angle, tuple(rate if i == axis else 0.0 for i in range(3))


def _pushing(axis: int) -> Vec3:
    return tuple(200.0 if i == axis else 0.0 for i in range(3))


def _stuck_cfg() -> SupervisionConfig:
    return cfg(frozen_cycles=4, frozen_torque_nm=(100.0, 100.0, 100.0))


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_one_axis_stuck_while_the_others_move_trips_on_its_own_run(axis):
    """Only `axis` repeats, pushed past frozen_torque_nm: FEEDBACK_FROZEN on exactly its
    frozen_cycles-th repeat, with that axis named; the others move every cycle."""
    c = _stuck_cfg()
    s = Supervisor(c, T)
    verdicts = [s.check_feedback(k, *_stuck_sample(axis, k, 0.05), _pushing(axis), active=True)
                for k in range(c.frozen_cycles + 2)]
    frozen = [bool(v.latch & F.FEEDBACK_FROZEN) for v in verdicts]
    assert frozen == [False] * c.frozen_cycles + [True, True]
    assert not any(v.rejected for v in verdicts)
    assert verdicts[c.frozen_cycles].axis == axis
    assert verdicts[c.frozen_cycles].latch == F.FEEDBACK_FROZEN


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_one_axis_stuck_with_a_rate_trips_on_its_third_repeat(axis):
    """Only `axis` repeats its sample with a rate that says it moved 6 angle LSB in 3
    cycles (more than 4 from the third repeat on; no torque): FEEDBACK_FROZEN from the
    third repeat, not before."""
    c = _stuck_cfg()
    rate = 2 * c.angle_lsb_rad / T
    s = Supervisor(c, T)
    angle0, rate0 = _stuck_sample(axis, 0, 0.05, rate)
    s.check_feedback(0, angle0, rate0, ZERO3, active=True)
    frozen = []
    for k in range(1, 6):
        # the reference moves on by rate T a cycle, the stuck one stays
        angle, r = _stuck_sample(axis, k, 0.05, rate)
        v = s.check_feedback(k, angle, r, ZERO3, active=True)
        frozen.append(bool(v.latch & F.FEEDBACK_FROZEN))
        if frozen[-1]:
            assert v.axis == axis
    assert frozen == [False, False, True, True, True]


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("what", ["angle", "rate"])
def test_a_repeat_of_the_angle_or_the_rate_alone_is_no_stuck_run(axis, what):
    """`axis` repeats its angle but not its rate, or its rate but not its angle, pushed
    past frozen_torque_nm for 3 x frozen_cycles cycles: never FEEDBACK_FROZEN."""
    c = _stuck_cfg()
    s = Supervisor(c, T)
    for k in range(3 * c.frozen_cycles):
        if what == "angle":
            sample = _stuck_sample(axis, k, 0.05, 1e-6 * (k % 2))
        else:
            sample = _stuck_sample(axis, k, 0.05 + 1e-7 * k, 1e-4)
        v = s.check_feedback(k, *sample, _pushing(axis), active=True)
        assert not v.latch & F.FEEDBACK_FROZEN, (axis, what, k)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_cycle_where_every_axis_moves_restarts_the_stuck_run(axis):
    """`axis` stuck and pushed for one repeat fewer than frozen_cycles, then one sample
    where every axis moves, then stuck again: the trip comes frozen_cycles repeats after
    the restart, none before."""
    c = _stuck_cfg()
    s = Supervisor(c, T)
    m = c.frozen_cycles
    frozen = []
    for k in range(2 * m + 1):
        value = 0.05 if k < m else 0.05 + 1e-7
        v = s.check_feedback(k, *_stuck_sample(axis, k, value), _pushing(axis), active=True)
        frozen.append(bool(v.latch & F.FEEDBACK_FROZEN))
    assert frozen == [False] * (2 * m) + [True]


def test_the_step_is_the_wrapped_difference_bit_for_bit():
    """The angle step of the plausibility check (its wrap written out) is
    |wrap_rad(angle - angle_ref) - rate_ref T| bit for bit: the margin of one accepted
    sample is that over the bound, on angles all around the circle."""
    c = cfg()
    rng = random.Random(5)
    for _ in range(300):
        s = Supervisor(c, T)
        ref_angle = rng.uniform(-3.2, 3.2)
        ref_rate = rng.uniform(-1.0, 1.0)
        angle = ref_angle + ref_rate * T + rng.uniform(-2e-6, 2e-6)
        angle += rng.choice([0.0, 2 * math.pi, -2 * math.pi])
        s.check_feedback(0, (0.0, ref_angle, 0.0), (0.0, ref_rate, 0.0), ZERO3, active=True)
        v = s.check_feedback(1, (0.0, angle, 0.0), (0.0, ref_rate, 0.0), ZERO3, active=True)
        assert not v.rejected
        step = abs(wrap_rad(angle - ref_angle) - ref_rate * T)
        assert s.margins["angle_step"] == step / s._step_bounds(1)[1][0], (ref_angle, angle)
