"""The direct source's rate prediction over the platform gyro's latency
(controller.laws.inertial, "Gyro latency") and the rule that decides where it runs
(controller.laws.gyro_prediction): exact on the torque's own effect through the emulator's
gyro, the loop it buys (python-control cross-checks it: tests/test_margins_modes.py), and the
loops that keep the measured rate."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller.enums import Design
from controller.errors import ConfigError
from controller.laws import case_estimate, gyro_prediction, inertial, ude, ude_frames
from controller.laws.common import Measurement
from controller.laws.margins import ms_worst
from controller.laws.model import ZERO3
from controller.wire.samples import PlatformRates
from plant_emulator.plant.sensors import Gyro, GyroSpec

TS = 0.001


@pytest.fixture(autouse=True)
def _rule_asked_afresh():
    """Every test asks the Ms rule itself: under `make mutation` the process that forks the
    mutants has run these tests once already, and the rule's cache would answer a mutant
    with the original's verdicts."""
    gyro_prediction._needs.cache_clear()
    yield


@pytest.mark.parametrize("delay", [0.0, 0.4, 1.0, 1.5, 2.0, 3.7])
def test_the_weights_span_the_measured_rates_whole_age(delay):
    """The prediction covers D + mu of group delay and the half sample of a delta's mean."""
    weights = inertial.prediction_weights(delay)
    assert sum(weights) == pytest.approx(delay + 0.5, abs=1e-12)
    assert all(w > 0.0 for w in weights)
    assert len(weights) == int(math.floor(delay)) + (2 if delay % 1.0 else 1)


@pytest.mark.parametrize("delay", [0.0, 1.0, 1.3, 2.6])
def test_the_prediction_is_exact_for_the_torques_own_effect(delay):
    """A rate driven by held accelerations alone (piecewise linear in time), seen through
    the emulator's gyro with a group delay: the delta's mean rate plus the weighted
    increments is the rate at the sample instant, to rounding."""
    gyro = Gyro(GyroSpec(name="delayed", sample_period_s=TS, delay_samples=delay), seed=1)
    weights = inertial.prediction_weights(delay)
    rng = np.random.default_rng(4)
    accel = rng.normal(scale=3.0, size=(80, 3))  # held over [t_k, t_k+1)
    rate = np.zeros(3)
    increments: list[np.ndarray] = []  # T a_j, newest first
    checked = 0
    for k in range(len(accel)):
        # the true rotation over [t_k, t_k+1]; then the state at t_k+1
        turned = rate * TS + 0.5 * accel[k] * TS * TS
        rate = rate + accel[k] * TS
        increments.insert(0, accel[k] * TS)
        delta = gyro.sample((k + 1) * TS, tuple(turned)).delta_angle_rad
        if k < len(weights) + 3:
            continue
        predicted = np.asarray(delta) / TS + sum(
            w * r for w, r in zip(weights, increments, strict=False))
        np.testing.assert_allclose(predicted, rate, atol=1e-9)
        checked += 1
    assert checked > 60


def _params(paper, design, delay=None):
    return replace(inertial.make_params(design, paper.nominal, paper.control),
                   gyro_delay_samples=delay)


def test_it_brings_design4_under_ms_2_at_the_presets_delay(paper):
    """At one sample of gyro delay Design-4 closed on the measured rate is above Ms 2;
    on the predicted one, below 1.7 (the fallback's come-back level) on the true plant
    and the nominal model; the rule configures it so, and configures no prediction for
    the loops already below Ms 2."""
    for plant in (paper.plant, paper.nominal):
        bare = ms_worst(_params(paper, Design.UDE2), plant, ZERO3, TS, 0.0,
                        gyro_delay_samples=1.0)
        predicted = ms_worst(_params(paper, Design.UDE2, 1.0), plant, ZERO3, TS, 0.0,
                             gyro_delay_samples=1.0)
        assert bare > gyro_prediction.MS_PREDICT
        assert predicted < 1.7
    run = gyro_prediction.configured(_params(paper, Design.UDE2), TS, 1.0)
    assert run.gyro_delay_samples == 1.0 and run.predict_weights == (1.0, 0.5)
    for design, delay in ((Design.UDE2, 0.0), (Design.UDE, 1.0), (Design.UDE, 0.0)):
        law = gyro_prediction.configured(_params(paper, design, 1.0), TS, delay)
        assert law.gyro_delay_samples is None and law.predict_weights == ()
        assert ms_worst(_params(paper, design), paper.nominal, ZERO3, TS, 0.0,
                        gyro_delay_samples=delay) <= gyro_prediction.MS_PREDICT
    for design in (Design.PD, Design.FL):  # no observer: nothing to predict with
        law = gyro_prediction.configured(_params(paper, design), TS, 1.0)
        assert law.predict_weights == ()


