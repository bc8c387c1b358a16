"""Stability margins of every design on the scenario's plant: at q = 0, over the working
envelope, and the extra delay and inertia error each design survives.

The loop is the sampled, delayed loop of controller.laws.linear, broken at one axis's
actuator input (controller.laws.margins). M(q) depends on psi and theta only (not on
phi), so the envelope is a grid over psi and theta; the default, +/-30 deg on both, is a
stabilized gimbal's working range well clear of gimbal lock (psi = +/-90 deg).

* "extra delay survived": the largest extra actuation delay on one axis (all else as in
  the scenario) that keeps the sampled loop stable, exact (bisection on the poles), at q = 0;
* "inertia survived": the range of plant/nominal inertia ratios (every inertia of the
  plant scaled, friction as in the scenario) over which the loop at q = 0 stays stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from controller.enums import Design
from controller.errors import ConfigError
from controller.laws import inertial
from controller.laws.design import make_params
from controller.laws.gyro_delays import GYRO_GROUP_DELAY_SAMPLES
from controller.laws.gyro_prediction import configured
from controller.laws.linear import sampled_loop, spectral_radius
from controller.laws.margins import (
    AxisMargins,
    axis_margins,
    delay_limit_s,
    jitter_margin_s,
    margins,
)
from controller.laws.model import ZERO3, Vec3
from controller.node.fallback import MS_COME_BACK, MS_FALL_BACK, fallback_limits
from controller.spec.scenario import Scenario
from plant_emulator.bench.report import DESIGN_KEYS

AXES = ("phi", "psi", "theta")


@dataclass(frozen=True, slots=True)
class Envelope:
    """Joint configurations (deg) over which the margins are evaluated: the grid
    psi_deg x theta_deg at phi = 0 (M(q) does not depend on phi)."""

    psi_deg: tuple[float, ...] = (-30.0, -15.0, 0.0, 15.0, 30.0)
    theta_deg: tuple[float, ...] = (-30.0, -15.0, 0.0, 15.0, 30.0)

    def __post_init__(self) -> None:
        for name in ("psi_deg", "theta_deg"):
            values = tuple(float(v) for v in getattr(self, name))
            if not values or not all(math.isfinite(v) and abs(v) < 90.0 for v in values):
                raise ConfigError(f"envelope {name} must be finite angles within +/-90 deg")
            object.__setattr__(self, name, values)

    @classmethod
    def symmetric(cls, half_range_deg: float, points: int = 5) -> Envelope:
        """psi and theta each on `points` equally spaced values in +/- half_range_deg."""
        if points < 1:
            raise ConfigError(f"envelope points must be >= 1, got {points}")
        if points == 1:
            grid: tuple[float, ...] = (0.0,)
        else:
            step = 2.0 * half_range_deg / (points - 1)
            grid = tuple(-half_range_deg + i * step for i in range(points))
        return cls(grid, grid)

    def configurations_rad(self) -> list[Vec3]:
        return [
            (0.0, math.radians(psi), math.radians(theta))
            for psi in self.psi_deg
            for theta in self.theta_deg
        ]


def _axis_dict(m: AxisMargins) -> dict[str, Any]:
    def r(v: float | None, nd: int) -> float | str | None:
        if v is None:
            return None
        return "inf" if math.isinf(v) else round(v, nd)

    return {
        "gain_margin_db": r(m.gain_margin_db, 2),
        "gain_margin_low_db": r(m.gain_margin_low_db, 2),
        "phase_margin_deg": r(m.phase_margin_deg, 2),
        "delay_margin_ms": r(m.delay_margin_s * 1e3, 4),
        "crossover_hz": r(m.crossover_rad_s / (2.0 * math.pi), 3),
        "stable": m.stable,
    }


def inertia_limits(
    scenario: Scenario, design: Design, actuation_delay_s: float
) -> tuple[float, float]:
    """(low, high): the plant/nominal inertia ratios at which the loop at q = 0 loses
    stability (bisection; 0 or inf when it is stable down to 1e-3 or up to 1e3)."""
    params = make_params(design, scenario.nominal, scenario.control)
    friction = 1.0 + scenario.friction_fraction

    def stable(factor: float) -> bool:
        plant = scenario.nominal.scaled(factor, friction)
        loop = sampled_loop(params, plant, ZERO3, scenario.sample_period_s, actuation_delay_s)
        return spectral_radius(loop.closed) < 1.0

    def edge(inside: float, outside: float) -> float:
        for _ in range(50):
            mid = math.sqrt(inside * outside)
            inside, outside = (mid, outside) if stable(mid) else (inside, mid)
        return inside

    if not stable(1.0 + scenario.inertia_fraction):
        return (math.nan, math.nan)
    start = 1.0 + scenario.inertia_fraction
    low = 0.0 if stable(1e-3) else edge(start, 1e-3)
    high = math.inf if stable(1e3) else edge(start, 1e3)
    return (low, high)


def design_margins(
    scenario: Scenario,
    design: Design,
    actuation_delay_s: float,
    envelope: Envelope,
    *,
    limits: bool = True,
) -> dict[str, Any]:
    """Margins of one design (JSON-ready): per axis at q = 0, the worst over the envelope
    (and where), and with `limits` the extra delay and inertia ratios survived."""
    params = make_params(design, scenario.nominal, scenario.control)
    period = scenario.sample_period_s
    at_zero = margins(params, scenario.plant, ZERO3, period, actuation_delay_s)
    worst: list[dict[str, Any]] = []
    per_q = [
        (q, margins(params, scenario.plant, q, period, actuation_delay_s))
        for q in envelope.configurations_rad()
    ]
    for axis in range(3):
        rows = [(q, m[axis]) for q, m in per_q]
        q_dm, m_dm = min(rows, key=lambda r: r[1].delay_margin_s)
        worst.append(
            {
                "gain_margin_db": round(min(m.gain_margin_db for _, m in rows), 2),
                "phase_margin_deg": round(min(m.phase_margin_deg for _, m in rows), 2),
                "delay_margin_ms": round(m_dm.delay_margin_s * 1e3, 4),
                "delay_margin_at_deg": [round(math.degrees(v), 1) for v in q_dm],
                "stable": all(m.stable for _, m in rows),
            }
        )
    out: dict[str, Any] = {
        "at_q0": {AXES[i]: _axis_dict(at_zero[i]) for i in range(3)},
        "envelope_worst": {AXES[i]: worst[i] for i in range(3)},
    }
    if limits:
        out["extra_delay_survived_ms"] = {
            AXES[i]: round(
                delay_limit_s(params, scenario.plant, ZERO3, period, actuation_delay_s, i) * 1e3,
                4,
            )
            for i in range(3)
        }
        low, high = inertia_limits(scenario, design, actuation_delay_s)
        out["inertia_ratio_survived"] = [
            round(low, 4),
            "inf" if math.isinf(high) else round(high, 3),
        ]
    return out


def margins_report(
    scenario: Scenario,
    actuation_delay_s: float,
    envelope: Envelope | None = None,
    designs: tuple[Design, ...] = tuple(Design),
    *,
    limits: bool = True,
) -> dict[str, Any]:
    """Margins of `designs` on the scenario's true plant with the drives' delay."""
    envelope = envelope or Envelope()
    return {
        "scenario": scenario.name,
        "sample_period_s": scenario.sample_period_s,
        "actuation_delay_s": actuation_delay_s,
        "plant_inertia_ratio": 1.0 + scenario.inertia_fraction,
        "envelope_deg": {
            "phi": [0.0],
            "psi": list(envelope.psi_deg),
            "theta": list(envelope.theta_deg),
        },
        "designs": {
            DESIGN_KEYS[d]: design_margins(scenario, d, actuation_delay_s, envelope, limits=limits)
            for d in designs
        },
    }


def _f(v: Any, fmt: str) -> str:
    """A number in `fmt` ("7.2f"), or a text ("inf", None as "-") right-aligned as wide."""
    if v is None or isinstance(v, str):
        return format("-" if v is None else v, ">" + fmt.split(".")[0])
    return format(v, fmt)


def format_margins(report: dict[str, Any]) -> str:
    """The margins report as text: one line per design and axis."""
    env = report["envelope_deg"]
    lines = [
        f"Margins of the sampled loop (Ts {report['sample_period_s'] * 1e3:g} ms, actuation "
        f"delay {report['actuation_delay_s'] * 1e3:g} ms, plant inertia "
        f"{report['plant_inertia_ratio']:g} x nominal), loop broken at one axis",
        f"{'':<13}{'at q = 0':<48}| worst over psi, theta in "
        f"[{min(env['psi']):g}, {max(env['psi']):g}] deg",
        f"{'design':<7}{'axis':<6}{'GM dB':>7}{'GMlow dB':>9}{'PM deg':>8}{'DM ms':>8}"
        f"{'fc Hz':>8}{'':>8}| {'GM dB':>7}{'PM deg':>8}{'DM ms':>8}",
    ]
    for key, rep in report["designs"].items():
        for axis in AXES:
            a, w = rep["at_q0"][axis], rep["envelope_worst"][axis]
            lines.append(
                f"{key:<7}{axis:<6}{_f(a['gain_margin_db'], '7.2f')}"
                f"{_f(a['gain_margin_low_db'], '9.2f')}{_f(a['phase_margin_deg'], '8.2f')}"
                f"{_f(a['delay_margin_ms'], '8.3f')}{_f(a['crossover_hz'], '8.2f')}{'':>8}| "
                f"{_f(w['gain_margin_db'], '7.2f')}{_f(w['phase_margin_deg'], '8.2f')}"
                f"{_f(w['delay_margin_ms'], '8.3f')}"
            )
    if any("extra_delay_survived_ms" in rep for rep in report["designs"].values()):
        lines.append("")
        lines.append(
            "What each design survives at q = 0 (exact, from the poles): extra actuation delay "
            "on one axis (ms), plant/nominal inertia ratio"
        )
        for key, rep in report["designs"].items():
            if "extra_delay_survived_ms" not in rep:
                continue
            delays = " ".join(f"{rep['extra_delay_survived_ms'][a]:8.3f}" for a in AXES)
            low, high = rep["inertia_ratio_survived"]
            lines.append(f"{key:<7}delay {delays}    inertia {low:g} .. {high}")
    return "\n".join(lines)


# ----------------------------------------------------------------------- every mode
def stabilization_modes() -> list[tuple[str, float | None, tuple[str, ...]]]:
    """(label, gyro delay in samples or None, the presets with it): `relative` (the
    encoders), then `inertial` direct once per distinct preset delay (gyro_delays)."""
    by_delay: dict[float, list[str]] = {}
    for name, delay in GYRO_GROUP_DELAY_SAMPLES.items():
        by_delay.setdefault(delay, []).append(name)
    modes: list[tuple[str, float | None, tuple[str, ...]]] = [("relative", None, ())]
    for delay in sorted(by_delay):
        modes.append((f"direct, gyro {delay:g} sample", delay, tuple(by_delay[delay])))
    return modes


def law_of(scenario: Scenario, design: Design, gyro_delay_samples: float | None):
    """The law whose loop the mode closes: the relative law, or the inertial one with its
    rate prediction for the gyro's delay (as the node configures it from the preset)."""
    if gyro_delay_samples is None:
        return make_params(design, scenario.nominal, scenario.control)
    return configured(inertial.make_params(design, scenario.nominal, scenario.control),
                      scenario.sample_period_s, gyro_delay_samples)


