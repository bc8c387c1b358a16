"""A codec compiled from the DBC at load time: raw integers <-> payload bytes, per message.

The DBC stays the only truth of the wire format: nothing here names a message, a signal or
a bit position.  :func:`compile_message` reads cantools' :class:`~cantools.database.can.
Message` and its signals (start bit, length, byte order, signedness, scale, offset,
minimum, maximum, VAL_ table) and writes, once per message, three small Python functions
with every shift, mask and limit inlined as a constant:

* ``encode(raw: Mapping[str, int]) -> bytes``: every signal's raw integer (two's
  complement for signed ones) shifted into one integer, then ``int.to_bytes``;
  unused bits are 0 (cantools' ``padding=False``);
* ``decode(data: bytes) -> dict[str, int]``: ``int.from_bytes`` once, then one shift and
  mask per signal (and the sign fold ``(x ^ h) - h`` for signed ones);
* ``out_of_range(raw) -> str | None``: for values from ``decode``, the name of the first
  signal whose raw value lies outside the DBC ``[minimum, maximum]`` (:func:`raw_limits`)
  or its VAL_ table (a signal whose limits are its whole bit width is not looked at:
  no decoded value can leave it).

It produces the same bytes and values as ``cantools`` ``encode(raw, scaling=False,
padding=False, strict=False)`` / ``decode(data, decode_choices=False, scaling=False)``
for every in-range raw value (``tests/test_wire_compiled.py`` compares both on random
values for every message of the DBC and on every frame of the golden logs); cantools
stays the reference and the tool for everything else.  About 8x faster than cantools
for the gimbal's 8-byte frames (``make bench``): the hot path builds and reads several
frames per 1 ms cycle on each node.

Byte orders: for a little-endian (Intel) signal, ``start`` is its LSB and its shift in
``int.from_bytes(data, "little")`` is ``start``.  For a big-endian (Motorola) signal,
``start`` is its MSB in the DBC's sawtooth numbering; at network bit ``m`` (bit 0 = MSB of
byte 0) the signal's LSB is network bit ``m + length - 1``, whose shift in
``int.from_bytes(data, "big")`` is ``8 * size - m - length``.

Not compiled (cantools does them, behind the same three functions, see
:class:`CantoolsMessageCodec`): multiplexed messages, containers, float signals.  Received
payloads shorter than the message raise ``ValueError``; extra bytes are ignored (as by
cantools).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal

RawValues = Mapping[str, int]


def raw_limits(sig: DbcSignal) -> tuple[int, int]:
    """Raw integer limits ``(lo, hi)`` of a signal: its DBC ``[minimum, maximum]`` mapped
    through scale and offset (a missing limit is the bit width's), intersected with what
    ``length`` bits hold.  A 1e-6 LSB tolerance keeps a limit that the DBC prints rounded
    (``3.141594`` for ``2094396 * 1.5e-6``) on its integer (cantools issue #370)."""
    if sig.is_signed:
        bit_lo, bit_hi = -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    else:
        bit_lo, bit_hi = 0, (1 << sig.length) - 1
    scale, offset = sig.scale, sig.offset
    minimum = sig.minimum if sig.minimum is not None else bit_lo * scale + offset
    maximum = sig.maximum if sig.maximum is not None else bit_hi * scale + offset
    if scale < 0:  # a negative scale maps the physical maximum to the raw minimum
        minimum, maximum = maximum, minimum
    lo = max(bit_lo, math.ceil((minimum - offset) / scale - 1e-6))
    hi = min(bit_hi, math.floor((maximum - offset) / scale + 1e-6))
    return lo, hi


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """Where one signal sits: shift in the payload integer of its byte order, bit mask,
    sign bit (0 if unsigned), raw limits and VAL_ raw values (None without a table)."""

    name: str
    big_endian: bool
    shift: int
    mask: int
    sign_bit: int
    raw_lo: int
    raw_hi: int
    choices: frozenset[int] | None

    def __post_init__(self) -> None:
        if self.shift < 0 or self.mask <= 0:
            raise ValueError(f"{self.name}: signal outside its message (shift {self.shift})")


def signal_layout(sig: DbcSignal, size_bytes: int) -> SignalLayout:
    """The layout of `sig` in a payload of `size_bytes` bytes (cantools' numbering)."""
    if sig.byte_order == "big_endian":
        msb = 8 * (sig.start // 8) + (7 - sig.start % 8)  # sawtooth -> network bit number
        shift = 8 * size_bytes - msb - sig.length
    else:
        shift = sig.start
    if shift < 0 or shift + sig.length > 8 * size_bytes:
        raise ValueError(f"{sig.name}: bits {sig.start}+{sig.length} outside {size_bytes} bytes")
    lo, hi = raw_limits(sig)
    choices = frozenset(int(k) for k in sig.choices) if sig.choices else None
    return SignalLayout(
        name=sig.name,
        big_endian=sig.byte_order == "big_endian",
        shift=shift,
        mask=(1 << sig.length) - 1,
        sign_bit=(1 << (sig.length - 1)) if sig.is_signed else 0,
        raw_lo=lo,
        raw_hi=hi,
        choices=choices,
    )


@dataclass(frozen=True, slots=True)
class CompiledMessage:
    """The compiled codec of one message (see the module docstring for the three calls).

    ``source`` is the generated Python text (for reading and for tests), ``layouts`` the
    signals in DBC order.
    """

    name: str
    frame_id: int
    size_bytes: int
    layouts: tuple[SignalLayout, ...]
    encode: Callable[[RawValues], bytes]
    decode: Callable[[bytes], dict[str, int]]
    out_of_range: Callable[[RawValues], str | None]
    source: str

    @property
    def signal_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.layouts)


@dataclass(frozen=True, slots=True)
class CantoolsMessageCodec:
    """The same three calls through cantools, for what :func:`compile_message` does not
    compile (multiplexed or container messages, float signals)."""

    name: str
    frame_id: int
    size_bytes: int
    dbc: DbcMessage
    layouts: tuple[SignalLayout, ...]

    def encode(self, raw: RawValues) -> bytes:
        return bytes(self.dbc.encode(dict(raw), scaling=False, padding=False, strict=False))

    def decode(self, data: bytes) -> dict[str, int]:
        return dict(self.dbc.decode(bytes(data), decode_choices=False, scaling=False))

    def out_of_range(self, raw: RawValues) -> str | None:
        for s in self.layouts:
            if s.name in raw and not _in_range(s, raw[s.name]):
                return s.name
        return None

    @property
    def signal_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.layouts)


MessageCodec = CompiledMessage | CantoolsMessageCodec


def _in_range(s: SignalLayout, value: Any) -> bool:
    return s.raw_lo <= value <= s.raw_hi and (s.choices is None or value in s.choices)


def compilable(msg: DbcMessage) -> bool:
    """True if :func:`compile_message` writes code for `msg` (else cantools does it)."""
    return not (
        msg.is_multiplexed()
        or msg.is_container
        or any(s.is_float or s.multiplexer_ids for s in msg.signals)
    )


def _encode_source(size: int, layouts: tuple[SignalLayout, ...]) -> str:
    def terms(big: bool) -> str:
        parts = [
            f"((r[{s.name!r}] & {s.mask:#x}) << {s.shift})"
            if s.shift
            else f"(r[{s.name!r}] & {s.mask:#x})"
            for s in layouts
            if s.big_endian is big
        ]
        return " | ".join(parts) if parts else "0"

    little = any(not s.big_endian for s in layouts)
    big = any(s.big_endian for s in layouts)
    lines = ["def encode(r):"]
    if little and not big:
        lines.append(f"    return ({terms(False)}).to_bytes({size}, 'little')")
    elif big and not little:
        lines.append(f"    return ({terms(True)}).to_bytes({size}, 'big')")
    else:  # both orders: OR the big-endian bits in through their little-endian reading
        lines.append(f"    be = ({terms(True)}).to_bytes({size}, 'big')")
        lines.append(
            f"    return (({terms(False)}) | _from_bytes(be, 'little')).to_bytes({size}, 'little')"
        )
    return "\n".join(lines) + "\n"


def _field(s: SignalLayout, var: str) -> str:
    x = f"(({var} >> {s.shift}) & {s.mask:#x})" if s.shift else f"({var} & {s.mask:#x})"
    if s.sign_bit:
        return f"(({x} ^ {s.sign_bit:#x}) - {s.sign_bit:#x})"
    return x


def _decode_source(name: str, size: int, layouts: tuple[SignalLayout, ...]) -> str:
    lines = [
        "def decode(data):",
        f"    if len(data) < {size}:",
        f"        raise ValueError('{name}: ' + str(len(data)) + ' bytes, expected {size}')",
    ]
    if any(not s.big_endian for s in layouts):
        lines.append("    v = _from_bytes(data, 'little')")  # bytes past `size` are masked off
    if any(s.big_endian for s in layouts):
        lines.append(f"    w = _from_bytes(data[:{size}], 'big')")
    items = [f"{s.name!r}: {_field(s, 'w' if s.big_endian else 'v')}" for s in layouts]
    lines.append("    return {" + ", ".join(items) + "}")
    return "\n".join(lines) + "\n"


def full_width(s: SignalLayout) -> bool:
    """True if the signal's raw limits are its whole bit width (no decoded value can leave
    them: a range check would be dead code)."""
    if s.sign_bit:
        return (s.raw_lo, s.raw_hi) == (-s.sign_bit, s.sign_bit - 1)
    return (s.raw_lo, s.raw_hi) == (0, s.mask)


def choices_refuse(s: SignalLayout) -> bool:
    """True if the signal's VAL_ table leaves out a raw value inside its raw limits (a
    membership test then refuses what the range check passes); False without a table, or
    with one that names every value of the limits and nothing else."""
    return s.choices is not None and s.choices != frozenset(range(s.raw_lo, s.raw_hi + 1))


def checked(s: SignalLayout) -> bool:
    """Whether a decoder must check the raw value of ``s``: its raw limits are narrower
    than its bit width, or its VAL_ table refuses a value inside them (a table naming
    every value of the limits adds nothing to the range check: no test is written)."""
    return not full_width(s) or choices_refuse(s)


def _range_source(layouts: tuple[SignalLayout, ...]) -> str:
    lines = ["def out_of_range(r):"]
    for i, s in enumerate(layouts):
        if s.choices is None and full_width(s):
            continue  # a decoded value always fits its bit width
        lines.append(f"    x = r[{s.name!r}]")
        cond = f"not {s.raw_lo} <= x <= {s.raw_hi}"
        if s.choices is not None:
            cond += f" or x not in _choices{i}"
        lines.append(f"    if {cond}:")
        lines.append(f"        return {s.name!r}")
    lines.append("    return None")
    return "\n".join(lines) + "\n"


def compile_message(msg: DbcMessage) -> MessageCodec:
    """The codec of one DBC message: generated code, or cantools where not compilable."""
    size = int(msg.length)
    layouts = tuple(signal_layout(s, size) for s in msg.signals)
    if not compilable(msg):
        return CantoolsMessageCodec(msg.name, int(msg.frame_id), size, msg, layouts)
    source = (
        _encode_source(size, layouts)
        + "\n"
        + _decode_source(msg.name, size, layouts)
        + "\n"
        + _range_source(layouts)
    )
    namespace: dict[str, Any] = {"_from_bytes": int.from_bytes}
    namespace.update(
        {f"_choices{i}": s.choices for i, s in enumerate(layouts) if s.choices is not None}
    )
    exec(compile(source, f"<wire_compiled {msg.name}>", "exec"), namespace)  # noqa: S102
    return CompiledMessage(
        name=msg.name,
        frame_id=int(msg.frame_id),
        size_bytes=size,
        layouts=layouts,
        encode=namespace["encode"],
        decode=namespace["decode"],
        out_of_range=namespace["out_of_range"],
        source=source,
    )


def compile_database(messages) -> dict[str, MessageCodec]:
    """One codec per message of `messages` (e.g. ``db.messages``), by message name."""
    return {m.name: compile_message(m) for m in messages}
