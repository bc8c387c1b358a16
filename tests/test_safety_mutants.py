"""Behavioural tests for the mutants of the safety code that survived the suite (issue 17,
item 4): each asserts what the code must do, black box on the bus where it can be, so that
the mutant named in its docstring fails it (`make mutation` reruns them all)."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import pytest
from test_safety_found import K_FAULT, Bench, Cmd, State, T, drop_feedback, frozen_psi, on_axis

from controller.enums import Axis, Design
from controller.laws.model import ZERO3, mass_matrix
from controller.node.innovation import MAX_GATE_CYCLES, InnovationGate, gate_limits
from controller.node.supervision_config import SupervisionConfig
from controller.node.supervisor import Supervisor
from controller.wire.samples import ControllerFault

F = ControllerFault
PSI = Axis.PSI


def bench_cfg(paper, **changes) -> SupervisionConfig:
    return replace(SupervisionConfig.bench(paper.control.torque_limit_nm, paper.nominal), **changes)


def test_an_arm_without_clear_faults_leaves_a_latched_fault_at_zero_torque(paper):
    """Mutant: the READY check of the ARM dropped (re-armed with faults latched at 8.5-10.6
    kN.m). Feedback lost for 10 cycles (FEEDBACK_TIMEOUT latched), back again; the
    operator's authenticated ARM without CLEAR_FAULTS: FAULT, zero torque, the fault kept."""
    b = Bench(paper, rx=drop_feedback(K_FAULT, K_FAULT + 10))
    b.schedule(K_FAULT + 30, lambda b: b.send(Cmd.ARM))
    b.run(K_FAULT + 60)
    assert b.row(K_FAULT + 29).state is State.FAULT
    for k in range(K_FAULT + 31, K_FAULT + 60):
        r = b.row(k)
        assert r.state is State.FAULT and r.faults == F.FEEDBACK_TIMEOUT and r.torque_nm == ZERO3


@pytest.mark.parametrize("old, new", [(Design.UDE, Design.UDE2), (Design.UDE2, Design.UDE)])
def test_a_design_switch_while_active_keeps_the_estimate(paper, old, new):
    """Mutant: the switch between the two UDE filter orders starts the new law fresh
    (d_hat 0). At the disturbance's peak (d_hat ~ -2.2 rad/s^2 on psi, 7.4 kN.m of torque)
    the switch keeps d_hat continuous (its change at the switch is within the largest
    change of the 50 cycles before, +1 mrad/s^2) and the torque step within the largest
    step of those cycles."""
    k = 750  # sin(2 pi 0.75 s) = -1: the paper's disturbance at its peak
    b = Bench(paper, design=old)
    b.schedule(k - 1, lambda b: b.send(Cmd.SELECT_DESIGN, new))
    b.run(k + 20)
    assert b.row(k - 1).design is old and b.row(k).design is new
    assert abs(b.row(k - 1).d_hat[PSI]) > 2.0
    change = [abs(b.row(j).d_hat[i] - b.row(j - 1).d_hat[i]) for j in range(k - 50, k)
              for i in range(3)]
    for i in range(3):
        assert abs(b.row(k).d_hat[i] - b.row(k - 1).d_hat[i]) <= max(change) + 1e-3
    assert max(b.torque_steps(k, k + 3)) <= max(b.torque_steps(k - 50, k))
    assert b.first_fault(0) is None


def test_the_frozen_trip_fires_at_its_configured_cycle_count(paper):
    """Mutant: the pushed run compared with > instead of >= (one cycle late). psi frozen at
    rate 0 with every torque above frozen_torque_nm (1 N m here), the model-based checks off
    so that the count alone decides: FEEDBACK_FROZEN exactly frozen_cycles after the first
    repeated sample (K_FAULT + 1), not one later."""
    cfg = bench_cfg(paper, model=None, frozen_cycles=10, frozen_torque_nm=(1.0, 1.0, 1.0))
    b = Bench(paper, supervision=cfg, rx=on_axis(PSI, K_FAULT, None, frozen_psi(rate_rad_s=0.0)))
    b.run(K_FAULT + 30)
    assert b.first_fault(K_FAULT) == K_FAULT + cfg.frozen_cycles
    assert b.row(K_FAULT + cfg.frozen_cycles).faults == F.FEEDBACK_FROZEN


def _stuck(sup: Supervisor, angle, rate, cycles: int, torque=ZERO3) -> list[bool]:
    """The same sample (angle, rate) for `cycles` cycles from k = 0: FEEDBACK_FROZEN per k."""
    return [bool(sup.check_feedback(k, angle, rate, torque, active=True).latch
                 & F.FEEDBACK_FROZEN) for k in range(cycles)]


