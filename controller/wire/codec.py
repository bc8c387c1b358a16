"""Typed samples <-> ``can.Message`` for the gimbal bus: :class:`Encoder` and :class:`Decoder`.

The samples are :mod:`controller.wire.samples`, the DBC's messages and limits
:mod:`controller.wire.specs`, which signal each sample field is :mod:`controller.wire.bindings`.

Encoding: physical values outside the DBC ``[minimum, maximum]`` are clamped to the limit
(the raw value that encodes to it) and reported in :attr:`Encoded.clamped`; NaN/inf raise
:class:`~controller.errors.CodecError`.  Counters (SYNC counter, cycle and overrun counts)
wrap modulo their field width; the TORQUE_CMD alive counter is the cycle counter mod 16.
Encoding and decoding go through raw integers, so there is no float comparison at the
range limit (cantools issue #370); every raw value is range-checked or clamped here before
it is packed, so no out-of-range raw value that would corrupt neighbouring signals (issue
#786) can occur.  The packing itself is :mod:`controller.wire.wire_compiled`, compiled from the
same cantools objects at load (the same bytes as cantools ``encode(..., scaling=False,
strict=False)``, several times faster).  :meth:`Encoder.encode` and :meth:`Decoder.decode`
first run a function generated per message at load (the "compiled path",
:mod:`controller.wire.codegen`: pack, CRC and sample in one, ~1-2 us instead of ~4-6); for
anything it does not take it leaves the frame to the generic code here, which gives the same
result.
"""

from __future__ import annotations

import math
import operator
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from functools import lru_cache
from typing import Any

import can

from controller.errors import CodecError
from controller.wire import e2e
from controller.wire.bindings import BINDING_OF_MESSAGE, Field, sample_fields
from controller.wire.codegen import CompiledCodec, compile_codec
from controller.wire.freshness import CYCLE_MODULUS, freshness_bytes, rebuild_cycle
from controller.wire.profiles import DEFAULT_PROFILE, ProfileRef, counter_steps, profile_view
from controller.wire.samples import ControllerStatus, Sample, Sync
from controller.wire.specs import (
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    IDENTITY,
    MessageSpec,
    SignalSpec,
    message_specs,
    message_specs_by_id,
)


@dataclass(frozen=True, slots=True)
class Encoded:
    """A built frame and the names of the signals whose value was clamped into range."""

    message: can.Message
    clamped: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Decoded:
    """An accepted frame.

    ``timestamp_s`` is the frame's receive timestamp (s); ``counter_gap`` is the number of
    frames of this message lost since the previous accepted one (0 normally; E2E counter
    skip).  The sample itself is valid when ``counter_gap > 0``.
    """

    sample: Sample
    timestamp_s: float
    counter_gap: int = 0


class RejectReason(Enum):
    """Why the :class:`Decoder` rejected a frame."""

    UNKNOWN_ID = "unknown_id"
    EXTENDED_ID = "extended_id"
    FD_FRAME = "fd_frame"
    REMOTE_OR_ERROR_FRAME = "remote_or_error_frame"
    DLC = "dlc"
    CRC = "crc"
    COUNTER_REPEATED = "counter_repeated"
    # Reserved: the Decoder reports a skip as Decoded.counter_gap > 0, never as a Rejection.
    COUNTER_SKIPPED = "counter_skipped"
    RANGE = "range"
    MALFORMED = "malformed"  # cantools could not unpack the payload (should not happen)
    NOT_SYNCED = "not_synced"  # a Cycle24 frame before any SYNC: its freshness is unknown


@dataclass(frozen=True, slots=True)
class Rejection:
    """A rejected frame: its ID, message name (None if unknown), the failed check, details."""

    frame_id: int
    message_name: str | None
    check: RejectReason
    detail: str



def _as_int(value: Any, message: str, signal: str) -> int:
    try:
        return operator.index(value)
    except TypeError:
        raise CodecError(f"{message}.{signal}: expected an integer, got {value!r}") from None



