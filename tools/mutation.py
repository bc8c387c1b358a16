"""`make mutation`: mutmut on the safety files, the kill ratio, the equivalent mutants.

    .venv/bin/python tools/mutation.py              # mutmut run, then the report
    .venv/bin/python tools/mutation.py --report     # the report of the last run only

The files and the tests each mutant runs against are [tool.mutmut] of pyproject.toml (the
supervision's pure helpers and their call-by-call tests, the mutant tests of issue 17, the
supervisor's per-axis reference and a few bus-level runs; the gyro latency's rate
prediction and tests/test_gyro_prediction.py). mutmut forks each mutant from
the process that collected the tests and runs only the tests that cover the mutated
function, fastest first, stopping at the first failure.

Budget: --budget-s of wall time (default 3600 s: the whole run of 1353 mutants takes 5-6 min on
2 cores shared at load ~4, and took 24 min for 1019 at load ~14); beyond it the run stops and
the report says so.

The report: killed, survived, timeouts, the kill ratio killed / (mutants - equivalent),
and every survivor that tests/data/equivalent_mutants.txt does not list (one line per
equivalent mutant: its name, then `#` and why no test can tell it from the original).
Exit 0 if the ratio is >= 95 % and every survivor is listed; 1 otherwise (also when mutants
were not checked: an --only run judges only its own); 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENTS = ROOT / "tests" / "data" / "equivalent_mutants.txt"
TARGET = 0.95
MUTMUT = [sys.executable, "-m", "mutmut"]


def equivalents(path: Path = EQUIVALENTS) -> dict[str, str]:
    """{mutant name: reason} of the listed equivalent mutants; a line without a reason is
    an error (exit 2)."""
    out: dict[str, str] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        name, sep, reason = line.partition("#")
        if not sep or not reason.strip() or not name.strip():
            raise SystemExit(f"{path}:{number}: expected '<mutant name>  # <why equivalent>'")
        out[name.strip()] = reason.strip()
    return out


def survivors() -> list[str]:
    """The names of the surviving mutants of the last run (`mutmut results`)."""
    res = subprocess.run([*MUTMUT, "results"], cwd=ROOT, capture_output=True, text=True,
                         check=False)
    names = []
    for line in res.stdout.splitlines():
        name, _, status = line.strip().rpartition(": ")
        if status == "survived":
            names.append(name)
    return names


def stats() -> dict[str, int]:
    subprocess.run([*MUTMUT, "export-cicd-stats"], cwd=ROOT, capture_output=True, check=False)
    path = ROOT / "mutants" / "mutmut-cicd-stats.json"
    if not path.is_file():
        raise SystemExit("no mutation run to report: run tools/mutation.py first")
    return json.loads(path.read_text())


def report(partial: bool) -> int:
    s = stats()
    equivalent = equivalents()
    alive = survivors()
    unexplained = [n for n in alive if n not in equivalent]
    # the mutants this run's results judge (an --only run leaves the others not checked)
    checked = s["killed"] + s["timeout"] + s["survived"] + s["suspicious"] + s.get("segfault", 0)
    judged = checked - len([n for n in alive if n in equivalent])
    not_checked = s["total"] - checked - s["skipped"] - s["no_tests"]
    killed = s["killed"] + s["timeout"]
    ratio = killed / judged if judged else 0.0
    print(f"mutants: {s['total']}  killed {s['killed']}  timeout {s['timeout']}  "
          f"survived {s['survived']} (equivalent {len(alive) - len(unexplained)}, "
          f"unexplained {len(unexplained)})  no tests {s['no_tests']}  "
          f"suspicious {s['suspicious']}" + (f"  not checked {not_checked}" if not_checked else ""))
    print(f"kill ratio: {killed} / {judged} = {100 * ratio:.1f} % (target >= {TARGET:.0%})"
          + ("  PARTIAL: the run hit its time budget" if partial else ""))
    for name in unexplained:
        print(f"  survived, not listed as equivalent: {name}  (mutmut show {name})")
    return 0 if ratio >= TARGET and not unexplained and not partial and not not_checked else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--report", action="store_true", help="report the last run, do not run")
    p.add_argument("--budget-s", type=float, default=3600.0, help="wall-time budget, s")
    p.add_argument("--max-children", type=int, default=2, help="mutants run in parallel")
    p.add_argument("--only", action="append", default=[], metavar="GLOB",
                   help="only the mutants whose name matches (fnmatch), e.g. "
                        "'controller.node.innovation.*'; repeatable")
    args = p.parse_args(argv)
    if not args.budget_s > 0 or args.max_children < 1:
        p.error("--budget-s must be > 0 and --max-children >= 1")
    partial = False
    if not args.report:
        # its own process group: on the budget's end mutmut and the workers it forked stop
        run = subprocess.Popen([*MUTMUT, "run", "--max-children", str(args.max_children),
                                *args.only], cwd=ROOT, start_new_session=True)
        try:
            run.wait(timeout=args.budget_s)
        except subprocess.TimeoutExpired:
            partial = True
            os.killpg(run.pid, signal.SIGTERM)
            run.wait()
    return report(partial)


if __name__ == "__main__":
    sys.exit(main())