@pytest.mark.parametrize("rate_rad_s", [-4.6e-4, 4.6e-4])
def test_a_stuck_encoder_trips_on_the_size_of_its_rate_whatever_its_sign(paper, rate_rad_s):
    """Mutant: the absolute value of the frozen rate dropped (a negative rate never says
    the axis moved). The frozen sample's rate r says the angle must have moved 4 LSB after n
    repeats, n = max(3, first n with |r| n T > 4 LSB): the same n for -r and r."""
    cfg = bench_cfg(paper)
    n = 3
    while not abs(rate_rad_s) * n * T > 4 * cfg.angle_lsb_rad:
        n += 1
    trips = _stuck(Supervisor(cfg, T), (0.0, 0.2, 0.0), (0.0, rate_rad_s, 0.0), n + 5)
    assert trips.index(True) == n  # sample 0 is the original, 1..n the repeats


def test_a_rate_step_beyond_its_bound_is_rejected(paper):
    """Mutant: the rate-step check dropped. A sample whose angle follows the reference rate
    exactly but whose rate steps by 1.5 times a_max T (+ quantization): rejected."""
    cfg = bench_cfg(paper)
    sup = Supervisor(cfg, T)
    ref_rate = 0.1
    assert not sup.check_feedback(0, ZERO3, (0.0, ref_rate, 0.0), ZERO3, active=True).rejected
    rate_bound = cfg.max_accel_rad_s2[1] * T + 2 * cfg.rate_lsb_rad_s
    verdict = sup.check_feedback(1, (0.0, ref_rate * T, 0.0),
                                 (0.0, ref_rate + 1.5 * rate_bound, 0.0), ZERO3, active=True)
    assert verdict.rejected and "axis 1" in verdict.detail


def test_the_angle_step_is_judged_against_the_reference_rate(paper):
    """Mutant: the angle-rate consistency computed with the new sample's rate instead of
    the reference's. The angle moved by exactly ref_rate T and the rate stepped by 0.8 of
    its bound (a plausible acceleration): accepted. With the new rate the angle step would
    be off by 0.8 a_max T^2, beyond its bound: the mutant rejects it."""
    cfg = bench_cfg(paper)
    sup = Supervisor(cfg, T)
    ref_rate = 0.1
    sup.check_feedback(0, ZERO3, (0.0, ref_rate, 0.0), ZERO3, active=True)
    rate_bound = cfg.max_accel_rad_s2[1] * T + 2 * cfg.rate_lsb_rad_s
    verdict = sup.check_feedback(1, (0.0, ref_rate * T, 0.0),
                                 (0.0, ref_rate + 0.8 * rate_bound, 0.0), ZERO3, active=True)
    assert not verdict.rejected and verdict.latch == F(0)


# --------------------------------------------------------------------------- the innovation gate
# (controller.node.innovation, pure: its documented gate, judged at its boundaries)


def _gate(paper, nominal=None, **changes) -> InnovationGate:
    cfg = bench_cfg(paper, **changes)
    return InnovationGate(gate_limits(cfg), nominal or paper.nominal, T)


def _still(paper, **changes):
    """A gate on the paper's inertias without friction (no torque, no acceleration: the
    predicted interval is the reference itself), its reference accepted at rest at k = 0."""
    nominal = replace(paper.nominal, friction_nms_rad=ZERO3)
    g = _gate(paper, nominal, **changes)
    assert not g.judge(0, ZERO3, ZERO3, ZERO3).rejected
    g.accepted(0, ZERO3, ZERO3)
    return g, bench_cfg(paper, **changes)


def test_a_rejected_sample_names_its_axis(paper):
    """Mutant: the verdict's axis dropped (the caller then stops every axis, not psi's).
    A psi rate far outside its gate: rejected, axis 1."""
    g, _ = _still(paper)
    verdict = g.judge(1, ZERO3, (0.0, 1.0, 0.0), ZERO3)
    assert verdict.rejected and verdict.axis == PSI


def test_a_skipped_axis_does_not_skip_the_others(paper):
    """Mutant: the loop over the axes ends at a skipped one (`break` for `continue`). phi
    skipped (a stopped axis' stand-in), psi's rate far outside its gate: still rejected."""
    g, _ = _still(paper)
    verdict = g.judge(1, ZERO3, (0.0, 1.0, 0.0), ZERO3, skip=(True, False, False))
    assert verdict.rejected and verdict.axis == PSI


