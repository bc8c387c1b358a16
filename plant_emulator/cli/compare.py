"""`gimbal-hil compare`: Table 1 and Figs. 2-3 for the four designs, with their margins.

By default each design runs over the bus (controller and emulator in lockstep on
python-can's virtual bus) and the table is computed from what crossed the bus; the
in-process reference simulation runs beside it as the yardstick. `--reference` skips
the bus. A design whose Design value the DBC does not carry yet (Design-4 before the DBC
v2) is shown from the in-process reference and says so. Below the table: the margins of
each design's sampled loop at q = 0 and the worst over the envelope (bench.margins).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.cli.options import output_dir, require_bench, written
from controller.enums import Design
from controller.numbers import PROCESSES
from controller.spec.scenario import load_scenario
from controller.wire.specs import load_database
from plant_emulator.bench.bus_trace import StreamingTrace
from plant_emulator.bench.harness import run_hil
from plant_emulator.bench.margins import AXES, margins_report
from plant_emulator.bench.parallel import Task, resolve_jobs, run_tasks, stop_requested
from plant_emulator.bench.reference import Trace, simulate
from plant_emulator.bench.report import (
    DESIGN_KEYS,
    PAPER_TABLE1,
    design_report,
    format_table,
    streamed_report,
)
from plant_emulator.cli.commands import HELP
from plant_emulator.cli.progress import add_progress_arguments, progress
from plant_emulator.plant.emulator import EmulatorConfig

ACTUATION_DELAY_S = 0.0002


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("compare", help=HELP["compare"])
    p.add_argument(
        "--scenario", default="paper", help="scenario name or TOML path (default: paper)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--out", type=Path, default=None, help="directory for fig2.png and fig3.png")
    p.add_argument(
        "--reference", action="store_true", help="only the in-process reference simulation (no bus)"
    )
    p.add_argument(
        "--jobs", type=PROCESSES, default=None, metavar="N",
        help="worker processes for the independent runs (default: the cores available, at "
        "most 4; 1: one after the other in this process; the results are the same)",
    )
    add_progress_arguments(p)
    p.set_defaults(func=_do_compare)


def design_on_bus(design: Design) -> bool:
    """Whether the DBC's Design enumeration (CTRL_STATUS.ActiveDesign) has this value."""
    sig = load_database().get_message_by_name("CTRL_STATUS").get_signal_by_name("ActiveDesign")
    return sig.choices is not None and int(design) in sig.choices


def format_margins_brief(report: dict[str, Any]) -> str:
    """One line per design: the smallest margins over the three axes, at q = 0 and over
    the envelope (the full table: `gimbal-hil margins`)."""
    env = report["envelope_deg"]
    lines = [
        f"Margins of the sampled loop (actuation delay {report['actuation_delay_s'] * 1e3:g} ms), "
        "smallest over the axes; `gimbal-hil margins` for the full table",
        f"{'':<10}{'at q = 0':<32}   | worst over psi, theta in "
        f"[{min(env['psi']):g}, {max(env['psi']):g}] deg",
        f"{'design':<10}{'GM dB':>8}{'PM deg':>8}{'DM ms':>8}{'fc Hz':>8}   |"
        f"{'GM dB':>8}{'PM deg':>8}{'DM ms':>8}",
    ]
    for key, rep in report["designs"].items():
        q0 = [rep["at_q0"][a] for a in AXES]
        worst = [rep["envelope_worst"][a] for a in AXES]
        lines.append(
            f"{key:<10}{min(a['gain_margin_db'] for a in q0):8.2f}"
            f"{min(a['phase_margin_deg'] for a in q0):8.2f}"
            f"{min(a['delay_margin_ms'] for a in q0):8.3f}"
            f"{max(a['crossover_hz'] for a in q0):8.2f}   |"
            f"{min(w['gain_margin_db'] for w in worst):8.2f}"
            f"{min(w['phase_margin_deg'] for w in worst):8.2f}"
            f"{min(w['delay_margin_ms'] for w in worst):8.3f}"
        )
    return "\n".join(lines)


