"""Where a campaign's runs execute: one run is one task in one process.

* ``local`` (default): a dask.distributed LocalCluster on this machine's cores, one worker
  process per core and one thread per worker (a run is pure Python: threads would share
  one GIL), ``distributed.scheduler.allowed-failures`` set to the campaign's
  allowed_failures (a run that kills its worker is retried that often, then raises
  KilledWorker here: a row with status "killed"), Dask's profiler of the workers off (no
  dashboard reads it).
* ``--scheduler tcp://HOST:PORT`` (or ``tls://``): an existing Dask cluster, the same
  tasks; its security from the TLS options given (distributed.Security), else Dask's own
  configuration (``distributed.comm.tls.*``, DASK_DISTRIBUTED__COMM__TLS__* variables). Its
  allowed-failures is the scheduler's own setting. The workers need only this package
  installed in the same environment: each worker's fingerprint (environment.py) is
  compared with the client's before any run and by every task, and a worker that differs
  is refused (ConfigError naming it and the difference).
* ``processes``: plain forked processes, one per run, at most `jobs` at a time; a child
  that dies before it hands back its row (a signal, the OOM killer) is retried up to
  allowed_failures times, then its row is "killed"; an exception the run raises beyond
  runner.execute's own handling is an "error" row, as a Dask task's that errs.

Every worker warms up once, in its start-up and never in a timed run (:func:`warm_up`: the
harness imported, numba imported and the plant's compiled step loaded from its cache, the
wire codec generated and compiled, each profile's wire hash computed): a
Dask worker through a worker plugin (:func:`_worker_plugin`, so a worker that joins or is
restarted later warms up too), the forked processes by inheriting the parent's, warmed up
before the first fork.

Each executor's :meth:`rows` yields finished rows as they come and stops early when
`should_stop()` says so (Ctrl-C): the runs not started are cancelled, those in flight
are abandoned (their workers stopped), the rows already yielded stand.
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from multiprocessing.connection import wait
from typing import Any

from controller.enums import WireProfile
from controller.errors import ConfigError
from controller.wire.codec import Encoder
from controller.wire.wire_hash import identity_key
from plant_emulator.bench.campaign import environment
from plant_emulator.bench.campaign.handout import HandOut, Slots
from plant_emulator.bench.campaign.runner import execute, run_task
from plant_emulator.bench.campaign.seeds import run_seed
from plant_emulator.bench.campaign.spec import Campaign, draw
from plant_emulator.plant import compiled

EXECUTORS = ("local", "processes")
POLL_S = 0.05
"""How often a waiting executor looks at should_stop, s (a finished row wakes it at once;
wall clock: it only decides when a finished row is written, never a run's result)."""
SPARE_TASKS = 1
"""Runs submitted to a Dask cluster beyond one per worker thread. The scheduler binds the
spare to a worker at once (tasks submitted a few at a time are not queued at the scheduler
whatever distributed.scheduler.worker-saturation says: it queues only large groups), so
the worker it lands on starts it without a round trip through this client; the other, if
it frees first, waits for the client's next submit. Left to Dask, the spare went to the
same worker every time (a tie of equal occupancies); it is submitted to the worker
expected to free first (handout.Slots). Without a spare every hand-over is a
round trip through the client (measured: longer gaps between a worker's runs); with it,
the spare's run is chosen a row earlier (part of the order's gain given up)."""
WORK_STEALING = False
STALL_CHECK_S = 5.0
"""After this long without a row, the executor looks for runs placed on a worker that is
gone (DaskExecutor.rows' unpin), s of wall clock."""
CONNECT_TIMEOUT_S = 30.0
"""How long a --scheduler connection and its first worker may take to come, s."""


def failed_row(campaign: Campaign, run_id: int, status: str, error: str) -> dict[str, Any]:
    """The row of a run that produced none itself (its worker died, the task failed)."""
    return {"run_id": run_id, "seed": run_seed(campaign.seed, run_id), "status": status,
            **draw(campaign, run_id), "error": error}


class ProcessExecutor:
    """Forked processes, one per run (see the module)."""

    def __init__(self, campaign: Campaign, jobs: int) -> None:
        self.campaign = campaign
        self.workers = jobs
        warm_up()  # once here: every forked run inherits it
        self._ctx = multiprocessing.get_context("fork")
        self._running: dict[int, tuple[Any, Any]] = {}

    def _start(self, run_id: int) -> None:
        parent, child = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(target=_child, args=(child, self.campaign, run_id),
                                 name=f"campaign-run-{run_id}", daemon=True)
        proc.start()
        child.close()
        self._running[run_id] = (proc, parent)

    def rows(self, run_ids: Sequence[int], should_stop: Callable[[], bool]
             ) -> Iterator[dict[str, Any]]:
        order = HandOut(self.campaign, run_ids)  # longest expected first (handout.py)
        deaths: dict[int, int] = {}
        while len(order) or self._running:
            if should_stop():
                return
            while len(order) and len(self._running) < self.workers:
                self._start(order.next())
            handles = [h for proc, conn in self._running.values() for h in (conn, proc.sentinel)]
            wait(handles, timeout=POLL_S)
            for run_id, (proc, conn) in list(self._running.items()):
                row = None
                if conn.poll():
                    try:
                        row = conn.recv()
                    except (EOFError, OSError):  # closed, or a row its death cut short
                        row = None
                if row is None and proc.is_alive():
                    continue
                proc.join()
                conn.close()
                del self._running[run_id]
                if row is not None:
                    order.done(row)
                    yield row
                    continue
                deaths[run_id] = deaths.get(run_id, 0) + 1
                if deaths[run_id] > self.campaign.allowed_failures:
                    yield failed_row(self.campaign, run_id, "killed",
                                     f"its process died {deaths[run_id]} times (last exit "
                                     f"code {proc.exitcode})")
                else:
                    order.again(run_id)

    def close(self) -> None:
        for proc, conn in self._running.values():
            proc.kill()
            proc.join()
            conn.close()
        self._running.clear()


def _child(conn, campaign: Campaign, run_id: int) -> None:
    """A run's process: the parent owns Ctrl-C (SIGINT ignored here).  An exception that
    execute() does not turn into a row itself is an "error" row, as a Dask task's that
    errs (DaskExecutor.rows), not a death to retry."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        row = execute(campaign, run_id)
    except Exception as exc:  # noqa: BLE001 - handed back as its row, as on Dask
        row = failed_row(campaign, run_id, "error", f"{type(exc).__name__}: {exc}")
    conn.send(row)
    conn.close()


class DaskExecutor:
    """A LocalCluster (address None) or an existing cluster at `address` (see the module)."""

    def __init__(self, campaign: Campaign, jobs: int, address: str | None = None,
                 security: Any = None) -> None:
        import dask
        from distributed import Client, LocalCluster

        self.campaign = campaign
        self.cluster = None
        if address is None:
            # Dask's statistical profiler samples each worker's stack every 10 ms for a
            # dashboard this cluster does not have: ~1 % of a worker's CPU, and its GIL
            with dask.config.set({"distributed.scheduler.allowed-failures":
                                  campaign.allowed_failures,
                                  "distributed.scheduler.work-stealing": WORK_STEALING,
                                  "distributed.worker.profile.enabled": False}):
                self.cluster = LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=True,
                    dashboard_address=None, silence_logs=logging.ERROR,
                )
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(address, security=security, timeout=CONNECT_TIMEOUT_S)
                self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as err:
                raise ConfigError(f"--scheduler {address}: cannot reach a scheduler with "
                                  f"workers there ({type(err).__name__}: {err})") from err
        self.environment = environment.fingerprint()
        self.client.register_plugin(_worker_plugin(), name=WARM_UP_PLUGIN)
        self._check_workers()
        self._threads = self.client.nthreads()  # each worker's address: its threads
        self.workers = sum(self._threads.values())
        self._futures: list[Any] = []

    def _check_workers(self) -> None:
        found = self.client.run(_warm_worker)
        for worker, fp in sorted(found.items()):
            diff = environment.differences(self.environment, fp)
            if diff:
                raise ConfigError(f"worker {worker} refused: its environment differs from "
                                  f"this client's ({'; '.join(diff)})")

    def rows(self, run_ids: Sequence[int], should_stop: Callable[[], bool]
             ) -> Iterator[dict[str, Any]]:
        from distributed import as_completed
        from distributed.scheduler import KilledWorker

        # handed out as rows come, longest expected first (handout.py): a run per worker
        # thread and SPARE_TASKS more (see there), a new one submitted as each row comes
        order = HandOut(self.campaign, run_ids)
        slots = Slots(self._threads)
        prefix = f"campaign-{self.campaign.hash[:12]}-run-"
        done = as_completed()
        run_of: dict[str, tuple[int, str | None]] = {}

        def submit(run_id: int | None = None, tries: int = 0) -> None:
            if run_id is None:
                run_id = order.next()
                addr = slots.place(run_id, order.expected_s(run_id), time.perf_counter())
            else:  # again, anywhere: the worker it was placed on is gone
                addr = None
            key = f"{prefix}{run_id}" + (f"-again-{tries}" if tries else "")
            f = self.client.submit(run_task, run_id, campaign=self.campaign,
                                   environment=self.environment, key=key,
                                   pure=False, workers=None if addr is None else [addr],
                                   allow_other_workers=addr is not None)
            run_of[f.key] = (run_id, addr)
            self._futures.append(f)
            done.add(f)

        def unpin(stalled: dict[int, int]) -> None:
            """A loose restriction does not save a run whose worker died: the scheduler
            leaves it "no-worker" for ever (valid_workers ignores loose restrictions once
            a worker joins), and so a finished run whose row was lost with its worker.
            Such runs are cancelled and submitted again, unrestricted."""
            threads = self.client.nthreads()
            for f in list(self._futures):
                run_id, addr = run_of.get(f.key, (None, None))
                if run_id is None or addr is None or addr in threads or f.status == "error":
                    continue  # (an erred run is a row already: KilledWorker, an exception)
                run_of.pop(f.key)
                self._futures.remove(f)
                f.cancel()
                stalled[run_id] = stalled.get(run_id, 0) + 1
                submit(run_id, stalled[run_id])
            slots.update(threads)

        for _ in range(min(len(order), self.workers + SPARE_TASKS)):
            submit()
        stalled: dict[int, int] = {}
        idle_since = time.monotonic()
        while not done.is_empty():
            if should_stop():
                return
            batch = done.next_batch(block=False)
            if not batch:
                _wait_ready(done, POLL_S)
                if time.monotonic() - idle_since > STALL_CHECK_S:
                    unpin(stalled)  # wall clock: it never changes what a run computes
                    idle_since = time.monotonic()
                continue
            idle_since = time.monotonic()
            for f in batch:
                if f.key not in run_of:
                    continue  # cancelled by unpin and submitted again
                run_id, addr = run_of.pop(f.key)
                if f.status == "finished":
                    try:
                        row = f.result(timeout=STALL_CHECK_S)
                    except TimeoutError:  # its row lost with its worker: unpin
                        run_of[f.key] = (run_id, addr)
                        unpin(stalled)
                        if f.key in run_of:  # its worker is there: a slow fetch, again
                            done.add(f)
                        continue
                    slots.finished(addr, run_id, time.perf_counter())
                    order.done(row)
                else:
                    slots.finished(addr, run_id, time.perf_counter())
                    exc = f.exception()
                    if isinstance(exc, environment.EnvironmentMismatch):
                        raise ConfigError(f"run {run_id}: {exc}")
                    status = "killed" if isinstance(exc, KilledWorker) else "error"
                    row = failed_row(self.campaign, run_id, status,
                                     f"{type(exc).__name__}: {exc}")
                    self._threads = self.client.nthreads()  # a worker may have been replaced
                    slots.update(self._threads)
                f.release()
                self._futures.remove(f)
                if len(order):
                    submit()
                yield row

    def close(self) -> None:
        if self._futures:
            self.client.cancel(self._futures)
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _wait_ready(done: Any, timeout_s: float) -> None:
    """Until `done` (a distributed.as_completed) has a finished future or `timeout_s` has
    passed: woken by the future's arrival (as_completed notifies its thread_condition), so
    a row is taken when it comes, not up to a poll period later (the campaign's last row:
    its wall); the timeout keeps should_stop looked at. A time.sleep where that condition is
    not there (another distributed)."""
    cond = getattr(done, "thread_condition", None)
    if cond is None:
        time.sleep(timeout_s)
        return
    with cond:
        cond.wait_for(done.has_ready, timeout=timeout_s)


def warm_up() -> None:
    """What every run of a process needs once, done before the first: the harness imported
    (runner imports it), numba imported and the plant's compiled step loaded (or compiled
    into numba's cache by the first process after an install), the wire codec's per-message
    functions generated and compiled (~75 ms, a third of a smoke run's own cost: without it
    each worker's first run pays it), each wire profile's hash (the IDENTITY frames') and
    the fingerprint computed. All are cached per process, so the runs compute the same."""
    compiled.enable()
    Encoder()
    for profile in WireProfile:
        identity_key(profile)
    environment.fingerprint()


WARM_UP_PLUGIN = "gimbal-hil-campaign-warm-up"
"""The worker plugin's name: registering it again (another campaign on the same cluster)
replaces it, and a worker that has it warms up once."""


def _worker_plugin():
    """A distributed.WorkerPlugin whose setup() runs warm_up() on each worker, those there
    now and those that join later (a worker restarted after a run killed it)."""
    from distributed import WorkerPlugin

    class WarmUp(WorkerPlugin):
        idempotent = True

        def setup(self, worker) -> None:
            warm_up()

    return WarmUp()


def _warm_worker() -> dict[str, str]:
    """On a worker: warm_up() (already done by the plugin: a no-op then), and the worker's
    fingerprint."""
    warm_up()
    return environment.fingerprint()


def security_from(ca_file: str | None, cert: str | None, key: str | None) -> Any:
    """A distributed.Security from the TLS options (None: Dask's own configuration)."""
    if ca_file is None and cert is None and key is None:
        return None
    from distributed.security import Security

    return Security(tls_ca_file=ca_file, tls_client_cert=cert, tls_client_key=key,
                    require_encryption=True)


def open_executor(campaign: Campaign, kind: str, jobs: int, scheduler: str | None,
                  security: Any = None):
    """The executor for the command line's choice."""
    if scheduler is not None:
        return DaskExecutor(campaign, jobs, scheduler, security)
    if kind == "processes":
        return ProcessExecutor(campaign, jobs)
    return DaskExecutor(campaign, jobs)
