"""The compiled per-message path of the codec (Encoder.encode / Decoder.decode) against the
generic path it short-cuts: the same frames, errors, rejections and decoder state for
random samples and frames, the usual ones and the odd ones (out of range, NaN, wrong
types, corrupted, replayed, out of sync)."""

from __future__ import annotations

import math
import random
from typing import Any

import can
import numpy as np
import pytest

from controller.enums import (
    Axis,
    BrakeState,
    Design,
    DriveState,
    LifecycleState,
    OperatorCommandKind,
    RefFrame,
    SafeState,
    StabilizationMode,
    StabSource,
    StopSource,
    WireProfile,
)
from controller.wire import codec, e2e
from controller.wire.bindings import BINDINGS
from controller.wire.codec import Decoded, Decoder, Encoded, Encoder
from controller.wire.freshness import expected_freshness
from controller.wire.profiles import profile_view
from controller.wire.samples import (
    AxisFeedback,
    AxisFeedbackFd,
    CaseRates,
    CaseRatesFd,
    ControllerCounters,
    ControllerCounters2,
    ControllerStatus,
    ControllerStatus2,
    DriveSafety,
    DriveStatus,
    FreshnessSync,
    Identity,
    OperatorAuth,
    OperatorSetpoint,
    PlatformRates,
    PlatformRatesFd,
    PointingSetpoint,
    Sync,
    TorqueCommand,
    TorqueCommandFd,
    TruthAngles,
    TruthDisturbance,
    UdeTelemetry,
    VehicleRates,
)
from controller.wire.specs import IDENTITY, message_specs, message_specs_by_id
from controller.wire.verdicts import REFUSED, VERIFIED

VIEWS = {b.sample: b.view for b in BINDINGS if b.view is not None}

SLOTS = tuple(s for s in can.Message.__slots__ if s != "__weakref__")


def generic_encoder() -> Encoder:
    enc = Encoder()
    enc._compiled_encoders = {}  # every sample through _fields / _frame
    enc._compiled_frames = {}
    return enc


def generic_decoder(**kwargs: Any) -> Decoder:
    dec = Decoder(**kwargs)
    dec._compiled_decoders = {}  # every frame through _decode
    dec._compiled_samples = {}
    return dec


def frame_state(m: can.Message) -> tuple[Any, ...]:
    """Every slot of a frame, with the types that equality would hide (2 == 2.0)."""
    return tuple((s, type(getattr(m, s)), getattr(m, s)) for s in SLOTS)


def encode_outcome(enc: Encoder, sample: Any, ts: Any, frame_only: bool = False,
                   entry: str = "encode") -> tuple[Any, ...]:
    """What ``enc.<entry>`` did; ``frame_only``: without what was clamped (the
    ``encode_frame`` entry does not say)."""
    try:
        if entry == "encode_frame":
            msg, clamped = enc.encode_frame(sample, ts), None
        else:
            e = enc.encode(sample, ts)
            msg, clamped = e.message, e.clamped
    except Exception as exc:  # noqa: BLE001 - the error itself is compared
        return ("raised", type(exc), str(exc), dict(enc._counters))
    if frame_only:
        return ("built", frame_state(msg), dict(enc._counters))
    return ("built", frame_state(msg), clamped, dict(enc._counters))


def auth_route(dec: Decoder, msg: can.Message):
    """The controller's route for a MAC'd frame (controller.node.inputs): the authenticating
    function :meth:`Decoder.auth_function` gives, its ``verify`` (here one that takes every
    frame) handed the k' :meth:`Decoder.frame_cycle` reads, then decode_sample where it
    gives none, returns VERIFIED or was not called."""
    seen: list[int] = []

    def verify(data, k: int) -> bool:
        seen.append(k)
        return True

    function = dec.auth_function(msg.arbitration_id)
    r = None if function is None else function(dec, msg, verify)
    assert r is not REFUSED
    assert seen == ([] if r is None else [dec.frame_cycle(msg)])
    return dec.decode_sample(msg) if r is None or r is VERIFIED else r


