"""`gimbal-emulator`: the emulated gimbal drives as their own process on any python-can bus.

gimbal-emulator -i udp_multicast -c 239.74.163.2 --scenario paper --log e.asc
gimbal-emulator -i socketcan -c vcan0 --realtime \
    --fault stuck_encoder,target=psi,start_s=2,duration_s=1

Lockstep (default, for `gimbal-controller` in lockstep): the drives' clock is the SYNC
time, so runs are deterministic; a controller that stops stops that clock, and
--idle-timeout (wall clock) removes torque. --realtime (for `gimbal-controller
--realtime`): the drives' clock is the wall clock, and their command watchdog removes
torque --command-timeout after the last command, whether SYNC comes or not.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

from controller.cli.options import OneLineParser, add_version_argument, distinct_files
from controller.deploy.rt_process import StopRequest, freeze_heap
from controller.errors import ConfigError, GimbalError
from controller.node.clock import RealtimeClock
from controller.numbers import DELAY_S, PERIOD_S, RUN_S, count
from controller.spec.scenario import MAX_RUN_CYCLES, load_scenario
from controller.wire.bus import FD_OPEN_KWARGS as _FD_BUS
from controller.wire.bus import add_bus_arguments, open_bus
from plant_emulator.cli.fault_args import add_fault_arguments, fault_plan
from plant_emulator.log_io import open_writer
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode
from plant_emulator.plant.exogenous import load_exogenous


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="gimbal-emulator", description=__doc__.splitlines()[0])
    add_version_argument(p)
    add_bus_arguments(p)
    p.add_argument("--scenario", default="paper", help="scenario (true plant, disturbances)")
    p.add_argument(
        "--idle-timeout",
        type=RUN_S,
        default=2.0,
        help="no SYNC for this long (s): the controller is gone, remove torque, exit",
    )
    p.add_argument(
        "--max-cycles",
        type=count(1, MAX_RUN_CYCLES),
        default=None,
        help="answer this many SYNCs, then exit (a drive that dies on cue, for tests)",
    )
    p.add_argument(
        "--busy-poll",
        action="store_true",
        help="poll the bus without blocking (run pinned to a core of its own: taskset -c N)",
    )
    p.add_argument("--actuation-delay", type=DELAY_S, default=0.0002,
                   help="s (< the period)")
    watchdog = p.add_mutually_exclusive_group()
    watchdog.add_argument(
        "--command-timeout",
        type=RUN_S,
        default=None,
        metavar="S",
        help="drive command watchdog: no valid TORQUE_CMD for S s removes torque "
        "(default 5 periods)",
    )
    watchdog.add_argument(
        "--watchdog-cycles",
        type=count(2, MAX_RUN_CYCLES, why="a timeout longer than one period"),
        default=None,
        metavar="N",
        help="the same timeout given in periods (N x the period, on the drives' clock)",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="the drives' clock is the wall clock (default: lockstep, the SYNC time)",
    )
    p.add_argument(
        "--free-running",
        type=PERIOD_S,
        default=None,
        metavar="PERIOD_S",
        help="do not answer SYNC: send feedback every PERIOD_S on the wall clock",
    )
    p.add_argument(
        "--duration", type=RUN_S, default=None, help="free-running run length, s"
    )
    p.add_argument("--log", type=Path, default=None, help="log what the emulator sends")
    p.add_argument(
        "--exo",
        type=Path,
        default=None,
        metavar="LOG_OR_CSV",
        help="plant replay: vehicle rates and disturbances from a bus log or a CSV",
    )
    p.add_argument(
        "--config",
        default=None,
        metavar="CONFIG",
        help="the controller's deployment configuration (a file or a shipped example): its "
        "[bus] wire_profile, and on the fd profile its [fd] keys (default: the scenario's "
        "profile, classical only)",
    )
    p.add_argument(
        "--fd-store",
        type=Path,
        default=None,
        metavar="FILE",
        help="fd profile: the drives' persisted freshness (the highest reset counter they "
        "accepted; written before a new run's FRESHNESS_SYNC is taken); required with an fd "
        "configuration",
    )
    add_fault_arguments(p)
    return p


def _profile_and_fd(args: argparse.Namespace, scenario):
    """The wire profile (the configuration's, else the scenario's) and, on the fd profile,
    the emulated nodes' keys from [fd] (bench keys only where the controller takes them: the
    virtual interface or [security] allow_bench_key) with the drives' store."""
    if args.config is None:
        if args.fd_store is not None:
            raise ConfigError("--fd-store: needs --config (an fd configuration's [fd] keys)")
        return scenario.wire_profile, None
    from controller.deploy.config import fd_keys, load_config
    from controller.enums import WireProfile
    from controller.wire.fd_freshness import ResetCounterFile
    from plant_emulator.plant.fd_nodes import FdNodes

    _, cfg = load_config(args.config)
    profile = cfg.bus.profile
    if profile is not WireProfile.FD:
        if args.fd_store is not None:
            raise ConfigError("--fd-store: the configuration's wire profile is not fd")
        return profile, None
    if args.fd_store is None:
        raise ConfigError("--fd-store FILE is required on the fd profile (the drives' "
                          "persisted freshness)")
    keys = fd_keys(cfg, args.interface)  # bench keys only where the controller takes them
    # required as the controller's is: with a key of its own, a lost store would let the
    # frames of a controller run before it verify again at the restarted drives
    return profile, FdNodes(keys, ResetCounterFile(args.fd_store, required=not keys.all_bench))


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = StopRequest()
    # the whole run defers stop signals: its loop polls them and ends with zero torque
    with stop.installed(), stop.deferred():
        return _run(args, stop)