def _worst_of_axes(per_axis: tuple[AxisMargins, ...], jitter_s: float) -> dict[str, Any]:
    """The worst axis for each figure (q = 0: the axes differ in the 4th digit)."""
    lows = [m for m in per_axis if m.gain_margin_low_db is not None]
    low = max(lows, key=lambda m: m.gain_margin_low_db) if lows else None
    ms = max(per_axis, key=lambda m: m.ms)
    mt = max(per_axis, key=lambda m: m.mt)
    hz = 1.0 / (2.0 * math.pi)
    return {
        "stable": all(m.stable for m in per_axis),
        "gain_margin_db": round(min(m.gain_margin_db for m in per_axis), 2),
        "gain_margin_low_db": None if low is None else round(low.gain_margin_low_db, 2),
        "gain_margin_low_hz": None if low is None else round(low.gain_margin_low_rad_s * hz, 2),
        "phase_margin_deg": round(min(m.phase_margin_deg for m in per_axis), 2),
        "ms": round(ms.ms, 3),
        "ms_hz": round(ms.ms_rad_s * hz, 1),
        "mt": round(mt.mt, 3),
        "mt_hz": round(mt.mt_rad_s * hz, 1),
        "delay_margin_ms": round(min(m.delay_margin_s for m in per_axis) * 1e3, 3),
        "jitter_margin_ms": round(jitter_s * 1e3, 3),
        "kao_lincoln_ms": round(min(m.kao_lincoln_bound_s for m in per_axis) * 1e3, 3),
    }


