"""tools/bench.py's bookkeeping (no timing is asserted anywhere: these check the medians,
the ratios and the worker's contract on made-up and tiny inputs)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_spec = importlib.util.spec_from_file_location("bench", ROOT / "tools" / "bench.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def _machine():
    return {"date": "d", "tree": "t", "implementation": "CPython", "python": "3.11",
            "cpu": "cpu", "cores": 2, "load_average_start": (1.0, 1.0, 1.0),
            "load_average_end": (2.0, 2.0, 2.0)}


def test_aggregate_takes_medians_and_keeps_agreeing_digests():
    samples = {
        "hil/ude/1000": {
            "base": [{"realtime_factor": r, "digest": "abc"} for r in (1.0, 3.0, 2.0)],
            "new": [{"realtime_factor": r, "digest": "abc"} for r in (9.0, 4.0, 5.0)],
        },
        "codec": {"new": [{"SYNC": {"x": 1.0}}, {"SYNC": {"x": 3.0}}, {"SYNC": {"x": 2.0}}]},
        "odd": {"new": [{"digest": "a"}, {"digest": "b"}]},
    }
    agg = bench.aggregate(samples)
    assert agg["hil/ude/1000"]["base"]["realtime_factor"] == 2.0
    assert agg["hil/ude/1000"]["new"] == {"realtime_factor": 5.0, "digest": "abc", "runs": 3}
    assert agg["codec"]["new"]["SYNC"] == {"x": 2.0}
    assert agg["odd"]["new"]["digest"] == ["a", "b"]  # disagreement is shown, not hidden


def test_table_puts_the_speed_up_beside_the_figures():
    figures = {
        "law/ude": {"base": {"p50_us": 8.0, "p99_us": 20.0}, "new": {"p50_us": 4.0,
                                                                      "p99_us": 10.0}},
        "hil/ude/1000": {"base": {"realtime_factor": 2.0, "digest": "x"},
                         "new": {"realtime_factor": 6.0, "digest": "y"}},
        "ivp/ude/1000": {"new": {"realtime_factor": 3.0}},
    }
    res = {"machine": _machine(), "figures": figures, "contenders": ["base", "new"],
           "reps": 3, "quick": True, "hil_seconds": 0.5}
    text = bench.table(res)
    law = next(line for line in text.splitlines() if "ude law only p50" in line)
    assert law.split()[-4:] == ["8", "4", "2.00x", "us"]  # base, new, lower is better
    hil = next(line for line in text.splitlines() if "ude 1 kHz bus-level" in line)
    assert "3.00x" in hil  # higher is better: new / base
    ivp = next(line for line in text.splitlines() if "solve_ivp" in line and "ude 1" in line)
    assert "2.00x" in ivp  # bus-level 6 against solve_ivp 3
    assert "frames differ" in text  # digests x != y


def test_table_with_two_bases_compares_frames_within_a_wire_version():
    figures = {
        "law/ude": {"b1": {"p50_us": 9.0}, "b2": {"p50_us": 6.0}, "new": {"p50_us": 3.0}},
        "hil/ude/1000": {"b1": {"realtime_factor": 2.0, "digest": "v1"},
                         "b2": {"realtime_factor": 4.0, "digest": "v2"},
                         "new": {"realtime_factor": 8.0, "digest": "v2"}},
    }
    res = {"machine": _machine(), "figures": figures, "contenders": ["b1", "b2", "new"],
           "wire": {"b1": "gimbal-hil 1", "b2": "gimbal-hil 2", "new": "gimbal-hil 2"},
           "reps": 3, "quick": True, "hil_seconds": 0.5}
    text = bench.table(res)
    law = next(line for line in text.splitlines() if "ude law only p50" in line)
    assert law.split()[-6:] == ["9", "6", "3", "3.00x", "2.00x", "us"]
    hil = next(line for line in text.splitlines() if "ude 1 kHz bus-level" in line)
    assert hil.split()[-6:-2] == ["8", "4.00x", "2.00x", "x"]
    assert "frames differ between contenders" not in text  # v1 differs from v2 by design
    assert "differ by design" in text
    figures["hil/ude/1000"]["new"]["digest"] = "v2-changed"
    assert "frames differ between contenders of one wire version (b2, new)" in bench.table(res)


@pytest.mark.slow
def test_worker_reports_a_run_of_this_tree():
    out = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "bench_worker.py"), "hil", "pd", "1000", "0.05"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["state"] == "ACTIVE" and result["frames"] > 250
    assert result["_tree"] == str(ROOT)
    assert result["cpu_s"] > 0 and result["realtime_factor"] > 0


def test_worker_node_task_withholds_the_frames_it_is_told_to():
    """The fd node task with its rate frames withheld (tools/fd_campaign.py): the node
    takes two frames a cycle fewer and still runs the loop."""
    def node(*without):
        out = subprocess.run(
            [sys.executable, str(ROOT / "tools" / "bench_worker.py"), "node", "ude", "300",
             "inproc", "1", "fd", *without],
            cwd=ROOT, capture_output=True, text=True, check=True,
        )
        return json.loads(out.stdout.strip().splitlines()[-1])

    full, bare = node(), node("PLATFORM_RATES_FD,CASE_RATES_FD")
    assert full["state"] == bare["state"] == "ACTIVE"
    assert full["mac_failures"] == bare["mac_failures"] == 0
    assert full["frames_per_cycle"] - bare["frames_per_cycle"] == pytest.approx(2.0, abs=0.01)


def test_table_shows_the_run_max_rss_against_duration():
    figures = {
        "run-rss/10": {"base": {"max_rss_mib": 83.5}, "new": {"max_rss_mib": 73.0}},
        "run-rss/120": {"base": {"max_rss_mib": 290.0}, "new": {"max_rss_mib": 72.9}},
    }
    res = {"machine": _machine(), "figures": figures, "contenders": ["base", "new"],
           "reps": 1, "quick": False, "hil_seconds": 2.0}
    lines = bench.table(res).splitlines()
    row = next(line for line in lines if "--duration 120, max RSS" in line)
    assert row.split()[-4:] == ["290", "72.9", "3.98x", "MiB"]
    assert "  new: 120 s run - 10 s run = -0.1 MiB" in lines
    assert "  base: 120 s run - 10 s run = +206.5 MiB" in lines


def test_max_rss_measures_a_command_in_its_own_process():
    """A child that allocates 64 MiB and touches it: its peak is above that, and this
    process's 256 MiB are not counted (a forked child's peak includes its parent's)."""
    c = bench.Contender("new", ROOT)
    ballast = bytearray(256 * 2**20)
    ballast[::4096] = b"x" * len(ballast[::4096])
    code = "b = bytearray(64 * 2**20); b[::4096] = b'x' * len(b[::4096])"
    got = c.max_rss([sys.executable, "-c", code])
    assert 64 < got["max_rss_mib"] < 64 + 100
    del ballast
    with pytest.raises(RuntimeError, match="failed"):
        c.max_rss([sys.executable, "-c", "raise SystemExit(3)"])


