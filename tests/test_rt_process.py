"""Stop signals as requests (controller.deploy.rt_process.StopRequest) and the loops that poll
them."""

from __future__ import annotations

import itertools
import json
import signal
import subprocess
import sys
import time

import can
import pytest

from controller.deploy.rt_process import StopRequest, Terminated
from controller.enums import Design, LifecycleState
from controller.laws.model import ZERO3
from controller.wire.codec import Decoder, Rejection
from controller.wire.samples import TorqueCommand
from plant_emulator.bench.harness import run_hil


@pytest.fixture
def default_stop_signals():
    """SIGINT and SIGTERM as a foreground process starts with them (Python's default
    handlers), whatever an earlier test in this process left; restored after."""
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    yield
    for s, handler in before.items():
        signal.signal(s, handler)


def test_signals_raise_outside_deferred_and_are_only_recorded_inside(default_stop_signals):
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    stop = StopRequest()
    with stop.installed():
        with pytest.raises(Terminated) as err:  # set-up, pure computation: stop at once
            # raise_signal: to this (main) thread; os.kill(getpid()) may be taken by any
            # thread an earlier test left running, and the handler then runs too late
            signal.raise_signal(signal.SIGINT)
        assert err.value.code == 128 + signal.SIGINT and err.value.signal_name == "SIGINT"
    stop = StopRequest()
    with stop.installed(), stop.deferred() as requested:
        assert not requested()
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGINT)  # a second one cannot cut the shutdown short
        assert requested() and stop.signum == signal.SIGTERM
    with pytest.raises(Terminated) as err:
        stop.raise_if_requested()
    assert err.value.code == 128 + signal.SIGTERM
    assert {s: signal.getsignal(s) for s in before} == before


def test_an_ignored_signal_stays_ignored():
    """A background job (`cmd &` in a script) starts with SIGINT ignored: keep it so."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with StopRequest().installed():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    finally:
        signal.signal(signal.SIGINT, previous)


def test_should_stop_ends_the_run_cleanly_with_zero_torque(paper):
    calls = itertools.count()
    result = run_hil(paper, Design.UDE, cycles=500, should_stop=lambda: next(calls) >= 120)
    assert result.controller.stopped and result.controller.cycles == 120
    assert result.final_state is LifecycleState.ACTIVE
    decoder, torques = Decoder(), []
    for msg in result.frames:
        r = decoder.decode(msg)
        if not isinstance(r, Rejection) and isinstance(r.sample, TorqueCommand):
            torques.append(r.sample.torque_nm)
    assert len(torques) == 121  # cycles 0..119 and the shutdown cycle
    assert torques[119] != ZERO3 and torques[120] == ZERO3


def test_sigterm_stops_a_controller_waiting_for_an_absent_peer(tmp_path):
    """Lockstep, no emulator, --lockstep-wait 60: each cycle would wait a minute for
    feedback (INIT: the peer may still be starting); SIGTERM must still end the run
    within 0.1 s of polling, with its zero-torque shutdown cycle, exit 143."""
    log = tmp_path / "c.log"
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "controller.cli", "run", "--config", "emulator", "--lockstep",
            "-i", "virtual", "-c", "nobody-here",
            "--lockstep-wait", "60", "--duration", "10", "--log", str(log), "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while not _catches_sigterm(proc.pid):  # its StopRequest handler is installed
            assert proc.poll() is None and time.monotonic() < deadline, "never ready"
            time.sleep(0.05)
        time.sleep(0.5)  # most likely in cycle 0's wait by now (either way it must stop)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)  # far less than the 60 s wait
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "stopped by SIGTERM after" in err and "Traceback" not in err
    frames = [m.arbitration_id for m in can.LogReader(str(log))]
    # the shutdown cycle: SYNC, zero TORQUE_CMD, then the final CTRL_STATUS
    assert frames[-3:] == [0x080, 0x100, 0x240]
    assert frames.count(0x080) <= 2  # cycle 0 at most (its wait cut short), then shutdown
    summary = json.loads(out)
    assert summary["state"] == "INIT" and summary["cycles"] <= 1


def _catches_sigterm(pid: int) -> bool:
    """Whether the process has a handler for SIGTERM (Linux: SigCgt in /proc/PID/status)."""
    try:
        status = open(f"/proc/{pid}/status").read()
    except OSError:
        return False
    mask = next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt"))
    caught = int(mask, 16)
    return bool(caught >> (signal.SIGTERM - 1) & 1)