def test_the_rule_predicts_strictly_above_its_ms_on_the_laws_own_model(paper, monkeypatch):
    """The rule's boundary: a law whose bare loop at the gyro's delay has exactly the limit
    Ms (on its own nominal model, at q = 0, no actuation delay) does not predict; one ulp
    below the limit, it does. So the rule reads that very Ms, to the last bit."""
    bare = _params(paper, Design.UDE2)
    ms = ms_worst(bare, paper.nominal, ZERO3, TS, 0.0, gyro_delay_samples=1.0)
    assert ms > gyro_prediction.MS_PREDICT  # the preset's case: it predicts
    monkeypatch.setattr(gyro_prediction, "MS_PREDICT", ms)
    assert gyro_prediction.needs_prediction(bare, TS, 1.0) is False
    monkeypatch.setattr(gyro_prediction, "MS_PREDICT", math.nextafter(ms, 0.0))
    assert gyro_prediction.needs_prediction(bare, TS, 1.0) is True


def test_a_law_without_an_observer_drops_a_stated_delay(paper):
    """PD and FL given a gyro delay come back without it (no prediction, and none stated:
    `check` reports a law with a delay as predicting)."""
    for design in (Design.PD, Design.FL):
        law = gyro_prediction.configured(_params(paper, design, 1.0), TS, 1.0)
        assert law.gyro_delay_samples is None and law.predict_weights == ()
        assert law == _params(paper, design)


def test_configuring_a_configured_law_gives_the_same_law(paper):
    """The rule judges the law without its prediction whatever it is given with: Design-4
    already predicting at one sample is configured to predict again (its own predicted
    loop is below Ms 2, which must not switch the prediction off)."""
    once = gyro_prediction.configured(_params(paper, Design.UDE2), TS, 1.0)
    assert once.gyro_delay_samples == 1.0
    assert gyro_prediction.configured(once, TS, 1.0) == once


def test_the_rule_computes_one_ms_per_law_without_prediction_or_case_filter(paper, monkeypatch):
    """The node configures each law with its case rate filter (which the direct loop's
    margins, on a still case, do not read) and may configure a configured law again: one
    Ms computation serves them all, the bare law's own at q = 0 with no actuation delay
    (ms_worst, counted here, answers a fixed Ms above the limit)."""
    calls = []

    def ms_counted(*args, **kwargs):
        calls.append((args, kwargs))
        return 3.0

    base = _params(paper, Design.UDE2)
    filt = case_estimate.RateFilter(0.005, 1e-4, case_estimate.CaseMotion(0.5, 10.0))
    monkeypatch.setattr(gyro_prediction, "ms_worst", ms_counted)
    gyro_prediction._needs.cache_clear()
    try:
        plain = gyro_prediction.configured(base, TS, 1.0)
        filtered = gyro_prediction.configured(replace(base, case_filter=filt), TS, 1.0)
        stated = gyro_prediction.configured(replace(base, gyro_delay_samples=3.0), TS, 1.0)
        info = gyro_prediction._needs.cache_info()
    finally:
        gyro_prediction._needs.cache_clear()  # no answer of the stand-in outlives the test
    assert calls == [((base, paper.nominal, ZERO3, TS, 0.0), {"gyro_delay_samples": 1.0})]
    assert (info.misses, info.hits) == (1, 2)
    assert plain.gyro_delay_samples == 1.0
    assert filtered == replace(plain, case_filter=filt) and stated == plain


def test_a_delay_stated_a_sample_off_costs_margin_not_stability(paper):
    """The preset's delay stated a sample too long (the gyro answers earlier): still below
    Ms 2 on the true plant. A sample too short: stable, Ms below 2.3, where the loop on the
    measured rate at that delay is above 5."""
    for law_delay, true_delay in ((1.0, 0.0), (2.0, 1.0)):
        ms = ms_worst(_params(paper, Design.UDE2, law_delay), paper.plant, ZERO3, TS, 0.0,
                      gyro_delay_samples=true_delay)
        assert ms < 2.0, (law_delay, true_delay, ms)
    short = ms_worst(_params(paper, Design.UDE2, 1.0), paper.plant, ZERO3, TS, 0.0,
                     gyro_delay_samples=2.0)
    bare = ms_worst(_params(paper, Design.UDE2), paper.plant, ZERO3, TS, 0.0,
                    gyro_delay_samples=2.0)
    assert short < 2.3 and bare > 5.0, (short, bare)


