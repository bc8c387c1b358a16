"""The 32-bit MAC of the fd profile's real-time frames (AUTOSAR SecOC style, CMAC32).

A message with ``SecOCProfile = CMAC32`` (TORQUE_CMD_FD, PLATFORM_RATES_FD, AXIS_FD_*,
CASE_RATES_FD, FRESHNESS_SYNC) ends in a ``Mac`` signal, its last 4 bytes::

    Mac = first 4 bytes of AES-128-CMAC(K_sender, b"GIMBAL-RT" || frame ID (2 bytes LE)
                                        || bytes 0..DLC-5 (the E2E CRC included) || FV (8 B LE))

The sender applies E2E first (the codec), then the MAC (:func:`sign_payload`); a receiver
checks both: a MAC that fails is a security event (forged, replayed from another freshness,
or of another key), a MAC that verifies over a CRC that fails a faulty sender.  K_sender is
the key of the message's DBC sender (:mod:`controller.wire.fd_keys`); the CMAC itself is
the operator path's (``cryptography``'s AES-CMAC): one MAC implementation.  A node builds a
:class:`FrameMac` per frame ID it signs or verifies, once.

The freshness value FV = ResetCounter << 40 | k: the controller's persisted reset counter (24
bits, incremented and written to disk before the first MAC'd frame of every run:
:mod:`controller.wire.fd_freshness`) and the cycle number k (40 bits: 2**40 ms is 34.8
years, it never wraps), and a sender never signs an FV at or below the last it signed for
an ID, nor follows a SYNC that steps k by more than a lost frame's worth
(:data:`~controller.wire.fd_freshness.MAX_SYNC_STEP`).  So no (key, frame ID, FV)
repeats: a frame recorded before a restart does not verify after it, and within a run a
receiver accepts a frame only if its FV is above the last one it accepted for that ID
(:class:`ReplayGuard`).

Why 32 bits (the issue allows 24..32, as AUTOSAR SecOC's profiles do).  An attacker who
owns the bus can at most send one shortest MAC'd frame (12 bytes, unstuffed, 5 Mbit/s data
phase: 55.6 us) back to back: 17,986 guesses per second (:func:`max_guess_rate_per_s`).
Each guess is accepted with probability 2**-L, so without any reaction the mean time to the
first accepted forgery is 2**L / rate: 15.5 min at 24 bits, 4.1 h at 28, 66.3 h at 32
(:func:`mean_time_to_forgery_s`).  The receivers react: :data:`MAC_FAILURE_LIMIT` (3)
failures within :data:`MAC_FAILURE_WINDOW_S` (1 s) latch MAC_FAILURE (the controller stops
in a controlled stop, the drives take their compromised-command stop), and only the
authenticated operator re-arms (the drives: only a restarted controller's verified
FRESHNESS_SYNC, never an unauthenticated CTRL_STATUS).  The latch does not end the
guessing at once: the controlled stop runs on the feedback that still verifies, and drives
without stop functions of their own on the commands that still verify, so for its 0.5 s
(controlled_stop_s) every frame is still judged by its MAC.  A flood is therefore a
detected attack (latched, counted) that gives the forger at most 3 + 17,986 x 0.5 = 8,996
guesses, each of which acts for one cycle if it verifies (a command up to the torque
limit at the drives, one sample at the controller, which its plausibility checks judge):
P <= 2.1e-6 at 32 bits, 5.4e-4 at 24; a key under which such attacks recur is to be
replaced (100 of them: P <= 2.1e-4 at 32 bits).  An attacker that stays under the window
(2 guesses per second, for ever) is never latched and needs on average 2**L / 2 s: 97 days
at 24 bits, 68 years at 32; over one year of service that is 3.8 expected forgeries at 24
bits and P = 1.5 % at 32 -- every failure is counted on the bus (CTRL_COUNTERS2
MacFailures), so such a campaign is visible long before.  24 bits would need a key
lifetime of days; 32 bits costs one byte (~8 us per frame at 5 Mbit/s; the frames stay 12
and 16 bytes).

Pure: no bus, no clock; a failure window is told the time.
"""