def decode_outcome(dec: Decoder, msg: can.Message, entry: str = "decode") -> tuple[Any, ...]:
    """What ``dec.<entry>`` returned and the decoder's state after it; ``decode_sample``
    results are compared as ``decode``'s projected onto the sample (see
    :func:`as_sample`)."""
    try:
        r = auth_route(dec, msg) if entry == "auth_function" else getattr(dec, entry)(msg)
    except Exception as exc:  # noqa: BLE001
        return ("raised", type(exc), str(exc))
    return (r, repr(r), type(getattr(r, "timestamp_s", None)), dict(dec._last_counter),
            dec.cycle, dec._synced, dec.resynced, dict(dec.rejection_counts),
            dec.unknown_count)


def as_view(outcome: tuple[Any, ...]) -> tuple[Any, ...]:
    """A ``decode_sample`` outcome as a ``views`` decoder reports it: a sample whose binding
    has a view (AXIS_FD's AxisFeedback), that view of the sample's fields."""
    r = outcome[0]
    view = VIEWS.get(type(r))
    if view is None:
        return outcome
    v = view(**{f: getattr(r, f) for f in view.__dataclass_fields__})
    return (v, repr(v), *outcome[2:])


def as_sample(outcome: tuple[Any, ...]) -> tuple[Any, ...]:
    """A ``decode`` outcome as ``decode_sample`` reports it: the sample, not the Decoded."""
    r = outcome[0]
    if not isinstance(r, Decoded):
        return outcome
    return (r.sample, repr(r.sample), type(None), *outcome[3:])


# ------------------------------------------------------------------ random samples


def phys(rng: random.Random, limit: float) -> Any:
    """A physical value: mostly in range (floats), sometimes at or beyond a limit, NaN,
    inf, an int, a numpy float, or not a number at all."""
    u = rng.random()
    if u < 0.6:
        return rng.uniform(-limit, limit)
    return rng.choice([limit, -limit, limit * 1.5, -limit * 7, math.nan, math.inf, -math.inf,
                       0.0, -0.0, 3, np.float64(rng.uniform(-limit, limit)),
                       np.float32(0.25), True, "0.5", None, 1e300])


def wrap(rng: random.Random, bits: int) -> Any:
    u = rng.random()
    if u < 0.7:
        return rng.randrange(-(1 << (bits + 2)), 1 << (bits + 2))
    return rng.choice([0, (1 << bits) - 1, 1 << bits, -1, True, np.int64(5), 2.0, None, "3"])


def flag(rng: random.Random) -> Any:
    return rng.choice([True, False, True, False, 0, 1, 2, np.bool_(True), None, "x", 1.0])


def integer(rng: random.Random, lo: int, hi: int, enum: Any = None) -> Any:
    u = rng.random()
    if enum is not None and u < 0.5:
        return rng.choice(list(enum))
    if u < 0.8:
        return rng.randint(lo, hi)
    return rng.choice([lo - 1, hi + 1, -5, np.int16(lo), float(lo), None, "1", True])


def triple(rng: random.Random, limit: float) -> Any:
    u = rng.random()
    values = [phys(rng, limit) if rng.random() < 0.3 else rng.uniform(-limit, limit)
              for _ in range(3)]
    if u < 0.7:
        return tuple(values)
    return rng.choice([values, np.array([0.5, -0.5, 0.25]), tuple(values[:2]), (1.0,) * 4,
                       None])  # (an iterator: see the test of generators)


def axis(rng: random.Random) -> Any:
    return rng.choice([*Axis, *Axis, 0, 2, 3, -1, "PHI", None])


def cycle(rng: random.Random) -> Any:
    return rng.choice([rng.randrange(1 << 26), rng.randrange(1 << 26), 0, (1 << 24) - 1,
                       1 << 24, -3, True, np.int64(77), 1.0])


def stops(rng: random.Random) -> Any:
    return (flag(rng), flag(rng), flag(rng)) if rng.random() < 0.9 else rng.choice(
        [None, (True,), [False, True, False]])


