"""The one place a python-can bus is built from configuration.

Arguments are spelled as python-can's own tools spell them (interface, channel,
bitrate); anything not given comes from python-can's configuration file / environment
(can.util.load_config), so `can0` on the vehicle is `--interface socketcan --channel can0`.

Bus hygiene for a deployment (:func:`open_configured_bus`): acceptance filters built from
the DBC (the frames this node receives, and its own IDs, which a foreign-sender check must
see), in the kernel on SocketCAN; a bit rate that python-can would silently drop on an
interface that cannot set it is compared with the kernel's (SocketCAN) or reported.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import can

from controller.errors import BusError
from controller.numbers import BITRATE

CAN_SFF_MASK = 0x7FF  # an exact 11-bit identifier


def open_bus(
    interface: str | None, channel: str | None, bitrate: int | None = None, **kwargs
) -> can.BusABC:
    """Open a bus; a failure is a BusError naming the interface and channel."""
    config = {
        k: v
        for k, v in dict(interface=interface, channel=channel, bitrate=bitrate).items()
        if v is not None
    }
    config.update(kwargs)
    try:
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as err:
        shown = {k: (f"{len(v)} filters" if k == "can_filters" else v) for k, v in config.items()}
        hint = ""
        if getattr(err, "errno", None) == 97 or "Address family not supported" in str(err):
            hint = " (this kernel has no CAN: modprobe can-raw, or a kernel with CAN)"
        elif "interface" not in config and "Unknown interface type" in str(err):
            hint = (" (no interface given, and none in python-can's configuration: "
                    "-i/--interface, e.g. -i socketcan -c can0)")
        raise BusError(f"cannot open CAN bus {shown}: {err}{hint}") from err


def add_bus_arguments(parser) -> None:
    """--interface/--channel/--bitrate, like python-can's can.logger and can.player."""
    parser.add_argument(
        "-i",
        "--interface",
        default=None,
        help="python-can interface (virtual, socketcan, udp_multicast, ...)",
    )
    parser.add_argument(
        "-c", "--channel", default=None, help="channel, e.g. can0, vcan0, 239.74.163.2"
    )
    parser.add_argument("-b", "--bitrate", type=BITRATE, default=None, help="bitrate in bit/s")


# ----------------------------------------------------------------------------- filters


def node_frame_ids(node: str, profile=None) -> tuple[frozenset[int], frozenset[int]]:
    """(IDs `node` receives, IDs `node` sends) in `profile` (default: the default wire
    profile), from the DBC's receivers and senders."""
    from controller.wire.profiles import DEFAULT_PROFILE, profile_view
    from controller.wire.specs import load_database

    ids = profile_view(DEFAULT_PROFILE if profile is None else profile).frame_ids
    messages = [m for m in load_database().messages if m.frame_id in ids]
    received = frozenset(m.frame_id for m in messages if node in m.receivers)
    sent = frozenset(m.frame_id for m in messages if node in m.senders)
    return received, sent


def receive_filters(node: str = "CTRL", profile=None) -> list[dict[str, Any]]:
    """python-can ``can_filters`` admitting exactly what `node` reads plus its own IDs
    (standard 11-bit frames) in `profile` (default: the default one), sorted by ID."""
    received, sent = node_frame_ids(node, profile)
    return [
        {"can_id": i, "can_mask": CAN_SFF_MASK, "extended": False}
        for i in sorted(received | sent)
    ]


def format_filters(filters: Iterable[dict[str, Any]]) -> str:
    """candump's spelling of the filters: ``080:7FF,100:7FF,...``."""
    return ",".join(f"{f['can_id']:03X}:{f['can_mask']:03X}" for f in filters)


# ----------------------------------------------------------------------------- SocketCAN


@dataclass(frozen=True, slots=True)
class LinkState:
    """A SocketCAN interface as the kernel reports it (`ip -details -json link show`).

    kind: "can", "vcan", ...; operstate: "UP", "DOWN", ...; can_state: "ERROR-ACTIVE",
    "ERROR-PASSIVE", "BUS-OFF", ... (None for vcan); bitrate_bit_s: the configured bit
    rate (None for vcan, which has none); restart_ms: bus-off auto-restart (0 = off);
    txqueuelen: frames the transmit queue holds.
    """

    name: str
    kind: str
    operstate: str
    can_state: str | None
    bitrate_bit_s: int | None
    sample_point: str | None
    restart_ms: int | None
    txqueuelen: int | None
    berr_tx: int | None
    berr_rx: int | None

    def describe(self) -> str:
        parts = [f"{self.name}: {self.kind}, {self.operstate}"]
        if self.can_state:
            parts.append(f"state {self.can_state}")
        if self.bitrate_bit_s is not None:
            parts.append(f"bitrate {self.bitrate_bit_s} bit/s (sample point {self.sample_point})")
        if self.restart_ms is not None:
            parts.append(f"restart-ms {self.restart_ms}")
        if self.txqueuelen is not None:
            parts.append(f"txqueuelen {self.txqueuelen}")
        if self.berr_tx is not None:
            parts.append(f"error counters tx {self.berr_tx} rx {self.berr_rx}")
        return ", ".join(parts)


