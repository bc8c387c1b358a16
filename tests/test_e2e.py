"""AUTOSAR E2E profile 2: CRC vectors, protect/check, and corruption detection."""

from __future__ import annotations

import dataclasses
import random
import struct
from typing import Any

import can
import pytest
from cantools.autosar.end_to_end import check_profile2_crc, compute_profile2_crc
from crccheck.crc import Crc8Autosar
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.enums import (
    Axis,
    BrakeState,
    Design,
    DriveState,
    LifecycleState,
    RefFrame,
    SafeState,
    StabilizationMode,
    StabSource,
    StopSource,
    WireProfile,
)
from controller.wire import e2e
from controller.wire.bindings import message_name_of
from controller.wire.codec import Decoded, Decoder, Encoder, Rejection, RejectReason, make_frame
from controller.wire.freshness import freshness_bytes, has_cycle_freshness, rebuild_cycle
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
    OperatorSetpoint,
    PlatformRates,
    PlatformRatesFd,
    PointingSetpoint,
    TorqueCommand,
    TorqueCommandFd,
    UdeTelemetry,
    VehicleRates,
)
from controller.wire.specs import MESSAGE_NAMES, data_ids, is_protected, message_specs


@pytest.mark.parametrize(("data", "crc"), [
    # AUTOSAR SWS CRC Library, CRC8H2F check values
    ("00000000", 0x12), ("F20183", 0xC2), ("0FAA0055", 0xC6), ("00FF5511", 0x77),
    ("332255AABBCCDDEEFF", 0x11), ("926B55", 0x33), ("FFFFFFFF", 0x6C),
])
def test_crc8h2f_reference_vectors(data, crc):
    assert Crc8Autosar.calc(bytes.fromhex(data)) == crc


def test_derive_data_ids_literal():
    assert e2e.derive_data_ids(0x100) == (
        0x00, 0xA0, 0x82, 0x22, 0x47, 0xE7, 0xC5, 0x65,
        0xF5, 0x55, 0x77, 0xD7, 0xB2, 0x12, 0x30, 0x90)
    assert e2e.derive_data_ids(0x110)[0] == 0x10
    assert data_ids("TORQUE_CMD") == e2e.derive_data_ids(0x100)


def test_parse_data_ids_rejects_wrong_count():
    with pytest.raises(ValueError):
        e2e.parse_data_ids("0x01,0x02")
    with pytest.raises(ValueError):
        e2e.parse_data_ids(",".join(["0x100"] * 16))


def test_protect_layout_and_crc_by_hand():
    ids = e2e.derive_data_ids(0x100)
    out = e2e.protect(bytes.fromhex("00 f0 32 00 ff ff ff 7f"), 0x2B, ids)
    assert out[1] == 0xFB  # counter 0x2B mod 16 = 0xB in the low nibble, high nibble kept
    expected = Crc8Autosar.calc(out[1:] + bytes([ids[0xB]]))
    assert out[0] == expected
    assert check_profile2_crc(out, ids[0xB]) is True  # cantools agrees
    chk = e2e.check(out, ids)
    assert chk == e2e.E2ECheck(e2e.E2EStatus.OK, 0xB, expected, expected)


def test_check_short_and_wrong():
    ids = e2e.derive_data_ids(0x120)
    assert e2e.check(b"\x00", ids).status is e2e.E2EStatus.TOO_SHORT
    good = e2e.protect(bytes(8), 3, ids)
    bad = bytes([good[0] ^ 1]) + good[1:]
    assert e2e.check(bad, ids).status is e2e.E2EStatus.WRONG_CRC
    with pytest.raises(ValueError):
        e2e.protect(b"\x00", 0, ids)


def test_counter_delta():
    assert e2e.counter_delta(3, 3) == 0
    assert e2e.counter_delta(15, 0) == 1
    assert e2e.counter_delta(14, 2) == 4