def random_sample(rng: random.Random) -> Any:
    kind = rng.randrange(25)
    if kind == 13:
        return TorqueCommandFd(cycle(rng), triple(rng, 65534.0), stops(rng), flag(rng),
                               integer(rng, 0, 0xFFFFFFFF))
    if kind in (14, 15, 16, 17):
        cls = (PlatformRates, PlatformRatesFd, CaseRates, CaseRatesFd)[kind - 14]
        limit = (0.00163835, 0.00163835, 0.0065534, 0.0032767)[kind - 14]
        extra = (integer(rng, 0, 0xFFFFFFFF),) if cls in (PlatformRatesFd, CaseRatesFd) else ()
        return cls(cycle(rng), triple(rng, limit), flag(rng), flag(rng), flag(rng), flag(rng),
                   *extra)
    if kind == 18:
        return AxisFeedbackFd(axis(rng), phys(rng, 3.141594), phys(rng, 26.2143), cycle(rng),
                              flag(rng), flag(rng), flag(rng), integer(rng, 0, 4, SafeState),
                              integer(rng, 0, 3, BrakeState), integer(rng, 0, 5, StopSource),
                              phys(rng, 65534.0), integer(rng, 0, 255),
                              integer(rng, 0, 0xFFFFFFFF))
    if kind == 19:
        return PointingSetpoint(integer(rng, 0, 2, RefFrame), phys(rng, 3.2767),
                                phys(rng, 1.63835), phys(rng, 1.63835))
    if kind == 20:
        return ControllerStatus2(integer(rng, 0, 1, StabilizationMode),
                                 integer(rng, 0, 3, StabSource), integer(rng, 0, 0xFFFF),
                                 integer(rng, 0, 0xFF), integer(rng, 0, 2, RefFrame),
                                 integer(rng, 0, 2), integer(rng, 0, 7), flag(rng),
                                 flag(rng))
    if kind == 21:
        return ControllerCounters2(integer(rng, 6, 8), (wrap(rng, 16), wrap(rng, 16), 0))
    if kind == 22:
        return DriveSafety(axis(rng), integer(rng, 0, 4, SafeState), integer(rng, 0, 3, BrakeState),
                           integer(rng, 0, 5, StopSource), integer(rng, 0, 255), phys(rng, 2.55))
    if kind == 23:
        return FreshnessSync(integer(rng, 0, (1 << 24) - 1), integer(rng, 0, (1 << 40) - 1),
                             integer(rng, 0, 0xFFFFFFFF))
    if kind == 24:
        return TorqueCommand(cycle(rng), triple(rng, 65534.0), stops(rng), flag(rng))
    if kind == 0:
        return Sync(wrap(rng, 8))
    if kind == 1:
        return TorqueCommand(cycle(rng), triple(rng, 65534.0))
    if kind == 2:
        return AxisFeedback(axis(rng), phys(rng, 3.141594), phys(rng, 26.2143), cycle(rng),
                            flag(rng), flag(rng), flag(rng))
    if kind == 3:
        return VehicleRates(phys(rng, 3.2767), phys(rng, 3.2767), phys(rng, 3.2767))
    if kind == 4:
        return ControllerStatus(integer(rng, 0, 3, LifecycleState), integer(rng, 0, 3, Design),
                                integer(rng, 0, 0xFFFF), integer(rng, 0, 0xFF), wrap(rng, 24))
    if kind == 5:
        counts = (wrap(rng, 16), wrap(rng, 16), wrap(rng, 16))
        return ControllerCounters(integer(rng, 0, 5), counts if rng.random() < 0.9
                                  else list(counts))
    if kind == 6:
        return DriveStatus(axis(rng), integer(rng, 0, 2, DriveState), integer(rng, 0, 0xFF),
                           phys(rng, 65534.0))
    if kind == 7:
        return UdeTelemetry(triple(rng, 327.67))
    if kind == 8:
        return OperatorSetpoint(triple(rng, 1.6383))
    if kind == 9:
        return OperatorAuth(integer(rng, 0, 4, OperatorCommandKind), integer(rng, 0, 3, Design),
                            wrap(rng, 24), integer(rng, 0, 0xFFFFFFFF))
    if kind == 10:
        node = rng.choice([*IDENTITY, "CTRL", "NOPE", None])
        return Identity(node, integer(rng, 0, 255), integer(rng, 0, 2),
                        integer(rng, 0, 0xFFFFFFFF))
    if kind == 11:
        return TruthAngles(triple(rng, 3.141594))
    return TruthDisturbance(triple(rng, 327.67))


