"""`gimbal-hil margins`: gain, phase and delay margins of every design's sampled loop.

Per axis, at q = 0 and the worst over the working envelope, on the scenario's true plant
with the drives' actuation delay; then the extra delay and the inertia error each design
survives; then every design in every stabilization mode (relative, inertial direct at each
gyro preset's group delay) with the lower gain margin, Ms, Mt, the delay and jitter
margins (plant_emulator.bench.margins). --plot DIR writes |S| and |T| per mode (PNG,
matplotlib: the bench extra).
"""

from __future__ import annotations

import json
from pathlib import Path

from controller.cli.options import output_dir, written
from controller.errors import ConfigError
from controller.laws.design import DESIGN_NAMES
from controller.numbers import DELAY_S, MAX_ENVELOPE_POINTS, Number, count
from controller.spec.scenario import load_scenario
from plant_emulator.bench.margins import (
    Envelope,
    format_margins,
    format_modes,
    margins_report,
    modes_report,
)
from plant_emulator.cli.commands import HELP

DEFAULT_ACTUATION_DELAY_S = 0.0002


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "margins", help=HELP["margins"]
    )
    p.add_argument("--scenario", default="paper", help="scenario name or TOML path")
    p.add_argument(
        "--design",
        choices=sorted(DESIGN_NAMES),
        action="append",
        default=None,
        help="only this design (repeatable; default: all)",
    )
    p.add_argument(
        "--actuation-delay",
        type=DELAY_S,
        default=DEFAULT_ACTUATION_DELAY_S,
        help="drive actuation delay, s (default 0.0002, the emulator's)",
    )
    p.add_argument(
        "--envelope-deg",
        type=Number(low=0.0, high=90.0, high_open=True, unit="deg",
                    why="psi and theta within +-90 deg, where M(q) stays regular"),
        default=30.0,
        help="psi and theta range of the envelope, +/- deg (default 30)",
    )
    p.add_argument(
        "--envelope-points", type=count(1, MAX_ENVELOPE_POINTS), default=5,
        help="grid points per angle (default 5)",
    )
    p.add_argument(
        "--no-limits",
        action="store_true",
        help="skip the extra-delay and inertia limits (bisections on the poles)",
    )
    p.add_argument(
        "--no-modes",
        action="store_true",
        help="skip the table of every stabilization mode (Ms, Mt, jitter margin)",
    )
    p.add_argument(
        "--plot",
        metavar="DIR",
        default=None,
        help="write |S| and |T| of every design per mode into DIR (PNG; the bench extra)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_do_margins)


def _do_margins(args) -> int:
    plot_sensitivities = None
    if args.plot is not None:
        try:  # matplotlib is the bench extra: its absence is one line, before the work
            from plant_emulator.bench.sensitivity_plot import plot_sensitivities
        except ImportError as err:
            raise ConfigError(
                f"--plot needs matplotlib (the bench extra: pip install 'gimbal-hil[bench]'): "
                f"{err}"
            ) from None
        output_dir(Path(args.plot), "--plot")  # before the work that fills it
    scenario = load_scenario(args.scenario)
    designs = tuple(DESIGN_NAMES[n] for n in (args.design or DESIGN_NAMES))
    report = margins_report(
        scenario,
        args.actuation_delay,
        Envelope.symmetric(args.envelope_deg, args.envelope_points),
        designs,
        limits=not args.no_limits,
    )
    if not args.no_modes:
        report.update(modes_report(scenario, args.actuation_delay, designs))
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(format_margins(report))
        if not args.no_modes:
            print()
            print(format_modes(report, args.actuation_delay))
    if plot_sensitivities is not None:
        with written(f"a figure in --plot {args.plot}"):
            paths = list(plot_sensitivities(scenario, args.actuation_delay, designs,
                                            args.plot))
        for path in paths:
            print(f"wrote {path}")
    return 0