@pytest.mark.parametrize("length", range(2, 9))
def test_every_byte1_corruption_changes_crc(length):
    """Including counter-nibble changes, which also switch the data ID: the CRC alone fails."""
    ids = e2e.derive_data_ids(0x1A5)
    base = bytes(range(0x30, 0x30 + length))
    for counter in range(16):
        good = e2e.protect(base, counter, ids)
        for value in range(256):
            if value == good[1]:
                continue
            bad = bytearray(good)
            bad[1] = value
            assert e2e.check(bad, ids).status is e2e.E2EStatus.WRONG_CRC, (counter, value)


@pytest.mark.parametrize("length", range(2, 9))
def test_every_byte1_corruption_changes_crc_with_a_fixed_freshness(length):
    """The same with implicit freshness bytes both sides agree on (the receiver's k does not
    depend on the corrupted byte): appending them keeps every syndrome non-zero."""
    ids = e2e.derive_data_ids(0x100)
    base = bytes(range(0x30, 0x30 + length))
    for fresh in (b"\x00\x00\x00", b"\x2b\x34\x12", b"\xff\xff\xff"):
        for counter in range(16):
            good = e2e.protect(base, counter, ids, fresh)
            assert e2e.check(good, ids, fresh).status is e2e.E2EStatus.OK
            for value in range(256):
                if value == good[1]:
                    continue
                bad = bytearray(good)
                bad[1] = value
                assert e2e.check(bad, ids, fresh).status is e2e.E2EStatus.WRONG_CRC, (
                    fresh, counter, value)


def test_freshness_is_appended_after_the_data_id():
    ids = e2e.derive_data_ids(0x110)
    payload = bytes.fromhex("00 b3 88 0a 8b 82 e5 f9")
    fresh = bytes.fromhex("11 01 00")
    assert e2e.compute_crc(payload, ids, fresh) == Crc8Autosar.calc(
        payload[1:] + bytes([ids[3]]) + fresh)
    assert e2e.compute_crc(payload, ids) == compute_profile2_crc(payload, ids[3])
    out = e2e.protect(payload, 3, ids, fresh)
    assert e2e.check(out, ids, fresh).status is e2e.E2EStatus.OK
    assert e2e.check(out, ids).status is e2e.E2EStatus.WRONG_CRC  # v1 view: no freshness
    assert e2e.check(out, ids, bytes.fromhex("11 02 00")).status is e2e.E2EStatus.WRONG_CRC


# --- via the Decoder: every protected message's golden frame --------------------------

PROTECTED_SAMPLES = [
    TorqueCommand(cycle=0x12342B, torque_nm=(100.0, -2.0, 65534.0)),
    AxisFeedback(Axis.PHI, 0.5, -1.25, 0x000111, True, True, False),
    AxisFeedback(Axis.PSI, -3.0, 20.0, 0xABCDFF, False, True, True),
    AxisFeedback(Axis.THETA, 1.5e-6, -1e-4, 0xFFFF00, True, False, False),
    VehicleRates(0.1, -0.2, 3.2767),
    OperatorSetpoint((0.1, -0.2, 1.6383)),
    ControllerStatus(LifecycleState.ACTIVE, Design.UDE2, 0x1009, 0x82, 123456),
    ControllerCounters(5, (1, 0xFFFF, 0x1234)),
    DriveStatus(Axis.PHI, DriveState.ENABLED, 0, 200.0),
    DriveStatus(Axis.PSI, DriveState.FAULT, 9, -65534.0),
    DriveStatus(Axis.THETA, DriveState.DISABLED, 0, 0.0),
    UdeTelemetry((1.5, -2.25, 300.0)),
    Identity("CTRL", 2, 0, 0x89ABCDEF),
    Identity("DRV_PHI", 2, 0, 0),
    Identity("DRV_PSI", 2, 0, 0xFFFFFFFF),
    Identity("DRV_THETA", 255, 0, 1),
    Identity("OPER", 0, 0, 0x01020304),
]
_SAMPLE_IDS = [message_name_of(s) for s in PROTECTED_SAMPLES]


def test_protected_samples_cover_every_protected_message():
    assert set(_SAMPLE_IDS) | set(_V3_IDS) == {n for n in MESSAGE_NAMES if is_protected(n)}


