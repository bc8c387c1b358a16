"""`gimbal-hil campaign run campaigns/smoke.toml` gives the same rows, sorted by run id (wall
time and worker aside), on a LocalCluster, on a `--scheduler` of separately started `dask
scheduler` / `dask worker` processes, and with plain processes: the determinism contract
across executors, through the command line as a user runs it."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from plant_emulator.bench.campaign.results import NOT_RESULTS, read_results

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "campaigns" / "smoke.toml"
BIN = Path(sys.executable).parent

pytestmark = pytest.mark.slow
RUNS = 4
"""The first half of smoke.toml's 8 runs (a design of each kind and its fault run among
them): the default suite stays short on two shared cores."""


def _campaign(out: Path, *extra: str) -> subprocess.CompletedProcess:
    p = subprocess.run([str(BIN / "gimbal-hil"), "campaign", "run", str(SMOKE), "--out",
                        str(out), "--jobs", "2", "--limit", str(RUNS), "-q", *extra],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert p.returncode == 0, p.stderr
    return p


def _rows(out: Path) -> list[dict]:
    table = read_results(out)
    assert table is not None
    return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v)
             for k, v in r.items() if k not in NOT_RESULTS} for r in table.to_pylist()]


@contextlib.contextmanager
def _cluster(tmp_path: Path, scheduler_env: dict[str, str] | None = None):
    """A scheduler and a worker process of two single-threaded workers, started as a user
    would (the `dask` command; `scheduler_env`: the scheduler's Dask settings), stopped
    after; yields the scheduler's address."""
    info = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(info)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env={**os.environ, **(scheduler_env or {})})]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(info.read_text())["address"]
        procs.append(subprocess.Popen([str(BIN / "dask"), "worker", "--scheduler-file",
                                       str(info), "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def dask_cluster(tmp_path):
    with _cluster(tmp_path) as address:
        yield address


def test_smoke_rows_are_identical_on_every_executor(tmp_path, dask_cluster):
    local = _campaign(tmp_path / "local")
    _campaign(tmp_path / "processes", "--executor", "processes")
    _campaign(tmp_path / "scheduler", "--scheduler", dask_cluster)
    rows = _rows(tmp_path / "local")
    assert [r["run_id"] for r in rows] == list(range(RUNS))
    assert _rows(tmp_path / "processes") == rows
    assert _rows(tmp_path / "scheduler") == rows
    # the rows are real runs: every status a verdict, the fault run stopped safely
    assert {r["status"] for r in rows} <= {"pass", "fail"}
    stopped = [r for r in rows if r["faults"] == "psi_feedback_lost"]
    assert stopped and all(r["fault_bits"] == 1 and r["time_to_safe_stop_s"] <= 0.010
                           for r in stopped)
    assert all(r["cycles"] == 2000 for r in rows)
    # the workers differ (the columns named as such), the results do not
    workers = {r["worker"] for r in read_results(tmp_path / "scheduler").to_pylist()}
    assert len(workers) >= 1 and all(":" in w for w in workers)
    assert "pass rate" in local.stdout and "Clopper-Pearson" in local.stdout
    assert (tmp_path / "local" / "worst").is_dir()
    assert "NOT REPRODUCED" not in local.stdout


def _on_run(run_id: int, act):
    """A Dask worker plugin: on every worker (the restarted ones too) the campaign's run
    `run_id` calls `act(run_id)` before it runs (which may not return)."""
    from distributed import WorkerPlugin

    class OnRun(WorkerPlugin):
        idempotent = True

        def setup(self, worker) -> None:
            from plant_emulator.bench.campaign import runner

            real = runner.execute

            def wrapped(c, i, **kw):
                if i == run_id:
                    act(i)
                return real(c, i, **kw)

            runner.execute = wrapped

    return OnRun()


def _dies_on_run(run_id: int, calls: str):
    """Run `run_id` kills its worker process, after noting the try in `calls`."""
    def dies(i: int) -> None:
        with open(calls, "a") as fh:
            fh.write(f"{i}\n")
        os.kill(os.getpid(), signal.SIGKILL)

    return _on_run(run_id, dies)


def test_a_run_that_kills_its_dask_worker_is_a_killed_row_after_allowed_failures(tmp_path):
    """On a Dask cluster the scheduler's allowed-failures (its own setting, 1 here) ends the
    retries of a run that kills its worker: KilledWorker, a "killed" row; the other runs
    are rows of their own, on the restarted workers."""
    from distributed import Client

    from plant_emulator.bench.campaign.drive import run_campaign
    from plant_emulator.bench.campaign.spec import draw, load_campaign

    campaign = load_campaign(SMOKE)
    calls = tmp_path / "calls"
    env = {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "1"}
    with _cluster(tmp_path, env) as address:
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
            client.register_plugin(_dies_on_run(1, str(calls)), name="dies-on-run-1")
        run_campaign(campaign, tmp_path / "out", scheduler=address, limit=3)
    rows = {r["run_id"]: r for r in read_results(tmp_path / "out").to_pylist()}
    assert sorted(rows) == [0, 1, 2]
    assert rows[1]["status"] == "killed" and "KilledWorker" in rows[1]["error"], rows[1]
    assert calls.read_text().split() == ["1", "1"]  # the first try and one retry
    assert rows[0]["status"] in ("pass", "fail") and rows[2]["status"] in ("pass", "fail")
    assert rows[1]["design"] == draw(campaign, 1)["design"]


def _raises_on_run(run_id: int):
    """Run `run_id` raises an exception that the run's own handling (runner.execute: the
    plant's and the controller's errors) does not catch, so that its task errs on the
    worker."""
    def raises(i: int) -> None:
        raise KeyError(f"no such gain for run {i}")

    return _on_run(run_id, raises)


def test_a_run_whose_task_errs_on_dask_is_an_error_row_and_the_others_go_on(tmp_path):
    """A task that raises on its Dask worker (not a death: the worker lives on) is an
    "error" row naming the exception; the campaign does not wait on it, and
    the other runs are rows of their own."""
    from distributed import Client

    from plant_emulator.bench.campaign.drive import run_campaign
    from plant_emulator.bench.campaign.spec import draw, load_campaign

    campaign = load_campaign(SMOKE)
    with _cluster(tmp_path) as address:
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
            client.register_plugin(_raises_on_run(1), name="raises-on-run-1")
        run_campaign(campaign, tmp_path / "out", scheduler=address, limit=3)
    rows = {r["run_id"]: r for r in read_results(tmp_path / "out").to_pylist()}
    assert sorted(rows) == [0, 1, 2]
    assert rows[1]["status"] == "error", rows[1]
    assert rows[1]["error"] == "KeyError: 'no such gain for run 1'", rows[1]
    assert rows[1]["design"] == draw(campaign, 1)["design"]
    assert rows[0]["status"] in ("pass", "fail") and rows[2]["status"] in ("pass", "fail")