def usual_samples() -> list[Any]:
    """What the nodes send every cycle: in range, the declared types."""
    return [
        Sync(17),
        TorqueCommand(70_000, (12.0, -300.5, 0.0)),
        *(AxisFeedback(a, 0.3, -2.0, 70_000, True, True, False) for a in Axis),
        VehicleRates(0.01, -0.02, 0.5),
        ControllerStatus(LifecycleState.ACTIVE, Design.UDE, 0, 2, 70_000),
        ControllerCounters(3, (1, 2, 65535)),
        *(DriveStatus(a, DriveState.ENABLED, 0, -4.0) for a in Axis),
        UdeTelemetry((0.5, -1.0, 2.0)),
        OperatorSetpoint((0.1, 0.0, -0.1)),
        OperatorAuth(OperatorCommandKind.ARM, Design.PD, 5, 0xDEADBEEF),
        *(Identity(node, 3, 0, 0x1234) for node in IDENTITY),
        TruthAngles((0.1, 0.2, 0.3)),
        TruthDisturbance((1.0, -1.0, 0.0)),
        TorqueCommandFd(70_000, (2.0, -4.0, 0.0), (False, True, False), False, 0xFEEDF00D),
        PlatformRates(70_000, (1e-4, -2e-4, 0.0), True, False, False, False),
        PlatformRatesFd(70_000, (1e-4, -2e-4, 0.0), True, False, False, False, 7),
        CaseRates(70_000, (1e-3, -2e-3, 0.0), True, False, False, False),
        CaseRatesFd(70_000, (1e-3, -2e-3, 0.0), True, False, False, False, 9),
        *(AxisFeedbackFd(a, 0.3, -2.0, 70_000, True, True, False, SafeState.RUN,
                         BrakeState.RELEASED, StopSource.NONE, 4.0, 0, 5) for a in Axis),
        PointingSetpoint(RefFrame.SPACE_AT_ENGAGE, 0.5, -0.25, 0.125),
        ControllerStatus2(StabilizationMode.RELATIVE, StabSource.ENCODERS, 0, 0,
                          RefFrame.SPACE_AT_ENGAGE, 0, 0, False, False),
        ControllerCounters2(8, (1, 2, 3)),
        *(DriveSafety(a, SafeState.RUN, BrakeState.NOT_FITTED, StopSource.NONE, 0, 2.55)
          for a in Axis),
        FreshnessSync(5, 70_000, 0xABCDEF01),
    ]


# ------------------------------------------------------------------ encoding


def test_compiled_encoders_take_the_usual_samples():
    """Each hot message has its compiled encoder and it builds the frame itself (None
    would mean: the generic path every time)."""
    compiled = codec._compiled()
    for sample in usual_samples():
        fn = compiled.encoders[type(sample)]
        encoded = fn({}, sample, 0.25)
        assert isinstance(encoded, Encoded), sample
        assert encoded.message.timestamp == 0.25
        frame = compiled.frame_encoders[type(sample)]({}, sample, 0.25)
        assert isinstance(frame, can.Message), sample
        assert frame_state(frame) == frame_state(encoded.message)


@pytest.mark.parametrize("entry", ["encode", "encode_frame"])
def test_encoder_builds_what_the_generic_path_builds(entry):
    rng = random.Random(20261215)
    fast, generic = Encoder(), generic_encoder()
    built = 0
    frame_only = entry == "encode_frame"
    for i in range(6000):
        sample = random_sample(rng)
        ts = rng.choice([0.0, 1.5, 3, np.float64(2.5), rng.random()]) if i % 7 else "late"
        got = encode_outcome(fast, sample, ts, frame_only, entry)
        assert got == encode_outcome(generic, sample, ts, frame_only), sample
        built += got[0] == "built"
        if rng.random() < 0.01:
            fast.reset_counters()
            generic.reset_counters()
    assert 2000 < built < 5800  # both the common and the odd cases were exercised


def test_encoder_matches_the_generic_path_on_subclasses_and_generators():
    class MyRates(VehicleRates):
        pass

    fast, generic = Encoder(), generic_encoder()
    for sample in (MyRates(0.1, 0.2, 0.3), UdeTelemetry(iter((1.0, 2.0, 3.0))),
                   TorqueCommand(5, (x for x in (2.0, 4.0, 6.0)))):
        twin = sample
        if isinstance(sample, UdeTelemetry):
            twin = UdeTelemetry(iter((1.0, 2.0, 3.0)))
        if isinstance(sample, TorqueCommand):
            twin = TorqueCommand(5, (x for x in (2.0, 4.0, 6.0)))
        assert encode_outcome(fast, sample, 0.0) == encode_outcome(generic, twin, 0.0)


