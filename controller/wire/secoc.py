"""Authenticated operator commands, SecOC-style (AUTOSAR SecOC / J1939-91C idea): key file,
truncated AES-128-CMAC, freshness value partly sent and partly kept in sync.

Wire contract v2, item 4 (see the brief / ``dbc/gimbal.dbc``):

* OPERATOR_SETPOINT carries the three setpoints (E2E profile 2) and is never acted on alone.
* OPERATOR_AUTH carries ``Command`` (4 bits, :class:`AuthCommand`), ``Design`` (4 bits),
  ``FreshnessLow`` (the low :data:`FRESHNESS_LOW_BITS` bits of the operator's 64-bit
  freshness value) and ``Mac`` = the first :data:`MAC_BYTES` bytes of::

      AES-128-CMAC(key, b"GIMBAL-OP" + frame_id (2 bytes LE) + command/design byte
                        + OPERATOR_SETPOINT data bytes [2:8] + freshness (8 bytes LE))

  ``frame_id`` is the OPERATOR_AUTH identifier (from the DBC; no ID is written here); the
  command/design byte is ``Command | Design << 4`` (byte 0 of OPERATOR_AUTH when its DBC puts
  Command at bits 0..3 and Design at bits 4..7).
* POINTING_SETPOINT (wire v3, the inertial mode's pointing attitude) is covered the same way
  in a domain of its own, its frame ID inside the input::

      AES-128-CMAC(key, b"GIMBAL-OP" + frame_id (2 bytes LE) + command/design byte
                        + POINTING_SETPOINT's ID (2 bytes LE) + its data bytes [1:8]
                        + freshness (8 bytes LE))

  (bytes 1..7: the alive counter's byte holds RefFrame in its high nibble; 20 bytes of input
  against the 17 of OPERATOR_SETPOINT, so no input of one kind is one of the other).

Freshness (receiver side, :class:`FreshnessVerifier`): the full value is rebuilt from its
24 sent bits as the value nearest to a reference (the last accepted value, or the receiver's
own clock reading if that is later), then accepted only if it is greater than the last
accepted one and below the reference + :data:`ACCEPTANCE_WINDOW`.  The freshness check
comes before the MAC (as SecOC's freshness manager does): a stale or replayed frame costs
no AES, so a flood of them cannot eat the cycle; the price is that a forged frame that also
carries a stale freshness is counted STALE, not BAD_MAC (it is rejected either way).

Sender side (:class:`FreshnessCounter`): ``next = max(previous + 1, clock ticks)``, so the
value never repeats within a process and, started from wall time (:func:`wall_clock_ticks`,
1 ms ticks since the Unix epoch), never goes back across a restart of the operator tool
either; lockstep runs and golden logs use no clock (start 1, +1 per frame).

Key file: 32 hex characters (16 bytes) on one line, ``#`` comment lines and blank lines
allowed; mode 0600 or stricter; checked against a configured key check value (KCV, the
first 3 bytes of AES-CMAC(key, 16 zero bytes), hex).  The key bytes never appear in a
repr, str, log line or exception text.  The committed bench key (``plant_emulator/bench/bench.key``,
:data:`BENCH_KEY_KCV`) is recognised by its KCV, wherever it was copied, and refused unless
``allow_bench_key`` (the controller allows it on the ``virtual`` interface or with an
explicit bench flag).  Git does not keep mode 0600: tests copy the bench key into a
temporary directory with mode 0600; the mode check is never relaxed, for the bench key
neither.

Pure: no bus, no clock, no I/O except :func:`load_key` reading its file.
"""

from __future__ import annotations

import errno
import hmac
import os
import stat
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum, IntEnum

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from controller.errors import ConfigError

KEY_BYTES = 16
"""AES-128 key length, bytes."""

KCV_BYTES = 3
"""Key check value length, bytes (6 hex characters)."""

MAC_BYTES = 4
"""Truncated MAC length on the wire, bytes (32 bits)."""

