"""Margins in every stabilization mode: the direct loop's measurement against the
emulator's gyro and the inertial law, Ms / Mt / the lower gain margin against
python-control, the jitter margin against a time-varying delay, the issue's figures."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controller.enums import Design
from controller.laws import inertial
from controller.laws import kinematics as kin
from controller.laws.design import make_params
from controller.laws.linear import _measurement_rows, law_realization, sampled_loop
from controller.laws.margins import (
    _opened,
    axis_margins,
    delay_limit_s,
    jitter_margin_s,
    margins,
)
from controller.laws.model import ZERO3
from plant_emulator.bench.margins import modes_report
from plant_emulator.cli import main
from plant_emulator.plant.attitude import rotation_increment
from plant_emulator.plant.sensors import Gyro, GyroSpec

DELAY_S = 0.0002
TS = 0.001
MODES = [None, 0.0, 1.0, "predicted1"]  # predicted1: one sample, the law's rate predicted
MODE_IDS = ["relative", "direct0", "direct1", "direct1-predicted"]


def _law(paper, design, gyro):
    if gyro is None:
        return make_params(design, paper.nominal, paper.control)
    return inertial.make_params(design, paper.nominal, paper.control)


@pytest.mark.parametrize("delay_samples", [0.0, 1.0, 1.3, 2.6])
def test_direct_measurement_is_the_emulators_gyro(delay_samples):
    """The angle and rate rows of the direct loop equal what the emulator's gyro emits
    (sensors.Gyro, its delay chain with a fractional part), integrated as the law does."""
    spec = GyroSpec(name="delayed", sample_period_s=TS, delay_samples=delay_samples)
    gyro = Gyro(spec, seed=1)
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.normal(scale=1e-4, size=(40, 3)), axis=0)  # joint-axis angles
    whole = int(math.floor(delay_samples))
    n_gyro = whole + 2
    n = 6 + 3 * n_gyro
    rows = _measurement_rows(n, 6, TS, (whole, delay_samples - whole, n_gyro))
    integral, previous = np.zeros(3), np.zeros(3)
    for k in range(1, len(x)):
        delta = gyro.sample(k * TS, tuple(x[k] - x[k - 1])).delta_angle_rad
        integral = integral + np.asarray(delta)
        if k < n_gyro + 1:
            previous = integral
            continue
        s = np.zeros(n)
        s[0:3] = x[k]
        for lag in range(1, n_gyro + 1):
            s[6 + 3 * (lag - 1) : 6 + 3 * lag] = x[k - lag]
        y = rows @ s
        np.testing.assert_allclose(y[0:3], integral + x[0], atol=1e-12)
        np.testing.assert_allclose(y[3:6], (integral - previous) / TS, atol=1e-9)
        previous = integral


@pytest.mark.parametrize("predict", [None, 1.0, 1.5], ids=["measured", "pred1", "pred1.5"])
@pytest.mark.parametrize("design", list(Design), ids=lambda d: d.name)
def test_inertial_realization_is_the_inertial_step(paper, design, predict):
    """The direct law's linear realization against controller.laws.inertial.step driven by
    gyro increments of a small motion (at q = 0, rigid case), torque by torque; with the
    rate predicted over a gyro delay too (its increments and the estimate's filter)."""
    params = replace(_law(paper, design, 0.0), gyro_delay_samples=predict)
    lin = law_realization(params, ZERO3, TS)
    state = inertial.initial_state(params, ZERO3)
    rng = np.random.default_rng(3)
    # from rest (the observer's first sample takes z = the measured rate: zero here, as
    # the realization's zero state); small enough that second-order terms are < 1e-6
    x = np.cumsum(rng.normal(scale=2e-8, size=(60, 3)), axis=0)
    x[0] = 0.0
    xd = np.gradient(x, TS, axis=0) + rng.normal(scale=1e-6, size=x.shape)
    xi = np.zeros(lin.order)
    attitude_prev = kin.gimbal_rotation((0.0, 0.0, 0.0))
    x_prev = np.zeros(3)
    for k in range(len(x)):
        attitude = kin.gimbal_rotation(tuple(x[k]))
        delta = rotation_increment(attitude_prev, attitude)
        attitude_prev = attitude
        meas = inertial.InertialMeasurement(tuple(x[k]), tuple(xd[k]), gyro_delta_rad=delta)
        state, out = inertial.step(params, state, meas, TS)
        y = np.concatenate((x[k], (x[k] - x_prev) / TS))
        enc = np.concatenate((x[k], xd[k]))
        torque = lin.c @ xi + lin.d @ y + lin.d_encoder @ enc
        xi = lin.a @ xi + lin.b @ y
        x_prev = x[k]
        scale = max(1.0, float(np.max(np.abs(torque))))
        np.testing.assert_allclose(out.torque_nm, torque, rtol=1e-5, atol=1e-5 * scale)


@pytest.mark.parametrize("gyro", MODES, ids=MODE_IDS)
@pytest.mark.parametrize("design", [Design.PD, Design.UDE, Design.UDE2], ids=lambda d: d.name)
def test_ms_mt_and_the_lower_gain_margin_against_python_control(paper, design, gyro):
    """python-control closes S = 1 / (1 + L) and T = L / (1 + L) itself (feedback of the
    opened state space) and reads their peaks from its own frequency response; its
    stability_margins gives the lower gain margin and where."""
    control = pytest.importorskip("control")
    law = _law(paper, design, 1.0 if gyro == "predicted1" else gyro)
    if gyro == "predicted1":
        if design is Design.PD:
            pytest.skip("PD has no observer: it never predicts")
        law, gyro = replace(law, gyro_delay_samples=1.0), 1.0
    loop = sampled_loop(law, paper.plant, ZERO3, TS, DELAY_S, gyro_delay_samples=gyro)
    a_i, b_i, c_i = _opened(loop, 0)
    ell = control.ss(a_i, b_i[:, None], -c_i[None, :], 0.0, TS)
    one = control.ss([], [], [], 1.0, TS)
    omega = np.geomspace(1e-2, math.pi / TS, 20000)
    ours = axis_margins(loop, 0)
    for sys, peak in ((control.feedback(one, ell), ours.ms), (control.feedback(ell, one), ours.mt)):
        mag = np.squeeze(sys.frequency_response(omega).magnitude)
        assert peak == pytest.approx(float(np.max(mag)), rel=2e-4)
        assert peak >= float(np.max(mag)) * (1.0 - 1e-9)  # refined, never below the grid
    frd = control.frd(ell, omega[::10])
    gms, _pms, _sms, wpcs, _wgcs, _wms = control.stability_margins(frd, returnall=True)
    below = [(g, w) for g, w in zip(gms, wpcs, strict=True) if g < 1.0]
    if ours.gain_margin_low_db is None:
        assert below == []
    else:  # python-control lists every phase crossover; the lower margin is the largest below 1
        gm, wpc = max(below)
        assert ours.gain_margin_low_db == pytest.approx(20.0 * math.log10(gm), abs=0.05)
        assert ours.gain_margin_low_rad_s == pytest.approx(wpc, rel=2e-3)
    above = [g for g in gms if g > 1.0]
    if above:  # (PD, FL: the only phase crossover is at the Nyquist frequency itself)
        assert ours.gain_margin_db == pytest.approx(20.0 * math.log10(min(above)), abs=0.05)
    # the continuous-time Kao-Lincoln figure: 1 / max(w |T|) on the same response
    t_mag = np.squeeze(control.feedback(ell, one).frequency_response(omega).magnitude)
    assert ours.kao_lincoln_bound_s == pytest.approx(1.0 / float(np.max(omega * t_mag)), rel=2e-4)


def test_the_issues_figures(paper):
    """Issue 16 item 8, by an independent computation: relative loop at 0.2 ms, q = 0."""
    by = {}
    for design in Design:
        by[design] = margins(_law(paper, design, None), paper.plant, ZERO3, TS, DELAY_S)[0]
    assert by[Design.UDE].gain_margin_low_db == pytest.approx(-28.27, abs=0.005)
    assert by[Design.UDE].gain_margin_low_rad_s / (2 * math.pi) == pytest.approx(1.92, abs=0.005)
    assert by[Design.UDE2].gain_margin_low_db == pytest.approx(-24.77, abs=0.005)
    assert by[Design.UDE2].gain_margin_low_rad_s / (2 * math.pi) == pytest.approx(7.71, abs=0.005)
    for design, ms in ((Design.PD, 1.01), (Design.FL, 1.01), (Design.UDE, 1.13),
                       (Design.UDE2, 1.27)):  # fmt: skip
        assert by[design].ms == pytest.approx(ms, abs=0.006)
    ude2 = _law(paper, Design.UDE2, None)
    one = margins(ude2, paper.plant, ZERO3, TS, DELAY_S + TS)[0]
    two = margins(ude2, paper.plant, ZERO3, TS, DELAY_S + 2 * TS)[0]
    assert one.ms == pytest.approx(2.06, abs=0.005) and one.phase_margin_deg == pytest.approx(
        36, abs=0.5
    )
    assert two.ms == pytest.approx(5.1, abs=0.05)
    # the issue's jitter bounds are the continuous-time Kao-Lincoln figure
    assert by[Design.UDE2].kao_lincoln_bound_s == pytest.approx(2.24e-3, abs=0.005e-3)
    assert by[Design.UDE].kao_lincoln_bound_s == pytest.approx(4.61e-3, abs=0.005e-3)


def test_jitter_margin_survives_a_time_varying_delay(paper):
    """Design-4 direct with a one-sample gyro (jitter margin below one period, where the
    delay of each update is exactly a switch between the fixed-delay loops): random and
    alternating extra delays up to 0.95 J (or the period) keep the loop converging; a
    constant delay just beyond the delay limit does not (the simulation can fail)."""
    params = _law(paper, Design.UDE2, 1.0)

    def closed(extra):
        loop = sampled_loop(params, paper.plant, ZERO3, TS, DELAY_S + extra, gyro_delay_samples=1.0)
        return loop.closed

    jm = jitter_margin_s(
        sampled_loop(params, paper.plant, ZERO3, TS, DELAY_S, gyro_delay_samples=1.0)
    )
    assert 0.5e-3 < jm < TS
    # below one period in all (the switch is exact there): [0, min(0.95 J, Ts - 0.2 ms)]
    levels = np.linspace(0.0, min(0.95 * jm, TS - DELAY_S - 1e-6), 8)
    mats = [closed(e) for e in levels]
    rng = np.random.default_rng(4)
    x0 = rng.normal(size=mats[0].shape[0])
    for pattern in ("random", "alternate"):
        x = x0.copy()
        for k in range(6000):
            i = rng.integers(len(mats)) if pattern == "random" else (len(mats) - 1) * (k % 2)
            x = mats[i] @ x
        assert np.linalg.norm(x) < 1e-6 * np.linalg.norm(x0), pattern
    limit = delay_limit_s(params, paper.plant, ZERO3, TS, DELAY_S, 0)
    assert jm < limit  # a constant delay is survived longer than an arbitrary one
    beyond = closed(limit + 2e-5)  # one more sample of history: its own initial state
    x1 = rng.normal(size=beyond.shape[0])
    x, growth = x1 / np.linalg.norm(x1), 0.0
    for _ in range(60):  # 6000 steps, renormalized every 100 (it grows without bound)
        for _ in range(100):
            x = beyond @ x
        growth += math.log(np.linalg.norm(x))
        x = x / np.linalg.norm(x)
    assert growth > 1.0


def test_modes_report_orders_the_designs(paper):
    """Every mode: Design-4 has the highest Ms and the least delay and jitter margin; the
    gyro's sample of delay costs every design margin; every loop stable."""
    rep = modes_report(paper, DELAY_S, designs=(Design.UDE, Design.UDE2), extra_periods=())
    modes = rep["modes"]
    assert list(modes) == ["relative", "direct, gyro 0 sample", "direct, gyro 1 sample"]
    assert modes["direct, gyro 1 sample"]["presets"] == [
        "tactical_fog",
        "adis16495",
        "industrial_mems",
    ]
    for mode in modes.values():
        ude, ude2 = mode["designs"]["ude"], mode["designs"]["ude2"]
        assert ude["stable"] and ude2["stable"]
        assert ude2["ms"] > ude["ms"] and ude2["delay_margin_ms"] < ude["delay_margin_ms"]
        assert ude2["jitter_margin_ms"] < ude["jitter_margin_ms"]
        for f in (ude, ude2):
            assert f["jitter_margin_ms"] < f["delay_margin_ms"]
    d4 = [m["designs"]["ude2"] for m in modes.values()]
    assert d4[0]["ms"] < d4[1]["ms"] < d4[2]["ms"]
    # the direct Design-4 at one sample of gyro delay: its rate predicted, below Ms 2
    assert d4[2]["rate_predicted"] and d4[2]["ms"] < 2.0
    assert not any(m["designs"]["ude"]["rate_predicted"] for m in modes.values())
    assert not d4[0]["rate_predicted"] and not d4[1]["rate_predicted"]


def test_cli_plot_writes_one_figure_per_mode(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "plots"
    argv = ["margins", "--no-limits", "--envelope-points", "1", "--design", "ude2"]
    assert main([*argv, "--no-modes", "--plot", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "sensitivity_direct__gyro_0_sample.png",
        "sensitivity_direct__gyro_1_sample.png",
        "sensitivity_relative.png",
    ]
    assert all((out / n).stat().st_size > 10_000 for n in names)
    assert "wrote " in capsys.readouterr().out


def test_cli_plot_without_matplotlib_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    monkeypatch.delitem(sys.modules, "plant_emulator.bench.sensitivity_plot", raising=False)
    assert main(["margins", "--plot", str(tmp_path), "--no-modes", "--no-limits"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plot needs matplotlib" in err[0] and "bench" in err[0]