def test_the_rate_after_a_gap_is_predicted_from_every_cycle_s_torque(paper):
    """Mutant: the predicted rate's lower end takes only the last cycle's acceleration
    (`=` for `+=`). Full psi torque for 8 cycles since the reference (7 samples missing):
    the rate must have grown by 8 a T; a sample whose rate grew by only a T (its angle on
    the prediction) is off by 7 a T, beyond the gate of 8 (10 rad/s^2 + 0.2 a) T."""
    torque = (0.0, 60000.0, 0.0)
    g = _gate(paper)
    g.judge(0, ZERO3, ZERO3, torque)
    g.accepted(0, ZERO3, ZERO3)
    a = g.acceleration(ZERO3, ZERO3, torque)[PSI]
    n = MAX_GATE_CYCLES
    assert (n - 1) * a > n * (10.0 + 0.2 * a)  # the rate is off by more than its gate
    for k in range(1, n):
        g.judge(k, ZERO3, ZERO3, torque)  # the samples that did not pass
    angle = (0.0, a * T * T * n * n / 2.0, 0.0)  # where the full torque puts it
    verdict = g.judge(n, angle, (0.0, a * T, 0.0), torque)
    assert verdict.rejected and verdict.axis == PSI and "rate innovation" in verdict.detail


@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("which", ["rate", "angle"])
def test_the_gate_is_where_its_noise_puts_it(paper, n, which):
    """Mutants: the noise's 4 sigma (5 sigma), its rate gate 2 x 4 sigma (3 x), its angle
    gate (rate_lsb - 4 sigma) n T or (rate_lsb + 4 sigma) T / n. An encoder rate noise of
    sigma = 10 mrad/s, no torque, the sample n cycles after the reference: the gates of the
    module's docstring,
        rate gate  = n d T + 2 rate_lsb + 8 sigma
        angle gate = d T^2 n^2 / 2 + 2 angle_lsb + rate_lsb n T + 4 sigma n T,
    a sample 0.9 of a gate away passes, 1.1 of it away is rejected."""
    g, cfg = _still(paper, rate_noise_rad_s=0.01)
    d, s = cfg.disturbance_rad_s2[PSI], cfg.rate_noise_rad_s
    rate_gate = n * d * T + 2 * cfg.rate_lsb_rad_s + 8 * s
    angle_gate = (d * T * T * n * n / 2.0 + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * n * T
                  + 4 * s * n * T)
    verdicts = []
    for factor in (0.9, 1.1):
        h = copy.deepcopy(g)
        for k in range(1, n):
            h.judge(k, ZERO3, ZERO3, ZERO3)
        off = factor * (rate_gate if which == "rate" else angle_gate)
        angle, rate = ((0.0, 0.0, 0.0), (0.0, off, 0.0)) if which == "rate" else \
            ((0.0, off, 0.0), (0.0, 0.0, 0.0))
        verdicts.append(h.judge(n, angle, rate, ZERO3).rejected)
    assert verdicts == [False, True]


def test_a_sample_exactly_on_the_rate_gate_passes(paper):
    """Mutant: `>=` for `>` on the rate's gate ratio. The gate is the largest innovation a
    healthy encoder can show: a sample exactly on it (no torque, no friction: the innovation
    is the rate itself, the gate d T + 2 rate_lsb + 8 sigma to the last bit) passes."""
    g, cfg = _still(paper)
    noise = 4.0 * cfg.rate_noise_rad_s
    on_gate = cfg.disturbance_rad_s2[PSI] * T + 2 * cfg.rate_lsb_rad_s + 2 * noise
    assert not g.judge(1, ZERO3, (0.0, on_gate, 0.0), ZERO3).rejected
    assert g.judge(1, ZERO3, (0.0, math.nextafter(on_gate, 1.0), 0.0), ZERO3).rejected


def _frozen_trips(paper, signs: list[float]) -> tuple[list[bool], int | None]:
    """A frozen psi reading (at rest) under a torque whose model acceleration is
    signs[k] x 0.5 rad/s^2, the allowance 0.496 rad/s^2 (no model error): the gate's
    FEEDBACK_FROZEN per cycle, and the first cycle the module's rule trips (the excess
    e = 0.004 rad/s^2, signed, integrated twice beyond 2 LSB of angle or of rate)."""
    lim = bench_cfg(paper, disturbance_rad_s2=(0.496, 0.496, 0.496), model_error_fraction=0.0)
    nominal = replace(paper.nominal, friction_nms_rad=ZERO3)
    g = InnovationGate(gate_limits(lim), nominal, T)
    torque = [float(x) for x in mass_matrix(nominal, ZERO3) @ [0.0, 0.5, 0.0]]
    e = 0.5 - 0.496
    v = x = 0.0
    expected = None
    for k in range(1, len(signs)):  # sample 0 starts the run
        v += signs[k] * e * T
        x += v * T
        if expected is None and (abs(x) > 2 * lim.angle_lsb_rad or abs(v) > 2 * lim.rate_lsb_rad_s):
            expected = k
    trips = [g.judge(k, ZERO3, ZERO3, tuple(signs[k] * t for t in torque)).frozen
             for k in range(len(signs))]
    return trips, expected


