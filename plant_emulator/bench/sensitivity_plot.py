"""|S| and |T| of every design, one figure per stabilization mode (matplotlib: the bench
extra; importing this module without it raises ImportError).

S = 1 / (1 + L) and T = L / (1 + L) of the loop broken at the phi axis's actuator input
(controller.laws.margins.loop_transfer; at q = 0 the axes are decoupled and agree to the
4th digit), on the scenario's true plant with the drives' actuation delay, from 0.1 Hz to
the Nyquist frequency.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controller.enums import Design  # noqa: E402
from controller.laws.linear import sampled_loop  # noqa: E402
from controller.laws.margins import loop_transfer  # noqa: E402
from controller.laws.model import ZERO3  # noqa: E402
from controller.spec.scenario import Scenario  # noqa: E402
from plant_emulator.bench.margins import law_of, stabilization_modes  # noqa: E402
from plant_emulator.bench.report import DESIGN_KEYS  # noqa: E402

_POINTS = 1500


def _file_name(label: str) -> str:
    return "sensitivity_" + "".join(c if c.isalnum() else "_" for c in label).strip("_") + ".png"


def plot_sensitivities(
    scenario: Scenario, actuation_delay_s: float, designs: tuple[Design, ...], out_dir: str
) -> list[Path]:
    """One PNG per mode in `out_dir` (an existing directory: the CLI's output_dir): |S|
    (top) and |T| (bottom) in dB."""
    out = Path(out_dir)
    period = scenario.sample_period_s
    w = np.geomspace(2.0 * math.pi * 0.1, math.pi / period, _POINTS)
    paths = []
    for label, delay, presets in stabilization_modes():
        fig, (ax_s, ax_t) = plt.subplots(2, 1, sharex=True, figsize=(7.0, 6.0))
        for design in designs:
            loop = sampled_loop(
                law_of(scenario, design, delay),
                scenario.plant,
                ZERO3,
                period,
                actuation_delay_s,
                gyro_delay_samples=delay,
            )
            ell = loop_transfer(loop, 0, w)
            f_hz = w / (2.0 * math.pi)
            name = DESIGN_KEYS[design]
            ax_s.semilogx(f_hz, 20.0 * np.log10(np.abs(1.0 / (1.0 + ell))), label=name)
            ax_t.semilogx(f_hz, 20.0 * np.log10(np.abs(ell / (1.0 + ell))), label=name)
        for ax, what in ((ax_s, "|S|"), (ax_t, "|T|")):
            ax.axhline(20.0 * math.log10(2.0), color="grey", lw=0.8, ls="--")
            ax.set_ylabel(f"{what} dB")
            ax.grid(True, which="both", lw=0.3)
            ax.legend(loc="lower left" if what == "|T|" else "upper left", fontsize=8)
        ax_s.set_ylim(bottom=-60.0)  # the peak, not the integral action's slope
        ax_t.set_ylim(bottom=-40.0)
        ax_t.set_xlabel("frequency, Hz")
        title = label + (f" ({', '.join(presets)})" if presets else "")
        ax_s.set_title(
            f"{title}\nloop broken at phi, Ts {period * 1e3:g} ms, actuation delay "
            f"{actuation_delay_s * 1e3:g} ms (dashed: 2 = 6 dB)",
            fontsize=9,
        )
        path = out / _file_name(label)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
