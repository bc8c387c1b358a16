"""The vehicle path end to end: the unit's hardening as systemd scores it, the exit codes,
a bus not ready at start, journald priorities, and the documented key set-up as a
non-root service user."""

from __future__ import annotations

import ctypes
import errno
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import uuid
from pathlib import Path

import pytest
from test_packaging import INSTALLED, ROOT, UNIT, _settings  # the unit, read once

from controller.cli import EXIT_BUS, EXIT_CHECK_FAILED, EXIT_CONFIG, EXIT_FAULT, EXIT_OK
from controller.cli import main as controller_main
from controller.cli.run import exit_code
from controller.deploy import bus_ready
from controller.deploy.bus_ready import (
    MAX_RETRY_S,
    BusNotReady,
    retry_delay_s,
    socketcan_not_ready,
    wait_for_bus,
)
from controller.deploy.config import load_config
from controller.deploy.journal import (
    SD_DEBUG,
    SD_ERR,
    SD_INFO,
    SD_WARNING,
    priority_of,
    stderr_is_journal,
)
from controller.deploy.rt_setup import restore_gc
from controller.errors import BusError, ConfigError
from controller.resources import config_path
from controller.wire.secoc import key_check_value

EXPOSURE_MAX = 3.0  # issue 20's target for `systemd-analyze security`
EXE = Path(sys.executable).parent / "gimbal-controller"


def _analyze() -> str:
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze not installed (apt-get install systemd)")
    return analyze


def _unit_here(tmp_path: Path) -> Path:
    """The unit with ExecStart= at this checkout's entry point (verify checks it exists)."""
    if not EXE.exists():
        pytest.skip(f"{EXE} not installed (make venv)")
    unit = tmp_path / UNIT.name
    unit.write_text(UNIT.read_text().replace(INSTALLED, str(EXE)))
    return unit


# ------------------------------------------------------------------------------ the unit


def test_unit_exposure_is_at_most_3(tmp_path):
    analyze = _analyze()
    unit = _unit_here(tmp_path)
    res = subprocess.run([analyze, "security", "--offline=yes", "--no-pager", str(unit)],
                         capture_output=True, text=True, timeout=60)
    out = res.stdout + res.stderr
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+) (\w+)", out)
    assert m, out
    exposure = float(m.group(1))
    assert exposure <= EXPOSURE_MAX, out


def test_unit_holds_no_capability_and_keeps_realtime():
    """SCHED_FIFO and mlockall come from the rlimits, so no capability is needed; the
    sandbox must not take away what [realtime] and SocketCAN use."""
    s = _settings()
    assert s["CapabilityBoundingSet"] == [""] and s["AmbientCapabilities"] == [""]
    assert s["RestrictRealtime"] == ["no"]  # SCHED_FIFO
    assert "AF_CAN" in s["RestrictAddressFamilies"][0].split()
    assert "PrivateNetwork" not in s  # SocketCAN lives in the host's network namespace
    denied = [v for v in s["SystemCallFilter"] if v.startswith("~")]
    assert not any("@resources" in v for v in denied)  # sched_setscheduler, mlockall


def test_unit_documentation_is_a_file_the_wheel_installs():
    """Documentation= names the page that pyproject's data-files put into the venv."""
    (doc,) = _settings()["Documentation"]
    data_files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "data-files"]
    venv = str(Path(INSTALLED).parents[1])
    installed = {f"file://{venv}/{target}/{Path(src).name}"
                 for target, sources in data_files.items() for src in sources}
    assert doc in installed, (doc, installed)
    for sources in data_files.values():
        for src in sources:
            assert (ROOT / src).is_file(), src


PR_SET_MDWE = 65  # prctl(2), Linux >= 6.3
PR_MDWE_REFUSE_EXEC_GAIN = 1


