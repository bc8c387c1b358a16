"""The programs on the fd profile, built from the configuration alone: `gimbal-controller
run` and `check` with [bus] wire_profile = "fd" take their FdLink (keys, reset counter
file) from [fd]; `gimbal-emulator --config` takes the same keys and keeps the drives'
freshness in its --fd-store, so frames of a controller run before an emulator restart stay
refused after it.  The two programs run in lockstep on one process's virtual bus (the
emulator's loop in a thread, as a second process would run it)."""

from __future__ import annotations

import json
import re
import shutil
import threading
import uuid

import pytest

from controller.cli import main as controller_main
from controller.deploy.config import load_config
from controller.deploy.rt_process import StopRequest
from controller.errors import ConfigError
from controller.resources import config_path
from controller.wire.fd_freshness import ResetCounterFile
from controller.wire.fd_keys import FD_SENDERS
from controller.wire.secoc import BENCH_NODE_KEY_KCVS
from plant_emulator.bench.fd_bench import bench_key_file
from plant_emulator.cli import emulator as emulator_cli

CYCLES = 400


def _fd_config(tmp_path, *, profile: str = "fd", fd_table: bool = True):
    """configs/emulator.toml on `profile`, with an [fd] table of the bench keys copied to
    tmp_path (mode 0600) and a reset counter file there."""
    text = config_path("emulator").read_text()
    text = text.replace("receive_filters = true",
                        f'receive_filters = true\nwire_profile = "{profile}"', 1)
    if fd_table:
        lines = ["", "[fd]", f'reset_counter_file = "{tmp_path / "ctrl.fd"}"']
        for node in FD_SENDERS:
            key = tmp_path / f"{node.lower()}.key"
            shutil.copyfile(bench_key_file(node), key)
            key.chmod(0o600)
            lines += [f'{node.lower()}_key_file = "{key}"',
                      f'{node.lower()}_key_kcv_hex = "{BENCH_NODE_KEY_KCVS[node]}"']
        text += "\n".join(lines) + "\n"
    path = tmp_path / "fd.toml"
    path.write_text(text)
    return path


def _json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.startswith("{")]


def _run_pair(config, store, channel: str, capsys):
    """The emulator program (its loop in a thread) and `gimbal-controller run --lockstep`
    on one virtual channel: (controller summary, emulator summary)."""
    # the emulator ends after the run's SYNCs (its cycles and the shutdown cycle's), or 30 s
    # after the last one: its idle timeout runs from its own start, and the controller
    # program's start-up (configuration, keys, real-time set-up) may take seconds
    args = emulator_cli.build_parser().parse_args(
        ["-i", "virtual", "-c", channel, "--config", str(config), "--fd-store", str(store),
         "--idle-timeout", "30", "--max-cycles", str(CYCLES + 1)])
    codes: list[int] = []
    emu = threading.Thread(target=lambda: codes.append(emulator_cli._run(args, StopRequest())))
    emu.start()
    try:
        code = controller_main(["run", "--config", str(config), "-i", "virtual", "-c", channel,
                                "--lockstep", "--duration", str(CYCLES / 1000), "--arm",
                                "--json"])
    finally:
        emu.join(timeout=30)
    out = _json_lines(capsys.readouterr().out)
    (ctrl,) = [o for o in out if "timing_us" in o]
    (emu_out,) = [o for o in out if "syncs" in o]
    assert code == 0 and codes == [0]
    return ctrl, emu_out


def test_controller_and_emulator_programs_run_the_fd_profile_from_the_config(tmp_path, capsys):
    config = _fd_config(tmp_path)
    store = tmp_path / "drives.fd"
    ctrl, emu = _run_pair(config, store, f"fd-programs-{uuid.uuid4().hex}", capsys)
    assert ctrl["state"] == "ACTIVE" and ctrl["fault_bits"] == 0
    assert ctrl["lockstep_timeouts"] == 0 and ctrl["missed_deadlines"] == 0
    # every command the drives took was MAC'd and verified; nothing failed a MAC
    fd = emu["fd"]
    assert fd["mac_failures"] == 0 and fd["replay_rejected"] == 0
    assert fd["commands_verified"] >= CYCLES - 1 and emu["commands_applied"] >= CYCLES - 1
    assert fd["freshness_syncs"] >= CYCLES // 100
    # the controller's reset counter went to disk before its first MAC'd frame (run 1);
    # the drives persisted the highest they accepted
    assert ResetCounterFile(tmp_path / "ctrl.fd").read() == 1
    assert emu["fd_highest_reset_counter"] == 1 and ResetCounterFile(store).read() == 1