def _cycle(sample) -> int:
    return sample.cycle if isinstance(sample, (TorqueCommand, AxisFeedback)) else 0


def _decoder_at(cycle: int) -> Decoder:
    dec = Decoder(follow_bus=False)
    dec.cycle = cycle
    return dec


def _with_data(msg, data):
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                       data=bytes(data), dlc=len(data), timestamp=msg.timestamp)


def _primed_decoder(sample, counter):
    """A decoder at the sample's cycle that has accepted the frame before (counter - 1), so
    continuity is live.  For TORQUE_CMD the frame before is the previous cycle's."""
    if isinstance(sample, TorqueCommand):
        dec = _decoder_at(sample.cycle - 1)
        previous = dataclasses.replace(sample, cycle=sample.cycle - 1)
    else:
        dec = _decoder_at(_cycle(sample))
        previous = sample
    assert not isinstance(dec.decode(make_frame(previous, counter - 1).message), Rejection)
    dec.cycle = _cycle(sample)
    return dec


_LOW_BITS = {"TORQUE_CMD": (8, 4)}  # (start, bits) of k's low bits; AXIS_FB_*: (15, 8)


def _low_bits(name):
    return _LOW_BITS.get(name, (15, 8))


def _freshness_seen(name, data, k_now):
    """The implicit freshness a receiver at cycle ``k_now`` uses for these (maybe corrupted)
    bytes: k rebuilt from the low bits the frame carries, then the bits it does not carry,
    k >> bits as 3 bytes LE (b"" without Cycle24)."""
    if not has_cycle_freshness(name):
        return b""
    start, bits = _low_bits(name)
    low = (int.from_bytes(data, "little") >> start) & ((1 << bits) - 1)
    return freshness_bytes(rebuild_cycle(k_now, low, bits), bits)


def test_freshness_seen_is_the_unsent_bits():
    # the helper above against literals: (k mod 2**24) >> 4 / >> 8, little endian
    torque = make_frame(TorqueCommand(0x12342B, (0.0, 0.0, 0.0)), 0).message.data
    assert _freshness_seen("TORQUE_CMD", torque, 0x12342B) == bytes.fromhex("42 23 01")
    assert _freshness_seen("TORQUE_CMD", torque, 0x12342B + 15) == bytes.fromhex("42 23 01")
    assert _freshness_seen("TORQUE_CMD", torque, 0x12342A) == bytes.fromhex("41 23 01")
    fb = make_frame(AxisFeedback(Axis.PSI, 0.0, 0.0, (1 << 24) + 0xABCDFF,
                                       True, True, False), 0).message.data
    assert _freshness_seen("AXIS_FB_PSI", fb, 0xABCDFF) == bytes.fromhex("cd ab 00")
    assert _freshness_seen("AXIS_FB_PSI", fb, 0xABCE00) == bytes.fromhex("cd ab 00")
    assert _freshness_seen("AXIS_FB_PSI", fb, 0x0000FE) == bytes.fromhex("ff ff 00")  # wraps
    assert _freshness_seen("VEHICLE_RATES", bytes(8), 5) == b""