def loop_figures(
    scenario: Scenario,
    design: Design,
    actuation_delay_s: float,
    gyro_delay_samples: float | None,
) -> dict[str, Any]:
    """Every margin of one design in one mode at q = 0 (JSON-ready, worst over the axes);
    `rate_predicted`: the law closes on the gyro's rate predicted over its latency."""
    law = law_of(scenario, design, gyro_delay_samples)
    loop = sampled_loop(
        law,
        scenario.plant,
        ZERO3,
        scenario.sample_period_s,
        actuation_delay_s,
        gyro_delay_samples=gyro_delay_samples,
    )
    per_axis = tuple(axis_margins(loop, axis) for axis in range(3))
    stable = all(m.stable for m in per_axis)
    figures = _worst_of_axes(per_axis, jitter_margin_s(loop) if stable else 0.0)
    figures["rate_predicted"] = getattr(law, "gyro_delay_samples", None) is not None
    return figures


def modes_report(
    scenario: Scenario,
    actuation_delay_s: float,
    designs: tuple[Design, ...] = tuple(Design),
    extra_periods: tuple[int, ...] = (1, 2),
) -> dict[str, Any]:
    """Margins of every design in every stabilization mode, and of each design in
    `relative` with whole periods of extra delay (what one or two late samples cost)."""
    period = scenario.sample_period_s
    modes = {}
    for label, delay, presets in stabilization_modes():
        modes[label] = {
            "gyro_delay_samples": delay,
            "presets": list(presets),
            "designs": {
                DESIGN_KEYS[d]: loop_figures(scenario, d, actuation_delay_s, delay) for d in designs
            },
        }
    extra = {
        f"+{n} period": {
            DESIGN_KEYS[d]: loop_figures(scenario, d, actuation_delay_s + n * period, None)
            for d in designs
        }
        for n in extra_periods
    }
    out: dict[str, Any] = {"modes": modes, "extra_delay": extra}
    if Design.UDE2 in designs:
        out["fallback"] = {
            label: _fallback_figures(scenario, delay) for label, delay, _ in stabilization_modes()
        }
    return out