def test_a_frozen_run_integrates_the_signed_excess(paper):
    """Mutant: the sign of the excess from `a_T > 1` instead of `a_T > 0`. A torque held 40
    cycles: the implied displacement e (n T)^2 / 2 passes 2 angle LSB, FEEDBACK_FROZEN where
    the rule says. The same torque reversed after 20 cycles: the implied motion goes there
    and back (1.6e-6 rad, within 2 LSB, at rest again): as plausible as a balanced
    disturbance, no trip in 60 cycles."""
    held, expected = _frozen_trips(paper, [1.0] * 41)
    assert expected is not None and held.index(True) == expected
    there_and_back, expected = _frozen_trips(paper, [1.0] * 21 + [-1.0] * 20 + [0.0] * 20)
    assert expected is None and not any(there_and_back)


def test_a_setpoint_outside_one_axis_envelope_is_clamped_whatever_the_others(paper):
    """Mutant: the no-ramp fast path checks phi against psi's envelope. An envelope wider
    on psi (1.5 rad) than on phi (1.0 rad): a phi setpoint of 1.2 rad is clamped to 1.0
    and reported limited."""
    sup = Supervisor(bench_cfg(paper, setpoint_envelope_rad=(1.0, 1.5, 1.0)), T)
    assert sup.setpoint((1.2, 0.0, 0.0), stopping=False) == ((1.0, 0.0, 0.0), True)
    assert sup.setpoint((-1.2, 0.0, 0.0), stopping=False) == ((-1.0, 0.0, 0.0), True)
    assert sup.setpoint((0.9, 1.4, -0.9), stopping=False) == ((0.9, 1.4, -0.9), False)


# --------------------------------------------------------------------------- exact boundaries
# A dyadic period and dyadic limits make every bound and every step exact in binary floating
# point (the angle's wrap adds and removes pi exactly for a dyadic step), so a sample can sit
# on a bound to the last bit: the bounds are inclusive (a healthy sample may reach them).
T2 = 2.0 ** -10  # s


def _dyadic(paper, **changes) -> SupervisionConfig:
    return bench_cfg(paper, max_accel_rad_s2=(64.0, 64.0, 64.0), angle_lsb_rad=2.0 ** -20,
                     rate_lsb_rad_s=2.0 ** -13, rate_noise_rad_s=0.0, **changes)


def test_a_sample_exactly_on_the_step_bounds_passes(paper):
    """Mutants: `>=` for `>` on the angle step's ratio and on the rate step's, and the rate
    left unjudged when the angle step is exactly on its bound. With a_max = 64 rad/s^2 and
    T = 2^-10 s the bounds are a T^2 / 2 + 2 angle_lsb + rate_lsb T and a T + 2 rate_lsb,
    exactly: a psi sample on the angle bound passes, one on the rate bound passes, and one
    on the angle bound with its rate beyond the rate bound is rejected on psi."""
    cfg = _dyadic(paper)
    step_bound = 64.0 * T2 * T2 / 2 + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * T2
    rate_bound = 64.0 * T2 + 2 * cfg.rate_lsb_rad_s
    cases = [((0.0, step_bound, 0.0), ZERO3, False),
             (ZERO3, (0.0, rate_bound, 0.0), False),
             ((0.0, step_bound, 0.0), (0.0, 2 * rate_bound, 0.0), True)]
    for angle, rate, rejected in cases:
        sup = Supervisor(cfg, T2)
        assert not sup.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True).rejected
        verdict = sup.check_feedback(1, angle, rate, ZERO3, active=True)
        assert verdict.rejected is rejected, (angle, rate)
        if rejected:
            assert verdict.axis == PSI


def test_a_sample_exactly_on_the_angle_gate_passes(paper):
    """Mutant: `>=` for `>` on the angle innovation's ratio. No friction, no torque, a
    disturbance allowance of 8 rad/s^2 and T = 2^-10 s: the angle gate d T^2 / 2 +
    2 angle_lsb + rate_lsb T is exact, and a psi sample on it passes."""
    cfg = _dyadic(paper, disturbance_rad_s2=(8.0, 8.0, 8.0))
    nominal = replace(paper.nominal, friction_nms_rad=ZERO3)
    g = InnovationGate(gate_limits(cfg), nominal, T2)
    g.judge(0, ZERO3, ZERO3, ZERO3)
    g.accepted(0, ZERO3, ZERO3)
    on_gate = 8.0 * (T2 * T2 * 0.5) + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * 1 * T2
    h = copy.deepcopy(g)
    assert not g.judge(1, (0.0, on_gate, 0.0), ZERO3, ZERO3).rejected
    assert h.judge(1, (0.0, on_gate + 2.0 ** -40, 0.0), ZERO3, ZERO3).rejected


