"""The source generator of the compiled codec.

Per message, two functions generated at load from the DBC specs (:mod:`controller.wire.specs`)
and the sample bindings (:data:`controller.wire.bindings.BINDINGS`), with every shift, mask,
scale, limit, frame ID and data-ID list inlined as a constant: pack + E2E CRC (+ freshness) +
frame in one function, and frame + CRC + counter + range checks + sample in the other (each
also unwrapped: the frame, the sample itself).  They are a fast path, never a second
definition of the format: each does the common case (in-range values of the usual types, a
frame that passes every check) and returns None for anything else, having changed nothing;
the caller then runs the generic path (:mod:`controller.wire.codec`), which builds the same
frame, raises the same error or returns the same rejection (tests/test_codec_fast.py compares
both on random samples and frames).

:func:`compile_codec` is called once per process by :mod:`controller.wire.codec`, which
hands it the result classes the generated functions build.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import can

from controller.errors import CodecError
from controller.wire import e2e, wire_compiled
from controller.wire.bindings import BINDINGS, Binding
from controller.wire.freshness import CYCLE_MODULUS
from controller.wire.profiles import counter_steps
from controller.wire.specs import COUNTER_SIGNAL, CRC_SIGNAL, MessageSpec, SignalSpec, message_specs
from controller.wire.verdicts import REFUSED, VERIFIED


@dataclass(frozen=True, slots=True)
class CompiledCodec:
    """The generated functions: encoders by sample type, ``(counters, sample, timestamp_s)
    -> Encoded | None``; decoders by frame ID, ``(decoder, msg) -> Decoded | None``;
    frame_encoders and sample_decoders: the same without the wrapper (``-> can.Message |
    None``, ``-> Sample | None``), for the node's hot path; view_decoders: by frame ID, of
    the messages whose binding has a ``view``, the sample decoder building the view (the
    same checks, ``-> view | None``); auth_decoders and auth_view_decoders: by frame ID, of
    the MAC'd messages with the cycle freshness (SecOCProfile = CMAC32), the sample (view)
    decoder that authenticates the frame before its E2E checks, ``(decoder, msg, verify)
    -> sample | None | REFUSED | VERIFIED`` (:func:`_decoder_source`); ``source`` by message
    name (for reading and tests)."""

    encoders: Mapping[type, Any]
    decoders: Mapping[int, Any]
    frame_encoders: Mapping[type, Any]
    sample_decoders: Mapping[int, Any]
    source: Mapping[str, str]
    view_decoders: Mapping[int, Any]
    auth_decoders: Mapping[int, Any]
    auth_view_decoders: Mapping[int, Any]


def _plain_dataclass(cls: type) -> bool:
    """True if instances of ``cls`` can be made by setting its slots (what its ``__init__``
    does, minus the frozen ``object.__setattr__`` calls): a slots dataclass, no
    ``__post_init__``, every field a member descriptor of its own."""
    fields = getattr(cls, "__dataclass_fields__", None)
    return (
        fields is not None
        and not hasattr(cls, "__post_init__")
        and tuple(getattr(cls, "__slots__", ())) == tuple(fields)
        and all(type(cls.__dict__.get(f)).__name__ == "member_descriptor" for f in fields)
    )


class _Source:
    """Builds one generated function: its lines and the constants it reads."""

    def __init__(self, namespace: dict[str, Any]) -> None:
        self.lines: list[str] = []
        self.ns = namespace

    def const(self, prefix: str, value: Any) -> str:
        name = f"_{prefix}{len(self.ns)}"
        self.ns[name] = value
        return name

    def emit(self, line: str, indent: int = 2) -> None:
        self.lines.append("    " * indent + line)

    def function(self, signature: str, result: str, fallback: str) -> str:
        """The text of ``def signature``: the lines emitted, inside a ``try`` whose any
        exception returns None (``fallback`` says what the caller then does)."""
        return "\n".join([f"def {signature}:", "    try:", *self.lines,
                          f"    except Exception:  # {fallback}", "        return None",
                          f"    return {result}"]) + "\n"

    def construct(self, var: str, cls: type, values: Mapping[str, str], indent: int = 2) -> None:
        """``var = cls(**values)``: through the slots when :func:`_plain_dataclass`."""
        if not _plain_dataclass(cls):
            args = ", ".join(f"{k}={v}" for k, v in values.items())
            self.emit(f"{var} = {self.const('cls', cls)}({args})", indent)
            return
        if set(values) != set(cls.__dataclass_fields__):
            raise CodecError(f"{cls.__name__}: compiled construction misses a field")
        self.emit(f"{var} = _new({self.const('cls', cls)})", indent)
        for field_name, expr in values.items():
            setter = self.const("set", cls.__dict__[field_name].__set__)
            self.emit(f"{setter}({var}, {expr})", indent)


def _compilable(spec: MessageSpec, b: Binding) -> bool:
    """The compiled path covers: a compiled (not cantools) layout, all signals Intel, the
    E2E signals where profile 2 puts them, every other signal bound to the sample."""
    if not isinstance(spec.wire, wire_compiled.CompiledMessage):
        return False
    layouts = {s.name: s for s in spec.wire.layouts}
    if any(s.big_endian for s in layouts.values()):
        return False
    e2e_signals = {CRC_SIGNAL: (0, 0xFF), COUNTER_SIGNAL: (8, 0xF)} if spec.protected else {}
    for name, (shift, mask) in e2e_signals.items():
        s = layouts.get(name)
        if s is None or (s.shift, s.mask, s.sign_bit) != (shift, mask, 0):
            return False
    bound = {bind.signal for bind in b.binds}
    return bound | set(e2e_signals) == set(layouts) and len(bound) == len(b.binds)


def _scaled_raw(src: _Source, sig: SignalSpec, x: str, r: str) -> None:
    """``r`` = the raw value of the in-range float ``x`` (as
    :func:`controller.wire.codec._raw` computes it)."""
    offset = "" if sig.offset == 0 else f" - {sig.offset!r}"
    src.emit(f"{r} = round(({x}{offset}) / {sig.scale!r})")
    # round() is monotonic: the raw clamp of codec._raw is needed only if a limit maps outside
    ends = [round((v - sig.offset) / sig.scale) for v in (sig.minimum, sig.maximum)]
    if min(ends) < sig.raw_lo:
        src.emit(f"if {r} < {sig.raw_lo}:")
        src.emit(f"{r} = {sig.raw_lo}", 3)
    if max(ends) > sig.raw_hi:
        src.emit(f"if {r} > {sig.raw_hi}:")
        src.emit(f"{r} = {sig.raw_hi}", 3)


def _frame_lines(arbitration_id: int, dlc: int, fd: bool = False, brs: bool = False) -> list[str]:
    """Statements making ``frame``: the ``can.Message`` that ``can.Message(timestamp=ts,
    arbitration_id=..., is_extended_id=False, is_fd=fd, bitrate_switch=brs, dlc=...,
    data=data)`` makes from the ``bytearray`` ``data`` (which it keeps, as the constructor
    does).

    Its ``__init__`` is Python that stores 12 slots (~0.35 us, a quarter of an encode); the
    same stores written out cost half.  The values are read from a frame the constructor
    built, and a second one built both ways must agree in every slot: else (another
    python-can) the constructor is called."""
    def public(ts: float, payload: bytes) -> can.Message:
        return can.Message(timestamp=ts, arbitration_id=arbitration_id, is_extended_id=False,
                           is_fd=fd, bitrate_switch=brs, dlc=dlc, data=payload)

    positional = [f"frame = _Message(timestamp=ts, arbitration_id={arbitration_id:#x}, "
                  f"is_extended_id=False, is_fd={fd}, bitrate_switch={brs}, dlc={dlc}, "
                  "data=data)"]
    slots = [name for name in getattr(can.Message, "__slots__", ()) if name != "__weakref__"]
    template = public(0.0, bytes(dlc))
    if hasattr(template, "__dict__") or "timestamp" not in slots or "data" not in slots:
        return positional
    lines = ["frame = _new(_Message)"]
    for name in slots:
        value = getattr(template, name)
        if name == "timestamp":
            lines.append("frame.timestamp = ts")
        elif name == "data":
            lines.append("frame.data = data")
        elif value is None or type(value) in (bool, int):
            lines.append(f"frame.{name} = {value!r}")
        else:
            return positional
    probe = bytearray(range(1, dlc + 1))
    ns: dict[str, Any] = {"_new": object.__new__, "_Message": can.Message, "ts": 0.5,
                          "data": probe}
    exec("\n".join(lines), ns)  # noqa: S102
    expected = public(0.5, probe)
    if any(type(getattr(ns["frame"], n)) is not type(getattr(expected, n))
           or getattr(ns["frame"], n) != getattr(expected, n) for n in slots):
        return positional
    return lines


def _freshness_bits(spec: MessageSpec) -> int:
    """How many bits the implicit freshness (k mod 2**24) >> low bits can have."""
    return 24 - spec.freshness[1] if spec.freshness is not None else 24


def _encoder_source(spec: MessageSpec, b: Binding, ns: dict[str, Any],
                    encoded: type | None) -> str:
    """``encode_<message>(counters, s, ts) -> Encoded | None``: the frame
    :meth:`controller.wire.codec.Encoder.encode` builds for sample ``s`` at ``ts`` s with the
    alive counters ``counters`` (advanced on success), as an ``encoded`` (the codec's
    ``Encoded``), or None (nothing changed) for the generic path.  ``encoded`` None:
    ``frame_<message>``, the same function returning the ``can.Message`` itself
    (:meth:`controller.wire.codec.Encoder.encode_frame`; the compiled path never clamps)."""
    wrapped = encoded is not None
    layouts = {s.name: s for s in spec.wire.layouts}
    src = _Source(ns)
    triples: dict[str, list[str]] = {}
    terms: list[tuple[int, str]] = []  # (shift, the raw value placed there)
    uses_cycle = spec.protected and (spec.freshness is not None or spec.counter_is_cycle)
    if uses_cycle:
        src.emit("cyc = s.cycle")
        src.emit("if cyc.__class__ is not int:")
        src.emit("return None", 3)
    for i, bind in enumerate(b.binds):
        sig = spec.signals[bind.signal]
        lay = layouts[bind.signal]
        x, r = f"x{i}", f"r{i}"
        if uses_cycle and (bind.attr, bind.kind) == ("cycle", "wrap"):
            src.emit(f"{r} = cyc & {(1 << sig.length) - 1:#x}")
            terms.append((lay.shift, r))
            continue
        if bind.index is None:
            src.emit(f"{x} = s.{bind.attr}")
        else:
            if bind.attr not in triples:
                t = f"t{len(triples)}"
                triples[bind.attr] = [f"{t}_{j}" for j in range(3)]
                src.emit(f"{t} = s.{bind.attr}")
                src.emit(f"if {t}.__class__ is not tuple and {t}.__class__ is not list:")
                src.emit("return None", 3)  # another iterable: the generic path unpacks it
                src.emit(f"{', '.join(triples[bind.attr])} = {t}")
            src.emit(f"{x} = {triples[bind.attr][bind.index]}")
        if bind.kind == "phys":
            src.emit(f"if {x}.__class__ is not float:")
            src.emit(f"{x} = float({x})", 3)
            src.emit(f"if not {sig.minimum!r} <= {x} <= {sig.maximum!r}:")
            src.emit("return None", 3)  # NaN, inf, a value to clamp
            _scaled_raw(src, sig, x, r)
        elif bind.kind == "wrap":
            src.emit(f"if {x}.__class__ is not int:")
            src.emit("return None", 3)
            src.emit(f"{r} = {x} & {(1 << sig.length) - 1:#x}")
        elif bind.kind == "bool":
            src.emit(f"if {x} is True:")
            src.emit(f"{r} = 1", 3)
            src.emit(f"elif {x} is False:")
            src.emit(f"{r} = 0", 3)
            src.emit("else:")
            src.emit("return None", 3)
        else:
            src.emit(f"{r} = _index({x})")
            cond = f"not {sig.raw_lo} <= {r} <= {sig.raw_hi}"
            if sig.choices is not None:
                cond += f" or {r} not in {src.const('choices', sig.choices)}"
            src.emit(f"if {cond}:")
            src.emit("return None", 3)
        terms.append((lay.shift, r if sig.raw_lo >= 0 else f"({r} & {lay.mask:#x})"))
    name = spec.name
    src.emit(f"k = counters.get({name!r}, 0)")
    fresh = None
    if spec.protected:
        counter = "k"
        if spec.counter_is_cycle:
            counter = "c"
            src.emit(f"c = cyc & {e2e.COUNTER_MODULUS - 1:#x}")
        if spec.freshness is not None:
            fresh = "f"
            src.emit(f"f = (cyc & {CYCLE_MODULUS - 1:#x}) >> {spec.freshness[1]}")
        terms.append((8, counter))
    # low bits first: OR-ing small ints is cheaper than OR-ing into a 64-bit one
    packed = " | ".join(f"({value} << {shift})" if shift else value
                        for shift, value in sorted(terms))
    src.emit(f"data = bytearray(({packed}).to_bytes({spec.dlc}, 'little'))")
    if spec.protected:  # the CRC from small ints (see _decoder_source), then into byte 0
        n = spec.crc_length  # the bytes before a MAC
        words = [f"w{j}" for j in range(n // 2)]
        split = src.const("words", _crc_split(spec))
        src.emit(f"b0, {', '.join(words)}, = {split}(data)")
        dids = src.const("dids", spec.data_ids)
        for line in e2e.crc_source(n, "v", f"{dids}[{counter}]", fresh,
                                   _freshness_bits(spec), words):
            src.emit(line)
        src.emit("data[0] = crc")
    src.emit("if ts.__class__ is not float:")
    src.emit("ts = float(ts)", 3)
    for line in _frame_lines(spec.frame_id, spec.dlc, spec.is_fd, spec.brs):
        src.emit(line)
    if wrapped:
        src.construct("encoded", encoded, {"message": "frame", "clamped": "()"})
    src.emit(f"counters[{name!r}] = (k + 1) & {e2e.COUNTER_MODULUS - 1:#x}")
    return src.function(f"{'encode' if wrapped else 'frame'}_{name}(counters, s, ts)",
                        "encoded" if wrapped else "frame",
                        "the generic path raises the error, or copes")


_STRUCT_CODES = {8: "b", 16: "h", 32: "i", 64: "q"}


def _crc_split(spec: MessageSpec) -> Any:
    """The ``struct`` call splitting a protected payload's first ``crc_length`` bytes into
    its CRC byte and CRC words (the bytes after them, a MAC, are not read)."""
    unit = struct.Struct(e2e.crc_words_format(spec.crc_length))
    return unit.unpack if spec.crc_length == spec.dlc else unit.unpack_from


def _struct_fields(layouts: list[wire_compiled.SignalLayout], size: int) -> str | None:
    """A ``struct`` format reading these (Intel, byte-aligned, 8/16/32/64-bit) signals of a
    ``size``-byte payload in order of position, or None if there are none."""
    fmt, at = "<", 0
    for lay in sorted(layouts, key=lambda s: s.shift):
        fmt += "x" * (lay.shift // 8 - at)
        code = _STRUCT_CODES[lay.mask.bit_length()]
        fmt += code if lay.sign_bit else code.upper()
        at = lay.shift // 8 + lay.mask.bit_length() // 8
    return fmt + "x" * (size - at) if layouts else None


def _byte_aligned(lay: wire_compiled.SignalLayout) -> bool:
    return not lay.big_endian and lay.shift % 8 == 0 and lay.mask.bit_length() in _STRUCT_CODES


def _word_field(shift: int, length: int, size: int) -> str:
    """The expression reading bits ``shift`` .. ``shift + length - 1`` of a protected
    ``size``-byte payload from its CRC units ``w<j>`` (bytes 2j+1 and 2j+2, the last one
    alone for an even ``size``, as :func:`controller.wire.e2e.crc_words_format` splits them):
    small integers, cheaper to shift than the payload as one 64-bit integer."""
    if shift < 8:
        raise ValueError("bits of the CRC byte are not in the words")
    pieces = []
    for j in range(size // 2):
        base = 8 + 16 * j
        width = 16 if 2 * j + 2 <= size - 1 else 8
        lo, hi = max(shift, base), min(shift + length, base + width)
        if lo >= hi:
            continue
        piece = f"(w{j} >> {lo - base})" if lo > base else f"w{j}"
        if hi < base + width:
            piece = f"({piece} & {(1 << (hi - lo)) - 1:#x})"
        pieces.append(f"({piece} << {lo - shift})" if lo > shift else piece)
    return "(" + " | ".join(pieces) + ")"


def _view_skips_enum(spec: MessageSpec, bind, lay: wire_compiled.SignalLayout) -> None:
    """A view that does not convert an enum signal accepts what the sample's decoding
    accepts only if the enum's members cover the VAL_ table (CodecError otherwise)."""
    if bind.enum is not None and not (
            lay.choices is not None
            and set(lay.choices) <= {int(m.value) for m in bind.enum}):
        raise CodecError(f"{spec.name}.{bind.signal}: a view skips its enum, whose "
                         "members must cover the VAL_ table")


