"""`gimbal-hil compare`: Table 1 and Figs. 2-3 for the three designs."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from controller.enums import Design
from controller.scenario import load_scenario
from plant_emulator.figures import figure2, figure3
from plant_emulator.linear_theory import predict_sampled
from plant_emulator.reference import simulate
from plant_emulator.report import DESIGN_KEYS, PAPER_TABLE1, design_report, format_table


def add_subparser(subparsers) -> None:
    p = subparsers.add_parser("compare", help="compare PD, FL and FL+UDE as in the paper's Table 1")
    p.add_argument("--scenario", default="paper", help="scenario name or TOML path (default: paper)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--out", type=Path, default=None, help="directory for fig2.png and fig3.png")
    p.add_argument("--reference", action="store_true",
                   help="in-process reference simulation (no bus)")
    p.set_defaults(func=_do_compare)


def _prediction(scenario) -> dict[str, list[float]]:
    out = {}
    for design in Design:
        try:
            out[DESIGN_KEYS[design]] = [round(math.degrees(p.error_rad), 6)
                                        for p in predict_sampled(scenario, design)]
        except ValueError:
            out[DESIGN_KEYS[design]] = "unstable"
    return out


def _do_compare(args) -> int:
    scenario = load_scenario(args.scenario)
    traces = {d: simulate(scenario, d) for d in Design}
    designs = {DESIGN_KEYS[d]: design_report(tr, scenario.steady_state_window_s[0])
               for d, tr in traces.items()}
    prediction = _prediction(scenario)
    result: dict[str, Any] = {
        "scenario": scenario.name,
        "source": "reference",
        "steady_state_window_s": list(scenario.steady_state_window_s),
        "designs": designs,
        "prediction_deg": prediction,
        "paper": PAPER_TABLE1,
    }
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        result["figures"] = [
            str(figure2(traces[Design.UDE], args.out / "fig2.png")),
            str(figure3(list(traces.values()), args.out / "fig3.png")),
        ]
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        shown = {k: v for k, v in prediction.items() if not isinstance(v, str)}
        print(format_table(designs, shown, scenario.steady_state_window_s))
        for fig in result.get("figures", []):
            print(f"wrote {fig}")
    return 0