def parse_link_json(text: str) -> LinkState:
    """The first interface of `ip -details -json link show DEV` output."""
    entries = json.loads(text)
    if not entries:
        raise BusError("ip printed no interface")
    e = entries[0]
    info = e.get("linkinfo", {})
    data = info.get("info_data", {}) or {}
    timing = data.get("bittiming", {}) or {}
    berr = data.get("berr_counter", {}) or {}
    return LinkState(
        name=str(e.get("ifname", "?")),
        kind=str(info.get("info_kind", e.get("link_type", "?"))),
        operstate=str(e.get("operstate", "?")),
        can_state=data.get("state"),
        bitrate_bit_s=timing.get("bitrate"),
        sample_point=timing.get("sample_point"),
        restart_ms=data.get("restart_ms"),
        txqueuelen=e.get("txqlen"),
        berr_tx=berr.get("tx"),
        berr_rx=berr.get("rx"),
    )


def socketcan_link(channel: str) -> LinkState:
    """The kernel's view of a SocketCAN interface (BusError if `ip` cannot tell)."""
    ip = shutil.which("ip")
    if ip is None:
        raise BusError("`ip` not found (apt-get install iproute2): cannot read the link state")
    res = subprocess.run(
        [ip, "-details", "-json", "link", "show", "dev", channel],
        capture_output=True,
        text=True,
        timeout=5,
        check=False,
    )
    if res.returncode != 0:
        raise BusError(f"ip link show {channel}: {res.stderr.strip() or res.returncode}")
    return parse_link_json(res.stdout)


def bitrate_problem(link: LinkState, bitrate_bit_s: int) -> str | None:
    """Why the link cannot carry the configured bit rate, or None if it does."""
    if link.kind == "vcan":
        return None  # a virtual CAN has no bit rate
    if link.bitrate_bit_s is None:
        return f"{link.name} reports no bit rate (is it a CAN interface, and configured?)"
    if link.bitrate_bit_s != bitrate_bit_s:
        return (
            f"{link.name} runs at {link.bitrate_bit_s} bit/s, the configuration says "
            f"{bitrate_bit_s}: ip link set {link.name} down; ip link set {link.name} up "
            f"type can bitrate {bitrate_bit_s} restart-ms 100"
        )
    return None


FD_OPEN_KWARGS: dict[str, dict[str, Any]] = {
    "virtual": {"protocol": can.CanProtocol.CAN_FD},
    "inproc": {},  # carries any frame as it is
}
"""How python-can opens an interface for CAN FD frames where it is not ``fd=True``."""


def open_configured_bus(cfg, *, node: str = "CTRL") -> tuple[can.BusABC, list[str]]:
    """Open the bus of a :class:`controller.deploy.config.BusConfig`; returns it and notes on
    what was applied (filters, bit rate). On SocketCAN a link whose bit rate differs from
    bitrate_bit_s, or that is down, is a BusError (python-can cannot set it); where the
    link cannot be read that is a note."""
    notes: list[str] = []
    kwargs: dict[str, Any] = dict(cfg.options)
    note = cfg.bitrate_note()
    if note is None:
        kwargs["bitrate"] = cfg.bitrate_bit_s
        notes.append(f"bitrate {cfg.bitrate_bit_s} bit/s set through python-can")
    elif cfg.interface == "socketcan":
        try:
            link = socketcan_link(cfg.channel)
        except BusError as err:
            if "does not exist" in str(err):
                raise BusError(f"no CAN interface {cfg.channel}: {err}") from err
            notes.append(f"bitrate not checked ({err}); {note}")
        else:
            problem = bitrate_problem(link, cfg.bitrate_bit_s)
            if problem:
                raise BusError(problem)
            if link.operstate == "DOWN":
                raise BusError(
                    f"{link.name} is down: ip link set {link.name} up type can bitrate "
                    f"{cfg.bitrate_bit_s} restart-ms 100"
                )
            notes.append(link.describe())
    else:
        notes.append(f"bitrate_bit_s {cfg.bitrate_bit_s}: {note}")
    from controller.wire.profiles import profile_view

    profile = cfg.profile
    if profile_view(profile).is_fd:  # CAN FD frames (FD_OPEN_KWARGS)
        kwargs.update(FD_OPEN_KWARGS.get(cfg.interface, {"fd": True}))
        notes.append(f"CAN FD frames (wire profile {profile.profile_name})")
    if cfg.receive_filters:
        kwargs["can_filters"] = receive_filters(node, profile)
        where = "kernel" if cfg.interface == "socketcan" else "python-can"
        notes.append(f"receive filters ({where}): {format_filters(kwargs['can_filters'])}")
    return open_bus(cfg.interface, cfg.channel, **kwargs), notes