def test_a_takeover_seeds_the_increments_with_the_torque_it_takes_over(paper):
    """initial_state with a last torque: the increments hold T B(q) T_last over the span,
    so the first predicted rate already counts the torque being applied."""
    params = _params(paper, Design.UDE2, 1.0)
    torque = (1000.0, -2000.0, 500.0)
    st = inertial.initial_state(params, ZERO3, last_torque_nm=torque, period_s=TS)
    b = params.b_per_kgm2
    expected = tuple(TS * b[i] * torque[i] for i in (0, 1, 2))  # J = I at q = 0, up to axes
    assert len(st.torque_increments_rad_s) == 2
    for inc in st.torque_increments_rad_s:
        assert sorted(abs(v) for v in inc) == pytest.approx(sorted(abs(v) for v in expected))
    assert inertial.initial_state(params, ZERO3).torque_increments_rad_s == ()


@pytest.mark.parametrize("bad", [-0.5, math.nan, 11.0])
def test_a_bad_delay_is_refused(paper, bad):
    with pytest.raises(ConfigError, match="gyro_delay_samples"):
        _params(paper, Design.UDE2, bad)


class _Platform:
    """Three platform axes at q = 0 on a still case, driven by the law's own model of the
    torque (J diag(b) T) and a slowly varying disturbance (rad/s^2), seen through the
    emulator's gyro one sample late: the loop the prediction is exact for."""

    def __init__(self, params):
        self.params = params
        self.gyro = Gyro(GyroSpec(name="delayed", sample_period_s=TS, delay_samples=1.0), seed=1)
        self.rate = np.zeros(3)
        self.k = 0

    def disturbance(self) -> np.ndarray:
        t = self.k * TS
        return np.array([3.0 + 2.0 * math.sin(2.0 * math.pi * t), -2.0 + t, 1.5])

    def apply(self, torque) -> tuple[float, float, float]:
        """Hold `torque` over one period; the gyro's delta of it (delivered next cycle)."""
        accel = np.asarray(inertial._platform_accel(self.params, ZERO3, torque, ZERO3))
        accel = accel + self.disturbance()
        turned = self.rate * TS + 0.5 * accel * TS * TS
        self.rate = self.rate + accel * TS
        self.k += 1
        return self.gyro.sample(self.k * TS, tuple(turned)).delta_angle_rad


def _predicted_error(params, state, delta, rate) -> float:
    """|the rate the law closes on next - the true rate at that instant|, rad/s."""
    predicted = np.asarray(delta) / TS + sum(
        w * np.asarray(r) for w, r in zip(params.predict_weights,
                                          state.torque_increments_rad_s, strict=False))
    return float(np.abs(predicted - rate).max())


def _closed(params, samples, takeover=None, bounds=None):
    """The direct law around _Platform for `samples`; takeover(k, state) may replace the
    state before sample k (a hand-over), bounds(k) give sample k's torque bounds (None:
    the limits). Torques and prediction errors per sample."""
    plant = _Platform(params)
    state = inertial.initial_state(params, ZERO3, period_s=TS)
    delta = ZERO3
    torques, errors = [], []
    for k in range(samples):
        if takeover is not None:
            state = takeover(k, state)
        errors.append(_predicted_error(params, state, delta, plant.rate))
        meas = inertial.InertialMeasurement(ZERO3, ZERO3, gyro_delta_rad=delta,
                                            torque_bounds_nm=bounds and bounds(k))
        state, out = inertial.step(params, state, meas, TS)
        torques.append(out.torque_nm)
        delta = plant.apply(out.torque_nm)
    return np.asarray(torques), np.asarray(errors)