def _raw(spec: SignalSpec, kind: str, value: Any, message: str) -> tuple[int, bool]:
    """Raw integer for one field and whether it was clamped."""
    if kind == "phys":
        try:
            x = value if type(value) is float else float(value)
        except (TypeError, ValueError):
            raise CodecError(f"{message}.{spec.name}: expected a number, got {value!r}") from None
        if not math.isfinite(x):
            raise CodecError(f"{message}.{spec.name}: non-finite value {x!r}")
        clamped = False
        if x < spec.minimum:
            x, clamped = spec.minimum, True
        elif x > spec.maximum:
            x, clamped = spec.maximum, True
        raw = round((x - spec.offset) / spec.scale)
        if raw < spec.raw_lo:
            raw = spec.raw_lo
        elif raw > spec.raw_hi:
            raw = spec.raw_hi
        return raw, clamped
    if kind == "wrap":
        return _as_int(value, message, spec.name) % (1 << spec.length), False
    if kind == "bool":
        if not isinstance(value, (bool, int)):
            raise CodecError(f"{message}.{spec.name}: expected a bool, got {value!r}")
        return int(bool(value)), False
    raw = _as_int(value, message, spec.name)
    if not spec.raw_lo <= raw <= spec.raw_hi or (spec.choices is not None
                                                 and raw not in spec.choices):
        raise CodecError(f"{message}.{spec.name}: value {value!r} not representable "
                         f"(allowed {spec.raw_lo}..{spec.raw_hi})")
    return raw, False


def make_frame(sample: Sample, alive_counter: int, timestamp_s: float = 0.0) -> Encoded:
    """Build the frame of one sample (pure; no state).

    ``alive_counter`` (taken mod 16) is the E2E counter of a protected message; it is ignored
    for TORQUE_CMD, whose E2E counter is ``sample.cycle % 16``, and for the unprotected
    SYNC/OPERATOR_AUTH/TRUTH_* messages.  TORQUE_CMD and AXIS_FB_* (E2EFreshness = Cycle24)
    add the bits of ``sample.cycle`` mod 2**24 they do not carry to their CRC
    (:func:`controller.wire.freshness.freshness_bytes`).
    ``timestamp_s`` (s) becomes ``can.Message.timestamp``.
    Raises :class:`CodecError` (naming message and signal) for NaN/inf or unrepresentable
    values.
    """
    name, fields = sample_fields(sample)
    return _frame(name, fields, sample, alive_counter, timestamp_s)


def _frame(name: str, fields: dict[str, Field], sample: Sample, alive_counter: int,
           timestamp_s: float) -> Encoded:
    spec = message_specs()[name]
    raw: dict[str, int] = {}
    clamped: list[str] = []
    for signal_name, (kind, value) in fields.items():
        r, was_clamped = _raw(spec.signals[signal_name], kind, value, name)
        raw[signal_name] = r
        if was_clamped:
            clamped.append(signal_name)
    if spec.protected:
        if spec.counter_is_cycle:
            cycle = sample.cycle  # type: ignore[union-attr]
            counter = _as_int(cycle, name, "cycle") % e2e.COUNTER_MODULUS
        else:
            counter = _as_int(alive_counter, name, COUNTER_SIGNAL) % e2e.COUNTER_MODULUS
        raw[CRC_SIGNAL] = 0
        raw[COUNTER_SIGNAL] = counter
    # every raw value was range-checked or clamped by _raw above (the compiled codec, like
    # cantools with strict=False, does not check)
    data = spec.wire.encode(raw)
    if spec.protected:
        fresh = b""
        if spec.freshness is not None:
            cycle = sample.cycle  # type: ignore[union-attr]
            fresh = freshness_bytes(_as_int(cycle, name, "cycle"), spec.freshness[1])
        # the CRC covers the bytes before a MAC (E2E first, then the MAC over the CRC)
        n = spec.crc_length
        data = e2e.protect(data[:n], raw[COUNTER_SIGNAL], spec.data_ids, fresh) + data[n:]
    frame = can.Message(timestamp=float(timestamp_s), arbitration_id=spec.frame_id,
                        is_extended_id=False, is_fd=spec.is_fd, bitrate_switch=spec.brs,
                        dlc=spec.dlc, data=data)
    return Encoded(frame, tuple(clamped))


