"""`gimbal-controller`: the controller as its own process on any python-can bus.

gimbal-controller --interface socketcan --channel can0 --design ude --realtime
gimbal-controller -i udp_multicast -c 239.74.163.2 --design ude --duration 10 --log c.asc
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from dataclasses import replace
from pathlib import Path

import can

from controller.bus import add_bus_arguments, open_bus
from controller.clock import LockstepClock, RealtimeClock
from controller.enums import Design, OperatorCommandKind
from controller.errors import GimbalError
from controller.laws.design import make_law
from controller.loop_config import LoopConfig
from controller.model import ZERO3
from controller.operator import OperatorEvent, OperatorGate
from controller.rt_process import StopRequest, freeze_heap
from controller.runtime import ControllerNode, format_timing_us
from controller.scenario import load_scenario
from controller.secoc import load_key
from controller.supervision_config import SupervisionConfig

DESIGNS = {d.name.lower(): d for d in Design}


def _flush_each_cycle(writer):
    """on_cycle hook: hand the cycle's frames to the OS, so a crash loses at most one cycle."""
    fh = getattr(writer, "file", None)
    if fh is None:
        return None
    return lambda k, node: fh.flush()  # noqa: ARG005


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gimbal-controller", description=__doc__.splitlines()[0])
    add_bus_arguments(p)
    p.add_argument("--scenario", default="paper", help="scenario (controller model and spec)")
    p.add_argument("--design", choices=sorted(DESIGNS), default="ude")
    p.add_argument("--duration", type=float, default=None, help="run length, s")
    p.add_argument("--realtime", action="store_true", help="wall clock (default: lockstep)")
    p.add_argument(
        "--arm",
        action="store_true",
        help="bench: arm at start without an operator frame, and run without the operator "
        "heartbeat (there is no operator)",
    )
    p.add_argument("--key-file", type=Path, default=None, help="operator key file (mode 0600)")
    p.add_argument("--key-kcv", default="", help="the key's check value (hex, 6 digits)")
    p.add_argument(
        "--bench",
        action="store_true",
        help="accept the committed bench key on a bus other than 'virtual' (bench only)",
    )
    p.add_argument("--max-hold-cycles", type=int, default=3)
    p.add_argument(
        "--lockstep-wait",
        type=float,
        default=2.0,
        metavar="S",
        help="lockstep: wall-clock bound of a cycle's wait for the feedback, s; after "
        "--max-hold-cycles without it (FAULT) cycles stop waiting",
    )
    p.add_argument(
        "--input-deadline",
        type=float,
        default=0.6,
        metavar="FRACTION",
        help="--realtime: wait for the feedback up to this fraction of the period "
        "(default 0.6; lockstep waits until it has arrived)",
    )
    p.add_argument(
        "--busy-poll",
        action="store_true",
        help="real time: poll the bus without blocking (run pinned to a core: taskset -c N)",
    )
    p.add_argument("--log", type=Path, default=None, help="log all traffic (format by extension)")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = StopRequest()
    # the whole run defers stop signals: its loop polls them and ends with zero torque
    with stop.installed(), stop.deferred():
        return _run(args, stop)


def _run(args: argparse.Namespace, stop: StopRequest) -> int:
    writer = None
    try:
        scenario = load_scenario(args.scenario)
        duration = args.duration if args.duration is not None else scenario.duration_s
        period = scenario.sample_period_s
        loop = LoopConfig(
            period_s=period,
            input_deadline_s=args.input_deadline * period,
            max_hold_cycles=args.max_hold_cycles,
            lockstep_wait_s=args.lockstep_wait,
            busy_poll=args.busy_poll,
        )
        laws = {d: make_law(d, scenario.nominal, scenario.control) for d in Design}
        bus = open_bus(args.interface, args.channel, args.bitrate)
        writer = can.Logger(str(args.log)) if args.log else None
        clock = RealtimeClock() if args.realtime else LockstepClock()
        key = None
        if args.key_file is not None:
            key = load_key(
                args.key_file,
                expected_kcv_hex=args.key_kcv,
                allow_bench_key=args.bench or args.interface == "virtual",
            )
        supervision = SupervisionConfig.bench(scenario.control.torque_limit_nm, scenario.nominal)
        if args.arm:
            supervision = replace(supervision, operator_timeout_s=None)
        node = ControllerNode(
            bus,
            laws,
            DESIGNS[args.design],
            loop,
            clock,
            supervision=supervision,
            operator=OperatorGate(key),
            recorder=writer,
            on_cycle=_flush_each_cycle(writer),
            should_stop=stop.requested,
        )
        if args.arm:
            node.request(OperatorEvent(OperatorCommandKind.ARM, DESIGNS[args.design], ZERO3, 0))
        try:
            freeze_heap()
            stats = node.run(int(round(duration / period)))
        finally:
            node.shutdown()
            bus.shutdown()
    except GimbalError as err:
        print(f"gimbal-controller: error: {err}", file=sys.stderr)
        return 2
    finally:
        if writer is not None:
            writer.stop()
    summary = {
        "state": node.state.name,
        "fault_bits": int(node.faults),
        "cycles": stats.cycles,
        "missed_deadlines": stats.missed_deadlines,
        "input_misses": stats.input_misses,
        "fault_cycles": stats.fault_cycles,
        "frames_sent": stats.frames_sent,
        "frames_received": stats.frames_received,
        "send_errors": stats.send_errors,
        "recv_errors": stats.recv_errors,
        "lockstep_timeouts": stats.lockstep_timeouts,
        "last_torque_nm": list(node.last_torque_nm),
        "timing_us": stats.timing_us(),
    }
    code = 0 if stop.signum is None else 128 + stop.signum
    if stop.signum is not None:
        name = signal.Signals(stop.signum).name
        print(f"gimbal-controller: stopped by {name} after {stats.cycles} cycles", file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
        return code
    timing = summary.pop("timing_us")
    print(" ".join(f"{k}={v}" for k, v in summary.items()))
    print("\n".join(format_timing_us(timing)))
    return code


if __name__ == "__main__":
    sys.exit(main())
