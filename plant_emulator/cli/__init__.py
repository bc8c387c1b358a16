"""`gimbal-hil`: the hardware-in-the-loop harness (one module per subcommand)."""

from __future__ import annotations

import argparse
import importlib
import signal
import sys

from controller.errors import GimbalError

SUBCOMMANDS = ("compare", "run", "busload", "replay", "plot")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gimbal-hil",
        description="Gimbal stabilization controller against its plant emulator over CAN.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(f"plant_emulator.cli.{name}").add_subparser(subparsers)
    return parser


class _Terminated(SystemExit):
    """SIGTERM, raised in the main thread so that every finally block runs (logs closed)."""


def _terminate(signum, frame) -> None:  # noqa: ARG001
    raise _Terminated(128 + signum)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(args.func(args))
    except GimbalError as err:
        print(f"gimbal-hil {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gimbal-hil {args.command}: interrupted", file=sys.stderr)
        return 130
    except _Terminated as term:
        print(f"gimbal-hil {args.command}: terminated (SIGTERM)", file=sys.stderr)
        return int(term.code)
    finally:
        signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
