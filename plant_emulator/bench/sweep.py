"""Robustness sweep: peak steady-state error and stability of each design over plant
inertia errors and actuation delays, with sensor noise, on the in-process reference.

Each grid point is one reference simulation (plant_emulator.bench.reference) of the
scenario with the plant's inertia = nominal x (1 + inertia error) (friction as in the
scenario), the drives' actuation delay (any length; the emulator cannot model a delay of a
period or more, the reference can) and white sensor noise on the measured angles and
rates. Beside each run the linear theory (plant_emulator.bench.theory) gives the loop's
spectral radius (stable < 1) and its noise-free steady-state error. Points run in
parallel on local cores (multiprocessing).

The simulation's outcome is "diverged" when its error leaves the +/-45 deg envelope or
its peak in the steady-state window exceeds the initial error, "saturating" when the
torque hits its limit in the window (an unstable linear loop caught in a limit cycle by
the saturation: bounded, but violent), "growing" when the peak of the window's second half
exceeds 1.5 times that of its first half, else "converged". The theory's verdict is exact
for the linear loop and is the one the table shows; a simulation that disagrees is flagged.
The noise table gives, per design at the scenario's working point, the
estimator's disturbance rejection (its estimation residual at the disturbance frequency)
beside its noise amplification (RMS d_hat per unit of rate noise, 1/s) and the RMS torque
the noise causes, predicted and measured (RMS of the torque difference between the noisy
and a noise-free run).
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controller.enums import Design
from controller.errors import ConfigError
from controller.spec.scenario import Scenario, with_overrides
from plant_emulator.bench.metrics import is_unstable
from plant_emulator.bench.reference import SensorNoise, simulate
from plant_emulator.bench.report import DESIGN_KEYS, UDE_DESIGNS

DEFAULT_NOISE = SensorNoise(angle_std_rad=1.5e-6, rate_std_rad_s=1e-4, seed=1)


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """The grid and the runs.

    inertia_errors: plant inertia / nominal - 1 (e.g. -0.5 .. 1.0).  delays_s: actuation
    delays, s.  duration_s: length of each run, s; window_start_s: the steady-state window
    is [window_start_s, duration_s].  noise: sensor noise (None: none).  workers: processes.
    working_delay_s: the drives' delay of the noise table's working point, s.  noise_table:
    compute the noise table (4 more runs per design pair).
    """

    inertia_errors: tuple[float, ...] = (-0.5, -0.25, 0.0, 0.1, 0.5, 1.0)
    delays_s: tuple[float, ...] = (0.0002, 0.001, 0.002, 0.003)
    designs: tuple[Design, ...] = tuple(Design)
    duration_s: float = 2.0
    window_start_s: float = 1.0
    noise: SensorNoise | None = DEFAULT_NOISE
    workers: int = 2
    working_delay_s: float = 0.0002
    noise_table: bool = True

    def __post_init__(self) -> None:
        errs = tuple(float(v) for v in self.inertia_errors)
        if not errs or not all(math.isfinite(v) and v > -0.9 for v in errs):
            raise ConfigError(f"inertia errors must be finite and > -0.9, got {errs!r}")
        delays = tuple(float(v) for v in self.delays_s)
        if not delays or not all(math.isfinite(v) and 0.0 <= v <= 0.1 for v in delays):
            raise ConfigError(f"delays must be in [0, 0.1] s, got {delays!r}")
        if not (0.0 <= self.window_start_s < self.duration_s):
            raise ConfigError("sweep window must start at >= 0 and before the end of the run")
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        object.__setattr__(self, "inertia_errors", errs)
        object.__setattr__(self, "delays_s", delays)


@dataclass(frozen=True, slots=True)
class SweepPoint:
    """One grid point: peak e_ss (deg, max over axes; None if the run did not converge),
    the simulation's outcome (module docstring), the theory's spectral radius and its
    noise-free prediction (deg, None if unstable)."""

    design: Design
    inertia_error: float
    delay_s: float
    peak_ess_deg: float | None
    sim_outcome: str
    theory_radius: float
    predicted_ess_deg: float | None

    @property
    def stable(self) -> bool:
        return self.theory_radius < 1.0

    @property
    def sim_stable(self) -> bool:
        return self.sim_outcome == "converged"


def _outcome(x: np.ndarray, saturated: np.ndarray, in_window: np.ndarray) -> str:
    window = x[in_window]
    if is_unstable(x) or not window.size:
        return "diverged"
    peak = float(np.max(np.abs(window)))
    if peak > float(np.max(np.abs(x[0]))):
        return "diverged"
    if np.any(saturated[in_window]):
        return "saturating"
    half = window.shape[0] // 2
    if half and float(np.max(np.abs(window[half:]))) > 1.5 * float(np.max(np.abs(window[:half]))):
        return "growing"
    return "converged"


def _scenario(base: Scenario, spec: SweepSpec, inertia_error: float) -> Scenario:
    return with_overrides(
        base,
        inertia_fraction=inertia_error,
        duration_s=spec.duration_s,
        steady_state_window_s=(spec.window_start_s, spec.duration_s),
    )


def _theory():
    """plant_emulator.bench.theory (scipy): imported when a sweep runs, not when the CLI
    builds its parser."""
    from plant_emulator.bench import theory

    return theory


def run_point(
    base: Scenario, spec: SweepSpec, design: Design, inertia_error: float, delay_s: float
) -> SweepPoint:
    """Simulate and predict one grid point (runs in a worker process)."""
    sc = _scenario(base, spec, inertia_error)
    radius = float(np.max(np.abs(_theory().closed_loop_poles(sc, design, delay_s))))
    predicted = None
    if radius < 1.0:
        predicted = max(
            math.degrees(p.error_rad) for p in _theory().predict_sampled(sc, design, delay_s)
        )
    with np.errstate(all="ignore"):
        try:
            tr = simulate(sc, design, actuation_delay_s=delay_s, noise=spec.noise)
            in_window = tr.t_s >= spec.window_start_s
            outcome = _outcome(tr.angle_rad, tr.saturated, in_window)
            peak = float(np.max(np.abs(tr.angle_rad[in_window])))
        except (ArithmeticError, ValueError):
            outcome, peak = "diverged", math.inf
    return SweepPoint(
        design=design,
        inertia_error=inertia_error,
        delay_s=delay_s,
        peak_ess_deg=math.degrees(peak) if math.isfinite(peak) and outcome != "diverged" else None,
        sim_outcome=outcome,
        theory_radius=radius,
        predicted_ess_deg=predicted,
    )


def _run_point_args(args: tuple) -> SweepPoint:
    return run_point(*args)


def _noise_row(base: Scenario, spec: SweepSpec, design: Design) -> dict[str, Any]:
    """Disturbance rejection beside noise amplification at the scenario's working point."""
    noise = spec.noise
    assert noise is not None
    delay = spec.working_delay_s
    sc = with_overrides(
        base,
        duration_s=spec.duration_s,
        steady_state_window_s=(spec.window_start_s, spec.duration_s),
    )
    pred = _theory().noise_response(sc, design, delay, noise.angle_std_rad, noise.rate_std_rad_s)
    clean = simulate(sc, design, actuation_delay_s=delay)
    noisy = simulate(sc, design, actuation_delay_s=delay, noise=noise)
    w = clean.t_s >= spec.window_start_s
    dt = noisy.torque_nm[w] - clean.torque_nm[w]
    row: dict[str, Any] = {
        "torque_noise_rms_nm_predicted": [round(v, 2) for v in pred.torque_rms_nm],
        "torque_noise_rms_nm_measured": [round(float(v), 2) for v in np.sqrt(np.mean(dt**2, 0))],
        "peak_ess_deg_clean": round(math.degrees(float(np.max(np.abs(clean.angle_rad[w])))), 6),
        "peak_ess_deg_noisy": round(math.degrees(float(np.max(np.abs(noisy.angle_rad[w])))), 6),
    }
    if design in UDE_DESIGNS:
        est = [p.estimation_error_rad_s2 for p in _theory().predict_sampled(sc, design, delay)]
        amp = sc.disturbance.acceleration_amplitude_rad_s2()
        row["estimation_residual_pct"] = round(
            100.0 * max(e / a for e, a in zip(est, amp, strict=True)), 4
        )
        row["noise_amplification_per_s"] = round(
            max(pred.d_hat_rms_rad_s2) / noise.rate_std_rad_s, 2
        )
    return row