def _fallback_figures(scenario: Scenario, gyro_delay_samples: float | None) -> dict[str, Any]:
    """The node's Design-4 -> Design-3 thresholds in one mode (controller.node.fallback:
    on the controller's nominal model, as the node computes them)."""
    fast = law_of(scenario, Design.UDE2, gyro_delay_samples)
    lim = fallback_limits(
        fast, scenario.nominal, scenario.sample_period_s, gyro_delay_samples=gyro_delay_samples
    )
    return {
        "fall_back_latency_ms": round(lim.fall_back_latency_s * 1e3, 3),
        "come_back_latency_ms": round(lim.come_back_latency_s * 1e3, 3),
        "window_cycles": lim.window_cycles,
        "late_share": lim.late_share,
        "clean_windows": lim.clean_windows,
    }


def _mode_row(label: str, key: str, f: dict[str, Any]) -> str:
    low = (
        f"{f['gain_margin_low_db']:7.2f} @{f['gain_margin_low_hz']:5.2f}"
        if f["gain_margin_low_db"] is not None
        else f"{'-':>7} {'':>6}"
    )
    if not f["stable"]:
        return f"{label:<22}{key:<6} UNSTABLE"
    return (
        f"{label:<22}{key:<6}{f['gain_margin_db']:7.2f} {low}{f['phase_margin_deg']:8.2f}"
        f"{f['ms']:7.2f} @{f['ms_hz']:6.1f}{f['mt']:7.2f} @{f['mt_hz']:6.1f}"
        f"{f['delay_margin_ms']:8.3f}{f['jitter_margin_ms']:8.3f}{f['kao_lincoln_ms']:8.3f}"
    )