@pytest.mark.wallclock
def test_the_controller_runs_under_memory_deny_write_execute():
    """MemoryDenyWriteExecute=yes: CPython, numpy, cryptography and the check's child
    processes must live without writable-and-executable memory. The kernel's own MDWE
    (the same refusal of W+X mappings) is set in the child before it execs the CLI."""
    libc = ctypes.CDLL(None, use_errno=True)
    probe = os.fork()
    if probe == 0:  # can this kernel do it at all?
        os._exit(0 if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) == 0 else 1)
    _, status = os.waitpid(probe, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        pytest.skip("this kernel has no prctl(PR_SET_MDWE) (Linux >= 6.3)")

    def mdwe() -> None:
        if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) != 0:
            os._exit(99)

    res = subprocess.run([str(EXE), "check", "--config", "emulator", "--offline"],
                         preexec_fn=mdwe, capture_output=True, text=True, timeout=120)
    assert res.returncode == EXIT_OK, res.stdout + res.stderr
    assert "check: PASS" in res.stdout
    # and it is really refused there: a W+X mapping fails in such a child
    code = ("import mmap, sys\n"
            "try:\n mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)\n"
            "except OSError:\n sys.exit(7)\n")
    res = subprocess.run([sys.executable, "-c", code], preexec_fn=mdwe, timeout=60)
    assert res.returncode == 7


# ----------------------------------------------------------------------------- exit codes


def test_exit_codes_are_distinct_and_in_the_help(capsys):
    codes = [EXIT_OK, EXIT_CONFIG, EXIT_CHECK_FAILED, EXIT_BUS, EXIT_FAULT]
    assert len(set(codes)) == len(codes) and EXIT_CONFIG == 2
    assert exit_code("FAULT", None) == EXIT_FAULT
    assert exit_code("READY", None) == exit_code("ACTIVE", None) == EXIT_OK
    assert exit_code("INIT", None) == EXIT_BUS  # no drive answered in the whole run
    assert exit_code("FAULT", 15) == 143  # a requested stop says so, whatever the state
    with pytest.raises(SystemExit):
        controller_main(["--help"])
    out = capsys.readouterr().out
    for code in (EXIT_CONFIG, EXIT_BUS, EXIT_FAULT):
        assert re.search(rf"^  {code} ", out, re.M), out
    assert _settings()["RestartPreventExitStatus"] == [str(EXIT_CONFIG)]


@pytest.mark.wallclock
def test_a_run_that_ends_in_fault_exits_5(capsys):
    """Lockstep against the emulator, whose drives fall silent after cycle 40: the loop
    holds max_hold_cycles, then FEEDBACK_TIMEOUT; the run's end in FAULT is exit 5, not 0."""
    import threading

    import can

    from controller.spec.scenario import load_scenario
    from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

    channel = f"test-fault-exit-{uuid.uuid4().hex[:8]}"
    scenario = load_scenario("paper")
    emu_bus = can.Bus(interface="virtual", channel=channel)
    emu = EmulatorNode(emu_bus, scenario, EmulatorConfig(
        period_s=0.001, torque_limit_nm=scenario.control.torque_limit_nm,
        silence_after_cycle=40))
    thread = threading.Thread(target=emu.serve, args=(1.0,), daemon=True)
    thread.start()
    try:
        rc = controller_main(["run", "--config", "emulator", "-c", channel, "--lockstep",
                              "--lockstep-wait", "0.005", "--duration", "0.08", "--json"])
    finally:
        restore_gc()
        thread.join(timeout=5)
        emu_bus.shutdown()
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["state"] == "FAULT" and summary["fault_bits"] & 0x01, summary
    assert rc == EXIT_FAULT


# ------------------------------------------------------------------ a bus not ready at start


def test_retry_delays_double_up_to_the_cap():
    delays = [retry_delay_s(n) for n in range(1, 10)]
    assert delays[:5] == pytest.approx([0.1, 0.2, 0.4, 0.8, 1.6])
    assert delays[5:] == [MAX_RETRY_S] * 4
    with pytest.raises(ValueError):
        retry_delay_s(0)


