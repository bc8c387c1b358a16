"""Recording: every run logs all traffic with python-can's writers (format by extension),
lockstep logs are identical byte for byte, the formats are standard (python-can's
LogReader, `cantools decode`), and a log survives SIGTERM (complete) and a crash (all but
the last cycle)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import can
import pytest

from controller import cli as controller_cli
from controller.enums import Design
from controller.spec.scenario import load_scenario
from controller.wire.specs import OPERATOR_AUTH, OPERATOR_SETPOINT, load_database
from plant_emulator.bench.harness import run_hil
from plant_emulator.log_io import read_log
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode
from plant_emulator.replay import ReplayOptions, replay_controller, split_cycles

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
FORMATS = (".asc", ".blf", ".log", ".csv", ".trc")


@pytest.fixture(scope="module")
def short():
    return replace(load_scenario("paper"), duration_s=0.05)


@pytest.mark.parametrize("suffix", FORMATS)
def test_every_format_is_read_back_by_python_can(tmp_path, short, suffix):
    path = tmp_path / f"run{suffix}"
    result = run_hil(short, Design.UDE, log_path=path)
    back = list(can.LogReader(str(path)))
    assert len(back) == len(result.frames) > 250
    for a, b in zip(result.frames, back, strict=True):
        assert (a.arbitration_id, bytes(a.data), a.dlc) == (b.arbitration_id, bytes(b.data), b.dlc)
        assert b.timestamp == pytest.approx(a.timestamp, abs=2e-6)
    # and the replay reproduces it
    log = read_log(path, strict=True)
    assert replay_controller(log, ReplayOptions(short)).identical


def test_mf4_when_asammdf_is_installed(tmp_path, short):
    pytest.importorskip("asammdf")  # optional (python-can[mf4]): it adds ~0.6 s to `import can`
    path = tmp_path / "run.mf4"
    result = run_hil(short, Design.PD, log_path=path)
    assert len(list(can.LogReader(str(path)))) == len(result.frames)


def test_mf4_without_asammdf_is_a_clear_cli_error(tmp_path):
    """Where asammdf is not installed (hidden here, if it is, by a None in
    sys.modules, which makes every `import asammdf` fail), .mf4 is a clear error."""
    hide = (
        "import sys; sys.modules['asammdf'] = None; "
        "from plant_emulator.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    args = ["run", "--duration", "0.01", "--log", str(tmp_path / "x.mf4")]
    proc = subprocess.run(
        [sys.executable, "-c", hide, *args], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2, proc.stderr
    assert "needs asammdf" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("suffix", [".asc", ".log", ".csv", ".blf"])
def test_lockstep_logs_are_identical_byte_for_byte(tmp_path, short, suffix):
    a, b = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
    run_hil(short, Design.FL, log_path=a)
    run_hil(short, Design.FL, log_path=b)
    assert a.read_bytes() == b.read_bytes()


def test_candump_log_is_decoded_by_cantools(tmp_path, short):
    path = tmp_path / "run.log"
    result = run_hil(short, Design.UDE, log_path=path)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "cantools",
            "decode",
            "--single-line",
            str(ROOT / "dbc" / "gimbal.dbc"),
        ],
        stdin=path.open(),
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    lines = proc.stdout.splitlines()
    assert len(lines) == len(result.frames)
    names = {m.name for m in load_database().messages}
    decoded = [line.split(" :: ", 1)[1].split("(", 1)[0] for line in lines]
    assert set(decoded) <= names and "TORQUE_CMD" in decoded and "UDE_TELEMETRY" in decoded
    torque = next(line for line in lines if "TORQUE_CMD(" in line)
    assert "TorquePhi:" in torque and "N.m" in torque


def _wait_for_frames(path: Path, proc: subprocess.Popen, min_bytes: int, timeout_s: float):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"the run ended early: {proc.communicate()}")
        if path.exists() and path.stat().st_size >= min_bytes:
            return
        time.sleep(0.05)
    pytest.fail(f"no log data in {path} after {timeout_s} s")


@pytest.mark.wallclock
def test_sigterm_leaves_a_complete_readable_log(tmp_path):
    path = tmp_path / "rt.asc"
    proc = subprocess.Popen(
        [str(BIN / "gimbal-hil"), "run", "--realtime", "--duration", "5", "--log", str(path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for_frames(path, proc, 20_000, 20.0)
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "terminated" in err
    assert path.read_text().endswith("End TriggerBlock\n")
    log = read_log(path, strict=True)
    assert len(list(can.LogReader(str(path)))) == log.total_frames
    cycles = split_cycles(log.frames, 0.001).cycles
    assert cycles[-1].k > 200  # frames up to the kill, > 0.2 s of run time
    assert cycles[-1].looks_like_shutdown  # the zero-torque shutdown cycle is in the log


def test_crash_loses_at_most_the_last_cycle(tmp_path):
    """SIGKILL (no cleanup at all) in the middle of a lockstep run."""
    path = tmp_path / "crash.log"
    proc = subprocess.Popen(
        [str(BIN / "gimbal-hil"), "run", "--duration", "30", "--log", str(path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        _wait_for_frames(path, proc, 50_000, 20.0)
        sizes = {path.stat().st_size}
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            sizes.add(path.stat().st_size)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    log = read_log(path)  # a cut last line would be reported, not raised
    # flushed between frames, once per cycle: the file ends with a whole line
    assert not any("incomplete last line" in w for w in log.warnings), log.warnings
    cycles = split_cycles(log.frames, 0.001).cycles
    assert len(cycles) > 50
    assert all(c.complete for c in cycles[:-1])  # only the last cycle may be partial
    assert os.path.getsize(path) > 50_000
    # the file grows cycle by cycle (a few hundred bytes), not in 8 KiB buffer chunks; the
    # lockstep run now does several cycles per 0.2 ms, faster than a poller on a loaded
    # 2-core machine samples the size, so a step may span a few cycles, never a buffer
    steps = sorted(b - a for a, b in zip(sorted(sizes), sorted(sizes)[1:], strict=False))
    assert steps and steps[0] < 8192 and steps[0] % 8192, steps[:5]


def test_gimbal_controller_logs_a_replayable_run(tmp_path, monkeypatch):
    """`gimbal-controller --arm --log` (no operator frame on the bus) against an emulator
    thread on a virtual bus: the log replays exactly (the replay arms at the first cycle)."""
    channel = f"test-record-ctrl-{os.getpid()}"
    scenario = load_scenario("paper")
    emu_bus = can.Bus(interface="virtual", channel=channel)
    emu = EmulatorNode(
        emu_bus,
        scenario,
        EmulatorConfig(
            period_s=scenario.sample_period_s, torque_limit_nm=scenario.control.torque_limit_nm
        ),
    )
    thread = threading.Thread(target=emu.serve, args=(1.0,), daemon=True)
    thread.start()
    path = tmp_path / "ctrl.asc"
    previous = signal.getsignal(signal.SIGTERM)
    try:
        rc = controller_cli.main(
            [
                "run",
                "--config",
                "emulator",
                "--lockstep",
                "-i",
                "virtual",
                "-c",
                channel,
                "--design",
                "fl",
                "--arm",
                "--duration",
                "0.1",
                "--log",
                str(path),
            ]
        )
    finally:
        signal.signal(signal.SIGTERM, previous)
        thread.join(timeout=5)
        emu_bus.shutdown()
    assert rc == 0
    log = read_log(path, strict=True)
    assert log.count(OPERATOR_AUTH) == 0 and log.count(OPERATOR_SETPOINT) == 0
    result = replay_controller(log, ReplayOptions(scenario))
    assert result.identical, [d.describe() for d in result.comparison.divergences[:5]]
    assert result.design is Design.FL
    assert any("armed at cycle 0" in n for n in result.notes)