def test_worker_runs_node_variants_side_by_side():
    """tools/fd_campaign.py's node variants, interleaved in one process (task_nodes): each
    on its own bus, each the loop it is alone (the frames it takes per cycle: task_node's),
    and a variant's context entered around its blocks only."""
    spec = importlib.util.spec_from_file_location("bench_worker",
                                                  ROOT / "tools" / "bench_worker.py")
    worker = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(worker)
    entered: list[str] = []

    class Around:
        def __enter__(self):
            entered.append("fd")

        def __exit__(self, *exc):
            return False

    variants = {"relative": ("relative", ""), "fd": ("fd", ""),
                "bare": ("fd", "PLATFORM_RATES_FD,CASE_RATES_FD")}
    res = worker.task_nodes("ude", "300", variants, block=50, around={"fd": Around})
    assert {r["state"] for r in res.values()} == {"ACTIVE"}
    assert res["fd"]["mac_failures"] == res["bare"]["mac_failures"] == 0
    assert res["fd"]["frames_per_cycle"] - res["bare"]["frames_per_cycle"] == pytest.approx(
        2.0, abs=0.01)
    alone = worker.task_node("ude", "300", "inproc", "1", "relative")
    assert res["relative"]["frames_per_cycle"] == alone["frames_per_cycle"]
    assert entered == ["fd"] * 6  # 300 cycles in blocks of 50
