"""AUTOSAR E2E profile 2: CRC vectors, protect/check, and corruption detection."""

from __future__ import annotations

import can
import pytest
from cantools.autosar.end_to_end import check_profile2_crc, compute_profile2_crc
from crccheck.crc import Crc8Autosar
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import codec, e2e
from controller.codec import Decoder, Encoder, RejectReason, make_frame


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
    assert codec.data_ids("TORQUE_CMD") == e2e.derive_data_ids(0x100)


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


# --- via the Decoder: every protected message's golden frame --------------------------

PROTECTED_SAMPLES = [
    codec.TorqueCommand(counter=0x2B, torque_nm=(100.0, -2.0, 65534.0)),
    codec.AxisFeedback(codec.Axis.PHI, 0.5, -1.25, 17, True, True, False),
    codec.AxisFeedback(codec.Axis.PSI, -3.0, 20.0, 0xFF, False, True, True),
    codec.AxisFeedback(codec.Axis.THETA, 1.5e-6, -1e-4, 0, True, False, False),
    codec.VehicleRates(0.1, -0.2, 3.2767),
    codec.OperatorCommand(True, False, True, codec.Design.UDE, (0.1, -0.2, 1.6383)),
    codec.ControllerStatus(codec.LifecycleState.ACTIVE, codec.Design.UDE, 9, 123456, 7),
    codec.DriveStatus(codec.Axis.PHI, codec.DriveState.ENABLED, 0, 200.0),
    codec.DriveStatus(codec.Axis.PSI, codec.DriveState.FAULT, 9, -65534.0),
    codec.DriveStatus(codec.Axis.THETA, codec.DriveState.DISABLED, 0, 0.0),
    codec.UdeTelemetry((1.5, -2.25, 300.0)),
]


def _with_data(msg, data):
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                       data=bytes(data), dlc=len(data), timestamp=msg.timestamp)


def _primed_decoder(sample, counter):
    """A decoder that has accepted the frame before (counter - 1), so continuity is live."""
    dec = Decoder()
    assert not isinstance(dec.decode(make_frame(sample, counter - 1).message), codec.Rejection)
    return dec


@pytest.mark.parametrize("sample", PROTECTED_SAMPLES, ids=lambda s: type(s).__name__)
def test_every_single_bit_flip_rejected(sample):
    good = make_frame(sample, 5).message
    ids = codec.data_ids(codec.message_name_of(sample))
    counter = good.data[1] & 0x0F
    for bit in range(8 * len(good.data)):
        bad = bytearray(good.data)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert e2e.check(bad, ids).status is e2e.E2EStatus.WRONG_CRC, bit
        for dec in (Decoder(), _primed_decoder(sample, counter)):
            result = dec.decode(_with_data(good, bad))
            assert isinstance(result, codec.Rejection), bit
            assert result.check is RejectReason.CRC, bit


@pytest.mark.parametrize("sample", PROTECTED_SAMPLES, ids=lambda s: type(s).__name__)
def test_every_single_byte_corruption_rejected(sample):
    good = make_frame(sample, 9).message
    dec = Decoder()
    for index in range(len(good.data)):
        for value in range(256):
            if value == good.data[index]:
                continue
            bad = bytearray(good.data)
            bad[index] = value
            result = dec.decode(_with_data(good, bad))
            assert isinstance(result, codec.Rejection), (index, value)
            assert result.check is RejectReason.CRC, (index, value)
    assert dec.rejection_counts[RejectReason.CRC] == 255 * len(good.data)
    assert not isinstance(dec.decode(good), codec.Rejection)  # the good frame still passes


def test_replay_rejected_and_skip_reported():
    enc, dec = Encoder(), Decoder()
    frames = [enc.encode(codec.VehicleRates(0.0, 0.0, float(i) * 1e-3)).message for i in range(6)]
    first = dec.decode(frames[0])
    assert isinstance(first, codec.Decoded) and first.counter_gap == 0
    replay = dec.decode(frames[0])
    assert isinstance(replay, codec.Rejection)
    assert replay.check is RejectReason.COUNTER_REPEATED
    assert replay.message_name == "VEHICLE_RATES" and "0" in replay.detail
    nxt = dec.decode(frames[1])
    assert isinstance(nxt, codec.Decoded) and nxt.counter_gap == 0
    skipped = dec.decode(frames[4])  # frames 2 and 3 lost
    assert isinstance(skipped, codec.Decoded)
    assert skipped.counter_gap == 2
    assert skipped.sample == codec.VehicleRates(0.0, 0.0, 0.004)
    dec.reset_counters()
    again = dec.decode(frames[4])
    assert isinstance(again, codec.Decoded) and again.counter_gap == 0


def test_counter_wraps_without_gap():
    enc, dec = Encoder(), Decoder()
    gaps = [dec.decode(enc.encode(codec.UdeTelemetry((0.0, 0.0, 0.0))).message) for _ in range(40)]
    assert all(isinstance(g, codec.Decoded) and g.counter_gap == 0 for g in gaps)


def test_torque_counter_is_cycle_counter_mod_16():
    dec = Decoder()
    r1 = dec.decode(make_frame(codec.TorqueCommand(254, (0.0, 0.0, 0.0)), 0).message)
    r2 = dec.decode(make_frame(codec.TorqueCommand(255, (0.0, 0.0, 0.0)), 0).message)
    r3 = dec.decode(make_frame(codec.TorqueCommand(0, (0.0, 0.0, 0.0)), 0).message)
    r4 = dec.decode(make_frame(codec.TorqueCommand(3, (0.0, 0.0, 0.0)), 0).message)
    assert [r.sample.counter for r in (r1, r2, r3, r4)] == [14, 15, 0, 3]
    assert [r.counter_gap for r in (r1, r2, r3, r4)] == [0, 0, 0, 2]
    rep = dec.decode(make_frame(codec.TorqueCommand(19, (0.0, 0.0, 0.0)), 0).message)
    assert isinstance(rep, codec.Rejection) and rep.check is RejectReason.COUNTER_REPEATED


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