class Encoder:
    """Builds frames with deterministic per-message E2E alive counters.

    Each protected message's counter starts at 0 and advances by 1 (mod 16) per frame
    successfully built and not taken back (:meth:`take_back`: the bus refused it);
    TORQUE_CMD uses the cycle counter mod 16 instead.
    """

    def __init__(self) -> None:
        self._counters: dict[str, int] = {}
        # the compiled codec is built here, not in a real-time node's first cycle
        compiled = _compiled()
        self._compiled_encoders = compiled.encoders
        self._compiled_frames = compiled.frame_encoders

    def encode(self, sample: Sample, timestamp_s: float = 0.0) -> Encoded:
        """Build the next frame for ``sample`` (see :func:`make_frame`): through the
        message's compiled function, or (for anything it does not take) the generic path."""
        compiled = self._compiled_encoders.get(type(sample))
        if compiled is not None:
            encoded = compiled(self._counters, sample, timestamp_s)
            if encoded is not None:
                return encoded
        return self._encode_generic(sample, timestamp_s)

    def encode_frame(self, sample: Sample, timestamp_s: float = 0.0) -> can.Message:
        """``encode(sample, timestamp_s).message``, without building the :class:`Encoded`
        (a sender that does not look at what was clamped: the node's every frame)."""
        compiled = self._compiled_frames.get(type(sample))
        if compiled is not None:
            frame = compiled(self._counters, sample, timestamp_s)
            if frame is not None:
                return frame
        return self._encode_generic(sample, timestamp_s).message

    def _encode_generic(self, sample: Sample, timestamp_s: float) -> Encoded:
        """The generic path (anything the compiled functions do not take)."""
        name, fields = sample_fields(sample)
        counter = self._counters.get(name, 0)
        encoded = _frame(name, fields, sample, counter, timestamp_s)
        self._counters[name] = (counter + 1) % e2e.COUNTER_MODULUS
        return encoded

    def take_back(self, msg: can.Message) -> None:
        """``msg``, built last for its message, was not sent (the bus refused it): its
        alive counter goes to the next frame instead. A receiver never saw it, so the next
        is one step on for it, not a gap, and not a repeat after 16 refused frames."""
        spec = message_specs_by_id().get(msg.arbitration_id)
        counter = None if spec is None else self._counters.get(spec.name)
        if counter is not None:
            self._counters[spec.name] = (counter - 1) % e2e.COUNTER_MODULUS

    def reset_counters(self) -> None:
        """Restart every alive counter at 0."""
        self._counters.clear()


# --------------------------------------------------------------------------- decoding


def _phys(spec: SignalSpec, raw: int) -> float:
    return float(raw * spec.scale + spec.offset)


def _build(spec: MessageSpec, raw: Mapping[str, int], cycle: int, view: bool = False) -> Sample:
    """Sample from range-checked raw values (``cycle``: the rebuilt k of a Cycle24 frame);
    ``view``: the binding's view, where it has one, of those values."""
    b, key = BINDING_OF_MESSAGE[spec.name]
    values: dict[str, Any] = {}
    triples: dict[str, list[Any]] = {}
    for bind in b.binds:
        r = raw[bind.signal]
        if bind.kind == "phys":
            x: Any = _phys(spec.signals[bind.signal], r)
        elif bind.kind == "bool":
            x = bool(r)
        elif bind.enum is not None:
            x = bind.enum(r)
        else:
            x = r
        if bind.index is None:
            values[bind.attr] = x
        else:
            triples.setdefault(bind.attr, [None, None, None])[bind.index] = x
    values.update((attr, tuple(t)) for attr, t in triples.items())
    if b.select is not None:
        values[b.select] = key
    if spec.freshness is not None:
        values["cycle"] = cycle
    if view and b.view is not None:
        return b.view(**{f: values[f] for f in b.view.__dataclass_fields__})
    return b.sample(**values)


_IDENTITY_NODE = {message: node for node, message in IDENTITY.items()}