class VirtualClock:
    def __init__(self) -> None:
        self.now_s = 0.0
        self.sleeps: list[float] = []

    def monotonic(self) -> float:
        return self.now_s

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.now_s += s


def test_a_late_bus_is_waited_for_with_a_line_per_attempt():
    clock = VirtualClock()
    ready_at_s = 1.0
    attempts = []

    def open_once(_cfg):
        if clock.now_s < ready_at_s:
            raise BusNotReady("no network interface can0")
        return "bus", ["opened"]

    got = wait_for_bus(None, 30.0, on_attempt=attempts.append, open_once=open_once,
                       sleep=clock.sleep, monotonic=clock.monotonic)
    assert got == ("bus", ["opened"])
    assert clock.sleeps == pytest.approx([0.1, 0.2, 0.4, 0.8])  # 1.5 s: ready at 1.0
    assert [a.number for a in attempts] == [1, 2, 3, 4]
    assert all(a.reason == "no network interface can0" for a in attempts)


def test_the_wait_is_bounded_in_total_then_a_bus_error():
    clock = VirtualClock()
    attempts = []

    def never(_cfg):
        raise BusNotReady("can0 is down (operstate down)")

    with pytest.raises(BusError, match=r"bus not ready after \d+ attempt\(s\) in 5\.0 s "
                                       r"\(watchdogs.bus_ready_timeout_s = 5\).*can0 is down"):
        wait_for_bus(None, 5.0, on_attempt=attempts.append, open_once=never,
                     sleep=clock.sleep, monotonic=clock.monotonic)
    assert clock.now_s == pytest.approx(5.0)  # the last wait is cut to the bound
    assert attempts[-1].retry_in_s is None and attempts[0].retry_in_s == pytest.approx(0.1)


@pytest.mark.parametrize("err", [ConfigError("bus.bitrate_bit_s: can0 runs at 500000"),
                                 BusError("cannot open CAN bus: no such interface 'x'")])
def test_what_time_cannot_cure_is_not_retried(err):
    clock = VirtualClock()

    def fails(_cfg):
        raise err

    with pytest.raises(type(err)):
        wait_for_bus(None, 30.0, on_attempt=lambda a: None, open_once=fails,
                     sleep=clock.sleep, monotonic=clock.monotonic)
    assert clock.sleeps == []


def test_socketcan_readiness_from_sysfs(tmp_path):
    assert "no network interface can0" in socketcan_not_ready("can0", tmp_path)
    (tmp_path / "can0").mkdir()
    (tmp_path / "can0" / "operstate").write_text("down\n")
    assert "can0 is down" in socketcan_not_ready("can0", tmp_path)
    (tmp_path / "can0" / "operstate").write_text("up\n")
    assert socketcan_not_ready("can0", tmp_path) is None
    (tmp_path / "can0" / "operstate").write_text("unknown\n")  # a vcan that is up
    assert socketcan_not_ready("can0", tmp_path) is None


def test_an_open_failure_is_not_ready_only_for_a_device_not_there(monkeypatch):
    import controller.wire.bus as wire_bus

    cfg = load_config("emulator")[1].bus

    def failing(errnum):
        def open_configured_bus(_cfg):
            raise BusError("cannot open") from OSError(errnum, os.strerror(errnum))
        return open_configured_bus

    monkeypatch.setattr(wire_bus, "open_configured_bus", failing(errno.ENODEV))
    with pytest.raises(BusNotReady):
        bus_ready.open_bus_once(cfg)
    monkeypatch.setattr(wire_bus, "open_configured_bus", failing(errno.EACCES))
    with pytest.raises(BusError) as caught:
        bus_ready.open_bus_once(cfg)
    assert not isinstance(caught.value, BusNotReady)


