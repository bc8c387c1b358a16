"""`gimbal-controller`: the controller on the vehicle (or against the emulator).

    gimbal-controller check    --config /etc/gimbal-controller/vehicle.toml
    gimbal-controller rt-check --config vehicle.toml --duration 30 --png rt.png
    gimbal-controller run      --config vehicle.toml          # wall clock, until stopped
    gimbal-controller run      --config emulator --lockstep --duration 10 --arm   # bench

One module per subcommand (``add_subparser`` + ``_do``); each imports what it needs when
it runs, so ``--help`` and ``--version`` load neither the bench (scipy, matplotlib) nor
the DBC. Without a subcommand the arguments are those of ``run``.

Exit codes: one meaning each (:data:`EXIT_CODES`, printed by ``--help``), so that the
systemd unit can tell what to retry: a configuration error is not retried
(``RestartPreventExitStatus=``), a bus not ready is waited for inside the process first.
A configuration error is one line on stderr, or check's FAIL line (a file that is not
TOML, a key out of range, a DBC that is not the wire contract, ...).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from controller.cli.options import OneLineParser, add_version_argument, run_guarded

SUBCOMMANDS = {"run": "run", "check": "check", "rt-check": "rt_check"}
EXIT_OK = 0
EXIT_INTERNAL = 1  # an unexpected exception (Python's own exit code of a traceback)
EXIT_CONFIG = 2  # also argparse's exit code of bad usage: the input given is wrong
EXIT_ERROR = EXIT_CONFIG
EXIT_CHECK_FAILED = 3
EXIT_BUS = 4
EXIT_FAULT = 5
SIGNAL_BASE = 128

EXIT_CODES = (
    ("0", "ok: check passed, or the run ended (--duration) in READY or ACTIVE"),
    ("1", "internal error (a traceback: a bug)"),
    ("2", "configuration or usage error, the key or file named (not to be retried)"),
    ("3", "check failed (each FAIL line names what)"),
    ("4", "bus not ready within watchdogs.bus_ready_timeout_s, or it failed; or the run "
          "ended in INIT: no drive answered"),
    ("5", "the run ended in FAULT (the bits in the event=stop line)"),
    ("128+N", "stopped by signal N after the zero-torque cycle (143 SIGTERM, 130 SIGINT; "
              "141: the reader of stdout went away)"),
)


def exit_codes_text() -> str:
    return "exit codes:\n" + "\n".join(f"  {code:<6} {what}" for code, what in EXIT_CODES)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="gimbal-controller",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=exit_codes_text(),
    )
    add_version_argument(parser)
    sub = parser.add_subparsers(dest="command", required=True, metavar="{run,check,rt-check}")
    for name, module in SUBCOMMANDS.items():
        importlib.import_module(f"controller.cli.{module}").add_subparser(sub, name)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv.insert(0, "run")  # the flag-only form of earlier versions is `run`
    args = build_parser().parse_args(argv)
    from controller.errors import ConfigError
    from controller.wire.contract import verify_dbc

    try:
        verify_dbc()  # no command starts on a DBC that is not the wire contract
    except ConfigError as err:
        print(f"gimbal-controller {args.command}: error: {err}", file=sys.stderr)
        return EXIT_ERROR
    # `| head`: exit 141; `> report.txt` on a full disk: one line, exit 2
    return run_guarded(f"gimbal-controller {args.command}", lambda: int(args.func(args)))