# ------------------------------------------------------------------ decoding


def valid_frames(rng: random.Random, enc: Encoder, k: int,
                 profile: WireProfile = WireProfile.RELATIVE) -> list[can.Message]:
    """One cycle's worth of frames for cycle k (SYNC, status, feedback, command, ...) of
    ``profile``'s messages."""
    samples = [
        Sync(k % 256),
        ControllerStatus(rng.choice(list(LifecycleState)), rng.choice(list(Design)),
                         rng.randrange(1 << 13), rng.randrange(256), k),
        TorqueCommand(k, tuple(rng.uniform(-600, 600) for _ in range(3))),
        *(AxisFeedback(a, rng.uniform(-3, 3), rng.uniform(-20, 20), k - rng.choice([0, 0, 1]),
                       rng.random() < 0.9, True, False) for a in Axis),
        VehicleRates(*(rng.uniform(-3, 3) for _ in range(3))),
        ControllerCounters(rng.randrange(6), (rng.randrange(1 << 16), 0, 5)),
        DriveStatus(rng.choice(list(Axis)), rng.choice(list(DriveState)), rng.randrange(256),
                    rng.uniform(-1000, 1000)),
        UdeTelemetry(tuple(rng.uniform(-300, 300) for _ in range(3))),
        OperatorAuth(rng.choice(list(OperatorCommandKind)), rng.choice(list(Design)),
                     rng.randrange(1 << 24), rng.randrange(1 << 32)),
        Identity(rng.choice(list(IDENTITY)), 3, rng.randrange(3), rng.randrange(1 << 32)),
        TruthAngles(tuple(rng.uniform(-3, 3) for _ in range(3))),
        TruthDisturbance(tuple(rng.uniform(-300, 300) for _ in range(3))),
        TorqueCommandFd(k, tuple(rng.uniform(-600, 600) for _ in range(3)),
                        (rng.random() < 0.1, False, False), False, rng.randrange(1 << 32)),
        PlatformRates(k, tuple(rng.uniform(-1e-3, 1e-3) for _ in range(3)), True, False,
                      False, rng.random() < 0.1),
        PlatformRatesFd(k, tuple(rng.uniform(-1e-3, 1e-3) for _ in range(3)), True, False,
                        False, False, rng.randrange(1 << 32)),
        CaseRatesFd(k, tuple(rng.uniform(-3e-3, 3e-3) for _ in range(3)), True, False,
                    False, False, rng.randrange(1 << 32)),
        *(AxisFeedbackFd(a, rng.uniform(-3, 3), rng.uniform(-20, 20), k - rng.choice([0, 0, 1]),
                         True, True, False, rng.choice(list(SafeState)),
                         rng.choice(list(BrakeState)), rng.choice(list(StopSource)),
                         rng.uniform(-600, 600), rng.randrange(256), rng.randrange(1 << 32))
          for a in Axis),
        PointingSetpoint(rng.choice(list(RefFrame)), rng.uniform(-3, 3), 0.5, -0.5),
        ControllerStatus2(rng.choice(list(StabilizationMode)), rng.choice(list(StabSource)),
                          rng.randrange(1 << 12), rng.randrange(256), RefFrame.SPACE_AT_ENGAGE,
                          int(profile), rng.randrange(8), False, rng.random() < 0.5),
        ControllerCounters2(rng.choice([6, 7, 8]), (rng.randrange(1 << 16), 0, 1)),
        DriveSafety(rng.choice(list(Axis)), rng.choice(list(SafeState)),
                    rng.choice(list(BrakeState)), rng.choice(list(StopSource)),
                    rng.randrange(64), rng.uniform(0, 2.55)),
        FreshnessSync(rng.randrange(1 << 24), k, rng.randrange(1 << 32)),
    ]
    if k % 2 == 0:  # CASE_RATES: every second cycle (its counter, k mod 16, steps by 2)
        samples.append(CaseRates(k, tuple(rng.uniform(-6e-3, 6e-3) for _ in range(3)), True,
                                 False, False, False))
    ids = profile_view(profile).frame_ids
    frames = [enc.encode(s, 0.001 * k).message for s in samples]
    return [f for f in frames if f.arbitration_id in ids]