MAC_DOMAIN = b"GIMBAL-OP"
"""Domain-separation prefix of the operator MAC input (no other MAC of the project uses it)."""

SETPOINT_MAC_SLICE = slice(2, 8)
"""The OPERATOR_SETPOINT data bytes the MAC covers (after the E2E CRC and alive bytes)."""

SETPOINT_DATA_BYTES = 8
"""Length of the OPERATOR_SETPOINT payload, bytes."""

POINTING_MAC_SLICE = slice(1, 8)
"""The POINTING_SETPOINT data bytes the MAC covers (after the E2E CRC)."""

FRESHNESS_BITS = 64
FRESHNESS_LOW_BITS = 24
"""Bits of the freshness value sent in OPERATOR_AUTH.FreshnessLow."""

ACCEPTANCE_WINDOW = 1 << 20
"""A freshness value must be below reference + this (ticks or frames) to be accepted."""

FRESHNESS_TICK_S = 0.001
"""Time base of a wall-clock derived freshness value: 1 tick = 1 ms since the Unix epoch.
The window of 2**20 ticks is then 17.5 min of clock skew or operator silence."""

_LOW_MASK = (1 << FRESHNESS_LOW_BITS) - 1
_HALF_RANGE = 1 << (FRESHNESS_LOW_BITS - 1)
_FRESHNESS_MAX = (1 << FRESHNESS_BITS) - 1

BENCH_KEY_KCV = "e59e33"
"""KCV of the committed bench key ``plant_emulator/bench/bench.key`` (the 16 ASCII bytes
``GIMBAL-HIL BENCH``): not a secret, refused outside the bench."""

BENCH_NODE_KEY_KCVS: dict[str, str] = {
    "CTRL": "3eb832", "DRV_PHI": "4bab3d", "DRV_PSI": "ff7a2f", "DRV_THETA": "4813fc",
    "PGYRO": "379ce6", "IMU": "2b2ec8",
}
"""KCVs of the committed bench keys of the fd profile's sending nodes
(``plant_emulator/bench/keys/<node>.key``, the 16 ASCII bytes ``GIMBAL-BENCH-<tag>``):
not secrets, refused outside the bench like the operator's bench key."""

BENCH_KCVS = frozenset({BENCH_KEY_KCV, *BENCH_NODE_KEY_KCVS.values()})
"""Every committed bench key, recognised by its KCV wherever it was copied."""

FRAME_MAC_DOMAIN = b"GIMBAL-RT"
"""Domain-separation prefix of the MAC'd real-time frames of the fd profile
(:mod:`controller.wire.frame_mac`); the operator frames use :data:`MAC_DOMAIN`."""


class KeyFileError(ConfigError):
    """A key file (the operator's or a sending node's) is missing, malformed, too open, of
    the wrong key, or a bench key where it is not allowed.
    The message names the file, never the key."""


class AuthCommand(IntEnum):
    """OPERATOR_AUTH.Command (4 bits).  Edge-triggered: each verified frame applies its
    command once; every verified frame, HEARTBEAT included, proves the operator alive."""

    HEARTBEAT = 0
    ARM = 1
    DISARM = 2
    CLEAR_FAULTS = 3
    SELECT_DESIGN = 4
    SELECT_MODE = 5  # the Design nibble carries the StabilizationMode (wire v3)


class AuthReject(Enum):
    """Why an OPERATOR_AUTH frame was not accepted (one counter each)."""

    BAD_MAC = "bad_mac"  # MAC does not match (forged, wrong key, or setpoint frame swapped)
    STALE = "stale"  # freshness older than the last accepted one (an old frame replayed)
    REPLAY = "replay"  # freshness equal to the last accepted one (the last frame resent)
    OUT_OF_WINDOW = "out_of_window"  # freshness too far ahead (>= reference + window)
    NO_SETPOINT = "no_setpoint"  # no OPERATOR_SETPOINT received yet: nothing to verify
    MALFORMED = "malformed"  # a field out of its range (undefined command, >24-bit low, ...)
    NOT_PERSISTED = "not_persisted"  # verified, but its freshness could not be persisted