def format_inertial(inertial: dict[str, dict[str, Any]], start_s: float) -> str:
    """The platform's inertial error per design (bus runs), one line each."""
    ground = any(m["earth_fixed"] for m in inertial.values())  # as run and replay say it
    lines = [f"Platform inertial error over t >= {start_s:g} s, holding the case attitude at "
             f"t = 0{', relative to the ground' if ground else ''} (deg; drift deg/s)",
             f"{'design':<10}{'peak':>12}{'rms':>12}{'drift':>12}{'jitter':>12}"]
    for key, m in inertial.items():
        lines.append(f"{key:<10}{m['peak_deg']:12.6f}{m['rms_deg']:12.6f}"
                     f"{m['drift_deg_s']:12.3e}{m['jitter_deg']:12.6f}")
    return "\n".join(lines)


def _prediction(scenario) -> dict[str, Any]:
    from plant_emulator.bench.theory import predict_sampled  # scipy: the bench extra

    out: dict[str, Any] = {}
    for design in Design:
        try:
            out[DESIGN_KEYS[design]] = [
                round(math.degrees(p.error_rad), 6)
                for p in predict_sampled(scenario, design, ACTUATION_DELAY_S)
            ]
        except ValueError:
            out[DESIGN_KEYS[design]] = "unstable"
    return out


@dataclass(frozen=True)
class BusRunSummary:
    """What the comparison keeps of a bus run: its report, and for the figures a series
    decimated to at most bus_trace.MAX_SERIES_POINTS cycles (None without figures); not its
    frames nor its whole trace (the run streams them past, and a worker process would have
    to send them back)."""

    report: dict[str, Any]
    series: Trace | None
    final_state: str
    frames_logged: int
    inertial: dict[str, Any] | None = None  # the platform's inertial error (as_dict)


def bus_run(scenario, design: Design, series: bool = False) -> BusRunSummary:
    """`design` against the emulator over the lockstep bus, as `gimbal-hil run` does it,
    measured over the scenario's steady-state window."""
    emu = EmulatorConfig(
        period_s=scenario.sample_period_s,
        actuation_delay_s=ACTUATION_DELAY_S,
        torque_limit_nm=scenario.control.torque_limit_nm,
        wire_profile=scenario.wire_profile,
    )
    start = scenario.steady_state_window_s[0]
    stream = StreamingTrace(
        scenario.sample_period_s, design, start, series_cycles=scenario.cycles if series else 0
    )
    run = run_hil(scenario, design, emulator=emu, should_stop=stop_requested, stream=stream,
                  inertial_from_s=start)
    report = streamed_report(
        design, stream.metrics, start, estimation_key="ude_vs_external_disturbance"
    )
    inertial = run.inertial.as_dict() if run.inertial is not None else None
    return BusRunSummary(report, stream.series(), run.final_state.name, run.frames_logged,
                         inertial)


def reference_run(scenario, design: Design) -> Trace:
    return simulate(scenario, design, actuation_delay_s=ACTUATION_DELAY_S)


def margins_of(scenario, design: Design) -> dict[str, Any]:
    """The margins report of one design (a task: merge_margins joins them)."""
    return margins_report(scenario, ACTUATION_DELAY_S, designs=(design,), limits=False)


def merge_margins(reports: list[dict[str, Any]]) -> dict[str, Any]:
    """One margins report from the per-design ones (same scenario, delay, envelope)."""
    merged = dict(reports[0])
    merged["designs"] = {k: v for r in reports for k, v in r["designs"].items()}
    return merged


def compare_tasks(
    scenario, on_bus: tuple[Design, ...], series: bool = False
) -> list[Task]:
    """The independent computations of one comparison (costs: relative CPU time);
    series: the bus runs keep a series for the figures."""
    tasks = [Task(("bus", d), bus_run, (scenario, d, series), cost=10.0) for d in on_bus]
    tasks += [Task(("margins", d), margins_of, (scenario, d), cost=2.0) for d in Design]
    tasks += [Task(("reference", d), reference_run, (scenario, d), cost=2.0) for d in Design]
    tasks.append(Task(("prediction",), _prediction, (scenario,), cost=0.5))
    return tasks


def _do_compare(args) -> int:
    # the bench extra: checked before the work, so that its absence fails at once; the
    # figures' matplotlib is imported here, to be inherited by forked workers
    require_bench("", "scipy", *(("matplotlib",) if args.out else ()))
    if args.out is not None:  # before the runs: a bad --out does not lose their work
        output_dir(args.out, "--out")
        import plant_emulator.bench.figures  # noqa: F401

    scenario = load_scenario(args.scenario)
    on_bus = () if args.reference else tuple(d for d in Design if design_on_bus(d))
    tasks = compare_tasks(scenario, on_bus, series=args.out is not None)
    figures = 2 if args.out is not None else 0
    with progress(args, len(tasks) + figures, desc="compare", unit="task") as shown:
        results = run_tasks(tasks, resolve_jobs(args.jobs), args.stop, on_done=shown.advance)
        result = _result(args, scenario, on_bus, results, shown.advance)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    _print_result(result, scenario)
    return 0