def test_an_engagement_predicts_from_its_first_sample(paper):
    """Engaged from the relative UDE at a hold against a disturbance (the node's
    initial_state: the last torque, the estimate mapped in), the first predicted rate is
    as good as the running law's: the prediction's memory holds the torque AND the
    estimate over its span (a torque-only seed leaves the rate short by the estimate's
    share, 1.5 Ts d_hat, and the filter's states at zero: the rate 2.2 mrad/s off and the
    torque 3.2 kN m off the running law's here)."""
    params = gyro_prediction.configured(_params(paper, Design.UDE2), TS, 1.0)
    relative = ude.UdeParams(params.b_per_kgm2, params.tau_s, params.gains,
                             params.torque_limit_nm, filter_order=2)
    k_on = 700

    def engage(k, state):
        if k != k_on:
            return state
        rel = ude_frames.to_joint(params.observer, state.ude, relative, ZERO3, ZERO3, ZERO3,
                                  ZERO3, params.onset_cos, TS)
        fresh = inertial.initial_state(params, ZERO3, last_torque_nm=state.torque_nm,
                                       relative_ude=rel, period_s=TS)
        return replace(fresh, attitude=state.attitude, t_s=state.t_s, source=state.source)

    torques, errors = _closed(params, 1000)
    engaged, engaged_errors = _closed(params, 1000, engage)
    running = errors[k_on - 100:k_on].max()
    assert engaged_errors[k_on:k_on + 20].max() < 2.0 * running, (engaged_errors[k_on:k_on + 5],
                                                                 running)
    assert np.abs(engaged[k_on:] - torques[k_on:]).max() < 100.0  # N m, of 1.7e4


@pytest.mark.parametrize("bounds", [((-4e3,) * 3, (4e3,) * 3),
                                    ((0.0, -4e3, -4e3), (0.0, 4e3, 4e3))],
                         ids=["saturated", "phi-stopped"])
def test_the_prediction_counts_the_torque_applied_not_the_demand(paper, bounds):
    """Over 100 samples the torque is held inside bounds (the supervisor's slew window, a
    stopped drive's zero) well below what the law demands: the increments take the torque
    applied, so the predicted rate stays as good as in the free run (0.045 mrad/s; the
    demand's would put it 1.5 Ts b (demand - applied) off: 1.7 and 7.4 mrad/s here)."""
    params = gyro_prediction.configured(_params(paper, Design.UDE2), TS, 1.0)
    _, free = _closed(params, 900)
    torques, errors = _closed(params, 900, bounds=lambda k: bounds if 600 <= k < 700 else None)
    assert np.abs(torques[300:600]).max() > 1.5e4  # the free run's demand, N m
    assert np.abs(torques[600:700]).max() <= 4e3  # held inside the bounds
    assert errors[601:720].max() < 2.0 * free[601:720].max(), (errors[601:606], free[601:606])


def test_a_switch_back_to_design4_predicts_from_its_first_sample(paper):
    """The latency fallback (or the operator) runs Design-3, which does not predict, and
    then Design-4 again (Stabilization.switch_design): Design-4's first predicted rate is
    as good as the running law's, its torque continuous (increments and filter states
    left from before the spell gave the rate 4.3 mrad/s off and a 4.4 kN m step of the
    torque in one sample here, against 34 N m a sample while running)."""
    stab = _stab_tactical(paper)
    d4, d3 = stab.laws[Design.UDE2], stab.laws[Design.UDE]
    assert d4.predict_weights and not d3.predict_weights
    plant = _Platform(d4)
    still = Measurement(ZERO3, ZERO3, ZERO3, ZERO3)
    design, delta = Design.UDE2, ZERO3
    torques, errors = [], []
    for k in range(1000):
        new = Design.UDE if 400 <= k < 700 else Design.UDE2
        if new is not design:
            stab.switch_design(design, new, still.angle_rad)
            design = new
        stab.on_platform_rates(PlatformRates(k, delta, True, False, False, False), k)
        if design is Design.UDE2 and stab.law_state is not None:
            errors.append(_predicted_error(d4, stab.law_state, delta, plant.rate))
        else:
            errors.append(math.nan)
        torque, _, _ = stab.step(design, still, k, None)
        torques.append(torque)
        delta = plant.apply(torque)
    torques, errors = np.asarray(torques), np.asarray(errors)
    running = np.nanmax(errors[300:400])
    assert np.nanmax(errors[700:720]) < 2.0 * running, (errors[700:705], running)
    steps = np.abs(np.diff(torques, axis=0)).max(axis=1)
    assert steps[700:720].max() < 5.0 * steps[300:399].max(), (steps[698:705],
                                                               steps[300:399].max())


def _stab_tactical(paper):
    """The node's stabilization shell with the tactical gyro (one sample: Design-4
    predicts), direct source, the inertial wire profile."""
    from controller.enums import WireProfile
    from controller.laws.design import InertialSpec
    from controller.node.loop_config import LoopConfig
    from controller.node.stabilization import Stabilization
    from controller.spec.vehicle import SensorsSpec

    laws = inertial.make_laws(paper.nominal, paper.control)
    return Stabilization(laws, InertialSpec(source="direct"), "inertial",
                         LoopConfig(wire_profile=WireProfile.INERTIAL), {"fault_latches": 0},
                         SensorsSpec(platform_gyro="tactical_fog"))