@pytest.mark.parametrize("which", ["rate", "angle"])
def test_the_frozen_check_trips_beyond_two_lsb_not_on_them(paper, which):
    """Mutants: `>=` for `>` on the frozen run's rate and displacement. The allowance set
    so that the excess e = |a_T| - d is 0.25 rad/s^2 to the last bit (no model error), T =
    2^-10 s: after one repeated sample the unexplained rate is e T = 2^-12 rad/s, its
    displacement e T^2 = 2^-22 rad; with 2 LSB equal to that figure the reading is still
    possible (on its bound), FEEDBACK_FROZEN one cycle later."""
    nominal = replace(paper.nominal, friction_nms_rad=ZERO3)
    probe = InnovationGate(gate_limits(bench_cfg(paper)), nominal, T2)
    torque = (0.0, 0.5 * mass_matrix(nominal, ZERO3)[1, 1], 0.0)
    a_t = probe.acceleration(ZERO3, ZERO3, torque)[PSI]
    d = a_t - 0.25
    assert a_t - d == 0.25  # exact (Sterbenz)
    lsb = {"rate": dict(rate_lsb_rad_s=2.0 ** -13, angle_lsb_rad=2.0 ** -10),
           "angle": dict(rate_lsb_rad_s=2.0 ** -5, angle_lsb_rad=2.0 ** -23)}[which]
    cfg = bench_cfg(paper, disturbance_rad_s2=(d, d, d), model_error_fraction=0.0, **lsb)
    g = InnovationGate(gate_limits(cfg), nominal, T2)
    trips = [g.judge(k, ZERO3, ZERO3, torque).frozen for k in range(4)]
    assert trips == [False, False, True, True]


# --------------------------------------------------------------------------- the supervisor


@pytest.mark.parametrize("axis", list(Axis))
def test_a_skipped_axis_is_not_judged_and_the_others_are(paper, axis):
    """Mutants: the skip test on the wrong axes (`and` for `or`, an axis twice), the
    stand-in built from the wrong arguments, and the stand-in's rates zeroed on the wrong
    axes. The axis being stopped (its drive brakes it: its reading is not used) was at
    5 rad/s in the reference and now jumps by 1 rad; the others turn steadily at 0.1 rad/s.
    Skipped, the sample passes and latches nothing; not skipped, it is rejected on that
    axis; and a jump on another axis is still rejected while this one is skipped."""
    cfg = bench_cfg(paper)
    skip = tuple(i == axis for i in range(3))
    ref_rate = tuple(5.0 if i == axis else 0.1 for i in range(3))
    angle = tuple(1.0 if i == axis else 0.1 * T for i in range(3))
    rate = tuple(5.0 if i == axis else 0.1 for i in range(3))
    results = []
    for s in (skip, (False, False, False)):
        sup = Supervisor(cfg, T)
        sup.check_feedback(0, ZERO3, ref_rate, ZERO3, active=True, skip=s)
        results.append(sup.check_feedback(1, angle, rate, ZERO3, active=True, skip=s))
    assert not results[0].rejected and results[0].latch == F(0)
    assert results[1].rejected and results[1].axis == axis
    other = (axis + 1) % 3
    sup = Supervisor(cfg, T)
    sup.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True, skip=skip)
    bad = tuple(1.0 if i == other else 0.0 for i in range(3))
    verdict = sup.check_feedback(1, bad, ZERO3, ZERO3, active=True, skip=skip)
    assert verdict.rejected and verdict.axis == other


def test_a_travel_trip_names_no_axis_and_a_frozen_one_names_its_axis(paper):
    """Mutants: the verdict's tripped axis "" or None. Beyond the psi travel limit:
    TRAVEL_LIMIT with no axis (a stop of every axis: its row); a psi encoder stuck with a
    rate: FEEDBACK_FROZEN naming psi (its axis stops, the others hold)."""
    cfg = bench_cfg(paper)
    sup = Supervisor(cfg, T)
    beyond = (0.0, cfg.travel_limit_rad[PSI] + 0.01, 0.0)
    verdict = sup.check_feedback(0, beyond, ZERO3, ZERO3, active=True)
    assert verdict.latch == F.TRAVEL_LIMIT and verdict.axis is None
    sup = Supervisor(cfg, T)
    verdicts = [sup.check_feedback(k, (0.0, 0.2, 0.0), (0.0, 0.01, 0.0), ZERO3, active=True)
                for k in range(6)]
    tripped = [v for v in verdicts if v.latch & F.FEEDBACK_FROZEN]
    assert tripped and tripped[0].axis == PSI