@pytest.mark.parametrize("sample", PROTECTED_SAMPLES, ids=_SAMPLE_IDS)
def test_every_single_bit_flip_rejected(sample):
    name = message_name_of(sample)
    good = make_frame(sample, 5).message
    ids = data_ids(name)
    counter = good.data[1] & 0x0F
    assert not isinstance(_decoder_at(_cycle(sample)).decode(good), Rejection)
    for bit in range(8 * len(good.data)):
        bad = bytearray(good.data)
        bad[bit // 8] ^= 1 << (bit % 8)
        fresh = _freshness_seen(name, bad, _cycle(sample))
        assert e2e.check(bad, ids, fresh).status is e2e.E2EStatus.WRONG_CRC, bit
        for dec in (_decoder_at(_cycle(sample)), _primed_decoder(sample, counter)):
            result = dec.decode(_with_data(good, bad))
            assert isinstance(result, Rejection), bit
            assert result.check is RejectReason.CRC, bit


# The bytes that carry the low bits of k: a corruption there can also move the k the
# receiver rebuilds into the previous 16 (TORQUE_CMD) / 256 (AXIS_FB) cycle block, which
# changes the unsent high bits in the CRC, so the CRC-8 no longer catches every such
# corruption (1 in 256 of those; test_wire_v2 counts them over every class of cycle, and
# they all decode as an older cycle); everything else keeps the v1 guarantee.
_FRESHNESS_BYTES = {"TORQUE_CMD": {1}, "AXIS_FB_PHI": {1, 2}, "AXIS_FB_PSI": {1, 2},
                    "AXIS_FB_THETA": {1, 2}}


@pytest.mark.parametrize("sample", PROTECTED_SAMPLES, ids=_SAMPLE_IDS)
def test_every_single_byte_corruption_rejected(sample):
    name = message_name_of(sample)
    good = make_frame(sample, 9).message
    dec = _decoder_at(_cycle(sample))
    skip = _FRESHNESS_BYTES.get(name, set())
    checked = 0
    for index in range(len(good.data)):
        if index in skip:
            continue
        for value in range(256):
            if value == good.data[index]:
                continue
            bad = bytearray(good.data)
            bad[index] = value
            result = dec.decode(_with_data(good, bad))
            checked += 1
            assert isinstance(result, Rejection), (index, value)
            assert result.check is RejectReason.CRC, (index, value)
    assert dec.rejection_counts[RejectReason.CRC] == checked == 255 * (len(good.data) - len(skip))
    assert not isinstance(dec.decode(good), Rejection)  # the good frame still passes


# Every freshness-byte corruption of the four golden Cycle24 frames (make_frame(sample, 9))
# that passes the CRC: (byte index, new value, the cycle the receiver at k rebuilds).
_GOLDEN_CRC_PASSES = {
    "TORQUE_CMD": [],
    "AXIS_FB_PHI": [(2, 0x0B, 0x000017)],  # SyncCounter 0x11 -> 0x17: k - 250, block 0
    "AXIS_FB_PSI": [],
    "AXIS_FB_THETA": [(2, 0x03, 0xFFFE06)],  # SyncCounter 0x00 -> 0x06: k - 250
}


@pytest.mark.parametrize("sample", PROTECTED_SAMPLES[:4], ids=_SAMPLE_IDS[:4])
def test_freshness_byte_corruptions_that_pass_the_crc(sample):
    """The first v2 draft (all 24 bits of k in the CRC) let, e.g., TORQUE_CMD k=0x12342B
    byte 1 0x0B -> 0x04 through; with only the unsent bits in the CRC, the corruptions that
    pass are the ones that move k into the previous block, each checked here by crccheck
    against the freshness of the cycle it decodes as: an older cycle, never k."""
    name = message_name_of(sample)
    good = make_frame(sample, 9).message
    ids = data_ids(name)
    start, bits = _low_bits(name)
    passed = []
    for index in sorted(_FRESHNESS_BYTES[name]):
        for value in range(256):
            if value == good.data[index]:
                continue
            bad = bytearray(good.data)
            bad[index] = value
            result = _decoder_at(sample.cycle).decode(_with_data(good, bad))
            if isinstance(result, Rejection):
                assert result.check is RejectReason.CRC, (index, value)
                continue
            k = result.sample.cycle
            passed.append((index, value, k))
            assert 0 < sample.cycle - k < 1 << bits  # older, and its low bits are the frame's
            assert k & ((1 << bits) - 1) == (int.from_bytes(bad, "little") >> start) & (
                (1 << bits) - 1)
            assert k >> bits != sample.cycle >> bits  # the previous block: other unsent bits
            crc_input = bytes(bad[1:]) + bytes([ids[bad[1] & 0x0F]])
            assert Crc8Autosar.calc(crc_input + (k >> bits).to_bytes(3, "little")) == bad[0]
            assert Crc8Autosar.calc(
                crc_input + (sample.cycle >> bits).to_bytes(3, "little")) != bad[0]
    assert passed == _GOLDEN_CRC_PASSES[name]


def test_replay_rejected_and_skip_reported():
    enc, dec = Encoder(), Decoder()
    frames = [enc.encode(VehicleRates(0.0, 0.0, float(i) * 1e-3)).message for i in range(6)]
    first = dec.decode(frames[0])
    assert isinstance(first, Decoded) and first.counter_gap == 0
    replay = dec.decode(frames[0])
    assert isinstance(replay, Rejection)
    assert replay.check is RejectReason.COUNTER_REPEATED
    assert replay.message_name == "VEHICLE_RATES" and "0" in replay.detail
    nxt = dec.decode(frames[1])
    assert isinstance(nxt, Decoded) and nxt.counter_gap == 0
    skipped = dec.decode(frames[4])  # frames 2 and 3 lost
    assert isinstance(skipped, Decoded)
    assert skipped.counter_gap == 2
    assert skipped.sample == VehicleRates(0.0, 0.0, 0.004)
    dec.reset_counters()
    again = dec.decode(frames[4])
    assert isinstance(again, Decoded) and again.counter_gap == 0


def test_counter_wraps_without_gap():
    enc, dec = Encoder(), Decoder()
    gaps = [dec.decode(enc.encode(UdeTelemetry((0.0, 0.0, 0.0))).message) for _ in range(40)]
    assert all(isinstance(g, Decoded) and g.counter_gap == 0 for g in gaps)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "generic"])
