"""What reading and writing bus logs share: formats, the error type, the DBC version."""

from __future__ import annotations

import can

from controller import codec, e2e
from controller.errors import GimbalError

READ_SUFFIXES = (".asc", ".blf", ".csv", ".log", ".trc", ".mf4")
WRITE_SUFFIXES = (".asc", ".blf", ".csv", ".log", ".trc", ".mf4")
TEXT_SUFFIXES = (".asc", ".csv", ".log", ".trc")

# Most protected frames failing their CRC means another DBC (E2E data IDs) rather than
# a few corrupted frames: above this fraction (and MIN_CRC_FAILURES frames) it is an error.
CRC_FAILURE_FRACTION = 0.5
MIN_CRC_FAILURES = 5

_EPOCH_ASC = "Thu Jan 01 00:00:00.000 1970"


class LogError(GimbalError):
    """A bus log cannot be read or used; the message names the file and the line/frame."""


def dbc_version() -> str:
    """The DBC's VERSION string (e.g. ``gimbal-hil 1``)."""
    return str(codec.load_database().version or "")


def frame_counter(msg: can.Message) -> int | None:
    """The E2E alive counter of a protected frame (low nibble of byte 1), else None."""
    name = codec.load_database().get_message_by_frame_id(msg.arbitration_id).name
    if not codec.is_protected(name) or len(msg.data) < 2:
        return None
    return int(msg.data[1]) & (e2e.COUNTER_MODULUS - 1)