def test_the_step_margins_report_the_largest_ratio_seen(paper):
    """Mutants: the angle-step margin stored under another key. One accepted psi sample
    at half its angle-step bound and a quarter of its rate-step bound: the margins report
    0.5 and 0.25 under their names (what `--margins` prints), and no other key appears."""
    cfg = bench_cfg(paper)
    sup = Supervisor(cfg, T)
    keys = set(sup.margins)
    a = cfg.max_accel_rad_s2[PSI]
    step_bound = a * T * T / 2 + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * T
    rate_bound = a * T + 2 * cfg.rate_lsb_rad_s
    sup.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True)
    verdict = sup.check_feedback(1, (0.0, 0.5 * step_bound, 0.0), (0.0, 0.25 * rate_bound, 0.0),
                                 ZERO3, active=True)
    assert not verdict.rejected
    assert set(sup.margins) == keys
    assert sup.margins["angle_step"] == pytest.approx(0.5)
    assert sup.margins["rate_step"] == pytest.approx(0.25)


def test_every_margin_starts_at_zero_and_reports_the_largest_ratio(paper):
    """Mutants: a margin starting at 1.0 (a fresh node would report every check at its
    threshold). A fresh supervisor: every margin 0; then psi at half its travel limit, a
    d_hat of a quarter of its limit, a following error of 0.3 of its limit (the vehicle
    preset: the check is armed with a setpoint ramp): those ratios."""
    sc = paper
    cfg = SupervisionConfig.vehicle(sc.control.torque_limit_nm, sc.nominal)
    sup = Supervisor(cfg, T)
    assert all(v == 0.0 for v in sup.margins.values())
    half = (0.0, 0.5 * cfg.travel_limit_rad[PSI], 0.0)
    assert not sup.check_feedback(0, half, ZERO3, ZERO3, active=True).rejected
    sup.check_estimator((0.0, 0.25 * cfg.estimator_limit_rad_s2[PSI], 0.0))
    sup.check_tracking(half, (0.0, half[PSI] + 0.3 * cfg.following_error_rad, 0.0))
    assert sup.margins["travel"] == pytest.approx(0.5)
    assert sup.margins["estimator"] == pytest.approx(0.25)
    assert sup.margins["following"] == pytest.approx(0.3)
    assert sup.margins["angle_step"] == 0.0 and sup.margins["rate_step"] == 0.0


def test_a_stop_without_its_length_is_at_zero_torque_at_once(paper):
    """Mutants: the controlled stop's counters None before the first hold_at. A fresh
    supervisor asked for a stopping cycle: zero torque bounds (a stop of no length)."""
    assert Supervisor(bench_cfg(paper), T).torque_bounds(ZERO3, stopping=True) == (ZERO3, ZERO3)


def test_the_soft_start_counts_from_the_supervisor_s_start(paper):
    """Mutant: the cycles since the arm start at 1. A supervisor starts as at an arm: its
    first cycle's torque limit is 1 / N of the full one (soft start N cycles)."""
    sup = Supervisor(bench_cfg(paper, soft_start_s=0.01), T)
    hi = sup.torque_bounds(ZERO3)[1]
    assert hi == pytest.approx(tuple(t / 10 for t in paper.control.torque_limit_nm))


@pytest.mark.parametrize("n", [1, 3])
@pytest.mark.parametrize("which", ["rate", "angle"])
def test_the_step_bounds_are_where_the_noise_puts_them(paper, n, which):
    """Mutants: the step bounds' noise term, 4 sigma (5 sigma, -4 sigma, 4 sigma / dt) and
    the rate bound's 2 x 4 sigma (3 x, -2 x). sigma = 10 mrad/s, the reference n cycles
    before, psi: the bounds of the module docstring,
        angle step <= a dt^2 / 2 + 2 angle_lsb + rate_lsb dt + 4 sigma dt
        rate step  <= a dt + 2 rate_lsb + 8 sigma          (dt = n T),
    a sample 0.9 of a bound away passes, 1.1 of it away is rejected."""
    cfg = bench_cfg(paper, rate_noise_rad_s=0.01)
    a, s, dt = cfg.max_accel_rad_s2[PSI], cfg.rate_noise_rad_s, n * T
    step_bound = a * dt * dt / 2 + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * dt + 4 * s * dt
    rate_bound = a * dt + 2 * cfg.rate_lsb_rad_s + 8 * s
    verdicts = []
    for factor in (0.9, 1.1):
        sup = Supervisor(cfg, T)
        sup.check_feedback(0, ZERO3, ZERO3, ZERO3, active=True)
        off = factor * (rate_bound if which == "rate" else step_bound)
        angle, rate = (ZERO3, (0.0, off, 0.0)) if which == "rate" else ((0.0, off, 0.0), ZERO3)
        verdicts.append(sup.check_feedback(n, angle, rate, ZERO3, active=True).rejected)
    assert verdicts == [False, True]