def _run_without_bus(timeout_s: float, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(EXE), "run", "--config", "emulator", "-i", "socketcan", "-c", "nosuchcan9",
         "--set", f"watchdogs.bus_ready_timeout_s={timeout_s}"],
        capture_output=True, text=True, timeout=60, **kw)


@pytest.mark.wallclock
def test_run_waits_for_an_absent_interface_then_exits_4():
    res = _run_without_bus(0.5)
    assert res.returncode == EXIT_BUS, res.stderr
    waits = re.findall(r"event=bus_wait attempt=(\d+) .*retry_in_s=(\S+)", res.stderr)
    assert [int(n) for n, _ in waits] == list(range(1, len(waits) + 1)) and len(waits) >= 3
    assert waits[-1][1] == "none" and float(waits[0][1]) == pytest.approx(0.1)
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("gimbal-controller: error: bus not ready after"), last
    assert "nosuchcan9" in last


# ------------------------------------------------------------------------------ journald


def test_levels_map_to_syslog_priorities():
    import logging

    assert [priority_of(v) for v in (logging.DEBUG, logging.INFO, logging.WARNING,
                                     logging.ERROR)] == [SD_DEBUG, SD_INFO, SD_WARNING, SD_ERR]
    assert priority_of(logging.CRITICAL) == 2 and priority_of(logging.INFO + 5) == SD_INFO


@pytest.mark.wallclock
def test_under_the_journal_every_line_carries_its_priority(tmp_path):
    """stderr is the stream $JOURNAL_STREAM names: <6> info, <4> the bus waits, <3> the
    one-line error; a stderr that is not that stream gets plain lines."""
    err_path = tmp_path / "stderr"
    with err_path.open("w") as err:
        st = os.fstat(err.fileno())
        env = dict(os.environ, JOURNAL_STREAM=f"{st.st_dev}:{st.st_ino}")
        res = subprocess.run(
            [str(EXE), "run", "--config", "emulator", "-i", "socketcan", "-c", "nosuchcan9",
             "--set", "watchdogs.bus_ready_timeout_s=0.2"],
            stdout=subprocess.PIPE, stderr=err, env=env, text=True, timeout=60)
        assert stderr_is_journal(env, err.fileno())
    assert res.returncode == EXIT_BUS
    lines = err_path.read_text().splitlines()
    assert lines and all(re.match(r"<\d>", line) for line in lines), lines
    assert any(line.startswith("<6>INFO event=start ") for line in lines), lines
    assert any(line.startswith("<4>WARNING event=bus_wait ") for line in lines), lines
    assert lines[-1].startswith("<3>gimbal-controller: error: bus not ready"), lines
    plain = _run_without_bus(0.2, env=dict(os.environ, JOURNAL_STREAM="1:2"))
    assert not re.search(r"^<\d>", plain.stderr, re.M), plain.stderr


# ------------------------------------------------------- the key as a non-root service user


def _as_user_command(user: str, argv: list[str]) -> list[str]:
    """argv as `user`, with no supplementary groups. The interpreter of this checkout may
    live under a directory the user cannot search (pyenv under /root, mode 0700): then it is
    made reachable inside a private mount namespace of this one command only (a bind of
    its prefix under a tmpfs over the closed directory); the host is not touched."""
    prefix = Path(sys.base_prefix).resolve()
    closed = next((p for p in reversed(prefix.parents)
                   if p != Path("/") and not os.stat(p).st_mode & 0o001), None)
    run_as = ["setpriv", f"--reuid={user}", f"--regid={user}", "--clear-groups", "--"]
    if closed is None:
        return run_as + argv
    if shutil.which("unshare") is None:
        pytest.skip(f"{prefix} is under {closed} (not searchable by others) and no unshare")
    inner = prefix.relative_to(closed)
    script = ('set -e; hold=$(mktemp -d); mount --bind "$1" "$hold"; '
              'mount -t tmpfs -o mode=0755 tmpfs "$2"; mkdir -p "$2/$3"; '
              'mount --bind "$hold" "$2/$3"; shift 3; exec "$@"')
    return ["unshare", "-m", "--propagation", "private", "sh", "-c", script, "sh",
            str(prefix), str(closed), str(inner), *run_as, *argv]