def _result(args, scenario, on_bus, results, on_done) -> dict[str, Any]:
    """The comparison as JSON-ready data, the figures drawn (with --out)."""
    start = scenario.steady_state_window_s[0]
    ref_traces = {d: results[("reference", d)] for d in Design}
    reference = {DESIGN_KEYS[d]: design_report(tr, start) for d, tr in ref_traces.items()}
    if args.reference:
        designs, traces, source = reference, ref_traces, "reference"
    else:
        runs = {d: results[("bus", d)] for d in on_bus}
        traces = {d: r.series for d, r in runs.items()}
        designs = {DESIGN_KEYS[d]: dict(r.report) for d, r in runs.items()}
        for d, r in runs.items():
            designs[DESIGN_KEYS[d]]["final_state"] = r.final_state
            designs[DESIGN_KEYS[d]]["frames_logged"] = r.frames_logged
            if r.inertial is not None:
                designs[DESIGN_KEYS[d]]["inertial_error"] = r.inertial
        for d in Design:
            if d not in runs:  # not on this DBC's wire yet: the in-process reference
                designs[DESIGN_KEYS[d]] = reference[DESIGN_KEYS[d]] | {"source": "reference"}
                traces[d] = ref_traces[d]
        designs = {DESIGN_KEYS[d]: designs[DESIGN_KEYS[d]] for d in Design}
        source = "bus"
    prediction = results[("prediction",)]
    margins = merge_margins([results[("margins", d)] for d in Design])
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "source": source,
        "steady_state_window_s": list(scenario.steady_state_window_s),
        "actuation_delay_s": ACTUATION_DELAY_S,
        "designs": designs,
        "reference": reference,
        "prediction_deg": prediction,
        "paper": PAPER_TABLE1,
        "margins": margins,
    }
    if args.out is not None:
        from plant_emulator.bench.figures import figure2, figure3

        figures = [
            Task("fig2", figure2, (ref_traces[Design.UDE], args.out / "fig2.png")),
            Task("fig3", figure3, (list(traces.values()), args.out / "fig3.png")),
        ]
        with written(f"a figure in --out {args.out}"):
            drawn = run_tasks(figures, resolve_jobs(args.jobs), args.stop, on_done=on_done)
        result["figures"] = [str(drawn["fig2"]), str(drawn["fig3"])]
    return result


def _print_result(result: dict[str, Any], scenario) -> None:
    source, designs, reference = result["source"], result["designs"], result["reference"]
    prediction, margins = result["prediction_deg"], result["margins"]
    print(
        f"source: {source} (scenario {scenario.name}, "
        f"actuation delay {ACTUATION_DELAY_S * 1e3:g} ms)"
    )
    shown = {k: v for k, v in prediction.items() if not isinstance(v, str)}
    print(format_table(designs, shown, scenario.steady_state_window_s))
    off_bus = [k for k, v in designs.items() if v.get("source") == "reference"]
    if source == "bus" and off_bus:
        print(
            f"({', '.join(off_bus)}: in-process reference; the DBC's Design enumeration has no "
            "value for it yet)"
        )
    inertial = {k: v["inertial_error"] for k, v in designs.items() if "inertial_error" in v}
    if inertial:
        print()
        print(format_inertial(inertial, scenario.steady_state_window_s[0]))
    print()
    print(format_margins_brief(margins))
    if source == "bus":
        print("\nIn-process reference (no bus, no quantization), peak e_ss deg:")
        for key, rep in reference.items():
            print(
                f"{key:<10}" + "".join(f"{v:10.5f}" for v in rep["peak_ess_deg"])
                if not isinstance(rep["peak_ess_deg"], str)
                else f"{key:<10}unstable"
            )
        for key in ("ude", "ude2"):
            if "ude_estimation" not in reference.get(key, {}):
                continue
            est = reference[key]["ude_estimation"]
            print(
                f"{key} vs true lumped uncertainty (reference): peak |d - d_hat| "
                + " ".join(f"{v:.5f}" for v in est["peak_error_rad_s2"])
                + " rad/s^2"
            )
    for fig in result.get("figures", []):
        print(f"wrote {fig}")