def _decoder_source(spec: MessageSpec, b: Binding, key: Any, ns: dict[str, Any],
                    decoded: type | None, view: type | None = None, auth: bool = False) -> str:
    """``decode_<message>(d, msg) -> Decoded | None``: what
    :meth:`controller.wire.codec.Decoder._decode` returns for an accepted frame, built as a
    ``decoded`` (the codec's ``Decoded``; its counter stored in ``d``), or None (nothing
    changed) for any frame it would reject, which it then does.  ``decoded`` None:
    ``sample_<message>``, the same function returning the sample itself
    (:meth:`controller.wire.codec.Decoder.decode_sample`).  ``view`` (the binding's
    :attr:`~controller.wire.bindings.Binding.view`, ``decoded`` None): ``view_<message>``,
    every check the same, returning the view built from the sample's fields it has; the
    signals of no view field are range-checked, never converted.

    ``auth`` (a MAC'd message with the cycle freshness, ``decoded`` None):
    ``auth_sample_<message>`` / ``auth_view_<message>(d, msg, verify)``, the same function
    with the frame authenticated before its E2E checks (SecOC before E2E): once the frame
    checks have passed and k' is rebuilt, ``verify(data, k')`` (the receiver's MAC and
    freshness check, which counts its failures); False: :data:`REFUSED`, nothing else judged
    and no counter taken; True, then an E2E or range check fails: :data:`VERIFIED` (the
    generic path, which never verifies, says why). None only before ``verify`` is called."""
    wrapped = decoded is not None
    out = b.sample if view is None else view
    wanted = set(out.__dataclass_fields__)
    layouts = {s.name: s for s in spec.wire.layouts}
    src = _Source(ns)
    fid = spec.frame_id
    fd_check = "not msg.is_fd" if spec.is_fd else "msg.is_fd"
    src.emit(f"if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or {fd_check}:")
    src.emit("return None", 3)
    src.emit("data = msg.data")
    src.emit(f"if msg.dlc != {spec.dlc} or len(data) != {spec.dlc}:")
    src.emit("return None", 3)
    values: dict[str, str] = {}
    # the signals read: a byte-aligned one through one struct call, the others from the CRC
    # words (a protected frame) or from the payload as one integer
    read: dict[int, wire_compiled.SignalLayout] = {}
    for i, bind in enumerate(b.binds):
        lay = layouts[bind.signal]
        checked = wire_compiled.checked(lay)
        if bind.attr not in wanted and not checked:
            if lay.choices is not None:
                _view_skips_enum(spec, bind, lay)
            continue  # a view's: a signal it does not carry and nothing checks
        if not (bind.attr == "cycle" and spec.freshness is not None and not checked):
            read[i] = lay  # (else: the rebuilt k is the sample's cycle)
    aligned = {i: lay for i, lay in read.items() if _byte_aligned(lay)}
    fields_format = _struct_fields(list(aligned.values()), spec.dlc)
    # a protected frame's other signals: from the CRC words (bytes 1-2, 3-4, ...)
    in_word: dict[int, str] = {}
    n = spec.crc_length  # the bytes the CRC words hold (those before a MAC)
    if spec.protected:
        for i, lay in read.items():
            if i not in aligned and lay.shift + lay.mask.bit_length() <= 8 * n:
                in_word[i] = _word_field(lay.shift, lay.mask.bit_length(), n)
    low = None  # the freshness' low bits
    if spec.freshness is not None:
        start, bits = spec.freshness
        low = "k" if spec.counter_is_cycle else _word_field(start, bits, n)
    if len(aligned) + len(in_word) < len(read):
        src.emit("v = _from_bytes(data, 'little')")
    if fields_format is not None:
        names = [f"r{i}" for i, _ in sorted(aligned.items(), key=lambda item: item[1].shift)]
        unpack = src.const("fields", struct.Struct(fields_format).unpack)
        src.emit(f"{', '.join(names)}, = {unpack}(data)")
    if spec.protected:
        words = [f"w{j}" for j in range(n // 2)]
        split = src.const("words", _crc_split(spec))
        src.emit(f"b0, {', '.join(words)}, = {split}(data)")
        src.emit("k = w0 & 0xf")
        fresh = None
        if spec.freshness is not None:
            start, bits = spec.freshness
            fresh = "f"
            src.emit("if not d._synced:")
            src.emit("return None", 3)
            src.emit("ref = d.cycle")
            src.emit(f"cyc = ref - ((ref - {low}) & {(1 << bits) - 1:#x})")
            auth_at = len(src.lines)  # the MAC is judged here (auth)
            src.emit(f"f = (cyc & {CYCLE_MODULUS - 1:#x}) >> {bits}")
            values["cycle"] = "cyc"
        dids = src.const("dids", spec.data_ids)
        for line in e2e.crc_source(n, "v", f"{dids}[k]", fresh, _freshness_bits(spec),
                                   words):
            src.emit(line)
        src.emit("if crc != b0:")
        src.emit("return None", 3)
        src.emit(f"last = d._last_counter.get({fid:#x})")
        src.emit("if last is None:")
        src.emit("gap = 0", 3)
        step = counter_steps().get(spec.name, 1)  # a k mod 16 counter moves by its period
        if spec.counter_is_cycle:  # the last k (Decoder.last_counter): ahead of it, no repeat
            src.emit("elif cyc > last:")
            ahead = "cyc - last - 1"
            src.emit(f"gap = {ahead}" if step == 1 else f"gap = ({ahead}) // {step}", 3)
        src.emit("else:")
        gap = f"((k - last) & {e2e.COUNTER_MODULUS - 1:#x}) - 1"
        src.emit(f"gap = {gap}" if step == 1 else f"gap = ({gap}) // {step}", 3)
        src.emit("if gap < 0:", 3)
        src.emit("return None", 4)  # a repeated counter
    else:
        src.emit("gap = 0")
    triples: dict[str, list[str]] = {}
    for i, bind in enumerate(b.binds):
        if i not in read:
            continue
        sig = spec.signals[bind.signal]
        lay = read[i]
        r, x = f"r{i}", f"x{i}"
        if i not in aligned:
            field = in_word.get(i) or (f"((v >> {lay.shift}) & {lay.mask:#x})" if lay.shift
                                       else f"(v & {lay.mask:#x})")
            if lay.sign_bit:
                field = f"(({field} ^ {lay.sign_bit:#x}) - {lay.sign_bit:#x})"
            src.emit(f"{r} = {field}")
        if wire_compiled.checked(lay):
            conds = [] if wire_compiled.full_width(lay) else \
                [f"not {lay.raw_lo} <= {r} <= {lay.raw_hi}"]
            if wire_compiled.choices_refuse(lay):
                conds.append(f"{r} not in {src.const('choices', lay.choices)}")
            src.emit(f"if {' or '.join(conds)}:")
            src.emit("return None", 3)
        if bind.attr not in wanted:  # a view's: checked above, not converted
            _view_skips_enum(spec, bind, lay)
            continue
        if bind.kind == "phys":
            expr = f"{r} * {sig.scale!r}"
            if sig.offset != 0 or sig.scale < 0:
                expr += f" + {sig.offset!r}"
            if not (type(sig.scale) is float or type(sig.offset) is float):
                expr = f"float({expr})"
            src.emit(f"{x} = {expr}")
        elif bind.kind == "bool":
            src.emit(f"{x} = {r} != 0")
        elif bind.enum is not None:
            members = src.const("members", {int(m.value): m for m in bind.enum})
            src.emit(f"{x} = {members}[{r}]")  # KeyError: the generic path raises
        else:
            x = r
        if bind.index is None:
            if not (bind.attr == "cycle" and "cycle" in values):  # the rebuilt k wins
                values[bind.attr] = x
        else:
            triples.setdefault(bind.attr, ["", "", ""])[bind.index] = x
    for attr, items in triples.items():
        values[attr] = f"({', '.join(items)},)"
    if b.select is not None:
        values[b.select] = src.const("key", key)
    src.construct("sample", out, values)
    if wrapped:
        src.emit("ts = msg.timestamp")
        src.emit("if ts.__class__ is not float:")
        src.emit("ts = float(ts)", 3)
        src.construct("decoded", decoded, {"sample": "sample", "timestamp_s": "ts",
                                           "counter_gap": "gap"})
    if spec.protected:
        src.emit(f"d._last_counter[{fid:#x}] = {'cyc' if spec.counter_is_cycle else 'k'}")
    prefix = "decode" if wrapped else "sample" if view is None else "view"
    if auth:
        if wrapped or spec.freshness is None:
            raise CodecError(f"{spec.name}: an authenticating decoder is of a sample or "
                             "view, and needs the cycle freshness")
        after = [line.replace("return None", "return _VERIFIED")
                 for line in src.lines[auth_at:]]
        return "\n".join([
            f"def auth_{prefix}_{spec.name}(d, msg, verify):", "    try:",
            *src.lines[:auth_at],
            "    except Exception:  # the generic path rejects, or raises", "        return None",
            "    if not verify(data, cyc):", "        return _REFUSED", "    try:", *after,
            "    except Exception:  # verified: the generic path rejects, or raises",
            "        return _VERIFIED", "    return sample"]) + "\n"
    return src.function(f"{prefix}_{spec.name}(d, msg)",
                        "decoded" if wrapped else "sample",
                        "the generic path rejects, or raises")


def _dispatch_source(b: Binding, names: Mapping[Any, str], ns: dict[str, Any],
                     prefix: str = "encode") -> str:
    """The encoder of a sample class whose ``select`` attribute chooses the message
    (``prefix``: ``encode`` for the Encoded ones, ``frame`` for the frame ones)."""
    src = _Source(ns)
    src.emit(f"a = s.{b.select}", 1)
    for key, name in names.items():
        src.emit(f"if a == {src.const('key', key)}:", 1)
        src.emit(f"return {prefix}_{name}(counters, s, ts)", 2)
    src.emit("return None", 1)
    return "\n".join([f"def {prefix}_{b.sample.__name__}(counters, s, ts):",
                      *src.lines]) + "\n"


def compile_codec(encoded: type, decoded: type) -> CompiledCodec:
    """Generate, compile and index the per-message functions; the wrapped ones build
    ``encoded`` (from a ``can.Message`` and the clamped signals) and ``decoded`` (from a
    sample, its timestamp and counter gap) results: the codec's ``Encoded`` and ``Decoded``."""
    specs = message_specs()
    ns: dict[str, Any] = {"_new": object.__new__, "_Message": can.Message,
                          "_from_bytes": int.from_bytes, "_index": operator.index,
                          "_REFUSED": REFUSED, "_VERIFIED": VERIFIED, **e2e.crc_namespace()}
    source: dict[str, str] = {}
    encoders: dict[type, str] = {}
    decoders: dict[int, str] = {}
    views: dict[int, str] = {}
    auths: dict[int, str] = {}
    for b in BINDINGS:
        names = {key: name for key, name in b.messages.items() if _compilable(specs[name], b)}
        for key, name in names.items():
            spec = specs[name]
            source[name] = "\n".join([
                _encoder_source(spec, b, ns, encoded), _decoder_source(spec, b, key, ns, decoded),
                _encoder_source(spec, b, ns, None),
                _decoder_source(spec, b, key, ns, None),
            ])
            decoders[spec.frame_id] = name
            if b.view is not None:
                source[name] += "\n" + _decoder_source(spec, b, key, ns, None, b.view)
                views[spec.frame_id] = name
            if spec.secoc and spec.freshness is not None:
                source[name] += "\n" + _decoder_source(spec, b, key, ns, None, auth=True)
                if b.view is not None:
                    source[name] += "\n" + _decoder_source(spec, b, key, ns, None, b.view,
                                                            auth=True)
                auths[spec.frame_id] = name
        if b.select is None and names:
            encoders[b.sample] = names[None]
        elif names:
            source[b.sample.__name__] = (_dispatch_source(b, names, ns) + "\n"
                                         + _dispatch_source(b, names, ns, "frame"))
            encoders[b.sample] = b.sample.__name__
    code = "\n".join(source.values())
    exec(compile(code, "<codec compiled>", "exec"), ns)  # noqa: S102
    return CompiledCodec(
        encoders={t: ns[f"encode_{f}"] for t, f in encoders.items()},
        decoders={i: ns[f"decode_{f}"] for i, f in decoders.items()},
        frame_encoders={t: ns[f"frame_{f}"] for t, f in encoders.items()},
        sample_decoders={i: ns[f"sample_{f}"] for i, f in decoders.items()},
        source=source,
        view_decoders={i: ns[f"view_{f}"] for i, f in views.items()},
        auth_decoders={i: ns[f"auth_sample_{f}"] for i, f in auths.items()},
        auth_view_decoders={i: ns[f"auth_view_{f}"] for i, f in auths.items() if i in views},
    )