def sweep_runs(spec: SweepSpec) -> int:
    """How many runs a sweep makes: one per grid point, and one per design for the noise
    table."""
    points = len(spec.designs) * len(spec.inertia_errors) * len(spec.delays_s)
    return points + (len(spec.designs) if _noise(spec) else 0)


def run_sweep(
    base: Scenario, spec: SweepSpec, on_done: Callable[[], None] | None = None
) -> dict[str, Any]:
    """Run the whole grid (and the noise table) and return the JSON-ready result;
    on_done is called (in this process) as each of the sweep_runs() runs finishes."""
    done = on_done or (lambda: None)
    jobs = [
        (base, spec, d, e, delay)
        for d in spec.designs
        for e in spec.inertia_errors
        for delay in spec.delays_s
    ]
    if spec.workers == 1:
        points = [_done(done, _run_point_args(j)) for j in jobs]
        noise_rows = (
            {d: _done(done, _noise_row(base, spec, d)) for d in spec.designs}
            if _noise(spec)
            else {}
        )
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=spec.workers, mp_context=ctx) as pool:
            futures = (
                {d: pool.submit(_noise_row, base, spec, d) for d in spec.designs}
                if _noise(spec)
                else {}
            )
            grid = [pool.submit(_run_point_args, j) for j in jobs]
            for _ in as_completed([*futures.values(), *grid]):
                done()
            points = [f.result() for f in grid]
            noise_rows = {d: f.result() for d, f in futures.items()}
    return {
        "scenario": base.name,
        "inertia_errors": list(spec.inertia_errors),
        "delays_s": list(spec.delays_s),
        "sample_period_s": base.sample_period_s,
        "duration_s": spec.duration_s,
        "steady_state_window_s": [spec.window_start_s, spec.duration_s],
        "noise": None
        if spec.noise is None
        else {
            "angle_std_rad": spec.noise.angle_std_rad,
            "rate_std_rad_s": spec.noise.rate_std_rad_s,
        },
        "points": [
            {
                "design": DESIGN_KEYS[p.design],
                "inertia_error": p.inertia_error,
                "delay_s": p.delay_s,
                "peak_ess_deg": None if p.peak_ess_deg is None else round(p.peak_ess_deg, 6),
                "sim_outcome": p.sim_outcome,
                "theory_radius": round(p.theory_radius, 6),
                "predicted_ess_deg": None
                if p.predicted_ess_deg is None
                else round(p.predicted_ess_deg, 6),
            }
            for p in points
        ],
        "working_delay_s": spec.working_delay_s,
        "noise_table": {DESIGN_KEYS[d]: row for d, row in noise_rows.items()},
    }