def resealed(rng: random.Random, name: str, cycle_k: int) -> bytes:
    """Random payload bytes with a valid E2E CRC (for the freshness of ``cycle_k``): what
    passes the CRC and must then meet the range checks."""
    spec = message_specs()[name]
    data = bytes(rng.randrange(256) for _ in range(spec.dlc))
    if not spec.protected:
        return data
    fresh = expected_freshness(name, data, cycle_k)
    n = spec.crc_length
    return e2e.protect(data[:n], data[1] & 0x0F, spec.data_ids, fresh) + data[n:]


def mutate(rng: random.Random, msg: can.Message, cycle_k: int) -> can.Message:
    m = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                    is_extended_id=msg.is_extended_id, is_fd=msg.is_fd,
                    bitrate_switch=msg.bitrate_switch, dlc=msg.dlc, data=bytes(msg.data))
    u = rng.randrange(10)
    if u == 0:  # one bit flipped
        i = rng.randrange(len(m.data))
        m.data[i] ^= 1 << rng.randrange(8)
    elif u == 1:
        m.data = m.data[:-1]
    elif u == 2:
        m.dlc = rng.randrange(9)
    elif u == 3:
        m.is_extended_id = True
    elif u == 4:
        m.is_remote_frame = rng.random() < 0.5
        m.is_error_frame = not m.is_remote_frame
    elif u == 5:
        m.is_fd = not m.is_fd
    elif u == 6:
        m.arbitration_id = rng.choice([0x7FF, 0x101, m.arbitration_id + 1])
    elif u == 7:
        name = message_specs_by_id()[msg.arbitration_id].name
        m.data = bytearray(resealed(rng, name, cycle_k + rng.choice([0, 0, -1, 256, 16])))
    elif u == 8:
        m.timestamp = rng.choice([1, np.float64(0.5)])
    return m


@pytest.mark.parametrize("profile", list(WireProfile))
@pytest.mark.parametrize("entry", ["decode", "decode_sample", "views", "auth_function"])
@pytest.mark.parametrize("follow_bus", [True, False])
def test_decoder_returns_what_the_generic_path_returns(follow_bus, entry, profile):
    """``views``: a views decoder's decode_sample (and decode: the generic path) against
    the plain generic decoder's, its samples projected on their views; ``auth_function``:
    the same through the node's route of its MAC'd frames (:func:`auth_route`), on every
    frame (a decoder that follows the bus has no compiled function to give)."""
    rng = random.Random(7 + follow_bus + 10 * int(profile))
    enc = Encoder()
    views = entry in ("views", "auth_function")
    fast = Decoder(follow_bus=follow_bus, profile=profile, views=views)
    generic = generic_decoder(follow_bus=follow_bus, profile=profile)
    accepted = taken = 0
    k = rng.randrange(1 << 24)
    history: list[can.Message] = []
    for i in range(400):
        # a bus starts at cycle 0: frames of it before the first SYNC would pass the CRC
        k = 0 if i == 0 else (k + rng.choice([1, 1, 1, 2, 300])) % (1 << 24)
        if not follow_bus:
            fast.cycle = generic.cycle = k
        frames = valid_frames(rng, enc, k, profile)
        if follow_bus and len(history) < 60:  # no SYNC or CTRL_STATUS yet: not synced
            frames = frames[2:]
        history.extend(frames)
        for msg in frames:
            if rng.random() < 0.3:
                msg = mutate(rng, msg, k)
            elif rng.random() < 0.05:
                msg = rng.choice(history[-200:])  # a replay
            got = decode_outcome(fast, msg, "decode_sample" if entry == "views" else entry)
            want = decode_outcome(generic, msg)
            accepted += isinstance(want[0], Decoded)
            if entry != "decode":
                want = as_sample(want)
            if views:
                want = as_view(want)
                taken += type(got[0]) in VIEWS.values()
            assert got == want, msg
        if rng.random() < 0.02:
            fast.reset_counters()
            generic.reset_counters()
    # accepted frames and every kind of rejection
    assert 0.3 * len(history) < accepted < 0.9 * len(history)
    if views and profile is WireProfile.FD:  # AXIS_FD into AxisFeedback
        assert taken > 300