def test_check_loads_the_fd_keys_and_reads_the_reset_counter(tmp_path, capsys):
    config = _fd_config(tmp_path)
    code = controller_main(["check", "--config", str(config), "--offline"])
    out = capsys.readouterr().out
    assert code == 0, out
    line = next(ln for ln in out.splitlines() if ln.startswith("fd:"))
    assert "OK" in line and BENCH_NODE_KEY_KCVS["CTRL"] in line and "(bench keys)" in line
    assert "reset counter 0" in line
    # the wire and load of the configured profile, not of the default one: the hash its
    # IDENTITY frames carry on the fd bus, the load at the DBC's data-phase rate
    from controller.enums import WireProfile
    from controller.wire.busload import load, profile_bus, profile_frames
    from controller.wire.profiles import profile_view
    from controller.wire.wire_hash import wire_hash

    wire = next(ln for ln in out.splitlines() if ln.startswith("wire:"))
    assert f"wire hash {wire_hash(WireProfile.FD):08x} (profile fd)" in wire, wire
    view = profile_view(WireProfile.FD)
    nominal, worst = load(profile_frames(view), profile_bus(view))
    busload = next(ln for ln in out.splitlines() if ln.startswith("busload:"))
    assert f"{nominal * 100:.1f} % nominal, {worst * 100:.1f} % worst-case" in busload
    assert "profile fd" in busload and "OK" in busload, busload


def test_bench_keys_are_refused_off_the_bench(tmp_path, capsys):
    config = _fd_config(tmp_path)  # a real bus names its inertial sensors (docs/vehicle.md)
    config.write_text(config.read_text() + '[sensors]\ncase_imu = "adis16495"\n'
                      'platform_gyro = "tactical_fog"\n')
    code = controller_main(["check", "--config", str(config), "--offline",
                            "-i", "socketcan", "-c", "can0"])
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("fd:"))
    assert code == 3 and "FAIL" in line and "bench key" in line


@pytest.mark.parametrize("profile, fd_table, match", [
    ("fd", False, r'bus.wire_profile "fd" needs an \[fd\] table'),
    ("relative", True, r'an \[fd\] table is for bus.wire_profile = "fd"'),
])
def test_the_profile_and_the_fd_table_must_agree(tmp_path, profile, fd_table, match):
    with pytest.raises(ConfigError, match=match):
        load_config(_fd_config(tmp_path, profile=profile, fd_table=fd_table))


def test_a_node_refuses_an_fd_link_on_a_classical_configuration(paper):
    from controller.enums import Design
    from controller.node.loop_config import LoopConfig
    from plant_emulator.bench.fd_bench import FdBench
    from plant_emulator.bench.harness import run_hil

    with pytest.raises(ConfigError, match='an fd link .* needs wire_profile "fd"'):
        run_hil(paper, Design.UDE, loop=LoopConfig(period_s=paper.sample_period_s), cycles=5,
                fd=FdBench())


# --------------------------------------------------------------------------- emulator restart


def _replay_into_restarted_emulator(frames, nodes, scenario):
    """The controller's frames of an earlier run (SYNC, FRESHNESS_SYNC, TORQUE_CMD_FD...)
    fed, in their order, into a new emulator whose drives hold `nodes`."""
    import can

    from controller.enums import WireProfile
    from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

    bus = can.Bus(interface="virtual", channel=f"fd-restart-{uuid.uuid4().hex}")
    try:
        cfg = EmulatorConfig(period_s=scenario.sample_period_s,
                             torque_limit_nm=scenario.control.torque_limit_nm,
                             wire_profile=WireProfile.FD)
        emu = EmulatorNode(bus, scenario, cfg, fd=nodes)
        for msg in frames:
            if not msg.is_rx:  # what the controller sent
                emu.handle(msg)
    finally:
        bus.shutdown()
    return emu


