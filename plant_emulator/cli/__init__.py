"""`gimbal-hil`: the hardware-in-the-loop harness (one module per subcommand)."""

from __future__ import annotations

import argparse
import importlib
import sys

from controller.errors import GimbalError
from controller.rt_process import StopRequest, Terminated

SUBCOMMANDS = ("compare", "run", "busload", "replay", "plot", "margins", "sweep", "proxy")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gimbal-hil",
        description="Gimbal stabilization controller against its plant emulator over CAN.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(f"plant_emulator.cli.{name}").add_subparser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop = StopRequest()
    args.stop = stop  # bus runs defer stop signals, poll them, and end cleanly
    with stop.installed():
        try:
            return int(args.func(args))
        except GimbalError as err:
            print(f"gimbal-hil {args.command}: error: {err}", file=sys.stderr)
            return 2
        except Terminated as term:
            print(f"gimbal-hil {args.command}: terminated ({term.signal_name})", file=sys.stderr)
            return int(term.code)


if __name__ == "__main__":
    sys.exit(main())