@pytest.mark.parametrize("axis", list(Axis))
def test_an_axis_turning_at_a_constant_rate_is_not_frozen(paper, axis):
    """Mutants: a repeated sample recognised by its angle OR its rate (instead of both).
    An axis turning at 0.01 rad/s: its rate reading repeats bit for bit, its angle
    advances; another whose angle repeats while its rate reading changes (alternating
    +-0.005 rad/s, inside the step bounds): neither is a frozen encoder in 30 cycles."""
    cfg = bench_cfg(paper)
    sup = Supervisor(cfg, T)
    for k in range(30):
        angle = tuple(0.01 * k * T if i == axis else 0.0 for i in range(3))
        rate = tuple(0.01 if i == axis else 0.0 for i in range(3))
        v = sup.check_feedback(k, angle, rate, ZERO3, active=True)
        assert not v.rejected and not v.latch & F.FEEDBACK_FROZEN, k
    sup = Supervisor(cfg, T)
    for k in range(30):
        rate = tuple((0.005 if k % 2 else -0.005) if i == axis else 0.0 for i in range(3))
        v = sup.check_feedback(k, (0.0, 0.2, 0.0), rate, ZERO3, active=True)
        assert not v.latch & F.FEEDBACK_FROZEN, k


def test_a_torque_at_the_frozen_threshold_is_not_pushing(paper):
    """Mutant: `>=` for `>` on the frozen-torque threshold. psi frozen at rest for 30 cycles
    under exactly frozen_torque_nm (10 cycles to trip): a torque a disturbance can balance,
    no trip; 1 N.m more trips at the 10th cycle of the run."""
    cfg = bench_cfg(paper, model=None, frozen_cycles=10, frozen_torque_nm=(100.0, 100.0, 100.0))
    for torque, first in ((100.0, None), (101.0, 10)):
        sup = Supervisor(cfg, T)
        trips = [bool(sup.check_feedback(k, (0.0, 0.2, 0.0), ZERO3, (0.0, torque, 0.0),
                                         active=True).latch & F.FEEDBACK_FROZEN)
                 for k in range(30)]
        assert (trips.index(True) if any(trips) else None) == first


def test_a_stuck_sample_whose_rate_says_exactly_4_lsb_is_not_yet_frozen(paper):
    """Mutant: `>=` for `>` on the 4 LSB the frozen sample's own rate says it moved. T =
    2^-10 s, angle LSB 2^-20 rad, the stuck rate 2^-10 rad/s: after 4 repeats the implied
    motion is 4 LSB exactly (not beyond), FEEDBACK_FROZEN at the 5th."""
    cfg = _dyadic(paper)
    sup = Supervisor(cfg, T2)
    trips = [bool(sup.check_feedback(k, (0.0, 0.2, 0.0), (0.0, 2.0 ** -10, 0.0), ZERO3,
                                     active=True).latch & F.FEEDBACK_FROZEN) for k in range(8)]
    assert trips.index(True) == 5


def test_a_ramp_s_last_step_onto_its_target_is_not_limited(paper):
    """Mutant: `>=` for `>` on the ramp's step. A setpoint ramp of 2^-4 rad/s, T = 2^-10 s
    (a step of 2^-14 rad, exact): a target one step away is reached in one cycle and the
    setpoint is not reported limited (SETPOINT_LIMITED is for a ramp still on its way)."""
    sup = Supervisor(_dyadic(paper, setpoint_rate_rad_s=2.0 ** -4), T2)
    sup.on_arm(ZERO3, ZERO3)
    step = 2.0 ** -4 * T2
    assert sup.setpoint((0.0, step, 0.0), stopping=False) == ((0.0, step, 0.0), False)
    assert sup.setpoint((0.0, 3 * step, 0.0), stopping=False) == ((0.0, 2 * step, 0.0), True)


@pytest.mark.parametrize("axis", [Axis.PSI, Axis.THETA])
def test_the_gate_keeps_its_mass_matrix_up_to_remass_rad(paper, axis):
    """Mutants: `>=` for `>` on REMASS_RAD. M(q) is recomputed only when an angle has moved
    beyond REMASS_RAD since it was last computed: at exactly 0.01 rad the acceleration is
    still M(0)^-1 T; beyond it, M(q)^-1 T. (M does not depend on phi, the outer joint: a
    recomputation on phi gives the same matrix.)"""
    from controller.node.innovation import REMASS_RAD

    g = _gate(paper)
    torque = (1000.0, 2000.0, 3000.0)
    at_zero = g.acceleration(ZERO3, ZERO3, torque)
    q = tuple(REMASS_RAD if i == axis else 0.0 for i in range(3))
    assert g.acceleration(q, ZERO3, torque) == at_zero
    beyond = tuple(2 * REMASS_RAD if i == axis else 0.0 for i in range(3))
    fresh = _gate(paper).acceleration(beyond, ZERO3, torque)
    assert g.acceleration(beyond, ZERO3, torque) == fresh