class Decoder:
    """Checks and decodes received frames; never raises on any frame content.

    A decoder takes the messages of one wire profile (``profile``, by default
    :data:`controller.wire.profiles.DEFAULT_PROFILE`): a frame of another profile's message
    is an unknown ID, a CAN FD frame of a classical message (or the reverse) an FD_FRAME.

    Checks, in order: frame kind (remote/error, extended ID, FD), known ID, DLC, E2E CRC
    (for TORQUE_CMD / AXIS_FB_* with the implicit cycle freshness), alive-counter
    continuity per message (a repeated counter is rejected; a skip is accepted and reported
    as :attr:`Decoded.counter_gap`), then every signal's raw value against the DBC range and
    VAL_ table.  A frame that passes the CRC but fails the range check still consumes its
    counter.  The first frame of a message after construction or :meth:`reset_counters` is
    accepted with any counter.

    Freshness: :attr:`cycle` is the receiver's own cycle number k.  A node that is the time
    master (the controller) sets it every cycle; any other decoder follows the bus: a SYNC
    advances it to the next k with that 8-bit counter, a CTRL_STATUS resyncs it to its
    CycleCount.  A Cycle24 frame's k is rebuilt from its low bits (TORQUE_CMD: the alive
    counter, 4 bits; AXIS_FB: SyncCounter, 8 bits) as the latest k' <= :attr:`cycle`, and
    its CRC is checked with k'; a frame from 16 (TORQUE_CMD) or 256 (AXIS_FB) cycles ago, or
    any replay, fails it.

    ``views``: a message whose binding has a view (:attr:`controller.wire.bindings.Binding.
    view`: AXIS_FD's AxisFeedback, what the controller reads of it) decodes into that view,
    the same checks made (the node's decoder: AXIS_FD straight into AxisFeedback, in the
    compiled path's one unpack).
    """

    def __init__(self, *, follow_bus: bool = True, profile: ProfileRef = DEFAULT_PROFILE,
                 views: bool = False) -> None:
        self._last_counter: dict[int, int] = {}
        self.profile = profile_view(profile)
        ids = self.profile.frame_ids
        self._specs = {fid: spec for fid, spec in message_specs_by_id().items() if fid in ids}
        self._fd_bus = self.profile.is_fd
        # the compiled codec is built here, not in a real-time node's first cycle
        compiled = _compiled()
        self._compiled_decoders = {i: f for i, f in compiled.decoders.items() if i in ids}
        self._compiled_samples = {i: f for i, f in compiled.sample_decoders.items() if i in ids}
        # the authenticating functions (auth_function), of the views where they are taken
        self._compiled_auth = {i: f for i, f in compiled.auth_decoders.items() if i in ids}
        if views:
            self._compiled_auth.update(
                (i, f) for i, f in compiled.auth_view_decoders.items() if i in ids)
        self.views = views
        if views:  # decode_sample: the views' functions; decode(): the generic path builds them
            self._compiled_samples.update(
                (i, f) for i, f in compiled.view_decoders.items() if i in ids)
            self._compiled_decoders = {i: f for i, f in self._compiled_decoders.items()
                                       if i not in compiled.view_decoders}
        self.unknown_count: int = 0
        self.rejection_counts: Counter[RejectReason] = Counter()
        self.cycle: int = 0
        self.follow_bus = follow_bus
        self._synced = not follow_bus  # a time master knows its cycle from the start
        self.resynced = not follow_bus  # the cycle's high bits came from a CTRL_STATUS

    def reset_counters(self) -> None:
        """Forget the last alive counter of every message (next frame starts afresh)."""
        self._last_counter.clear()

    def _framed(self, msg: can.Message) -> MessageSpec | None:
        """The spec of a frame that passes the checks before the E2E check (frame kind, ID
        of this profile, FD flag, DLC), else None."""
        spec = self._specs.get(msg.arbitration_id)
        if (spec is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame
                or bool(msg.is_fd) is not spec.is_fd):
            return None
        data = msg.data
        if data is None or msg.dlc != spec.dlc or len(data) != spec.dlc:
            return None
        return spec

    def frame_cycle(self, msg: can.Message) -> int | None:
        """The cycle k' a frame of a Cycle24 message carries (rebuilt from its low bits, as
        :meth:`decode` rebuilds it), after only the checks that come before the E2E check
        (frame kind, ID of this profile, FD flag, DLC, a known cycle); None if the frame
        fails one of them (:meth:`decode` then says which) or its message has no cycle
        freshness.  Reads nothing but the frame and :attr:`cycle`, changes nothing: a
        receiver authenticates a MAC'd frame under this k' before the decoder judges its
        CRC and alive counter (SecOC before E2E: an unauthenticated frame never reaches the
        counter state)."""
        spec = self._framed(msg)
        if spec is None or spec.freshness is None or not self._synced:
            return None
        start, bits = spec.freshness
        mask = (1 << bits) - 1
        ref = self.cycle
        return ref - ((ref - ((int.from_bytes(msg.data, "little") >> start) & mask)) & mask)

    @property
    def synced(self) -> bool:
        """Whether the decoder knows the bus's cycle (a follower after its first SYNC or
        CTRL_STATUS; a time master always): before it no cycle freshness can be rebuilt."""
        return self._synced

    def frame_raw(self, msg: can.Message) -> Mapping[str, int] | None:
        """The raw signal values of a frame that passes the checks before the E2E check
        (as :meth:`frame_cycle`; None if it fails one), unchecked otherwise: what a receiver
        reads of a MAC'd frame to authenticate it (FRESHNESS_SYNC's carried freshness)
        before the decoder judges it. Changes nothing."""
        spec = self._framed(msg)
        if spec is None:
            return None
        try:
            return spec.wire.decode(bytes(msg.data))
        except Exception:  # noqa: BLE001 - never raise on received bytes (decode says why)
            return None

    def auth_function(self, frame_id: int):
        """The compiled function that authenticates and decodes a frame of the MAC'd
        message ``frame_id``, ``f(decoder, msg, verify)``: after the frame checks, with k'
        rebuilt (as :meth:`frame_cycle`), ``verify(msg.data, k')`` first (SecOC before
        E2E); then the sample (or view) :meth:`decode_sample` gives.  It returns
        :data:`~controller.wire.verdicts.REFUSED` (``verify`` said no: nothing else judged,
        no state changed), :data:`~controller.wire.verdicts.VERIFIED` (verified, then an E2E
        or range check failed: :meth:`decode_sample` says which, without verifying), or
        None (``verify`` not called: :meth:`frame_cycle` and :meth:`decode_sample` do it
        the generic way).  None if ``frame_id`` has none, or this decoder follows the bus
        (the function does not move :attr:`cycle`)."""
        if self.follow_bus:
            return None
        return self._compiled_auth.get(frame_id)

    def decode(self, msg: can.Message) -> Decoded | Rejection:
        """Decode one frame into :class:`Decoded` or explain its :class:`Rejection`.

        An IDENTITY frame whose alive counter repeats is a restarted node announcing
        itself (its counters start at 0 again): it is taken, and that message's counter
        restarts from it (identity is idempotent: a true repeat carries the same content).
        """
        compiled = self._compiled_decoders.get(msg.arbitration_id)
        if compiled is not None:
            result = compiled(self, msg)  # None: not an accepted frame, the checks below say why
            if result is not None:
                if self.follow_bus:
                    self._follow(result.sample)
                return result
        return self._decode_generic(msg)

    def decode_sample(self, msg: can.Message) -> Sample | Rejection:
        """``decode(msg)`` for a receiver that needs only the sample: the accepted frame's
        sample (no :class:`Decoded` around it: no timestamp, no counter gap), or the same
        :class:`Rejection` (and the same decoder state) as :meth:`decode`."""
        compiled = self._compiled_samples.get(msg.arbitration_id)
        if compiled is not None:
            sample = compiled(self, msg)  # None: not an accepted frame, as in decode()
            if sample is not None:
                if self.follow_bus:
                    self._follow(sample)
                return sample
        result = self._decode_generic(msg)
        return result.sample if isinstance(result, Decoded) else result

    def _decode_generic(self, msg: can.Message) -> Decoded | Rejection:
        """The checks and decoding of :meth:`decode` for a frame the compiled function
        did not accept (or has none)."""
        result = self._decode(msg)
        if (
            isinstance(result, Rejection)
            and result.check is RejectReason.COUNTER_REPEATED
            and result.message_name in _IDENTITY_NODE
        ):
            self._last_counter.pop(int(msg.arbitration_id), None)
            result = self._decode(msg)
        if isinstance(result, Rejection):
            self.rejection_counts[result.check] += 1
            if result.check is RejectReason.UNKNOWN_ID:
                self.unknown_count += 1
        elif self.follow_bus:
            self._follow(result.sample)
        return result

    def _follow(self, sample: Sample) -> None:
        kind = type(sample)  # decoded here: never a subclass
        if kind is Sync:
            if not self._synced:
                self.cycle = sample.counter  # a bus starts at cycle 0 (or resyncs below)
                self._synced = True
            else:
                self.cycle += (sample.counter - self.cycle) % 256
        elif kind is ControllerStatus:
            # the status of cycle k, sent after SYNC(k): a follower at most 255 cycles
            # past it (a late status) keeps its cycle, one at most 255 behind it (lost
            # SYNCs) moves forward, counting the 2**24 wraps it has seen; anything else (a
            # restarted controller, a lost sync) takes the count
            ahead = (sample.cycle_count - self.cycle) % CYCLE_MODULUS
            if self._synced and ahead < 256:
                self.cycle += ahead
            elif not (self._synced and CYCLE_MODULUS - ahead < 256):
                self.cycle = sample.cycle_count
            self._synced = self.resynced = True

    def _decode(self, msg: can.Message) -> Decoded | Rejection:
        fid = int(msg.arbitration_id)
        if msg.is_error_frame or msg.is_remote_frame:
            return Rejection(fid, None, RejectReason.REMOTE_OR_ERROR_FRAME,
                             "error frame" if msg.is_error_frame else "remote frame")
        if msg.is_extended_id:
            return Rejection(fid, None, RejectReason.EXTENDED_ID, f"extended ID 0x{fid:08X}")
        if msg.is_fd and not self._fd_bus:
            return Rejection(fid, None, RejectReason.FD_FRAME, "CAN FD frame on a classical bus")
        spec = self._specs.get(fid)
        if spec is None:
            known = message_specs_by_id().get(fid)
            return Rejection(fid, None, RejectReason.UNKNOWN_ID, f"unknown ID 0x{fid:03X}" + (
                "" if known is None else
                f" ({known.name} is not in the {self.profile.name} profile)"))
        if bool(msg.is_fd) != spec.is_fd:
            return Rejection(fid, spec.name, RejectReason.FD_FRAME,
                             f"{'a CAN FD' if msg.is_fd else 'a classical'} frame for "
                             f"{'CAN FD' if spec.is_fd else 'classical'} message {spec.name}")
        data = bytes(msg.data) if msg.data is not None else b""
        if len(data) != spec.dlc or msg.dlc != spec.dlc:
            return Rejection(fid, spec.name, RejectReason.DLC,
                             f"DLC {msg.dlc} / {len(data)} data bytes, expected {spec.dlc}")
        gap = 0
        cycle = 0
        if spec.protected:
            fresh = b""
            if spec.freshness is not None:
                if not self._synced:
                    return Rejection(fid, spec.name, RejectReason.NOT_SYNCED,
                                     "no SYNC seen yet: the cycle freshness is unknown")
                start, bits = spec.freshness
                low = (int.from_bytes(data, "little") >> start) & ((1 << bits) - 1)
                cycle = rebuild_cycle(self.cycle, low, bits)
                fresh = freshness_bytes(cycle, bits)
            chk = e2e.check(data[:spec.crc_length], spec.data_ids, fresh)
            if chk.status is not e2e.E2EStatus.OK:
                return Rejection(fid, spec.name, RejectReason.CRC,
                                 f"CRC 0x{chk.received_crc:02X}, expected 0x{chk.expected_crc:02X} "
                                 f"for counter {chk.counter}"
                                 + (f" and cycle {cycle}" if fresh else ""))
            last = self._last_counter.get(fid)
            if last is not None:
                if spec.counter_is_cycle and cycle > last:
                    delta = cycle - last  # k itself: a sender 16 cycles late is no repeat
                else:
                    delta = e2e.counter_delta(last % e2e.COUNTER_MODULUS, chk.counter)
                if delta == 0:
                    return Rejection(fid, spec.name, RejectReason.COUNTER_REPEATED,
                                     f"counter {chk.counter} repeated")
                # a counter that is k mod 16 moves by the message's period in cycles
                gap = (delta - 1) // counter_steps().get(spec.name, 1)
            self._last_counter[fid] = cycle if spec.counter_is_cycle else chk.counter
        try:
            raw = spec.wire.decode(data)
        except Exception as exc:  # noqa: BLE001 - never raise on received bytes
            return Rejection(fid, spec.name, RejectReason.MALFORMED, repr(exc))
        signal_name = spec.wire.out_of_range(raw)
        if signal_name is not None:
            sig = spec.signals[signal_name]
            return Rejection(fid, spec.name, RejectReason.RANGE,
                             f"{signal_name} raw {raw[signal_name]} outside "
                             f"{sig.raw_lo}..{sig.raw_hi}"
                             + ("" if sig.choices is None
                                else f" or not in {sorted(sig.choices)}"))
        sample = _build(spec, raw, cycle, self.views)
        return Decoded(sample, float(msg.timestamp), gap)



@lru_cache(maxsize=1)
def _compiled() -> CompiledCodec:
    """The per-message functions (:func:`controller.wire.codegen.compile_codec`), generated
    once per process; they build this module's :class:`Encoded` and :class:`Decoded`."""
    return compile_codec(Encoded, Decoded)