# --------------------------------------------------------------------------- the key


@dataclass(frozen=True, slots=True, eq=False)
class OperatorKey:
    """A loaded key: the operator's, or (fd profile) a sending node's.  ``kcv_hex``: its key
    check value; ``is_bench``: it is one of the committed bench keys; ``source``: the file it
    came from.  The key bytes are kept only inside AES-CMAC contexts (one per MAC domain):
    repr/str show the KCV, never the key."""

    kcv_hex: str
    is_bench: bool
    source: str
    _context: cmac.CMAC = field(repr=False)
    _frame_context: cmac.CMAC = field(repr=False)

    def __repr__(self) -> str:
        bench = ", bench key" if self.is_bench else ""
        return f"OperatorKey(kcv={self.kcv_hex}{bench}, source={self.source!r})"

    __str__ = __repr__

    def __reduce__(self):  # never pickled (a log or a multiprocessing queue would carry it)
        raise TypeError("OperatorKey is not picklable")

    @classmethod
    def from_bytes(cls, key: bytes, *, source: str = "<memory>") -> OperatorKey:
        """A key from its 16 bytes (tests, the operator tool).  ``KeyFileError`` otherwise."""
        if not isinstance(key, (bytes, bytearray)) or len(key) != KEY_BYTES:
            raise KeyFileError(f"{source}: an operator key is {KEY_BYTES} bytes")
        kcv = key_check_value(bytes(key))
        context = cmac.CMAC(algorithms.AES(bytes(key)))
        frame_context = context.copy()
        context.update(MAC_DOMAIN)
        frame_context.update(FRAME_MAC_DOMAIN)
        return cls(kcv, kcv in BENCH_KCVS, source, context, frame_context)

    def _mac_context(self) -> cmac.CMAC:
        """A fresh CMAC context that has absorbed MAC_DOMAIN (copying it is 3x cheaper than
        a new AES key schedule per frame)."""
        return self._context.copy()

    def _frame_mac_context(self) -> cmac.CMAC:
        """A fresh CMAC context that has absorbed FRAME_MAC_DOMAIN (the fd frames)."""
        return self._frame_context.copy()


def truncated_cmac(context: cmac.CMAC, data: bytes) -> bytes:
    """The first :data:`MAC_BYTES` bytes of the CMAC of ``data`` in ``context`` (a fresh
    copy with its domain absorbed): the one MAC of the project, operator and fd frames."""
    context.update(data)
    return context.finalize()[:MAC_BYTES]


def key_check_value(key: bytes) -> str:
    """KCV of a 16-byte key: first 3 bytes of AES-CMAC(key, 16 zero bytes), lowercase hex."""
    c = cmac.CMAC(algorithms.AES(bytes(key)))
    c.update(bytes(KEY_BYTES))
    return c.finalize()[:KCV_BYTES].hex()


def _normalized_kcv(kcv_hex: str) -> str:
    text = str(kcv_hex).strip().lower()
    if len(text) != 2 * KCV_BYTES or any(ch not in "0123456789abcdef" for ch in text):
        raise ConfigError(f"expected_kcv_hex must be {2 * KCV_BYTES} hex characters, "
                          f"got {kcv_hex!r}")
    return text


MAX_KEY_FILE_BYTES = 4096
"""The most a key file may hold: one key line and its comments. A larger file is refused as
a whole (read in part, its key line could be cut off and the file would seem to hold none)."""


def parse_key_text(text: str, source: str) -> bytes:
    lines = [(n, line.strip()) for n, line in enumerate(text.splitlines(), start=1)]
    data = [(n, line) for n, line in lines if line and not line.startswith("#")]
    if len(data) != 1:
        raise KeyFileError(f"{source}: expected exactly one key line "
                           f"({2 * KEY_BYTES} hex characters), found {len(data)}")
    n, line = data[0]
    if len(line) != 2 * KEY_BYTES or any(ch not in "0123456789abcdefABCDEF" for ch in line):
        # never echo the line: it may be a key with a typo
        raise KeyFileError(f"{source}: line {n} is not {2 * KEY_BYTES} hex characters "
                           f"({len(line)} characters)")
    return bytes.fromhex(line)


