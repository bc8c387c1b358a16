"""Play the attacks of issue 9 on any python-can bus (a test instrument: never on a vehicle
in service).  Thin layer over ``plant_emulator.bench.attacks``, which the tests use.

    .venv/bin/python tools/attacker.py -i virtual -c gimbal disarm --at 500 --duration 5
    .venv/bin/python tools/attacker.py -i socketcan -c vcan0 torque --start 300 --cycles 200
    .venv/bin/python tools/attacker.py -i udp_multicast -c 239.74.163.2 silence --duration 10
    .venv/bin/python tools/attacker.py -i socketcan -c vcan0 dbc-skew \\
        --far-interface socketcan --far-channel vcan1 \\
        --replace "(1.5e-06,0) [-3.141594|3.141594]" "(3e-06,0) [-3.141594|3.141594]"

Cycles are the controller's, read from SYNC on the bus.  Message and signal names are the
DBC's (``--message`` points an operator attack at another frame, e.g. a v2 one).  At the end
it prints each frame it sent with its cycle.
"""

from __future__ import annotations

import argparse
import sys
import time

import can

from controller.enums import Design
from plant_emulator.bench import attacks as atk


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=10.0, help="seconds to listen (s)")


def _add_subparsers(sub) -> None:
    p = sub.add_parser("disarm", help="forged Disarm at a cycle")
    p.add_argument("--at", type=int, required=True)
    p.add_argument("--message", default=atk.OPERATOR_CMD)
    _common(p)
    p = sub.add_parser("arm", help="forged Arm once the controller reports READY")
    p.add_argument("--from-cycle", type=int, default=0)
    p.add_argument("--message", default=atk.OPERATOR_CMD)
    _common(p)
    p = sub.add_parser("clear-rearm", help="forged ClearFaults+Arm once the drives answer "
                       "again after a FAULT")
    p.add_argument("--feedback", default="AXIS_FB_THETA")
    p.add_argument("--message", default=atk.OPERATOR_CMD)
    _common(p)
    p = sub.add_parser("design", help="forged Disarm+Design+Arm: a design switch while ACTIVE")
    p.add_argument("--at", type=int, required=True)
    p.add_argument("--design", choices=[d.name.lower() for d in Design], default="pd")
    p.add_argument("--message", default=atk.OPERATOR_CMD)
    _common(p)
    p = sub.add_parser("setpoint", help="forged setpoint (default: psi at the DBC maximum, "
                       "past gimbal lock)")
    p.add_argument("--at", type=int, required=True)
    p.add_argument("--setpoint-rad", type=float, nargs=3, default=None,
                   metavar=("PHI", "PSI", "THETA"))
    p.add_argument("--message", default=atk.OPERATOR_CMD)
    _common(p)
    p = sub.add_parser("torque", help="forged TORQUE_CMD right after each SYNC")
    p.add_argument("--start", type=int, required=True)
    p.add_argument("--cycles", type=int, default=200)
    p.add_argument("--torque-nm", type=float, nargs=3, default=(0.0, 40000.0, 40000.0),
                   metavar=("PHI", "PSI", "THETA"))
    p.add_argument("--message", default=atk.TORQUE_CMD)
    _common(p)
    p = sub.add_parser("replay", help="capture a frame after one cycle, resend it at another")
    p.add_argument("--message", default=atk.OPERATOR_CMD)
    p.add_argument("--capture-at", type=int, default=0)
    p.add_argument("--replay-at", type=int, required=True)
    _common(p)
    p = sub.add_parser("silence", help="send nothing; report how long the controller stays "
                       "ACTIVE after the last operator frame")
    p.add_argument("--message", default=atk.OPERATOR_CMD)
    _common(p)
    p = sub.add_parser("dbc-skew", help="bridge to a far bus whose nodes then look built "
                       "from another DBC (text replacements of dbc/gimbal.dbc)")
    p.add_argument("--far-interface", required=True)
    p.add_argument("--far-channel", required=True)
    p.add_argument("--replace", nargs=2, action="append", required=True, metavar=("OLD", "NEW"))
    _common(p)


def build_attacks(args: argparse.Namespace, forger: atk.Forger) -> list:
    """The attacks a parsed command line asks for (dbc-skew excepted: it is a bridge)."""
    cmd = args.command
    if cmd == "disarm":
        return [atk.forged_disarm(args.at, args.message)]
    if cmd == "arm":
        return [atk.forged_arm_from_ready(args.from_cycle, args.message)]
    if cmd == "clear-rearm":
        return [atk.forged_clear_and_rearm(args.feedback, args.message)]
    if cmd == "design":
        return [atk.forged_design_switch(args.at, int(Design[args.design.upper()]),
                                         args.message)]
    if cmd == "setpoint":
        sp = args.setpoint_rad or (0.0, forger.signal_maximum(args.message, "SetpointPsi"), 0.0)
        return [atk.forged_setpoint(args.at, tuple(sp), args.message)]
    if cmd == "torque":
        return [atk.torque_hijack(args.start, args.cycles, tuple(args.torque_nm), args.message)]
    if cmd == "replay":
        return [atk.ReplayOnce("replay", args.message, atk.at_cycle(args.capture_at),
                               atk.at_cycle(args.replay_at))]
    if cmd == "silence":
        return [atk.SilenceProbe(args.message)]
    raise ValueError(f"not an attack: {cmd}")


def _serve_proxy(args, bus: can.BusABC) -> int:
    skew = atk.skewed_database([tuple(r) for r in args.replace])
    far = can.Bus(interface=args.far_interface, channel=args.far_channel)
    try:
        proxy = atk.DbcSkewProxy(bus, far, skew)
        end = time.monotonic() + args.duration
        while time.monotonic() < end:
            if not proxy.poll():
                time.sleep(0.0002)
    finally:
        far.shutdown()
    print(f"translated {proxy.translated_frames} frames of "
          f"{sorted(atk.differing_messages(proxy.true_db, skew))}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-i", "--interface", default="virtual")
    parser.add_argument("-c", "--channel", default="gimbal")
    parser.add_argument("-b", "--bitrate", type=int, default=None)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_subparsers(sub)
    args = parser.parse_args(argv)
    kwargs = {"bitrate": args.bitrate} if args.bitrate else {}
    bus = can.Bus(interface=args.interface, channel=args.channel, **kwargs)
    try:
        if args.command == "dbc-skew":
            return _serve_proxy(args, bus)
        forger = atk.Forger()
        attacks = build_attacks(args, forger)
        attacker = atk.Attacker(bus, attacks, forger)
        try:
            attacker.serve(args.duration)
        except KeyboardInterrupt:
            pass
    finally:
        bus.shutdown()
    for record in attacker.sent:
        print(f"cycle {record.cycle}: {record.label} ({record.message}, "
              f"id 0x{record.frame.arbitration_id:03X}, data {bytes(record.frame.data).hex()})")
    for attack in attacks:
        if isinstance(attack, atk.SilenceProbe):
            print(f"last operator frame at cycle {attack.last_operator_cycle}; controller "
                  f"ACTIVE {attack.active_cycles_without_operator()} cycles after it")
    if attacker.send_errors:
        print(f"{attacker.send_errors} send errors", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
