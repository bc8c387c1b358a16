"""The one place a python-can bus is built from configuration.

Arguments are spelled as python-can's own tools spell them (interface, channel,
bitrate); anything not given comes from python-can's configuration file / environment
(can.util.load_config), so `can0` on the vehicle is `--interface socketcan --channel can0`.
"""

from __future__ import annotations

import can

from controller.errors import BusError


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
        raise BusError(f"cannot open CAN bus {config}: {err}") from err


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
    parser.add_argument("-b", "--bitrate", type=int, default=None, help="bitrate in bit/s")