def test_frames_recorded_before_an_emulator_restart_are_refused_after_it(tmp_path, paper):
    """Two controller runs (reset counters 1 and 2) against drives that persist their
    freshness; then the emulator restarts and run 1's frames are replayed into it: its
    FRESHNESS_SYNC is of a lower reset counter than the store holds, so no command of it
    verifies.  Drives that kept the counter in memory only would take them (the contrast)."""
    from dataclasses import replace

    from controller.enums import Design, WireProfile
    from plant_emulator.bench.fd_bench import FdBench
    from plant_emulator.bench.harness import run_hil
    from plant_emulator.plant.fd_nodes import FdNodes

    sc = replace(paper, wire_profile=WireProfile.FD)
    store = ResetCounterFile(tmp_path / "drives.fd")
    bench = FdBench(drives_store=store)
    first = run_hil(sc, Design.UDE, cycles=300, fd=bench)
    second = run_hil(sc, Design.UDE, cycles=300, fd=bench)
    assert first.final_state.name == second.final_state.name == "ACTIVE"
    assert store.read() == 2  # what the drives accepted last, on disk

    restarted = _replay_into_restarted_emulator(first.frames, FdNodes(bench.keys, store), sc)
    counts = restarted.fd.counts
    assert counts["freshness_syncs"] == 0 and counts["freshness_syncs_refused"] >= 3
    assert counts["commands_verified"] == 0 and restarted.stats.commands_applied == 0
    assert counts["freshness_rejected"] >= 299  # no freshness of this run: refused
    forgetful = _replay_into_restarted_emulator(first.frames, FdNodes(bench.keys), sc)
    assert forgetful.fd.counts["commands_verified"] >= 299  # the attack the store stops


def test_frames_of_the_run_in_progress_are_refused_by_restarted_drives(tmp_path, paper):
    """The drives restart while the controller runs on (its reset counter unchanged): the
    FVs they accepted since its last FRESHNESS_SYNC are gone with them, so a FRESHNESS_SYNC
    of that run (recorded, replayed) would take their freshness back and the run's
    recorded commands would verify again. Restarted drives take only a new run's (a
    restarted controller: a reset counter above the one they hold)."""
    from dataclasses import replace

    from controller.enums import Design, WireProfile
    from plant_emulator.bench.fd_bench import FdBench
    from plant_emulator.bench.harness import run_hil
    from plant_emulator.plant.fd_nodes import FdNodes

    sc = replace(paper, wire_profile=WireProfile.FD)
    store = ResetCounterFile(tmp_path / "drives.fd")
    bench = FdBench(drives_store=store)
    run = run_hil(sc, Design.UDE, cycles=300, fd=bench)
    assert run.final_state.name == "ACTIVE" and store.read() == 1
    restarted = _replay_into_restarted_emulator(run.frames, FdNodes(bench.keys, store), sc)
    counts = restarted.fd.counts
    assert counts["freshness_syncs"] == 0 and counts["freshness_syncs_refused"] >= 3
    assert counts["commands_verified"] == 0 and restarted.stats.commands_applied == 0
    nxt = run_hil(sc, Design.UDE, cycles=300, fd=bench)  # a restarted controller: R = 2
    assert nxt.final_state.name == "ACTIVE" and store.read() == 2


def _own_keys_config(tmp_path, own: tuple[str, ...]):
    """_fd_config's bench keys with those of the nodes ``own`` replaced by keys of their
    own (none the bench's)."""
    from controller.wire.secoc import key_check_value

    text = _fd_config(tmp_path).read_text()
    for n, node in enumerate(FD_SENDERS):
        if node not in own:
            continue
        key = bytes(range(16 * n + 1, 16 * n + 17))
        (tmp_path / f"{node.lower()}.key").write_text(key.hex() + "\n")
        text = text.replace(f'{node.lower()}_key_kcv_hex = "{BENCH_NODE_KEY_KCVS[node]}"',
                            f'{node.lower()}_key_kcv_hex = "{key_check_value(key)}"')
    config = tmp_path / "own.toml"
    config.write_text(text)
    return config


