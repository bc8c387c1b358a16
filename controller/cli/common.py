"""What the subcommands share: the configuration with its command-line overrides, the
`logging` set-up, structured log lines, the laws."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

import can.cli

from controller.errors import ConfigError

log = logging.getLogger("gimbal-controller")

DESIGN_NAMES = ("pd", "fl", "ude", "ude2")  # checked against controller.enums.Design at load


def add_config_arguments(p: argparse.ArgumentParser) -> None:
    """--config, --set and the bus/loop flags that override the file."""
    p.add_argument(
        "--config",
        required=True,
        metavar="FILE|NAME",
        help="deployment configuration (TOML), or a shipped example: emulator, vehicle-can0",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="TABLE.KEY=VALUE",
        help="override one key (TOML value syntax), e.g. --set loop.period_s=0.002",
    )
    can.cli.add_bus_arguments(p, group_title="bus (overrides [bus])")
    p.add_argument("--design", default=None, help="override design.design (pd, fl, ude, ...)")
    g = p.add_argument_group("loop (overrides [loop])")
    g.add_argument("--max-hold-cycles", type=int, default=None, help="loop.max_hold_cycles")
    g.add_argument("--lockstep-wait", type=float, default=None, metavar="S",
                   help="loop.lockstep_wait_s")
    g.add_argument("--input-deadline", type=float, default=None, metavar="FRACTION",
                   help="loop.input_deadline_s as a fraction of loop.period_s")
    g.add_argument("--busy-poll", action="store_true", default=None, help="loop.busy_poll = true")


def overrides_from_args(args: argparse.Namespace, data: dict[str, Any]) -> list[tuple[str, Any]]:
    """(table.key, value) pairs from the flags, in a fixed order, then every --set."""
    from controller.deploy.config import parse_override

    out: list[tuple[str, Any]] = []
    for attr, key in (("interface", "bus.interface"), ("channel", "bus.channel"),
                      ("bitrate", "bus.bitrate_bit_s")):
        if attr in args:  # can.cli's arguments are absent unless given
            out.append((key, getattr(args, attr)))
    for attr in ("fd", "data_bitrate"):
        if attr in args:
            out.append((f"bus.options.{attr}", getattr(args, attr)))
    if "timing" in args:
        raise ConfigError("--timing has no TOML form here: set the bit timing with "
                          "the interface's own keys in [bus.options]")
    for k, v in getattr(args, "bus_kwargs", {}).items():
        out.append((f"bus.options.{k}", v))
    if args.design is not None:
        out.append(("design.design", args.design))
    if args.max_hold_cycles is not None:
        out.append(("loop.max_hold_cycles", args.max_hold_cycles))
    if args.lockstep_wait is not None:
        out.append(("loop.lockstep_wait_s", args.lockstep_wait))
    if args.input_deadline is not None:
        period = data.get("loop", {}).get("period_s")
        if not isinstance(period, int | float):
            raise ConfigError("--input-deadline needs loop.period_s in the configuration")
        out.append(("loop.input_deadline_s", args.input_deadline * period))
    if args.busy_poll:
        out.append(("loop.busy_poll", True))
    if getattr(args, "log", None) is not None:
        out.append(("logging.bus_log", str(args.log)))
    out.extend(parse_override(text) for text in args.set)
    return out


def load_from_args(args: argparse.Namespace):
    """(path, DeploymentConfig) of --config with every override applied."""
    from controller.deploy.config import config_from_dict, load_raw, set_key
    from controller.tables import in_file

    path, data = load_raw(args.config)
    with in_file(path):
        for dotted, value in overrides_from_args(args, data):
            set_key(data, dotted, value)
        return path, config_from_dict(data)


def run_deferring_stops(command: str, args: argparse.Namespace, run) -> int:
    """``run(args, stop)`` with SIGTERM/SIGINT deferred for all of it (its loop polls
    them and ends with the zero-torque cycle); a GimbalError is one line on stderr,
    prefixed with `command`: exit 4 for a bus error, else 2 (the configuration)."""
    from controller.cli import EXIT_BUS, EXIT_CONFIG
    from controller.deploy.rt_process import StopRequest
    from controller.errors import BusError, GimbalError

    stop = StopRequest()
    with stop.installed(), stop.deferred():
        try:
            return run(args, stop)
        except GimbalError as err:
            error_line(f"{command}: error: {err}")
            return EXIT_BUS if isinstance(err, BusError) else EXIT_CONFIG


def error_line(text: str) -> None:
    """One line on stderr, at the journal's error priority when stderr is the journal."""
    from controller.deploy.journal import SD_ERR, prefixed, stderr_is_journal

    print(prefixed(text, SD_ERR) if stderr_is_journal() else text, file=sys.stderr)


def setup_logging(level: str = "INFO") -> None:
    """The standard `logging` to stderr; under systemd (stderr is $JOURNAL_STREAM) each line
    starts with its journald priority (controller.deploy.journal) and has no timestamp of
    our own (the journal stamps every line)."""
    from controller.deploy.journal import JournalFormatter, stderr_is_journal

    journal = stderr_is_journal()
    fmt = "%(levelname)s %(message)s" if journal else \
        "%(asctime)s.%(msecs)03d %(levelname)s %(message)s"
    root = logging.getLogger()
    for handler in list(root.handlers):
        if getattr(handler, "_gimbal", False):
            root.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    handler._gimbal = True  # type: ignore[attr-defined]
    formatter = JournalFormatter if journal else logging.Formatter
    handler.setFormatter(formatter(fmt, datefmt="%Y-%m-%dT%H:%M:%S"))
    root.addHandler(handler)
    log.setLevel(level)


def _value(v: Any) -> str:
    text = str(v)
    return f'"{text}"' if (" " in text or not text) else text


def kv(event: str, **fields: Any) -> str:
    """A structured log line: ``event=NAME key=value ...`` (values with spaces quoted)."""
    return " ".join([f"event={event}"] + [f"{k}={_value(v)}" for k, v in fields.items()])


def make_laws(cfg):
    """Every design's law from [design] (the run may switch between them)."""
    from controller.enums import Design
    from controller.laws.design import make_law

    spec = cfg.design
    return {d: make_law(d, spec.model, spec.control) for d in Design}


def wire_identity(profile=None) -> tuple[str, str, str]:
    """(DBC version, hash label, hex hash): the wire hash of ``profile`` (a WireProfile;
    None: the default, relative), as the node's IDENTITY frames carry it on that profile's
    bus, where the codec has one (wire contract v2: SHA-256 over the canonical wire
    description), else the SHA-256 of the DBC file itself, labelled as such."""
    import hashlib

    from controller.wire import wire_hash as identity
    from controller.wire.specs import DBC_PATH, load_database

    version = str(load_database().version or "")
    wire_hash = getattr(identity, "wire_hash", None)
    if callable(wire_hash):
        value = wire_hash() if profile is None else wire_hash(profile)
        text = value.hex() if isinstance(value, bytes | bytearray) else f"{value:08x}" \
            if isinstance(value, int) else str(value)
        return version, "wire hash", text
    digest = hashlib.sha256(Path(DBC_PATH).read_bytes()).hexdigest()
    return version, "DBC file SHA-256", digest