@pytest.fixture
def service_user():
    if os.geteuid() != 0:
        pytest.skip("creating a throwaway service user needs root")
    for tool in ("useradd", "userdel", "setpriv", "install"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} not installed: cannot create and switch to a service user")
    name = f"gimbaltest{os.getpid() % 100000}"
    subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin",
                    "--user-group", name], check=True, capture_output=True, timeout=30)
    try:
        yield name
    finally:
        subprocess.run(["userdel", name], capture_output=True, timeout=30)


@pytest.mark.wallclock
def test_documented_key_setup_as_the_service_user(service_user, tmp_path):
    """docs/vehicle.md's steps (install -d -m 0750 -o root -g USER; the key 0600 owned by
    USER): `check` passes as that user; the key root-owned 0600 is one line naming the
    file, the user and the mode (check: FAIL, exit 3; run: exit 2)."""
    user = service_user
    base = Path("/tmp") / f"gimbal-key-{uuid.uuid4().hex[:8]}"  # tmp_path is root's 0700
    base.mkdir(mode=0o755)
    try:
        etc = base / "gimbal"
        key_hex = os.urandom(16).hex()
        staged = tmp_path / "operator.key"
        staged.write_text(key_hex + "\n")
        subprocess.run(["install", "-d", "-m", "0750", "-o", "root", "-g", user, str(etc)],
                       check=True, timeout=30)
        key = etc / "operator.key"
        subprocess.run(["install", "-m", "0600", "-o", user, "-g", user, str(staged), str(key)],
                       check=True, timeout=30)
        cfg_text = config_path("emulator").read_text()
        cfg_text = re.sub(r'(?m)^key_file = .*$', f'key_file = "{key}"', cfg_text)
        cfg_text = re.sub(r'(?m)^key_kcv_hex = .*$',
                          f'key_kcv_hex = "{key_check_value(bytes.fromhex(key_hex))}"',
                          cfg_text)
        cfg = base / "vehicle.toml"
        cfg.write_text(cfg_text)
        cfg.chmod(0o644)
        check = [str(EXE), "check", "--config", str(cfg), "--offline"]
        res = subprocess.run(_as_user_command(user, check), capture_output=True, text=True,
                             timeout=120)
        assert res.returncode == EXIT_OK, res.stdout + res.stderr
        assert re.search(rf"^key:\s+OK\s+operator key {re.escape(str(key))}: KCV ", res.stdout,
                         re.M), res.stdout

        os.chown(key, 0, 0)  # the slip: the key left root-owned 0600
        res = subprocess.run(_as_user_command(user, check), capture_output=True, text=True,
                             timeout=120)
        assert res.returncode == EXIT_CHECK_FAILED, res.stdout + res.stderr
        (line,) = [x for x in res.stdout.splitlines() if x.startswith("key:")]
        uid = int(subprocess.run(["id", "-u", user], capture_output=True, text=True,
                                 check=True).stdout)
        assert line == (f"key:       FAIL {key}: user {user} (uid {uid}) cannot read the "
                        f"operator key file: it is root:root mode 0600; "
                        f"chown {user} {key} && chmod 0600 {key}"), line
        run = [str(EXE), "run", "--config", str(cfg), "--duration", "0.01"]
        res = subprocess.run(_as_user_command(user, run), capture_output=True, text=True,
                             timeout=120)
        assert res.returncode == EXIT_CONFIG, res.stderr
        assert res.stderr.strip().splitlines()[-1] == (
            f"gimbal-controller: error: {line.split('FAIL ', 1)[1]}")
        assert "Traceback" not in res.stderr
    finally:
        shutil.rmtree(base, ignore_errors=True)