def _unpowered(paper, angle_psi: float, rate_psi: float, torque=(0.0, 60000.0, 0.0)):
    """Full psi torque over the two cycles before a psi sample one cycle after a reference
    at rest (no friction): the prediction is the full acceleration a over the cycle, the
    prediction without psi's torque none. The verdict of the sample (angle_psi, rate_psi)."""
    nominal = replace(paper.nominal, friction_nms_rad=ZERO3)
    g = _gate(paper, nominal)
    g.judge(0, ZERO3, ZERO3, torque)
    g.accepted(0, ZERO3, ZERO3)
    return g.judge(1, (0.0, angle_psi, 0.0), (0.0, rate_psi, 0.0), torque)


@pytest.mark.parametrize(("torque", "axis"), [((60000.0, 60000.0, 0.0), Axis.PHI),
                                              ((0.0, 60000.0, 60000.0), PSI)])
def test_only_the_rejected_axis_loses_its_torque_in_the_unpowered_prediction(paper, torque,
                                                                             axis):
    """Mutants: the prediction without torque built from another axis' component (the axes
    iterated wrong). Full torque on two axes (M(0) is diagonal: each axis' acceleration is
    its own torque's), every axis at rest: the first of them is rejected and unpowered; with
    the other axis' acceleration in its place it would not be."""
    verdict = _unpowered(paper, 0.0, 0.0, torque)
    assert verdict.rejected and verdict.axis == axis and verdict.unpowered


def test_a_sample_that_moves_as_without_its_torque_is_unpowered(paper):
    """Mutants: the torque taken off another axis' prediction, or another axis' torque
    taken off. psi at rest under full psi torque (a = 17.9 rad/s^2, beyond the gate of
    10 + 0.2 a): rejected, and inside the gates of the prediction without psi's torque."""
    verdict = _unpowered(paper, 0.0, 0.0)
    assert verdict.rejected and verdict.axis == PSI and verdict.unpowered


def test_a_sample_that_fits_neither_prediction_is_not_unpowered(paper):
    """Mutant: `or` for `and` (either gate of the prediction without torque enough). A psi
    sample at rest but 0.01 rad off (its rate fits no torque, its angle does not), and one
    on its angle but at -0.5 rad/s (the reverse): rejected, not unpowered."""
    for angle, rate in ((0.01, 0.0), (0.0, -0.5)):
        verdict = _unpowered(paper, angle, rate)
        assert verdict.rejected and verdict.axis == PSI and not verdict.unpowered


def test_a_sample_exactly_on_the_unpowered_rate_gate_is_unpowered(paper):
    """Mutant: `<` for `<=` on the rate gate of the prediction without torque. A psi rate of
    minus that gate exactly (d T + 2 rate_lsb, no noise; the innovation is the rate itself,
    the prediction without torque none): unpowered; one float further: not."""
    cfg = bench_cfg(paper)
    noise = 4.0 * cfg.rate_noise_rad_s
    on_gate = cfg.disturbance_rad_s2[PSI] * T + 2 * cfg.rate_lsb_rad_s + 2 * noise
    on = _unpowered(paper, 0.0, -on_gate)
    off = _unpowered(paper, 0.0, math.nextafter(-on_gate, -1.0))
    assert on.rejected and on.unpowered
    assert off.rejected and not off.unpowered


def test_a_sample_exactly_on_the_unpowered_angle_gate_is_unpowered(paper):
    """Mutant: `<` for `<=` on the angle gate of the prediction without torque. The dyadic
    gate of test_a_sample_exactly_on_the_angle_gate_passes (no friction, 8 rad/s^2, T =
    2^-10 s) without torque, full negative psi torque commanded over the cycle (the sample
    at rest is off the commanded rate): a psi angle exactly on the gate is unpowered, 2^-40
    rad further is not."""
    cfg = _dyadic(paper, disturbance_rad_s2=(8.0, 8.0, 8.0))
    nominal = replace(paper.nominal, friction_nms_rad=ZERO3)
    torque = (0.0, -60000.0, 0.0)
    g = InnovationGate(gate_limits(cfg), nominal, T2)
    g.judge(0, ZERO3, ZERO3, torque)
    g.accepted(0, ZERO3, ZERO3)
    on_gate = 8.0 * (T2 * T2 * 0.5) + 2 * cfg.angle_lsb_rad + cfg.rate_lsb_rad_s * 1 * T2
    h = copy.deepcopy(g)
    on = g.judge(1, (0.0, on_gate, 0.0), ZERO3, torque)
    off = h.judge(1, (0.0, on_gate + 2.0 ** -40, 0.0), ZERO3, torque)
    assert on.rejected and on.unpowered
    assert off.rejected and not off.unpowered
