"""Play the attacks of issue 9 on any python-can bus (a test instrument: never on a vehicle
in service).  Thin layer over ``plant_emulator.bench.attacks``, which the tests use.

    .venv/bin/python tools/attacker.py -i virtual -c gimbal disarm --at 500 --duration 5
    .venv/bin/python tools/attacker.py -i socketcan -c vcan0 torque --start 300 --cycles 200
    .venv/bin/python tools/attacker.py -i socketcan -c vcan0 swap-setpoint --from-cycle 0
    .venv/bin/python tools/attacker.py -i socketcan -c vcan0 frame --at 300 \\
        --message SYNC --signal SyncCounter=45
    .venv/bin/python tools/attacker.py -i udp_multicast -c 239.74.163.2 silence --duration 10
    .venv/bin/python tools/attacker.py -i socketcan -c vcan0 dbc-skew \\
        --far-interface socketcan --far-channel vcan1 --identity IDENTITY_DRV_PSI \\
        --replace "(1.5e-06,0) [-3.141594|3.141594]" "(3e-06,0) [-3.141594|3.141594]"

The attacker has the DBC (E2E data IDs, the implicit cycle freshness) but not the operator
key: a forged OPERATOR_AUTH carries the operator's next freshness and a guessed MAC.
Cycles are the controller's, read from SYNC on the bus.  Message and signal names are the
DBC's (``--message`` points an attack at another frame).  At the end it prints each frame
it sent with its cycle, and what the controller reported on the bus meanwhile (its fault
and warning bits in CTRL_STATUS, its auth_rejected and intrusions counters).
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


def _signal(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name, float(value)


def _add_subparsers(sub) -> None:
    p = sub.add_parser("disarm", help="forged DISARM (OPERATOR_AUTH, guessed MAC) at a cycle")
    p.add_argument("--at", type=int, required=True)
    p.add_argument("--message", default=atk.OPERATOR_AUTH)
    _common(p)
    p = sub.add_parser("arm", help="forged ARM once the controller reports READY")
    p.add_argument("--from-cycle", type=int, default=0)
    p.add_argument("--message", default=atk.OPERATOR_AUTH)
    _common(p)
    p = sub.add_parser("clear-rearm", help="forged CLEAR_FAULTS + ARM once the controller "
                       "reports FAULT")
    p.add_argument("--from-cycle", type=int, default=0)
    p.add_argument("--message", default=atk.OPERATOR_AUTH)
    _common(p)
    p = sub.add_parser("design", help="forged SELECT_DESIGN (a design switch while ACTIVE)")
    p.add_argument("--at", type=int, required=True)
    p.add_argument("--design", choices=[d.name.lower() for d in Design], default="pd")
    p.add_argument("--message", default=atk.OPERATOR_AUTH)
    _common(p)
    p = sub.add_parser("setpoint", help="forged OPERATOR_SETPOINT + OPERATOR_AUTH (default: "
                       "psi at the DBC maximum, past gimbal lock)")
    p.add_argument("--at", type=int, required=True)
    p.add_argument("--setpoint-rad", type=float, nargs=3, default=None,
                   metavar=("PHI", "PSI", "THETA"))
    _common(p)
    p = sub.add_parser("swap-setpoint", help="an OPERATOR_SETPOINT right after each genuine "
                       "one (before the OPERATOR_AUTH that covers it)")
    p.add_argument("--from-cycle", type=int, default=0)
    p.add_argument("--times", type=int, default=None, help="how many (default: every one)")
    p.add_argument("--setpoint-rad", type=float, nargs=3, default=(0.0, 1.0, 0.0),
                   metavar=("PHI", "PSI", "THETA"))
    _common(p)
    p = sub.add_parser("torque", help="forged TORQUE_CMD right after each SYNC (alive "
                       "counter and CRC with the cycle freshness of that SYNC)")
    p.add_argument("--start", type=int, required=True)
    p.add_argument("--cycles", type=int, default=200)
    p.add_argument("--torque-nm", type=float, nargs=3, default=(0.0, 40000.0, 40000.0),
                   metavar=("PHI", "PSI", "THETA"))
    p.add_argument("--message", default=atk.TORQUE_CMD)
    _common(p)
    p = sub.add_parser("frame", help="one forged frame of any message right after SYNC "
                       "(e.g. CTRL_STATUS, SYNC, IDENTITY_CTRL)")
    p.add_argument("--at", type=int, required=True)
    p.add_argument("--message", required=True)
    p.add_argument("--signal", type=_signal, action="append", default=[],
                   metavar="NAME=VALUE", help="a physical signal value (others 0)")
    _common(p)
    p = sub.add_parser("replay", help="record the operator's OPERATOR_SETPOINT + "
                       "OPERATOR_AUTH after one cycle, resend both verbatim at another")
    p.add_argument("--capture-at", type=int, default=0)
    p.add_argument("--auth-command", type=int, default=None,
                   help="only an OPERATOR_AUTH with this Command (0 HEARTBEAT .. 4 SELECT_DESIGN)")
    p.add_argument("--replay-at", type=int, required=True)
    _common(p)
    p = sub.add_parser("silence", help="send nothing; report how long the controller stays "
                       "ACTIVE after the last operator frame")
    p.add_argument("--message", default=atk.OPERATOR_AUTH)
    _common(p)
    p = sub.add_parser("dbc-skew", help="bridge to a far bus whose nodes then look built "
                       "from another DBC (text replacements of dbc/gimbal.dbc)")
    p.add_argument("--far-interface", required=True)
    p.add_argument("--far-channel", required=True)
    p.add_argument("--replace", nargs=2, action="append", default=[], metavar=("OLD", "NEW"))
    p.add_argument("--identity", action="append", default=[], metavar="MESSAGE",
                   help="an IDENTITY_* message of the far nodes: it carries the skewed "
                        "DBC's wire hash")
    p.add_argument("--from-cycle", type=int, default=0, help="the skew starts here")
    _common(p)


def build_attacks(args: argparse.Namespace, forger: atk.Forger) -> list:
    """The attacks a parsed command line asks for (dbc-skew excepted: it is a bridge)."""
    cmd = args.command
    if cmd == "disarm":
        return [atk.forged_disarm(args.at, args.message)]
    if cmd == "arm":
        return [atk.forged_arm_from_ready(args.from_cycle, args.message)]
    if cmd == "clear-rearm":
        return [atk.forged_clear_and_rearm(args.from_cycle, args.message)]
    if cmd == "design":
        return [atk.forged_design_switch(args.at, int(Design[args.design.upper()]),
                                         args.message)]
    if cmd == "setpoint":
        sp = args.setpoint_rad or (
            0.0, forger.signal_maximum(atk.OPERATOR_SETPOINT, "SetpointPsi"), 0.0)
        return [atk.forged_setpoint(args.at, tuple(sp))]
    if cmd == "swap-setpoint":
        return [atk.swapped_setpoint(args.from_cycle, tuple(args.setpoint_rad), args.times)]
    if cmd == "torque":
        return [atk.torque_hijack(args.start, args.cycles, tuple(args.torque_nm), args.message)]
    if cmd == "frame":
        forger.db.get_message_by_name(args.message)  # KeyError now, not at the trigger
        return [atk.forged_frame(args.at, args.message, dict(args.signal))]
    if cmd == "replay":
        capture = (atk.on_frame(atk.OPERATOR_AUTH, args.capture_at)
                   if args.auth_command is None
                   else atk.auth_command(args.auth_command, args.capture_at))
        return [atk.replayed_operator(capture, atk.at_cycle(args.replay_at), "replay")]
    if cmd == "silence":
        return [atk.SilenceProbe(args.message)]
    raise ValueError(f"not an attack: {cmd}")


def _serve_proxy(args, bus: can.BusABC) -> int:
    skew = atk.skewed_database([tuple(r) for r in args.replace])
    far = can.Bus(interface=args.far_interface, channel=args.far_channel)
    try:
        proxy = atk.DbcSkewProxy(bus, far, skew, identity_messages=args.identity,
                                 from_cycle=args.from_cycle)
        end = time.monotonic() + args.duration
        while time.monotonic() < end:
            if not proxy.poll():
                time.sleep(0.0002)
    finally:
        far.shutdown()
    print(f"translated {proxy.translated_frames} frames of "
          f"{sorted(atk.differing_messages(proxy.true_db, skew) | set(proxy.overrides))}; "
          f"skewed wire hash 0x{atk.wire_hash_of(skew):08X}")
    return 0


def report(attacker: atk.Attacker, attacks: list) -> list[str]:
    """What was sent (with its cycle) and what the controller said on the bus."""
    lines = [f"cycle {r.cycle}: {r.label} ({r.message}, id 0x{r.frame.arbitration_id:03X}, "
             f"data {bytes(r.frame.data).hex()})" for r in attacker.sent]
    for attack in attacks:
        if isinstance(attack, atk.SilenceProbe):
            lines.append(f"last operator frame at cycle {attack.last_operator_cycle}; "
                         f"controller ACTIVE {attack.active_cycles_without_operator()} "
                         f"cycles after it")
    view = attacker.view
    first = attacker.sent[0].cycle if attacker.sent else None
    if first is not None:
        after = [s for s in view.statuses if s.cycle >= first]
        if after:
            s = after[0]
            lines.append(f"first CTRL_STATUS from cycle {first}: cycle {s.cycle} "
                         f"{s.state.name} faults 0x{s.fault_bits:04X} "
                         f"warnings 0x{s.warning_bits:02X}")
    for name in ("auth_rejected", "intrusions"):
        seen = view.count_seen(name)
        if seen:
            lines.append(f"controller counter {name} = {seen[-1][1]} (cycle {seen[-1][0]})")
    return lines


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
    for line in report(attacker, attacks):
        print(line)
    if attacker.send_errors:
        print(f"{attacker.send_errors} send errors", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