def _run(args: argparse.Namespace, stop: StopRequest) -> int:
    writer = None
    try:
        distinct_files(("--exo", args.exo), ("--log", args.log))
        scenario = load_scenario(args.scenario)
        profile, fd = _profile_and_fd(args, scenario)
        cfg = EmulatorConfig(
            period_s=args.free_running or scenario.sample_period_s,
            actuation_delay_s=args.actuation_delay,
            command_timeout_s=_command_timeout_s(
                args, args.free_running or scenario.sample_period_s
            ),
            torque_limit_nm=scenario.control.torque_limit_nm,
            wire_profile=profile,
        )
        faults = fault_plan(args, scenario)
        if faults.kill_time_s("kill_controller") is not None:
            raise ConfigError("kill_controller: the emulator cannot kill the controller")
        bus = open_bus(args.interface, args.channel, args.bitrate,
                       **(_FD_BUS.get(args.interface, {"fd": True}) if fd is not None else {}))
        try:  # the bus shut down whatever ends the run (a plant it cannot build, too)
            writer = open_writer(args.log, flush_period_s=cfg.period_s) if args.log else None
            exo = load_exogenous(args.exo, period_s=cfg.period_s) if args.exo else None
            clock = RealtimeClock() if args.realtime else None
            emu = EmulatorNode(bus, scenario, cfg, recorder=writer, exo=exo, clock=clock,
                               faults=faults, fd=fd)
            should_stop = _killer(emu, faults.kill_time_s("kill_emulator"), stop.requested)
            freeze_heap()
            if args.free_running:
                emu.serve_free_running(
                    RealtimeClock(),
                    args.free_running,
                    args.duration or scenario.duration_s,
                    should_stop=should_stop,
                )
            else:
                emu.serve(
                    args.idle_timeout,
                    args.max_cycles,
                    busy_poll=args.busy_poll,
                    should_stop=should_stop,
                )
        finally:
            bus.shutdown()
    except GimbalError as err:
        print(f"gimbal-emulator: error: {err}", file=sys.stderr)
        return 2
    finally:
        if writer is not None:
            writer.stop()
    if writer is not None and writer.error is not None:  # a full disk: the log ends early
        print(f"gimbal-emulator: error: {writer.error}", file=sys.stderr)
        return 2
    s = emu.stats
    print(
        json.dumps(
            {
                "syncs": s.syncs,
                "commands_applied": s.commands_applied,
                "late_commands": s.late_commands,
                "missing_commands": s.missing_commands,
                "watchdog_trips": s.watchdog_trips,
                "rejected_commands": s.rejected_commands,
                "duplicate_commands": s.duplicate_commands,
                "double_commands": s.double_commands,
                "bus_errors": s.bus_errors,
                "send_errors": s.send_errors,
                "frames_sent": s.frames_sent,
                "drives": {
                    a.name.lower(): {"state": d.state.name, "fault_bits": int(d.faults)}
                    for a, d in emu.drives.items()
                },
                "faults": emu.fault_counts(),
                "final_angle_rad": list(emu.state.angle_rad),
                **({"fd": dict(emu.fd.counts), "fd_highest_reset_counter":
                    emu.fd.receiver.highest_reset_counter} if emu.fd is not None else {}),
            }
        )
    )
    if stop.signum is not None:
        name = signal.Signals(stop.signum).name
        print(f"gimbal-emulator: stopped by {name}: torque removed", file=sys.stderr)
        return 128 + stop.signum
    return 0


def _command_timeout_s(args: argparse.Namespace, period_s: float) -> float | None:
    if args.watchdog_cycles is None:
        return args.command_timeout
    return args.watchdog_cycles * period_s


def _killer(emu: EmulatorNode, kill_s: float | None, requested):
    """should_stop for the service loop; with a kill_emulator fault, the process SIGKILLs
    itself once the node's clock reaches kill_s (no torque removal, no log flush: a kill)."""
    if kill_s is None:
        return requested

    def should_stop() -> bool:
        if emu.now_s() >= kill_s:
            os.kill(os.getpid(), signal.SIGKILL)
        return requested()

    return should_stop


if __name__ == "__main__":
    sys.exit(main())
