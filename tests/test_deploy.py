"""Deployment (issue 10): the configuration file, `check`, the real-time set-up, sd_notify,
bounded statistics, receive filters, epoch-stamped logs, lazy imports, package data."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
from pathlib import Path

import can
import numpy as np
import pytest

from controller.cli import EXIT_FAULT, EXIT_OK
from controller.cli import main as controller_main
from controller.cli.check import effective_values, unit_of
from controller.cli.run import CycleHooks
from controller.deploy.config import (
    DeploymentConfig,
    config_from_dict,
    load_config,
    load_raw,
    parse_override,
    table_from_dict,
)
from controller.deploy.rt_setup import SlackCollector, apply_realtime, restore_gc, set_affinity
from controller.deploy.sdnotify import Notifier
from controller.enums import Design, LifecycleState
from controller.errors import ConfigError
from controller.laws.design import make_law
from controller.laws.linear import expm, loop_poles, sampled_loop
from controller.laws.model import ZERO3 as _Q0
from controller.node.stats import (
    FAULT_CYCLES_KEPT,
    HIST_BUCKETS,
    CycleStats,
    FirstCycles,
    Histogram,
)
from controller.spec.scenario import load_scenario
from controller.wire.bus import (
    bitrate_problem,
    node_frame_ids,
    parse_link_json,
    receive_filters,
)
from controller.wire.bus_log import open_writer
from controller.wire.codec import Decoder
from controller.wire.samples import ControllerFault
from controller.wire.specs import DBC_PATH, frame_id
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode


def closed_loop_poles(law, nominal, period):
    """The poles `check` prints: the sampled loop at q = 0 without actuation delay."""
    return loop_poles(sampled_loop(law.params, nominal, _Q0, period, 0.0))


ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ("emulator", "vehicle-can0")


def _toml(data) -> str:
    """A minimal TOML writer for the parsed example (tables, scalars, lists)."""
    lines: list[str] = []

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    def table(name, d):
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        if name:
            lines.append(f"[{name}]")
        lines.extend(f"{k} = {value(v)}" for k, v in scalars.items())
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{name}.{k}" if name else k, v)

    table("", data)
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- config


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_configs_load_and_match_the_paper_scenario(name):
    _, cfg = load_config(name)
    paper = load_scenario("paper")
    assert cfg.design.control == paper.control  # the same validated design specification
    assert cfg.design.model == paper.nominal
    assert cfg.design.design is Design.UDE
    assert cfg.loop.period_s == paper.sample_period_s == 0.001
    assert cfg.loop.status_every == 0  # from the DBC, not configured


def test_vehicle_example_is_vehicle_safe():
    _, cfg = load_config("vehicle-can0")
    assert (cfg.bus.interface, cfg.bus.channel, cfg.bus.bitrate_bit_s) == ("socketcan", "can0",
                                                                         1_000_000)
    assert cfg.realtime.sched_fifo_priority > 0 and not cfg.loop.busy_poll  # never spin in FIFO
    assert cfg.bus.receive_filters and cfg.watchdogs.service_watchdog


BROKEN = [
    # (what is changed, the key the error must name)
    (("loop", "period_ms", 0.001), "loop.period_ms"),  # wrong unit suffix: unknown key
    (("bus", "bitrate_bit_s", None), "bus.bitrate_bit_s"),  # missing
    (("loop", "max_hold_cycles", 3.5), "loop.max_hold_cycles"),  # not an integer
    (("loop", "input_deadline_s", 0.002), "loop.input_deadline_s"),  # beyond the period
    (("design.control", "ude_tau_s", -0.005), "design.control.ude_tau_s"),  # ScenarioSpec's
    (("design", "design", "lqr"), "design.design"),
    (("realtime", "sched_fifo_priority", 120), "realtime.sched_fifo_priority"),
    (("bus", "bitrate_bit_s", 2_000_000), "bus.bitrate_bit_s"),  # not classical CAN
    (("logging", "level", "LOUD"), "logging.level"),
    (("design.model.inertia", "outer_kgm2", [1.0, 2.0]), "design.model.inertia.outer_kgm2"),
    (("watchdogs", "drive_seen_timeout_s", "2"), "watchdogs.drive_seen_timeout_s"),
    (("bus.options", "bitrate", 500000), "bus.options"),  # has its own key
    (("", "limitz", {"x": 1}), "[limitz]"),  # unknown table
    (("realtime", "cpu_affinity", [1, 1]), "realtime.cpu_affinity"),
]


@pytest.mark.parametrize(("change", "key"), BROKEN, ids=[k for _, k in BROKEN])
def test_check_names_the_bad_key_of_a_broken_config(tmp_path, capsys, change, key):
    table, name, value = change
    _, data = load_raw("emulator")
    node = data
    for part in filter(None, table.split(".")):
        node = node[part]
    if value is None:
        del node[name]
    else:
        node[name] = value
    path = tmp_path / "broken.toml"
    path.write_text(_toml(data))
    rc = controller_main(["check", "--config", str(path), "--offline"])
    out = capsys.readouterr().out
    assert rc == 2, out
    assert key in out and "check: FAIL (config)" in out, out
    with pytest.raises(ConfigError, match=re.escape(key)):
        load_config(path)


def test_missing_table_is_named(tmp_path):
    _, data = load_raw("emulator")
    del data["watchdogs"]
    with pytest.raises(ConfigError, match=r"missing table \[watchdogs\]"):
        config_from_dict(data)


def test_overrides_are_validated_like_the_file():
    _, cfg = load_config("emulator", [parse_override("loop.period_s=0.002"),
                                      parse_override("loop.input_deadline_s=0.0012"),
                                      parse_override('bus.channel="other"')])
    assert (cfg.loop.period_s, cfg.loop.input_deadline_s, cfg.bus.channel) == (0.002, 0.0012,
                                                                             "other")
    with pytest.raises(ConfigError, match=r"loop\.period_z"):
        load_config("emulator", [parse_override("loop.period_z=1.0")])
    with pytest.raises(ConfigError, match=r"no table \[lop\]"):
        load_config("emulator", [parse_override("lop.period_s=1.0")])


def test_a_new_table_dataclass_plugs_in_by_its_field_names():
    """A frozen dataclass of another module maps from TOML with no code of its own."""

    @dataclasses.dataclass(frozen=True, slots=True)
    class StandIn:
        key_file: Path
        kcv_hex: str
        bench_key_allowed: bool
        operator_timeout_s: float
        slew_nm_s: tuple[float, float, float]
        note: str | None = None

        def __post_init__(self):
            if self.operator_timeout_s <= 0:
                raise ConfigError(f"operator_timeout_s must be > 0, got {self.operator_timeout_s}")

    good = {"key_file": "/etc/k", "kcv_hex": "abc123", "bench_key_allowed": False,
            "operator_timeout_s": 0.5, "slew_nm_s": [1, 2, 3]}
    got = table_from_dict(StandIn, good, "security")
    assert got == StandIn(Path("/etc/k"), "abc123", False, 0.5, (1.0, 2.0, 3.0), None)
    with pytest.raises(ConfigError, match=r"security\.operator_timeout_s must be > 0"):
        table_from_dict(StandIn, dict(good, operator_timeout_s=-1.0), "security")
    with pytest.raises(ConfigError, match=r"security\.slew_nm_s\[2\] must be a number"):
        table_from_dict(StandIn, dict(good, slew_nm_s=[1, 2, "x"]), "security")
    with pytest.raises(ConfigError, match=r"missing key security\.kcv_hex"):
        table_from_dict(StandIn, {k: v for k, v in good.items() if k != "kcv_hex"}, "security")


def test_every_physical_float_key_has_a_unit_suffix():
    _, cfg = load_config("emulator")
    unitless = {"damping_ratio"}  # a ratio
    lines = list(effective_values(cfg))
    floats = [ln for ln in lines if re.search(r" = -?[0-9.]+(e-?\d+)?( |$)", ln) and "." in
              ln.split(" = ")[1].split()[0]]
    for line in floats:
        key = line.split(" = ")[0].rsplit(".", 1)[-1]
        assert key in unitless or unit_of(key), line
    assert "loop.period_s = 0.001 s" in lines


# ----------------------------------------------------------------------------- check


@pytest.mark.wallclock
def test_check_on_the_emulator_config_sees_every_drive(capsys):
    """check against an emulator on a virtual bus: exit 0, every drive's frames seen in
    the READY protocol, never armed."""
    channel = f"test-check-{os.getpid()}"
    scenario = load_scenario("paper")
    emu_bus = can.Bus(interface="virtual", channel=channel)
    emu = EmulatorNode(emu_bus, scenario, EmulatorConfig(
        period_s=0.001, torque_limit_nm=scenario.control.torque_limit_nm))
    thread = threading.Thread(target=emu.serve, args=(1.0,), daemon=True)
    thread.start()
    try:
        rc = controller_main(["check", "--config", "emulator", "-c", channel])
    finally:
        restore_gc()
        thread.join(timeout=5)
        emu_bus.shutdown()
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "check: PASS" in out and re.search(r"drives:\s+OK", out), out
    for name in ("AXIS_FB_PHI", "AXIS_FB_PSI", "AXIS_FB_THETA", "DRIVE_STATUS_PHI",
                 "DRIVE_STATUS_PSI", "DRIVE_STATUS_THETA"):
        assert re.search(rf"{name} after [0-9.]+ ms", out), name
    assert 'DBC VERSION "gimbal-hil' in out and re.search(r"busload:\s+OK\s+56\.5 %", out)
    assert "max |z| = 0.989989 (stable)" in out
    assert emu.stats.commands_applied > 0 and emu.applied_nm == (0.0, 0.0, 0.0)


@pytest.mark.wallclock
def test_check_fails_naming_the_drives_when_nobody_answers(capsys):
    rc = controller_main(["check", "--config", "emulator", "-c", f"nobody-{os.getpid()}",
                          "--set", "watchdogs.drive_seen_timeout_s=0.2"])
    restore_gc()
    out = capsys.readouterr().out
    assert rc == 3
    assert "check: FAIL (drives)" in out and "AXIS_FB_PHI NOT seen" in out


@pytest.mark.wallclock
def test_check_on_the_vehicle_config(capsys, tmp_path):
    import secrets

    from controller.wire.secoc import key_check_value

    key = secrets.token_bytes(16)  # the vehicle's key lives outside the repository
    key_file = tmp_path / "operator.key"
    key_file.write_text(key.hex() + "\n")
    key_file.chmod(0o600)
    kcv = key_check_value(key)
    affinity, policy = os.sched_getaffinity(0), os.sched_getscheduler(0)
    rc = controller_main(["check", "--config", "vehicle-can0", "--offline",
                          "--set", f"security.key_file={key_file}",
                          "--set", f'security.key_kcv_hex="{kcv}"'])
    out = capsys.readouterr().out
    assert f"key:       OK   operator key {key_file}: KCV {kcv}" in out
    assert key.hex() not in out
    # the set-up is tried in a child: this process is left as it was
    assert (os.sched_getaffinity(0), os.sched_getscheduler(0)) == (affinity, policy)
    assert re.search(r"rt sched_fifo: (applied: SCHED_FIFO priority 80|NOT applied)", out)
    assert rc == 0, out
    assert 'bus.interface = "socketcan"' in out and "bus.bitrate_bit_s = 1000000 bit/s" in out


def test_a_kcv_of_digits_only_must_be_quoted(capsys):
    """A random key's KCV is all digits one time in 17 (and "1e5..." reads as a float):
    unquoted on --set it is a TOML number, and the error says how to write it."""
    rc = controller_main(["check", "--config", "vehicle-can0", "--offline",
                          "--set", "security.key_kcv_hex=609341"])
    out = capsys.readouterr().out
    assert rc != 0
    assert ('security.key_kcv_hex must be a string, got 609341 (a TOML string is quoted: '
            'security.key_kcv_hex = "609341")') in out


def test_socketcan_link_state_and_bitrate_from_the_kernel():
    text = json.dumps([{
        "ifname": "can0", "operstate": "UP", "txqlen": 1000,
        "linkinfo": {"info_kind": "can", "info_data": {
            "state": "ERROR-ACTIVE", "restart_ms": 100, "berr_counter": {"tx": 0, "rx": 0},
            "bittiming": {"bitrate": 500000, "sample_point": "0.875"}}},
    }])
    link = parse_link_json(text)
    assert (link.kind, link.operstate, link.can_state, link.bitrate_bit_s, link.restart_ms) == (
        "can", "UP", "ERROR-ACTIVE", 500000, 100)
    problem = bitrate_problem(link, 1_000_000)
    assert "runs at 500000 bit/s" in problem and "type can bitrate 1000000" in problem
    assert bitrate_problem(link, 500000) is None
    vcan = parse_link_json(json.dumps([{"ifname": "vcan0", "operstate": "UNKNOWN",
                                        "linkinfo": {"info_kind": "vcan"}}]))
    assert bitrate_problem(vcan, 1_000_000) is None


# ----------------------------------------------------------------------------- poles


def test_poles_match_python_control_for_pd_and_the_ude_axis_model():
    control = pytest.importorskip("control")
    _, cfg = load_config("emulator")
    period = cfg.loop.period_s
    nominal = cfg.design.model
    from controller.laws.model import ZERO3, mass_matrix

    m = np.diag(mass_matrix(nominal, ZERO3))
    pd_law = make_law(Design.PD, nominal, cfg.design.control)
    ude_law = make_law(Design.UDE, nominal, cfg.design.control)
    want_pd, want_ude = [], []
    for i in range(3):
        a = np.array([[0.0, 1.0], [0.0, -nominal.friction_nms_rad[i] / m[i]]])
        b = np.array([[0.0], [1.0 / m[i]]])
        sysd = control.c2d(control.ss(a, b, np.eye(2), np.zeros((2, 1))), period, "zoh")
        phi, gam = np.asarray(sysd.A), np.asarray(sysd.B)
        g = pd_law.params.gains
        k = np.array([[g.kp_nm_rad[i], g.kd_nms_rad[i]]])
        want_pd.extend(np.linalg.eigvals(phi - gam @ k))
        # UDE: T = (-k1 x - (k2 + 1/tau) v + z/tau) / b ; z+ = z + T (b T + (v - z)/tau)
        p = ude_law.params
        bb, tau = p.b_per_kgm2[i], p.tau_s
        row = np.array([-p.gains.k1_per_s2, -p.gains.k2_per_s - 1 / tau, 1 / tau]) / bb
        f = np.zeros((3, 3))
        f[0:2, 0:2] = phi
        f[0:2, :] += gam @ row[None, :]
        f[2] = period * bb * row
        f[2, 1] += period / tau
        f[2, 2] += 1.0 - period / tau
        want_ude.extend(np.linalg.eigvals(f))
    for law, want in ((pd_law, want_pd), (ude_law, want_ude)):
        got = sorted((z for z in closed_loop_poles(law, nominal, period) if abs(z) > 1e-12),
                     key=lambda z: (round(z.real, 6), z.imag))
        want = sorted(want, key=lambda z: (round(z.real, 6), z.imag))
        assert np.allclose(got, want, atol=1e-7), (got, want)


def test_poles_flag_an_unstable_design():
    _, cfg = load_config("emulator")
    spec = dataclasses.replace(cfg.design.control, go_sign="paper")  # the printed minus
    law = make_law(Design.UDE, cfg.design.model, spec)
    assert max(abs(z) for z in closed_loop_poles(law, cfg.design.model, 0.001)) > 1.0


def test_expm_against_a_closed_form():
    a = np.array([[0.0, 1.0], [0.0, -2.0]])
    got = expm(a * 0.7)
    e = math.exp(-1.4)
    assert np.allclose(got, [[1.0, (1 - e) / 2.0], [0.0, e]], atol=1e-13)


# ----------------------------------------------------------------------------- stats


def test_histogram_quantiles_within_a_percent_and_fixed_size():
    rng = np.random.default_rng(3)
    values = rng.lognormal(mean=-9.0, sigma=1.0, size=50_000)
    h = Histogram()
    size_before = len(h.counts)
    for v in values:
        h.add(float(v))
    assert len(h.counts) == size_before == HIST_BUCKETS
    for q in (0.5, 0.99, 0.999):
        exact = float(np.quantile(values, q, method="inverted_cdf"))
        assert exact <= h.quantile_s(q) <= exact * 1.0101, q
    assert h.quantile_s(1.0) == h.max_s == float(values.max())
    assert h.count == 50_000 and math.isclose(h.sum_s, float(values.sum()), rel_tol=1e-9)
    zeros = Histogram()
    for _ in range(10):
        zeros.add(0.0)
    assert zeros.summary_us()["p99"] == 0.0 and zeros.max_s == 0.0


def test_cycle_stats_keep_no_per_cycle_list():
    stats = CycleStats()
    for k in range(10_000):
        stats.lateness_s.append(1e-5)
        stats.fault_cycles.append(k)
    assert stats.fault_cycles == list(range(FAULT_CYCLES_KEPT))
    assert stats.fault_cycles.total == 10_000
    assert not any(isinstance(getattr(stats, f.name), list) and
                   not isinstance(getattr(stats, f.name), FirstCycles)
                   for f in dataclasses.fields(stats))
    assert stats.timing_us()["wakeup_lateness"]["count"] == 10_000


# ----------------------------------------------------------------------------- sd_notify


@pytest.fixture
def notify_socket(tmp_path):
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(2.0)
    yield str(path), sock
    sock.close()


def _drain(sock) -> list[str]:
    out = []
    sock.setblocking(False)
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except BlockingIOError:
        pass
    finally:
        sock.settimeout(2.0)
    return out


def test_sd_notify_ready_status_watchdog_on_a_fake_socket(notify_socket):
    path, sock = notify_socket
    n = Notifier.from_env({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000"})
    assert n.watchdog_enabled
    assert n.ready("running")
    assert sock.recv(4096).decode() == "READY=1\nSTATUS=running"
    n.cycle(10.0)  # first ping at once, then every half of WatchdogSec (0.1 s)
    n.cycle(10.05)
    n.cycle(10.1)
    assert _drain(sock) == ["WATCHDOG=1", "WATCHDOG=1"]
    n.stopping("bye")
    assert sock.recv(4096).decode() == "STOPPING=1\nSTATUS=bye"
    assert not Notifier.from_env({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "200000",
                                  "WATCHDOG_PID": str(os.getpid() + 1)}).watchdog_enabled
    assert not Notifier.from_env({}).ready()  # not under systemd: nothing, no error


def test_sd_notify_abstract_socket():
    name = f"gimbal-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    try:
        assert Notifier.from_env({"NOTIFY_SOCKET": "@" + name}).ready()
        assert sock.recv(4096) == b"READY=1"
    finally:
        sock.close()


def test_the_watchdog_is_fed_by_cycles_that_run_also_in_fault(notify_socket):
    path, sock = notify_socket
    n = Notifier(path, watchdog_usec=2)  # a ping after every cycle

    class Node:
        state = LifecycleState.FAULT
        faults = ControllerFault.FEEDBACK_TIMEOUT
        design = Design.UDE

    hooks = CycleHooks(n, SlackCollector(0), 0)
    for k in range(3):
        hooks(k, Node())
    got = _drain(sock)
    assert got.count("WATCHDOG=1") == 3 and any(g.startswith("STATUS=FAULT") for g in got)


@pytest.mark.wallclock
def test_run_under_a_fake_systemd(notify_socket, monkeypatch, capsys):
    """READY before the first cycle, WATCHDOG while cycles run, STOPPING at the end."""
    path, sock = notify_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    # a ping every 0.1 s: with READY, STOPPING and a few STATUS lines at most 10 datagrams
    # in a 0.4 s run, which the socket's queue (net.unix.max_dgram_qlen 10: 11 datagrams)
    # holds even if the reader below never runs before the end: none is dropped
    monkeypatch.setenv("WATCHDOG_USEC", "200000")
    channel = f"test-notify-{os.getpid()}"
    scenario = load_scenario("paper")
    emu_bus = can.Bus(interface="virtual", channel=channel)
    emu = EmulatorNode(emu_bus, scenario, EmulatorConfig(
        period_s=0.001, torque_limit_nm=scenario.control.torque_limit_nm))
    # the emulator's idle timeout runs from its start: 3 s, so that a loaded machine's
    # slow start-up of the controller does not find it gone (the run would end in INIT:
    # no drive answered, exit 4)
    thread = threading.Thread(target=emu.serve, args=(3.0,), daemon=True)
    thread.start()
    got: list[str] = []
    done = threading.Event()

    def systemd() -> None:  # reads as systemd does (the datagram queue is short)
        sock.settimeout(0.05)
        while not done.is_set():
            try:
                got.append(sock.recv(4096).decode())
            except TimeoutError:
                pass

    reader = threading.Thread(target=systemd, daemon=True)
    reader.start()
    try:
        rc = controller_main(["run", "--config", "emulator", "-c", channel, "--duration", "0.4"])
    finally:
        restore_gc()
        thread.join(timeout=5)
        emu_bus.shutdown()
        done.set()
        reader.join(timeout=5)
    assert not reader.is_alive()
    got += _drain(sock)  # a loaded reader may stop with datagrams still queued
    # the wall clock on a loaded machine may miss enough deadlines to fault: then exit 5
    assert rc in (EXIT_OK, EXIT_FAULT), rc
    assert got[0].startswith("READY=1") and got[-1].startswith("STOPPING=1"), got
    assert got.count("WATCHDOG=1") >= 3, got


# ----------------------------------------------------------------------------- rt set-up


def test_rt_setup_reports_every_step_and_why_not():
    _, cfg = load_config("emulator")
    steps = apply_realtime(cfg.realtime)
    restore_gc()
    names = [s.name for s in steps]
    assert names == ["cpu_affinity", "sched_fifo", "mlockall", "gc", "rt_throttling"]
    assert all(not s.requested for s in steps if s.name in ("cpu_affinity", "sched_fifo",
                                                            "mlockall"))
    bad = set_affinity((4096,))
    assert bad.requested and not bad.applied and "4096" in bad.line()
    assert "NOT applied" in bad.line()


def test_slack_collector_collects_every_n_cycles():
    c = SlackCollector(3)
    for _ in range(10):
        c.cycle()
    assert c.collections == 3


# ----------------------------------------------------------------------------- bus


def test_receive_filters_admit_what_the_controller_reads_and_its_own_ids():
    received, sent = node_frame_ids("CTRL")
    ids = {f["can_id"] for f in receive_filters("CTRL")}
    fid = frame_id
    assert sent == {fid("SYNC"), fid("TORQUE_CMD"), fid("CTRL_STATUS"), fid("CTRL_COUNTERS"),
                    fid("CTRL_STATUS2"), fid("CTRL_COUNTERS2"), fid("UDE_TELEMETRY"),
                    fid("IDENTITY_CTRL")}  # the default profile's: no FD frame
    assert ids == received | sent
    assert {fid("AXIS_FB_PHI"), fid("VEHICLE_RATES"), fid("OPERATOR_SETPOINT"),
            fid("OPERATOR_AUTH"), fid("IDENTITY_DRV_PSI")} <= ids
    assert not {fid("TRUTH_ANGLES"), fid("TRUTH_DISTURBANCE")} & ids
    channel = f"test-filters-{os.getpid()}"
    other = can.Bus(interface="virtual", channel=channel)
    ctrl = can.Bus(interface="virtual", channel=channel, can_filters=receive_filters("CTRL"))
    try:
        other.send(can.Message(arbitration_id=fid("TRUTH_ANGLES"), is_extended_id=False))
        other.send(can.Message(arbitration_id=fid("SYNC"), is_extended_id=False))  # own ID
        got = ctrl.recv(timeout=0.5)
        assert got is not None and got.arbitration_id == fid("SYNC")
        assert ctrl.recv(timeout=0.05) is None
    finally:
        ctrl.shutdown()
        other.shutdown()


def test_log_writer_stamps_epoch_time(tmp_path):
    path = tmp_path / "x.log"
    w = open_writer(path, time_offset_s=lambda: 1_700_000_000.0)
    w(can.Message(timestamp=0.25, arbitration_id=0x80, data=b"\x01", is_extended_id=False))
    w.stop()
    (msg,) = list(can.LogReader(str(path)))
    assert msg.timestamp == pytest.approx(1_700_000_000.25, abs=1e-6)


# ----------------------------------------------------------------------------- install


def test_help_and_version_load_neither_the_bench_nor_the_dbc():
    code = (
        "import sys\n"
        "from controller.cli import main\n"
        "try:\n"
        "    main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "bad = [m for m in ('scipy', 'matplotlib', 'control', 'cantools') if m in sys.modules]\n"
        "assert not bad, bad\n"
        "import plant_emulator.cli, plant_emulator.cli.emulator\n"
        "plant_emulator.cli.build_parser()\n"
        "bad = [m for m in ('scipy', 'matplotlib', 'control') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    res = subprocess.run([sys.executable, "-m", "controller.cli", "--version"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and res.stdout.startswith("gimbal-controller "), res


def test_data_is_found_through_the_package():
    import importlib.resources

    assert DBC_PATH.samefile(importlib.resources.files("controller.dbc") / "gimbal.dbc")
    from controller.resources import CONFIG_PACKAGE, SCENARIO_PACKAGE, names

    assert set(EXAMPLES) <= set(names(CONFIG_PACKAGE)) and "paper" in names(SCENARIO_PACKAGE)
    assert dataclasses.is_dataclass(DeploymentConfig)


def test_soak_tool_prints_rss_and_blocks_per_cycle():
    res = subprocess.run(
        [sys.executable, "tools/soak_memory.py", "lockstep", "--seconds", "0.3", "--every", "0.1"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("t_sim")]
    assert len(lines) == 3 and all("RSS" in ln and "state ACTIVE" in ln for ln in lines)
    assert re.search(r"blocks \d+ \([+-][0-9.]+/cycle\)", lines[-1]), lines
    assert res.stdout.splitlines()[-1].startswith("end: RSS")


@pytest.mark.wallclock
def test_rt_check_reports_the_loop_figures_without_torque(capsys, tmp_path):
    channel = f"test-rtcheck-{os.getpid()}"
    listener = can.Bus(interface="virtual", channel=channel)
    try:
        rc = controller_main(["rt-check", "--config", "emulator", "-c", channel,
                              "--duration", "0.2", "--json"])
        restore_gc()
        sent = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            sent.append(msg)
    finally:
        listener.shutdown()
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["timing_us"]) == {"wakeup_lateness", "input_wait", "cycle_compute",
                                        "law_compute"}
    # what does not depend on the machine's load: every one of the 200 cycles of 0.2 s was
    # run or counted as missed (a stall at the end may count a few beyond), each cycle run
    # sent one SYNC and one TORQUE_CMD (+ the shutdown cycle's), and every figure counts
    # the cycles run
    cycles = result["cycles"]
    assert 1 <= cycles <= 200 and cycles + result["missed_deadlines"] >= 200
    assert result["timing_us"]["law_compute"]["count"] == cycles
    assert sum(c for _, c in result["lateness_histogram"]) == cycles
    assert result["state"] == "INIT"  # nobody answered; never armed
    decoder = Decoder()  # every frame sent, in order: it follows SYNC (the freshness)
    decoded = [decoder.decode(m) for m in sent]
    torques = [d for m, d in zip(sent, decoded, strict=True)
               if m.arbitration_id == frame_id("TORQUE_CMD")]
    assert len(torques) == cycles + 1
    assert sum(1 for m in sent if m.arbitration_id == frame_id("SYNC")) == cycles + 1
    rejected = [d for d in torques if not hasattr(d, "sample")]
    assert rejected == [], rejected  # every command the node sent decodes, in order
    assert all(d.sample.torque_nm == (0.0, 0.0, 0.0) for d in torques)