def _done(on_done: Callable[[], None], result: Any) -> Any:
    on_done()
    return result


def _noise(spec: SweepSpec) -> bool:
    return spec.noise is not None and spec.noise_table


_SHORT = {"diverged": "div", "saturating": "sat", "growing": "grow", "converged": "conv"}


def _cell(p: dict[str, Any]) -> str:
    """e_ss (deg) of a stable point; "unst/<sim>" otherwise; * where the simulation's
    outcome disagrees with the theory."""
    converged = p["sim_outcome"] == "converged"
    if p["theory_radius"] >= 1.0:
        return f"unst/{_SHORT[p['sim_outcome']]}" + ("*" if converged else "")
    if not converged:
        return f"{_SHORT[p['sim_outcome']]}*"
    return f"{p['peak_ess_deg']:.3g}"


def format_sweep(result: dict[str, Any]) -> str:
    """The sweep as text: one block per design, inertia errors down, delays across."""
    delays = result["delays_s"]
    n = result["noise"]
    lines = [
        f"Robustness sweep (in-process reference, {result['duration_s']:g} s runs, peak e_ss "
        f"over [{result['steady_state_window_s'][0]:g}, {result['steady_state_window_s'][1]:g}] s,"
        " max over axes, deg)",
        "sensor noise: "
        + (
            "none"
            if n is None
            else f"angle {n['angle_std_rad']:g} rad, rate {n['rate_std_rad_s']:g} rad/s (1 sigma)"
        ),
        "unst/<sim>: the linear theory's spectral radius >= 1, then the simulation's outcome "
        "(div: diverged, sat: limit cycle at the torque limit, grow: growing);"
        " * the simulation disagrees with the theory",
    ]
    designs = list(dict.fromkeys(p["design"] for p in result["points"]))
    for key in designs:
        lines.append("")
        lines.append(
            f"{key:<6} inertia err  " + "".join(f"{f'{d * 1e3:g} ms':>11}" for d in delays)
        )
        for err in result["inertia_errors"]:
            row = [p for p in result["points"] if p["design"] == key and p["inertia_error"] == err]
            lines.append(f"{'':<6} {err * 100:+9.0f} %  " + "".join(f"{_cell(p):>11}" for p in row))
    table = result["noise_table"]
    if table:
        lines.append("")
        lines.append(
            f"Noise at the working point (delay {result['working_delay_s'] * 1e3:g} ms): "
            "disturbance rejection "
            "beside noise amplification"
        )
        lines.append(
            f"{'design':<7}{'est. residual %':>16}{'noise gain 1/s':>15}"
            f"{'T noise rms N m (pred/meas, phi)':>34}{'e_ss clean/noisy deg':>24}"
        )
        for key, row in table.items():
            res = row.get("estimation_residual_pct")
            gain = row.get("noise_amplification_per_s")
            lines.append(
                f"{key:<7}{'-' if res is None else f'{res:.3f}':>16}"
                f"{'-' if gain is None else f'{gain:.1f}':>15}"
                f"{row['torque_noise_rms_nm_predicted'][0]:>17.1f} /"
                f"{row['torque_noise_rms_nm_measured'][0]:>8.1f}"
                f"{'':>8}{row['peak_ess_deg_clean']:>11.5f} /{row['peak_ess_deg_noisy']:>9.5f}"
            )
    return "\n".join(lines)