def format_modes(report: dict[str, Any], actuation_delay_s: float) -> str:
    """The modes report as text: one line per mode and design, worst axis at q = 0."""
    lines = [
        f"Every design and stabilization mode at q = 0 (actuation delay "
        f"{actuation_delay_s * 1e3:g} ms; direct: the platform gyro's group delay in the "
        "loop), worst axis",
        f"{'mode':<22}{'design':<6}{'GM dB':>7} {'GMlow dB @ Hz':>14}{'PM deg':>8}"
        f"{'Ms @ Hz':>15}{'Mt @ Hz':>15}{'DM ms':>8}{'JM ms':>8}{'KL ms':>8}",
    ]
    for label, mode in report["modes"].items():
        for key, f in mode["designs"].items():
            lines.append(_mode_row(label, key, f))
    for label, rows in report["extra_delay"].items():
        for key, f in rows.items():
            lines.append(_mode_row(f"relative {label}", key, f))
    presets = "; ".join(
        f"{label}: {', '.join(m['presets'])}"
        for label, m in report["modes"].items()
        if m["presets"]
    )
    lines.append(f"gyro presets: {presets}")
    predicted = [f"{label} {key}" for label, mode in report["modes"].items()
                 for key, f in mode["designs"].items() if f.get("rate_predicted")]
    if predicted:
        lines.append("rate predicted over the gyro's latency (above Ms 2 without it): "
                     + ", ".join(predicted))
    lines.append(
        "JM: jitter margin, any extra delay in [0, JM] per torque update (sampled-data small "
        "gain, Kao & Lincoln 2004 / Cervin et al. 2004); KL: the continuous-time Kao-Lincoln "
        "bound 1 / max(w |T|), no hold or aliasing"
    )
    fallback = report.get("fallback")
    if fallback:
        lines.append("")
        lines.append(
            f"Design-4 -> Design-3 fallback (nominal model; a window of "
            f"{next(iter(fallback.values()))['window_cycles']} cycles is late when more than "
            f"{next(iter(fallback.values()))['late_share']:.0%} of its cycles exceed the latency)"
        )
        for label, f in fallback.items():
            fall, back = f["fall_back_latency_ms"], f["come_back_latency_ms"]
            if fall == 0.0:
                text = f"Design-4 is above Ms {MS_FALL_BACK:g} without latency: Design-3 runs"
            else:
                text = (
                    f"fall back above {fall:.3f} ms of latency (Ms {MS_FALL_BACK:g}), come back "
                    f"below {back:.3f} ms (Ms {MS_COME_BACK:g}) after {f['clean_windows']} clean "
                    "windows"
                )
            lines.append(f"{label:<22}{text}")
    return "\n".join(lines)