@pytest.mark.parametrize("own", [FD_SENDERS, ("IMU",)], ids=["all six", "one sender"])
def test_run_and_check_refuse_keys_of_their_own_without_their_reset_counter_file(
        tmp_path, capsys, own):
    """Keys that are not the bench's and no reset counter file: `run` stops before the
    bus opens with one line and exit 2, `check` fails its fd line; with the file made
    (holding 0) `check` reports the next start's counter. One key of its own among bench
    keys is enough: every sender signs under the controller's reset counter, so a lost
    file would let that sender's recorded frames verify again."""
    config = _own_keys_config(tmp_path, own)
    capsys.readouterr()
    code = controller_main(["run", "--config", str(config), "-i", "virtual", "-c",
                            f"fd-own-{uuid.uuid4().hex}", "--lockstep", "--duration", "0.01"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    errors = [line for line in err if " INFO " not in line]  # the log's start lines aside
    assert len(errors) == 1 and "ctrl.fd: no reset counter file" in errors[0], err
    assert not any("event=bus" in line for line in err)  # before the bus opens
    assert not (tmp_path / "ctrl.fd").exists()
    controller_main(["check", "--config", str(config)])
    out = capsys.readouterr().out
    assert "no reset counter file" in out and "FAIL" in out
    (tmp_path / "ctrl.fd").write_text("0\n")
    controller_main(["check", "--config", str(config)])
    assert "reset counter 0 in" in capsys.readouterr().out


def test_the_emulated_drives_refuse_to_start_without_their_store_under_a_key_of_its_own(
        tmp_path, capsys):
    """The drives' --fd-store is their persisted freshness: with a key of its own (here
    K_IMU among bench keys) a missing store is one line and exit 2 before the bus is
    used, as the controller's file is; with bench keys only it starts empty (0)."""
    config = _own_keys_config(tmp_path, ("IMU",))
    store = tmp_path / "drives.fd"

    def start(cfg) -> int:
        args = emulator_cli.build_parser().parse_args(
            ["-i", "virtual", "-c", f"fd-store-{uuid.uuid4().hex}", "--config", str(cfg),
             "--fd-store", str(store), "--idle-timeout", "0.05", "--max-cycles", "1"])
        return emulator_cli._run(args, StopRequest())

    capsys.readouterr()
    assert start(config) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drives.fd: no reset counter file" in err[0], err
    assert not store.exists()
    assert start(_fd_config(tmp_path)) == 0  # the bench keys: an empty store is 0
    capsys.readouterr()


@pytest.mark.wallclock
def test_check_probes_the_drives_of_the_fd_profile(tmp_path, capsys):
    """`check` on an fd configuration against the emulator program on the same profile:
    the drives' fd frames seen in the READY protocol (its SYNC and zero torque MAC'd on a
    reset counter of its own, persisted), never armed."""
    config = _fd_config(tmp_path)
    channel = f"fd-check-{uuid.uuid4().hex}"
    args = emulator_cli.build_parser().parse_args(
        ["-i", "virtual", "-c", channel, "--config", str(config), "--fd-store",
         str(tmp_path / "drives.fd"), "--idle-timeout", "3"])
    codes: list[int] = []
    emu = threading.Thread(target=lambda: codes.append(emulator_cli._run(args, StopRequest())))
    emu.start()
    try:
        rc = controller_main(["check", "--config", str(config), "-c", channel])
    finally:
        emu.join(timeout=30)
    out = capsys.readouterr().out
    assert rc == 0, out
    assert re.search(r"drives:\s+OK", out), out
    for name in ("AXIS_FD_PHI", "AXIS_FD_PSI", "AXIS_FD_THETA"):
        assert re.search(rf"{name} after [0-9.]+ ms", out), out
    assert "the probe ran on reset counter 1" in out
    assert ResetCounterFile(tmp_path / "ctrl.fd").read() == 1