def test_torque_counter_is_cycle_mod_16(compiled):
    dec = _decoder_at(0)
    if not compiled:  # every frame through the generic checks
        dec._compiled_decoders, dec._compiled_samples = {}, {}
    results = []
    for k in (254, 255, 256, 259):
        dec.cycle = k
        frame = make_frame(TorqueCommand(k, (0.0, 0.0, 0.0)), 0).message
        assert frame.data[1] & 0x0F == k % 16
        results.append(dec.decode(frame))
    assert [r.sample.cycle for r in results] == [254, 255, 256, 259]
    assert [r.counter_gap for r in results] == [0, 0, 0, 2]
    # the same counter 16 cycles on (a sender that stalled 15 cycles): the new command of
    # that cycle, its k rebuilt and checked by the CRC, is no repeat; 15 commands were lost
    dec.cycle = 259 + 16
    new = make_frame(TorqueCommand(259 + 16, (1.0, 0.0, 0.0)), 0).message
    late = dec.decode(new)
    assert isinstance(late, Decoded) and late.sample.cycle == 275 and late.counter_gap == 15
    rep = dec.decode(new)  # that frame again in its cycle: a repeat
    assert isinstance(rep, Rejection) and rep.check is RejectReason.COUNTER_REPEATED
    other = make_frame(TorqueCommand(259 + 16, (2.0, 0.0, 0.0)), 0).message
    assert dec.decode(other).check is RejectReason.COUNTER_REPEATED  # a second sender
    # and the old frame of cycle 259, replayed 16 cycles on, fails its CRC (freshness)
    old = make_frame(TorqueCommand(259, (0.0, 0.0, 0.0)), 0).message
    assert _decoder_at(259 + 16).decode(old).check is RejectReason.CRC


@settings(max_examples=500, deadline=None)
@given(
    payload=st.binary(min_size=2, max_size=64),
    data_ids=st.lists(st.integers(0, 255), min_size=16, max_size=16),
)
def test_table_crc_equals_cantools_profile2_crc(payload, data_ids):
    """The table-driven CRC is cantools' (crccheck's bitwise) profile-2 CRC, bit for bit."""
    expected = compute_profile2_crc(payload, data_ids[payload[1] & 0x0F])
    assert e2e.compute_crc(payload, data_ids) == expected
    assert e2e.compute_crc(bytearray(payload), tuple(data_ids)) == expected


def test_pair_table_is_two_steps_of_the_crc_table():
    t = e2e._CRC_TABLE
    rng = random.Random(3)
    for x in [0, 0xFFFF, *(rng.randrange(1 << 16) for _ in range(2000))]:
        assert e2e._CRC_PAIR_TABLE[x] == t[t[x & 0xFF] ^ (x >> 8)]
        assert e2e._CRC_PAIR_ZERO_TABLE[x] == t[t[t[x & 0xFF] ^ (x >> 8)]]