from __future__ import annotations

import hmac
from collections import deque
from dataclasses import dataclass, field

from controller.wire.response_time import frame_us
from controller.wire.secoc import MAC_BYTES, OperatorKey

RESET_COUNTER_BITS = 24
"""Bits of the persisted reset counter in FV: 2**24 restarts end a key's life."""
CYCLE_NUMBER_BITS = 40
"""Bits of the cycle number k in FV (2**40 cycles of 1 ms: 34.8 years)."""
MAX_RESET_COUNTER = (1 << RESET_COUNTER_BITS) - 1
MAX_CYCLE_NUMBER = (1 << CYCLE_NUMBER_BITS) - 1

MAC_FAILURE_LIMIT = 3
"""MAC failures within :data:`MAC_FAILURE_WINDOW_S` that latch MAC_FAILURE (wire plan 7):
one or two can be a corrupted frame whose CRC still passed (a 2**-8 chance each); three in a
second is an attack."""
MAC_FAILURE_WINDOW_S = 1.0
"""The window of :data:`MAC_FAILURE_LIMIT`, s of the node's clock."""

_compare_digest = hmac.compare_digest  # constant time; bound once (a lookup per frame less)

SHORTEST_MAC_FRAME_BYTES = 12
"""The shortest MAC'd frame of the fd profile (TORQUE_CMD_FD, the rate frames)."""


def freshness_value(reset_counter: int, cycle: int) -> int:
    """FV = reset_counter << 40 | cycle (``ValueError`` outside 24 / 40 bits)."""
    if not 0 <= reset_counter <= MAX_RESET_COUNTER:
        raise ValueError(f"reset counter must be 0..{MAX_RESET_COUNTER}, got {reset_counter}")
    if not 0 <= cycle <= MAX_CYCLE_NUMBER:
        raise ValueError(f"cycle number must be 0..{MAX_CYCLE_NUMBER}, got {cycle}")
    return (reset_counter << CYCLE_NUMBER_BITS) | cycle


def split_freshness(fv: int) -> tuple[int, int]:
    """(reset counter, cycle number) of a freshness value."""
    return fv >> CYCLE_NUMBER_BITS, fv & MAX_CYCLE_NUMBER


class FrameMac:
    """The MAC of one frame ID under its sender's key, built once per node and ID: a CMAC
    context with the domain and the ID already absorbed (``cryptography``'s CMAC, copied
    per frame: one copy, two updates and a finalize are the whole per-frame cost).

    Measured beside an RFC 4493 CMAC on a reused AES-ECB encryptor with the subkeys
    precomputed (tests/cmac_reference.py, the test oracle): the copied context is the faster
    of the two in CPython (the reference's XORs on Python ints cost more than the context's
    copy), so the project keeps one implementation, cryptography's, and proves it against
    the reference and RFC 4493's vectors (tests/test_cmac.py)."""

    __slots__ = ("frame_id", "crc_length", "_size", "_context")

    def __init__(self, key: OperatorKey, frame_id: int, crc_length: int) -> None:
        if not 0 <= frame_id <= 0x7FF:
            raise ValueError(f"frame_id must be an 11-bit identifier, got {frame_id:#x}")
        self.frame_id, self.crc_length = frame_id, crc_length
        self._size = crc_length + MAC_BYTES  # the frame's length, MAC included
        context = key._frame_mac_context()
        context.update(frame_id.to_bytes(2, "little"))
        self._context = context

    def __repr__(self) -> str:
        return f"FrameMac(frame_id={self.frame_id:#x}, crc_length={self.crc_length})"

    def __reduce__(self):  # never pickled: it holds the key
        raise TypeError("FrameMac is not picklable")

    def mac(self, data, fv: int) -> bytes:
        """The 4 MAC bytes over ``data[:crc_length]`` (the rest of ``data`` is ignored)."""
        context = self._context.copy()
        context.update(data[:self.crc_length])
        context.update(fv.to_bytes(8, "little"))
        return context.finalize()[:MAC_BYTES]

    def sign(self, data, fv: int) -> bytearray:
        """``data`` (an encoded frame whose Mac bytes are anything) with its MAC in place."""
        n = self.crc_length
        if len(data) != self._size:
            raise ValueError(f"a CMAC32 frame is {n} + {MAC_BYTES} bytes, got {len(data)}")
        context = self._context.copy()
        context.update(data[:n])
        context.update(fv.to_bytes(8, "little"))
        out = bytearray(data)
        out[n:] = context.finalize()[:MAC_BYTES]
        return out

    def verify(self, data, fv: int) -> bool:
        """True if ``data``'s last 4 bytes are the MAC of its first ``crc_length`` and ``fv``
        (constant-time compare; False for a payload of the wrong length)."""
        if len(data) != self._size:
            return False
        n = self.crc_length
        context = self._context.copy()
        context.update(data[:n])
        context.update(fv.to_bytes(8, "little"))
        return _compare_digest(context.finalize()[:MAC_BYTES], data[n:])


