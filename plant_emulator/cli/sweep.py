"""`gimbal-hil sweep`: peak steady-state error and stability of each design over plant
inertia errors and actuation delays, with sensor noise, as a table and a PNG
(plant_emulator.bench.sweep; in-process reference, on local cores)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from controller.cli.options import figure_path, require_bench, written
from controller.laws.design import DESIGN_NAMES
from controller.numbers import PROCESSES, RUN_S, SEED, Number, seconds
from controller.spec.scenario import MAX_SAMPLE_PERIOD_S, load_scenario
from plant_emulator.bench.reference import SensorNoise
from plant_emulator.bench.sweep import (
    SweepSpec,
    format_sweep,
    run_sweep,
    sweep_figure,
    sweep_runs,
)
from plant_emulator.cli.commands import HELP
from plant_emulator.cli.progress import add_progress_arguments, progress
from plant_emulator.plant.drive import encoder_rate_range_rad_s

_DEFAULT = SweepSpec()

DEFAULT_PNG = Path("out/sweep.png")


def _floats(domain: Number):
    """argparse type: comma-separated numbers, each in `domain`."""

    def parse(text: str) -> tuple[float, ...]:
        values = tuple(domain(v.strip()) for v in text.split(",") if v.strip())
        if not values:
            raise argparse.ArgumentTypeError(
                f"must be {domain.domain()}, one or more separated by commas; no number in "
                f"{text!r}")
        return values

    parse.__name__ = "list"
    parse.element = domain  # type: ignore[attr-defined]
    return parse


MAX_INERTIA_ERROR = 9.0
"""A plant up to ten times the model's inertia: the mirror of the lowest error taken, -0.9
(a tenth of it)."""
INERTIA_ERROR = Number(low=-0.9, low_open=True, high=MAX_INERTIA_ERROR,
                       why="plant inertia / nominal - 1: the plant's inertia stays positive")
DELAY_MS = Number(low=0.0, high=MAX_SAMPLE_PERIOD_S * 1e3, unit="ms",
                  why="at most MAX_SAMPLE_PERIOD_S")
NOISE_RAD = Number(low=0.0, high=math.pi, unit="rad",
                   why="1 sigma within the encoder's half range of pi rad")
NOISE_RAD_S = Number(low=0.0, high=encoder_rate_range_rad_s(), unit="rad/s",
                     why="1 sigma within the encoder's rate range, AXIS_FB.Rate")


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep", help=HELP["sweep"]
    )
    p.add_argument("--scenario", default="paper", help="scenario name or TOML path")
    p.add_argument(
        "--design", choices=sorted(DESIGN_NAMES), action="append", default=None,
        help="only this design (repeatable; default: all)",
    )  # fmt: skip
    p.add_argument(
        "--inertia-errors", type=_floats(INERTIA_ERROR), default=_DEFAULT.inertia_errors,
        metavar="LIST",
        help="plant inertia / nominal - 1, comma-separated (default -0.5,-0.25,0,0.1,0.5,1)",
    )  # fmt: skip
    p.add_argument(
        "--delays-ms", type=_floats(DELAY_MS), default=tuple(d * 1e3 for d in _DEFAULT.delays_s),
        metavar="LIST", help="actuation delays, ms, comma-separated (default 0.2,1,2,3)",
    )  # fmt: skip
    p.add_argument("--duration", type=RUN_S, default=_DEFAULT.duration_s,
                   help="run length, s")
    p.add_argument(
        "--window-start", type=seconds(low_open=False), default=_DEFAULT.window_start_s,
        help="start of the steady-state window, s",
    )  # fmt: skip
    p.add_argument(
        "--rate-noise", type=NOISE_RAD_S, default=1e-4, help="rate noise, rad/s (1 sigma; 0: none)"
    )
    p.add_argument("--angle-noise", type=NOISE_RAD, default=1.5e-6,
                   help="angle noise, rad (1 sigma)")
    p.add_argument("--seed", type=SEED, default=1, help="noise seed")
    p.add_argument("--workers", type=PROCESSES, default=2, help="processes (default 2)")
    p.add_argument(
        "--png", type=Path, default=None,
        help=f"figure (default {DEFAULT_PNG}, its directory made if missing)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_progress_arguments(p)
    p.set_defaults(func=_do_sweep)


def _do_sweep(args) -> int:
    require_bench("", "scipy", "matplotlib")
    if args.png is None:
        args.png = DEFAULT_PNG
        DEFAULT_PNG.parent.mkdir(exist_ok=True)
    figure_path(args.png, "--png")  # before the sweep: a bad --png does not lose its work
    scenario = load_scenario(args.scenario)
    noise = (
        None
        if args.rate_noise == 0.0 and args.angle_noise == 0.0
        else SensorNoise(args.angle_noise, args.rate_noise, args.seed)
    )
    spec = SweepSpec(
        inertia_errors=args.inertia_errors,
        delays_s=tuple(d * 1e-3 for d in args.delays_ms),
        designs=tuple(DESIGN_NAMES[n] for n in (args.design or DESIGN_NAMES)),
        duration_s=args.duration,
        window_start_s=args.window_start,
        noise=noise,
        workers=args.workers,
    )
    with progress(args, sweep_runs(spec), desc="sweep", unit="run") as shown:
        result = run_sweep(scenario, spec, on_done=shown.advance)
    with written(f"--png {args.png}"):
        result["figure"] = str(sweep_figure(result, args.png))
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(format_sweep(result))
    print(f"\nwrote {result['figure']}")
    return 0