@pytest.mark.parametrize("size", range(2, 9))
@pytest.mark.parametrize("freshness_bits", [None, 24, 20, 16, 9, 8, 3])
@pytest.mark.parametrize("with_words", [False, True])
def test_crc_source_computes_compute_crc(size, freshness_bits, with_words):
    with_freshness = freshness_bits is not None
    words = [f"w{i}" for i in range(size // 2)] if with_words else None
    lines = e2e.crc_source(size, "v", "did", "f" if with_freshness else None,
                           freshness_bits or 24, words)
    ns: dict[str, Any] = dict(e2e.crc_namespace())
    body = "".join(f"    {line}\n" for line in lines)
    unpack = f"    _, {', '.join(words)}, = _split(_to_bytes(v, {size}, 'little'))\n" if (
        with_words) else ""
    ns.update(_split=struct.Struct(e2e.crc_words_format(size)).unpack, _to_bytes=int.to_bytes)
    exec(f"def crc_of(v, did, f):\n{unpack}{body}    return crc\n", ns)  # noqa: S102
    rng = random.Random(size)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(size))
        ids = [rng.randrange(256) for _ in range(16)]
        fresh = rng.randrange(1 << (freshness_bits or 24))
        expected = e2e.compute_crc(data, ids, fresh.to_bytes(3, "little") if with_freshness
                                   else b"")
        assert ns["crc_of"](int.from_bytes(data, "little"), ids[data[1] & 0x0F], fresh) == (
            expected)


# --- wire v3: the FD data-ID basis, MAC'd frames, the new messages -------------------------


def _byte1_misses(basis, length: int, fresh: bytes = b"") -> list[tuple[int, int]]:
    """(counter, new byte 1) of every byte-1 corruption the CRC of a ``length``-byte payload
    does not catch, with data IDs derived from ``basis``."""
    ids = e2e.derive_data_ids(0x1A5, basis)
    base = bytes(range(0x30, 0x30 + length))
    misses = []
    for counter in range(16):
        good = e2e.protect(base, counter, ids, fresh)
        for value in range(256):
            if value != good[1]:
                bad = bytearray(good)
                bad[1] = value
                if e2e.check(bad, ids, fresh).status is e2e.E2EStatus.OK:
                    misses.append((counter, value))
    return misses


@pytest.mark.parametrize("length", [*range(2, 9), 12, 16])
@pytest.mark.parametrize("fresh", [b"", b"\x00\x00\x00", b"\x2b\x34\x12"])
def test_fd_basis_catches_every_byte1_corruption(length, fresh):
    """L_FD = (0x8B, 0xDA, 0x67, 0xFD): no byte-1 corruption passes for 2..8, 12 and 16
    bytes, with or without implicit freshness."""
    assert _byte1_misses(e2e.DATA_ID_BASIS_FD, length, fresh) == []


def test_v2_basis_misses_a_byte1_corruption_at_12_bytes():
    """Why the FD messages have their own basis: v2's leaves e = 0x84 (counter bit 2 with
    bit 7) undetected in 12-byte payloads (16 bytes pass)."""
    misses = _byte1_misses(e2e.DATA_ID_BASIS, 12)
    assert misses and all(c ^ v ^ 0x30 == 0x84 for c, v in misses)  # byte 1 was 0x30 | c
    assert _byte1_misses(e2e.DATA_ID_BASIS, 16) == []


def test_fd_messages_use_the_fd_basis_and_classical_ones_v2():
    for spec in message_specs().values():
        if spec.protected:
            basis = e2e.DATA_ID_BASIS_FD if spec.is_fd else e2e.DATA_ID_BASIS
            assert spec.data_ids == e2e.derive_data_ids(spec.frame_id, basis), spec.name
    assert message_specs()["TORQUE_CMD_FD"].data_ids[:4] == (0x01, 0x8A, 0xDB, 0x50)


V3_PROTECTED_SAMPLES = [
    TorqueCommandFd(0x12342B, (100.0, -2.0, 65534.0), (True, False, True), False, 0xDEADBEEF),
    PlatformRates(0x00ABC7, (1e-4, -1.6e-3, 0.00163835), True, False, True, False),
    PlatformRatesFd(0x00ABC8, (-5e-8, 0.0, 1e-3), True, True, False, True, 0x01020304),
    CaseRates(0x00ABCA, (2e-4, -0.0065534, 4e-7), True, False, False, False),
    CaseRatesFd(0x00ABCB, (1e-7, 0.0032767, -1e-3), False, False, False, True, 0xFFFFFFFF),
    *(AxisFeedbackFd(a, 0.5, -1.25, 0x000111, True, True, False, SafeState.RUN,
                     BrakeState.RELEASED, StopSource.NONE, 200.0, 0, 0xCAFEF00D) for a in Axis),
    PointingSetpoint(RefFrame.EARTH_AT_ENGAGE, -3.2767, 1.63835, 0.001),
    ControllerStatus2(StabilizationMode.INERTIAL, StabSource.INDIRECT, 0x0801, 0xA0,
                      RefFrame.HEADING_FOLLOW, 1, 0b101, True, True),
    ControllerCounters2(8, (3, 0xFFFF, 0)),
    FreshnessSync(0xABCDEF, (1 << 40) - 1, 0x12345678),
    *(DriveSafety(a, SafeState.SS1, BrakeState.APPLIED, StopSource.REQUEST, 1, 0.37)
      for a in Axis),
    Identity("PGYRO", 3, 1, 0x89ABCDEF),
    Identity("IMU", 3, 2, 1),
]
_V3_IDS = [message_name_of(s) for s in V3_PROTECTED_SAMPLES]


def _v3_decoder(name: str, cycle: int) -> Decoder:
    profile = next(p for p in WireProfile if name in profile_view(p).by_name)
    dec = Decoder(follow_bus=False, profile=profile)
    dec.cycle = cycle
    return dec


@pytest.mark.parametrize("sample", V3_PROTECTED_SAMPLES, ids=_V3_IDS)
def test_v3_every_single_bit_flip_before_the_mac_rejected(sample):
    """Every bit the CRC covers (those before a MAC: the MAC covers the CRC and is the
    receiver's security check, not E2E's), flipped: a CRC rejection, 12 and 16 bytes
    included; a flipped MAC bit passes E2E and changes only the decoded MAC."""
    name = message_name_of(sample)
    spec = message_specs()[name]
    good = make_frame(sample, 5).message
    k = getattr(sample, "cycle", 0)
    assert good.is_fd is spec.is_fd and len(good.data) == spec.dlc
    assert isinstance(_v3_decoder(name, k).decode(good), Decoded)
    for bit in range(8 * spec.dlc):
        bad = bytearray(good.data)
        bad[bit // 8] ^= 1 << (bit % 8)
        frame = can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                            is_fd=good.is_fd, data=bytes(bad), timestamp=0.0)
        result = _v3_decoder(name, k).decode(frame)
        if bit < 8 * spec.crc_length:
            assert isinstance(result, Rejection) and result.check is RejectReason.CRC, bit
        else:
            assert isinstance(result, Decoded), bit
            assert result.sample.mac == sample.mac ^ (1 << (bit - 8 * spec.crc_length))


def test_mac_is_outside_the_crc():
    """E2E first, then the MAC over the CRC: the CRC of a MAC'd frame is its classical
    layout's profile-2 CRC over bytes 1..DLC-5 (FD basis), whatever the MAC bytes."""
    a = make_frame(dataclasses.replace(V3_PROTECTED_SAMPLES[0], mac=0), 0).message.data
    b = make_frame(V3_PROTECTED_SAMPLES[0], 0).message.data
    assert a[:8] == b[:8] and a[8:] != b[8:]
    fresh = freshness_bytes(0x12342B, 4)
    assert e2e.check(bytes(b[:8]), data_ids("TORQUE_CMD_FD"), fresh).status is e2e.E2EStatus.OK