def sweep_figure(result: dict[str, Any], path: Path) -> Path:
    """One panel per design: log10 peak e_ss (deg) over delay x inertia error; unstable
    cells marked X. Returns the path written (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    delays = result["delays_s"]
    errs = result["inertia_errors"]
    designs = list(dict.fromkeys(p["design"] for p in result["points"]))
    fig, axes = plt.subplots(
        1, len(designs), figsize=(3.4 * len(designs) + 1.2, 3.8), squeeze=False,
        sharey=True, layout="constrained",
    )  # fmt: skip
    values = [p["peak_ess_deg"] for p in result["points"] if p["peak_ess_deg"] is not None]
    vmin = math.log10(max(min(values), 1e-6)) if values else -4.0
    vmax = math.log10(max(values)) if values else 0.0
    image = None
    for ax, key in zip(axes[0], designs, strict=True):
        grid = np.full((len(errs), len(delays)), np.nan)
        for p in result["points"]:
            if p["design"] != key:
                continue
            i, j = errs.index(p["inertia_error"]), delays.index(p["delay_s"])
            if p["theory_radius"] < 1.0 and p["sim_outcome"] == "converged":
                grid[i, j] = math.log10(p["peak_ess_deg"])
            else:
                ax.text(j, i, "X", ha="center", va="center", color="crimson", fontsize=14)
        image = ax.imshow(grid, origin="lower", aspect="auto", vmin=vmin, vmax=vmax, cmap="viridis")
        ax.set_xticks(range(len(delays)), [f"{d * 1e3:g}" for d in delays])
        ax.set_yticks(range(len(errs)), [f"{e * 100:+.0f}" for e in errs])
        ax.set_xlabel("actuation delay, ms")
        if ax is axes[0][0]:
            ax.set_ylabel("plant inertia error, %")
        ax.set_title(key)
    if image is not None:
        fig.colorbar(image, ax=axes[0].tolist(), label="log10 peak e_ss, deg")
    fig.suptitle("Robustness sweep (X: unstable)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