def load_key(path: str | os.PathLike[str], *, expected_kcv_hex: str,
             allow_bench_key: bool, what: str = "operator key") -> OperatorKey:
    """Read and check the key file at ``path`` (``what``: the key's name in the error
    messages, e.g. ``"CTRL key"``).

    Raises :class:`KeyFileError` (a ``ConfigError``) if the file is missing or not a regular
    file, if its mode gives any right to group or others (0600 or stricter required), if it is
    larger than MAX_KEY_FILE_BYTES, if it does not hold exactly one line of 32 hex characters
    (besides ``#`` comments and blank lines), if the key's KCV differs from
    ``expected_kcv_hex``, or if it is the bench key and ``allow_bench_key`` is False;
    ``ConfigError`` if ``expected_kcv_hex`` is not 6 hex characters.  The mode is read from
    the opened file (no check-then-open race).
    """
    expected = _normalized_kcv(expected_kcv_hex)
    source = str(path)
    try:
        fd = os.open(source, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except FileNotFoundError:
        raise KeyFileError(f"{source}: {what} file not found") from None
    except OSError as err:
        if err.errno == errno.ELOOP and os.path.islink(source):  # O_NOFOLLOW's refusal
            raise KeyFileError(f"{source}: a symbolic link (to {os.readlink(source)}), not "
                               f"the {what} file: name the file itself") from None
        raise KeyFileError(f"{source}: cannot open the {what} file "
                           f"({err.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f"{source}: not a regular file")
        if st.st_mode & 0o077:
            raise KeyFileError(f"{source}: mode {stat.S_IMODE(st.st_mode):04o} lets group or "
                               f"others read it; chmod 600 {source}")
        raw = os.read(fd, MAX_KEY_FILE_BYTES + 1)
    finally:
        os.close(fd)
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise KeyFileError(f"{source}: over {MAX_KEY_FILE_BYTES} bytes ({st.st_size}): a key "
                           f"file is one line of {2 * KEY_BYTES} hex characters and comments; "
                           f"is this the key file?")
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise KeyFileError(f"{source}: not an ASCII text file") from None
    key = OperatorKey.from_bytes(parse_key_text(text, source), source=source)
    if not hmac.compare_digest(key.kcv_hex, expected):
        raise KeyFileError(f"{source}: key check value {key.kcv_hex} differs from the "
                           f"configured {expected}: wrong key file")
    if key.is_bench and not allow_bench_key:
        raise KeyFileError(f"{source}: this is the committed bench key (KCV {key.kcv_hex}); "
                           f"it is refused outside the bench (virtual bus or bench flag)")
    return key


# --------------------------------------------------------------------------- the MAC


def command_design_byte(command: int, design: int) -> int:
    """The byte the MAC covers for Command and Design: ``command | design << 4``."""
    if not (0 <= command <= 0xF and 0 <= design <= 0xF):
        raise ValueError(f"command and design are 4-bit fields, got {command}, {design}")
    return command | (design << 4)


def mac_operator(key: OperatorKey, frame_id: int, command: int, design: int,
                 setpoint_bytes6: bytes, freshness: int) -> bytes:
    """The 4 MAC bytes of an OPERATOR_AUTH frame (see the module docstring for the input).

    ``frame_id``: the OPERATOR_AUTH 11-bit ID; ``setpoint_bytes6``: OPERATOR_SETPOINT data
    bytes [2:8]; ``freshness``: the full 64-bit value.  ``ValueError`` on a bad field.
    """
    return _mac_over(key, frame_id, command, design, b"", "setpoint_bytes6",
                     setpoint_bytes6, SETPOINT_MAC_SLICE, freshness)


def mac_operator_pointing(key: OperatorKey, frame_id: int, command: int, design: int,
                          pointing_id: int, pointing_bytes7: bytes, freshness: int) -> bytes:
    """The 4 MAC bytes of an OPERATOR_AUTH frame that covers a POINTING_SETPOINT
    (``pointing_id`` its 11-bit ID, ``pointing_bytes7`` its data bytes [1:8]); see the
    module docstring.  ``ValueError`` on a bad field."""
    if not 0 <= pointing_id <= 0x7FF:
        raise ValueError(f"pointing_id must be an 11-bit identifier, got {pointing_id:#x}")
    return _mac_over(key, frame_id, command, design, pointing_id.to_bytes(2, "little"),
                     "pointing_bytes7", pointing_bytes7, POINTING_MAC_SLICE, freshness)


def _mac_over(key: OperatorKey, frame_id: int, command: int, design: int, prefix: bytes,
              name: str, data: bytes, part: slice, freshness: int) -> bytes:
    """MAC_DOMAIN + ID + command/design byte + `prefix` + `data` (the `part` of a setpoint
    frame, checked for its length) + freshness, truncated to MAC_BYTES."""
    if not 0 <= frame_id <= 0x7FF:
        raise ValueError(f"frame_id must be an 11-bit identifier, got {frame_id:#x}")
    if len(data) != part.stop - part.start:
        raise ValueError(f"{name} must be {part.stop - part.start} bytes, got {len(data)}")
    if not 0 <= freshness <= _FRESHNESS_MAX:
        raise ValueError(f"freshness must be a 64-bit unsigned value, got {freshness}")
    return truncated_cmac(key._mac_context(),
                          frame_id.to_bytes(2, "little")
                          + bytes([command_design_byte(command, design)])
                          + prefix + bytes(data) + freshness.to_bytes(8, "little"))


def _setpoint_mac(key: OperatorKey, frame_id: int, command: int, design: int,
                  setpoint_data: bytes, freshness: int, pointing_id: int | None) -> bytes:
    """The MAC over an 8-byte setpoint payload of either kind (pointing_id None: an
    OPERATOR_SETPOINT)."""
    if pointing_id is None:
        return mac_operator(key, frame_id, command, design,
                            bytes(setpoint_data[SETPOINT_MAC_SLICE]), freshness)
    return mac_operator_pointing(key, frame_id, command, design, pointing_id,
                                 bytes(setpoint_data[POINTING_MAC_SLICE]), freshness)


# --------------------------------------------------------------------------- freshness


def wall_clock_ticks(time_ns: int) -> int:
    """Freshness ticks (:data:`FRESHNESS_TICK_S`, 1 ms) of a Unix time in ns (the caller
    reads the clock, e.g. ``time.time_ns()``)."""
    return max(0, int(time_ns) // round(FRESHNESS_TICK_S * 1e9))


def reconstruct_freshness(low: int, reference: int) -> int:
    """The value with low 24 bits ``low`` nearest to ``reference``: in
    (reference - 2**23, reference + 2**23].  May be negative near 0 (then it is stale)."""
    candidate = (reference & ~_LOW_MASK) | (low & _LOW_MASK)
    if candidate - reference > _HALF_RANGE:
        candidate -= 1 << FRESHNESS_LOW_BITS
    elif reference - candidate >= _HALF_RANGE:
        candidate += 1 << FRESHNESS_LOW_BITS
    return candidate


@dataclass(frozen=True, slots=True)
class FreshnessCheck:
    """Outcome of :meth:`FreshnessVerifier.check`: the rebuilt 64-bit value and, if it may
    not be accepted, why."""

    freshness: int
    reject: AuthReject | None


@dataclass(frozen=True, slots=True)
class FreshnessVerifier:
    """Receiver state: ``last_accepted`` is the freshness of the last accepted frame (or a
    floor: nothing at or below it is accepted).

    Start values: 0 in lockstep and golden logs (the operator starts at 1); in real use the
    controller's own wall clock, less the clock skew it tolerates
    (:meth:`from_clock`), so that frames recorded before a controller restart are STALE
    after it.
    """

    last_accepted: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.last_accepted <= _FRESHNESS_MAX:
            raise ValueError(f"last_accepted must be 64-bit unsigned, got {self.last_accepted}")

    @classmethod
    def from_clock(cls, clock_ticks: int, tolerance_ticks: int) -> FreshnessVerifier:
        """A verifier that accepts nothing older than ``clock_ticks - tolerance_ticks``."""
        return cls(max(0, int(clock_ticks) - int(tolerance_ticks)))

    def check(self, freshness_low: int, clock_ticks: int = 0) -> FreshnessCheck:
        """Rebuild and judge a received FreshnessLow (pure).

        The reference is ``max(last_accepted, clock_ticks)``; ``clock_ticks`` is the
        receiver's reading of the sender's time base (0 where none is shared, as in
        lockstep: then the rule is exactly last < f < last + window).
        """
        if not 0 <= freshness_low <= _LOW_MASK:
            return FreshnessCheck(-1, AuthReject.MALFORMED)
        reference = max(self.last_accepted, int(clock_ticks))
        f = reconstruct_freshness(freshness_low, reference)
        if f == self.last_accepted:
            return FreshnessCheck(f, AuthReject.REPLAY)
        if f < self.last_accepted:
            return FreshnessCheck(f, AuthReject.STALE)
        if f >= reference + ACCEPTANCE_WINDOW or f > _FRESHNESS_MAX:
            return FreshnessCheck(f, AuthReject.OUT_OF_WINDOW)
        return FreshnessCheck(f, None)

    def accepted(self, freshness: int) -> FreshnessVerifier:
        """The state after accepting ``freshness`` (must be > last_accepted)."""
        if freshness <= self.last_accepted:
            raise ValueError(f"freshness {freshness} is not after {self.last_accepted}")
        return FreshnessVerifier(freshness)


def next_freshness(previous: int, clock_ticks: int = 0) -> int:
    """The sender's next value: ``max(previous + 1, clock_ticks)`` (strictly increasing)."""
    value = max(previous + 1, int(clock_ticks))
    if value > _FRESHNESS_MAX:
        raise OverflowError("64-bit freshness value exhausted")
    return value


class FreshnessCounter:
    """The sender's (operator tool's) freshness counter: never repeats a value within the
    process, whatever threads call it.

    ``start``: the value before the first one handed out (0: the first value is 1).
    ``clock_ticks``: None (lockstep, golden logs: +1 per frame, deterministic) or a
    callable returning the current wall-clock ticks, e.g.
    ``lambda: wall_clock_ticks(time.time_ns())`` (real use: values follow the clock, so a
    restarted tool starts above every value it sent before, and the controller's clock
    reference keeps them inside its window).
    """

    def __init__(self, start: int = 0, clock_ticks: Callable[[], int] | None = None) -> None:
        if not 0 <= start < _FRESHNESS_MAX:
            raise ValueError(f"start must be 64-bit unsigned, got {start}")
        self._last = start
        self._clock_ticks = clock_ticks
        self._lock = threading.Lock()

    @property
    def last(self) -> int:
        """The last value handed out (or the start)."""
        return self._last

    def next(self) -> int:
        """A value greater than every value handed out before."""
        with self._lock:
            ticks = self._clock_ticks() if self._clock_ticks is not None else 0
            self._last = next_freshness(self._last, ticks)
            return self._last


def freshness_low(freshness: int) -> int:
    """The 24 bits of a freshness value sent in OPERATOR_AUTH.FreshnessLow."""
    return freshness & _LOW_MASK


# --------------------------------------------------------------------------- glue


@dataclass(frozen=True, slots=True)
class AuthResult:
    """Outcome of :meth:`OperatorAuthenticator.authenticate`.

    ``accepted``: the frame is authentic and fresh; then ``command`` is to be applied once
    (HEARTBEAT: nothing but liveness), ``design`` is the Design field (meaningful for
    SELECT_DESIGN and ARM), ``setpoint_bytes6`` are the OPERATOR_SETPOINT bytes [2:8] the
    MAC covers (to decode with the codec and apply), ``freshness`` the rebuilt value.  When
    rejected, ``reason`` says why and ``authenticator`` is the unchanged state.
    """

    authenticator: OperatorAuthenticator
    accepted: bool
    reason: AuthReject | None
    command: AuthCommand | None
    design: int
    setpoint_bytes6: bytes
    freshness: int


@dataclass(frozen=True, slots=True)
class OperatorAuthenticator:
    """Receiver of the authenticated operator path: the key, the OPERATOR_AUTH frame ID
    (from the DBC) and the freshness state.  Pure: :meth:`authenticate` returns the next
    state inside its result."""

    key: OperatorKey
    frame_id: int
    verifier: FreshnessVerifier = FreshnessVerifier()

    def authenticate(self, setpoint_data: bytes | None, command: int, design: int,
                     freshness_low: int, mac: bytes, clock_ticks: int = 0,
                     pointing_id: int | None = None) -> AuthResult:
        """Judge one OPERATOR_AUTH frame given the latest OPERATOR_SETPOINT payload (8 data
        bytes, already E2E-checked by the codec; None if none has been received yet), or
        the latest POINTING_SETPOINT's with its frame ID ``pointing_id``.

        Order: fields in range, a setpoint to verify, freshness (no AES spent on stale or
        replayed frames), then the MAC (constant-time compare).  Never raises for any
        field values.
        """

        def reject(reason: AuthReject, freshness: int = -1) -> AuthResult:
            return AuthResult(self, False, reason, None, design, b"", freshness)

        try:
            cmd = AuthCommand(command)
        except ValueError:
            return reject(AuthReject.MALFORMED)
        if not 0 <= design <= 0xF or len(mac) != MAC_BYTES:
            return reject(AuthReject.MALFORMED)
        if setpoint_data is None:
            return reject(AuthReject.NO_SETPOINT)
        if len(setpoint_data) != SETPOINT_DATA_BYTES:
            return reject(AuthReject.MALFORMED)
        fresh = self.verifier.check(freshness_low, clock_ticks)
        if fresh.reject is not None:
            return reject(fresh.reject, fresh.freshness)
        setpoint6 = bytes(setpoint_data[SETPOINT_MAC_SLICE])
        expected = _setpoint_mac(self.key, self.frame_id, cmd, design, setpoint_data,
                                 fresh.freshness, pointing_id)
        if not hmac.compare_digest(expected, bytes(mac)):
            return reject(AuthReject.BAD_MAC, fresh.freshness)
        nxt = OperatorAuthenticator(self.key, self.frame_id,
                                    self.verifier.accepted(fresh.freshness))
        return AuthResult(nxt, True, None, cmd, design, setpoint6, fresh.freshness)


@dataclass(frozen=True, slots=True)
class SignedAuth:
    """The fields of an OPERATOR_AUTH frame as the operator tool sends them."""

    command: AuthCommand
    design: int
    freshness_low: int
    mac: bytes
    freshness: int


def sign_operator(key: OperatorKey, frame_id: int, command: AuthCommand, design: int,
                  setpoint_data: bytes, freshness: int,
                  pointing_id: int | None = None) -> SignedAuth:
    """The sender's side: the OPERATOR_AUTH fields for ``command`` covering the
    OPERATOR_SETPOINT payload ``setpoint_data`` (8 bytes, as sent just before), or the
    POINTING_SETPOINT's of ID ``pointing_id``."""
    if len(setpoint_data) != SETPOINT_DATA_BYTES:
        raise ValueError(f"setpoint_data must be {SETPOINT_DATA_BYTES} bytes")
    mac = _setpoint_mac(key, frame_id, command, design, setpoint_data, freshness, pointing_id)
    return SignedAuth(AuthCommand(command), design, freshness_low(freshness), mac, freshness)