def test_an_authenticating_decoder_refuses_before_any_other_check_and_changes_nothing():
    """verify False: REFUSED, the decoder's state as it was (no counter taken), whatever the
    frame's CRC; a frame that fails a frame check never reaches verify (None)."""
    rng = random.Random(19)
    enc = Encoder()
    dec = Decoder(follow_bus=False, profile=WireProfile.FD, views=True)
    refused = 0
    for k in range(1, 200):
        dec.cycle = k
        for msg in valid_frames(rng, enc, k, WireProfile.FD):
            if rng.random() < 0.3:
                msg = mutate(rng, msg, k)
            function = dec.auth_function(msg.arbitration_id)
            if function is None:
                continue
            before = (dict(dec._last_counter), dict(dec.rejection_counts))
            calls: list[int] = []
            r = function(dec, msg, lambda data, c, calls=calls: calls.append(c) or False)
            assert (dict(dec._last_counter), dict(dec.rejection_counts)) == before
            assert r is (REFUSED if calls else None)
            assert calls == ([] if dec.frame_cycle(msg) is None else [dec.frame_cycle(msg)])
            refused += r is REFUSED
            dec.decode_sample(msg)  # the frame taken, as a verified one would be
    assert refused > 500


def test_decoder_matches_the_generic_path_at_every_range_limit():
    """Each signal's raw value at, and one past, each of its limits (and every value of a
    VAL_ table field), the frame's other signals in range, the E2E bytes valid."""
    rng = random.Random(11)
    for name, spec in message_specs().items():
        profile = next(p for p in WireProfile if name in profile_view(p).by_name)
        layouts = spec.wire.layouts
        base = {s.name: max(s.raw_lo, min(0, s.raw_hi)) for s in layouts}
        for s in layouts:
            bit_lo = -s.sign_bit if s.sign_bit else 0
            bit_hi = s.sign_bit - 1 if s.sign_bit else s.mask
            values = {s.raw_lo - 1, s.raw_lo, s.raw_hi, s.raw_hi + 1, bit_lo, bit_hi}
            values |= set(range(bit_lo, min(bit_hi, bit_lo + 16) + 1))
            for value in sorted(v for v in values if bit_lo <= v <= bit_hi):
                raw = {**base, s.name: value}
                data = spec.wire.encode(raw)
                k = rng.randrange(1 << 24)
                if spec.protected:
                    fresh = expected_freshness(name, data, k)
                    n = spec.crc_length
                    data = e2e.protect(data[:n], data[1] & 0x0F, spec.data_ids, fresh) + data[n:]
                msg = can.Message(arbitration_id=spec.frame_id, is_extended_id=False,
                                  is_fd=spec.is_fd, dlc=spec.dlc, data=data)
                args = {"follow_bus": False, "profile": profile}
                fast = Decoder(**args)
                generic = generic_decoder(**args)
                fast.cycle = generic.cycle = k
                assert decode_outcome(fast, msg) == decode_outcome(generic, msg), (name, raw)
                plain = generic_decoder(**args)
                plain.cycle = k
                want = as_view(as_sample(decode_outcome(plain, msg)))
                for entry in ("decode_sample", "decode"):  # views: compiled, and generic
                    fast = Decoder(**args, views=True)
                    generic = generic_decoder(**args, views=True)
                    fast.cycle = generic.cycle = k
                    got = decode_outcome(fast, msg, entry)
                    assert as_sample(got) == as_sample(decode_outcome(generic, msg, entry)) \
                        == want, (name, raw, entry)


def test_compiled_decoders_take_the_usual_frames():
    enc = Encoder()
    dec = Decoder(follow_bus=False)
    dec.cycle = 70_000
    compiled = codec._compiled()
    for sample in usual_samples():
        msg = enc.encode(sample, 0.5).message
        counters = dict(dec._last_counter)
        result = compiled.decoders[msg.arbitration_id](dec, msg)
        assert isinstance(result, Decoded), sample
        dec._last_counter = counters  # the same frame again, through the sample entry
        assert compiled.sample_decoders[msg.arbitration_id](dec, msg) == result.sample
        profile = next(p for p in WireProfile if msg.arbitration_id in profile_view(p).frame_ids)
        assert result == generic_decoder(follow_bus=False, profile=profile).decode(msg) or (
            message_specs_by_id()[msg.arbitration_id].freshness is not None
        )  # (the generic one has no cycle yet)