def frame_mac(key: OperatorKey, frame_id: int, protected: bytes, fv: int) -> bytes:
    """The 4 MAC bytes over ``protected`` (bytes 0..DLC-5 of the frame) and ``fv``."""
    return FrameMac(key, frame_id, len(protected)).mac(protected, fv)


def sign_payload(key: OperatorKey, frame_id: int, data: bytes, crc_length: int,
                 fv: int) -> bytes:
    """``data`` (an encoded frame whose Mac bytes are anything) with its MAC in place."""
    return bytes(FrameMac(key, frame_id, crc_length).sign(data, fv))


def verify_payload(key: OperatorKey, frame_id: int, data: bytes, crc_length: int,
                   fv: int) -> bool:
    """True if the frame's last 4 bytes are the MAC of its first ``crc_length`` and ``fv``
    (constant-time compare; False for a payload of the wrong length)."""
    return FrameMac(key, frame_id, crc_length).verify(data, fv)


@dataclass(slots=True)
class ReplayGuard:
    """Per frame ID, the freshness value last accepted: a frame is fresh only above it."""

    last: dict[int, int] = field(default_factory=dict)

    def fresh(self, frame_id: int, fv: int) -> bool:
        return fv > self.last.get(frame_id, -1)

    def accept(self, frame_id: int, fv: int) -> None:
        self.last[frame_id] = fv


@dataclass(slots=True)
class FailureWindow:
    """Counts failures on the node's clock; :meth:`record` is True when ``limit`` of them
    fell within ``window_s`` (the MAC_FAILURE latch)."""

    limit: int = MAC_FAILURE_LIMIT
    window_s: float = MAC_FAILURE_WINDOW_S
    times: deque = field(default_factory=deque)
    total: int = 0

    def __post_init__(self) -> None:
        if self.limit < 1 or not self.window_s > 0.0:
            raise ValueError(f"a failure window needs limit >= 1 and window_s > 0, got "
                             f"{self.limit}, {self.window_s}")

    def record(self, t_s: float) -> bool:
        self.total += 1
        times = self.times
        times.append(t_s)
        while times and t_s - times[0] >= self.window_s:
            times.popleft()
        return len(times) >= self.limit


# --------------------------------------------------------------------------- the MAC length


def max_guess_rate_per_s(data_bitrate_bit_s: float) -> float:
    """The most MAC'd frames per second one attacker can inject: the shortest one back to
    back, unstuffed (its fastest form), 1 Mbit/s arbitration."""
    return 1e6 / frame_us(SHORTEST_MAC_FRAME_BYTES, True, True, 1e6, data_bitrate_bit_s,
                          stuffed=False)


def mean_time_to_forgery_s(mac_bits: int, guesses_per_s: float) -> float:
    """Mean time until one guessed MAC of ``mac_bits`` is accepted (geometric: 2**L
    guesses on average)."""
    return float(2 ** mac_bits) / guesses_per_s


def forgery_probability(mac_bits: int, guesses: float) -> float:
    """Upper bound (union bound) of P(at least one accepted forgery) in ``guesses``."""
    return min(1.0, guesses / float(2 ** mac_bits))
