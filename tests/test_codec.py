"""Codec: golden bytes, round trips, clamping, non-finite values, decoder checks."""

from __future__ import annotations

import math

import can
import pytest
from crccheck.crc import Crc8Autosar
from hypothesis import given, settings
from hypothesis import strategies as st

from controller import codec, e2e
from controller.codec import (
    AxisFeedback,
    ControllerFault,
    ControllerStatus,
    Decoded,
    Decoder,
    DriveFault,
    DriveStatus,
    Encoder,
    OperatorCommand,
    Rejection,
    RejectReason,
    Sync,
    TorqueCommand,
    TruthAngles,
    TruthDisturbance,
    UdeTelemetry,
    VehicleRates,
    frame_id,
    make_frame,
)
from controller.enums import Axis, Design, DriveState, LifecycleState
from controller.errors import CodecError

PI = math.pi

# (sample, alive counter, message, expected payload) -- bytes computed once and checked by
# hand against the DBC layout (see test_golden_by_hand); written out literally.
GOLDEN = [
    (Sync(counter=0xA5), 0, "SYNC", "a5"),
    (TorqueCommand(counter=0x2B, torque_nm=(100.0, -2.0, 65534.0)), 0, "TORQUE_CMD",
     "b5 0b 32 00 ff ff ff 7f"),
    (AxisFeedback(Axis.PHI, 0.5, -1.25, 17, True, True, False), 0, "AXIS_FB_PHI",
     "34 b0 88 0a 8b 82 e5 f9"),
    (AxisFeedback(Axis.PSI, -3.0, 20.0, 0xFF, False, True, True), 7, "AXIS_FB_PSI",
     "aa e7 7f c0 bd 10 a8 61"),
    (AxisFeedback(Axis.THETA, 1.5e-6, -1e-4, 0, True, False, False), 15, "AXIS_FB_THETA",
     "45 1f 80 00 00 e0 ff ff"),
    (VehicleRates(0.1, -0.2, 3.2767), 1, "VEHICLE_RATES", "82 01 e8 03 30 f8 ff 7f"),
    (OperatorCommand(True, False, True, Design.UDE, (0.1, -0.2, 1.6383)), 2, "OPERATOR_CMD",
     "9e 52 d1 07 30 f8 ff 1f"),
    (ControllerStatus(LifecycleState.ACTIVE, Design.UDE,
                      ControllerFault.OVERRUN | ControllerFault.FEEDBACK_TIMEOUT, 123456, 7),
     3, "CTRL_STATUS", "42 a3 09 40 e2 01 07 00"),
    (DriveStatus(Axis.PHI, DriveState.ENABLED, 0, 200.0), 4, "DRIVE_STATUS_PHI",
     "3b 14 00 64 00"),
    (DriveStatus(Axis.PSI, DriveState.FAULT, DriveFault.WATCHDOG | DriveFault.ENCODER, -65534.0),
     5, "DRIVE_STATUS_PSI", "cc 25 09 01 80"),
    (DriveStatus(Axis.THETA, DriveState.DISABLED, 0, 0.0), 6, "DRIVE_STATUS_THETA",
     "52 06 00 00 00"),
    (UdeTelemetry((1.5, -2.25, 300.0)), 8, "UDE_TELEMETRY", "15 08 96 00 1f ff 30 75"),
    (TruthAngles((0.1, -PI, PI)), 0, "TRUTH_ANGLES", "35 82 40 ac 00 7a ea 3f"),
    (TruthDisturbance((1.0, -2.0, 327.67)), 0, "TRUTH_DISTURBANCE", "64 00 38 ff ff 7f"),
]

IDS = {
    "SYNC": 0x080, "TORQUE_CMD": 0x100, "AXIS_FB_PHI": 0x110, "AXIS_FB_PSI": 0x111,
    "AXIS_FB_THETA": 0x112, "VEHICLE_RATES": 0x120, "OPERATOR_CMD": 0x180, "CTRL_STATUS": 0x240,
    "DRIVE_STATUS_PHI": 0x250, "DRIVE_STATUS_PSI": 0x251, "DRIVE_STATUS_THETA": 0x252,
    "UDE_TELEMETRY": 0x360, "TRUTH_ANGLES": 0x700, "TRUTH_DISTURBANCE": 0x701,
}


def test_golden_covers_every_message():
    assert {g[2] for g in GOLDEN} == set(codec.MESSAGE_NAMES) == set(IDS)


@pytest.mark.parametrize(("sample", "counter", "name", "payload"), GOLDEN,
                         ids=[g[2] for g in GOLDEN])
def test_golden_bytes(sample, counter, name, payload):
    enc = make_frame(sample, counter, timestamp_s=12.5)
    msg = enc.message
    assert msg.data == bytes.fromhex(payload)
    assert msg.arbitration_id == IDS[name] == frame_id(name)
    assert msg.is_extended_id is False and msg.is_fd is False and not msg.is_remote_frame
    assert msg.dlc == len(bytes.fromhex(payload))
    assert msg.timestamp == 12.5
    assert enc.clamped == ()
    assert codec.message_name_of(sample) == name


@pytest.mark.parametrize(("sample", "counter", "name", "payload"), GOLDEN,
                         ids=[g[2] for g in GOLDEN])
def test_golden_decodes(sample, counter, name, payload):
    frame = can.Message(arbitration_id=IDS[name], is_extended_id=False,
                        data=bytes.fromhex(payload), timestamp=3.0)
    result = Decoder().decode(frame)
    assert isinstance(result, Decoded), result
    assert result.timestamp_s == 3.0 and result.counter_gap == 0
    got = result.sample
    assert type(got) is type(sample)
    if isinstance(sample, TorqueCommand):
        assert got.counter == sample.counter % 16
    for field in sample.__slots__:
        if field == "counter" and isinstance(sample, TorqueCommand):
            continue
        want, have = getattr(sample, field), getattr(got, field)
        if isinstance(want, tuple):
            assert have == pytest.approx(want, abs=2e-6), field
        elif isinstance(want, float):
            assert have == pytest.approx(want, abs=1e-6), field
        else:
            assert have == want, field


def test_golden_by_hand():
    # TORQUE_CMD: raw 50 = 0x0032, -1 = 0xFFFF, 32767 = 0x7FFF little endian; counter
    # 0x2B mod 16 = 0xB; data ID = 0x00 ^ L(1) ^ L(2) ^ L(8) = 0xA0 ^ 0x82 ^ 0xF5 = 0xD7.
    body = bytes.fromhex("0b 32 00 ff ff ff 7f")
    assert Crc8Autosar.calc(body + bytes([0xD7])) == 0xB5
    # AXIS_FB_THETA: counter 15 | EncoderValid (bit 12) = 0x1F; SyncCounter 0; angle raw 1 at
    # bit 23 -> byte 2 = 0x80; rate raw -1 (19 ones) from bit 45 -> 0xE0 0xFF 0xFF.
    assert bytes.fromhex(GOLDEN[4][3])[1:] == bytes([0x1F, 0x80, 0x00, 0x00, 0xE0, 0xFF, 0xFF])
    # DRIVE_STATUS_PSI: counter 5 | state FAULT (2) << 4 = 0x25; faults 0x09; -65534/2 = -32767.
    assert bytes.fromhex(GOLDEN[9][3])[1:] == bytes([0x25, 0x09]) + (-32767).to_bytes(
        2, "little", signed=True)


# --- round trips ---------------------------------------------------------------------


def _roundtrip(sample):
    enc = make_frame(sample, 0)
    assert enc.clamped == ()
    res = Decoder().decode(enc.message)
    assert isinstance(res, Decoded), res
    return res.sample


def finite(lo, hi):
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(list(Axis)), finite(-3.141594, 3.141594), finite(-26.2143, 26.2143),
       st.integers(0, 255), st.booleans(), st.booleans(), st.booleans())
def test_axis_feedback_roundtrip(axis, angle, rate, sync, ev, de, df):
    got = _roundtrip(AxisFeedback(axis, angle, rate, sync, ev, de, df))
    assert got.axis is axis and got.sync_counter == sync
    assert (got.encoder_valid, got.drive_enabled, got.drive_fault) == (ev, de, df)
    assert abs(got.angle_rad - angle) <= 0.75e-6 + 1e-12
    assert abs(got.rate_rad_s - rate) <= 0.5e-4 + 1e-12


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 255), st.tuples(*[finite(-65534, 65534)] * 3))
def test_torque_roundtrip(counter, torque):
    got = _roundtrip(TorqueCommand(counter, torque))
    assert got.counter == counter % 16
    assert all(abs(a - b) <= 1.0 for a, b in zip(got.torque_nm, torque, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[finite(-3.2767, 3.2767)] * 3))
def test_vehicle_rates_roundtrip(pqr):
    got = _roundtrip(VehicleRates(*pqr))
    got_t = (got.p_rad_s, got.q_rad_s, got.r_rad_s)
    assert all(abs(a - b) <= 0.5e-4 + 1e-12 for a, b in zip(got_t, pqr, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(list(LifecycleState)), st.sampled_from(list(Design)),
       st.integers(0, 255), st.integers(0, 2**24 - 1), st.integers(0, 2**16 - 1))
def test_controller_status_roundtrip(state, design, faults, cycles, overruns):
    got = _roundtrip(ControllerStatus(state, design, faults, cycles, overruns))
    assert got == ControllerStatus(state, design, faults, cycles, overruns)


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(list(Axis)), st.sampled_from(list(DriveState)), st.integers(0, 255),
       finite(-65534, 65534))
def test_drive_status_roundtrip(axis, state, faults, torque):
    got = _roundtrip(DriveStatus(axis, state, faults, torque))
    assert (got.axis, got.state, got.fault_bits) == (axis, state, faults)
    assert abs(got.applied_torque_nm - torque) <= 1.0


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[finite(-327.67, 327.67)] * 3))
def test_ude_and_truth_disturbance_roundtrip(d):
    for sample, field in ((UdeTelemetry(d), "d_hat_rad_s2"),
                          (TruthDisturbance(d), "disturbance_rad_s2")):
        got = getattr(_roundtrip(sample), field)
        assert all(abs(a - b) <= 0.005 + 1e-12 for a, b in zip(got, d, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[finite(-3.141594, 3.141594)] * 3))
def test_truth_angles_roundtrip(a):
    got = _roundtrip(TruthAngles(a)).angle_rad
    assert all(abs(x - y) <= 1.5e-6 + 1e-12 for x, y in zip(got, a, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.booleans(), st.booleans(), st.booleans(), st.sampled_from(list(Design)),
       st.tuples(*[finite(-1.6383, 1.6383)] * 3))
def test_operator_roundtrip(arm, disarm, clear, design, sp):
    got = _roundtrip(OperatorCommand(arm, disarm, clear, design, sp))
    assert (got.arm, got.disarm, got.clear_faults, got.design) == (arm, disarm, clear, design)
    assert all(abs(x - y) <= 0.5e-4 + 1e-12 for x, y in zip(got.setpoint_rad, sp, strict=True))


# --- limits, clamping, non-finite ------------------------------------------------------

# (factory taking one physical value, message, signal, maximum, LSB, decoded-field getter)
LIMITS = [
    (lambda v: TorqueCommand(0, (v, 0.0, 0.0)), "TorquePhi", 65534.0, 2.0,
     lambda s: s.torque_nm[0]),
    (lambda v: AxisFeedback(Axis.PSI, v, 0.0, 0, True, True, False), "Angle", 3.141594, 1.5e-6,
     lambda s: s.angle_rad),
    (lambda v: AxisFeedback(Axis.PHI, 0.0, v, 0, True, True, False), "Rate", 26.2143, 1e-4,
     lambda s: s.rate_rad_s),
    (lambda v: VehicleRates(0.0, v, 0.0), "RateQ", 3.2767, 1e-4, lambda s: s.q_rad_s),
    (lambda v: DriveStatus(Axis.THETA, DriveState.ENABLED, 0, v), "AppliedTorque", 65534.0, 2.0,
     lambda s: s.applied_torque_nm),
    (lambda v: UdeTelemetry((0.0, 0.0, v)), "DHatTheta", 327.67, 0.01,
     lambda s: s.d_hat_rad_s2[2]),
    (lambda v: OperatorCommand(False, False, False, Design.PD, (0.0, v, 0.0)), "SetpointPsi",
     1.6383, 1e-4, lambda s: s.setpoint_rad[1]),
    (lambda v: TruthAngles((v, 0.0, 0.0)), "TrueAnglePhi", 3.141594, 3e-6,
     lambda s: s.angle_rad[0]),
    (lambda v: TruthDisturbance((0.0, v, 0.0)), "TrueDistPsi", 327.67, 0.01,
     lambda s: s.disturbance_rad_s2[1]),
]
LIMIT_IDS = [x[1] for x in LIMITS]


@pytest.mark.parametrize(("make", "signal", "vmax", "lsb", "get"), LIMITS, ids=LIMIT_IDS)
def test_exact_limits_not_clamped(make, signal, vmax, lsb, get):
    for v in (vmax, -vmax):
        enc = make_frame(make(v), 0)
        assert enc.clamped == ()
        res = Decoder().decode(enc.message)
        assert isinstance(res, Decoded)
        assert get(res.sample) == pytest.approx(v, abs=1e-9)


@pytest.mark.parametrize(("make", "signal", "vmax", "lsb", "get"), LIMITS, ids=LIMIT_IDS)
def test_one_lsb_beyond_is_clamped_and_reported(make, signal, vmax, lsb, get):
    for v, limit in ((vmax + lsb, vmax), (-vmax - lsb, -vmax), (1e9, vmax), (-1e9, -vmax)):
        enc = make_frame(make(v), 0)
        assert enc.clamped == (signal,)
        assert enc.message.data == make_frame(make(limit), 0).message.data
        res = Decoder().decode(enc.message)
        assert isinstance(res, Decoded)
        assert get(res.sample) == pytest.approx(limit, abs=1e-9)


@pytest.mark.parametrize(("make", "signal", "vmax", "lsb", "get"), LIMITS, ids=LIMIT_IDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_raises_naming_message_and_signal(make, signal, vmax, lsb, get, bad):
    sample = make(bad)
    with pytest.raises(CodecError) as info:
        make_frame(sample, 0)
    assert signal in str(info.value)
    assert codec.message_name_of(sample) in str(info.value)


def test_clamping_one_signal_leaves_neighbours_intact():
    enc = make_frame(AxisFeedback(Axis.PHI, 1e3, -1e3, 0xAB, True, False, True), 0)
    assert enc.clamped == ("Angle", "Rate")
    res = Decoder().decode(enc.message)
    assert isinstance(res, Decoded)
    s = res.sample
    assert (s.sync_counter, s.encoder_valid, s.drive_enabled, s.drive_fault) == (
        0xAB, True, False, True)
    assert s.angle_rad == pytest.approx(3.141594) and s.rate_rad_s == pytest.approx(-26.2143)


def test_counters_wrap_modulo_field_width():
    s = Decoder().decode(make_frame(ControllerStatus(
        LifecycleState.READY, Design.PD, 0, 2**24 + 5, 2**16 + 7), 0).message).sample
    assert (s.cycle_count, s.overrun_count) == (5, 7)
    assert make_frame(Sync(256), 0).message.data == b"\x00"
    assert make_frame(Sync(-1), 0).message.data == b"\xff"
    fb = Decoder().decode(make_frame(AxisFeedback(Axis.PHI, 0.0, 0.0, 300, True, True, False),
                                     0).message).sample
    assert fb.sync_counter == 300 % 256


@pytest.mark.parametrize("sample", [
    ControllerStatus(LifecycleState.READY, Design.PD, 256, 0, 0),
    ControllerStatus(LifecycleState.READY, 3, 0, 0, 0),  # type: ignore[arg-type]
    DriveStatus(Axis.PHI, DriveState.ENABLED, -1, 0.0),
    DriveStatus(Axis.PHI, 7, 0, 0.0),  # type: ignore[arg-type]
    DriveStatus(5, DriveState.ENABLED, 0, 0.0),  # type: ignore[arg-type]
    OperatorCommand(True, False, False, Design.PD, (0.0, 0.0)),  # type: ignore[arg-type]
    Sync(1.5),  # type: ignore[arg-type]
    TorqueCommand(0, (0.0, "x", 0.0)),  # type: ignore[arg-type]
    "not a sample",  # type: ignore[list-item]
])
def test_unrepresentable_raises_codec_error(sample):
    with pytest.raises(CodecError):
        make_frame(sample, 0)


def test_encoder_counters():
    enc = Encoder()
    counters = [enc.encode(VehicleRates(0.0, 0.0, 0.0)).message.data[1] & 0x0F
                for _ in range(18)]
    assert counters == list(range(16)) + [0, 1]
    # independent per message
    assert enc.encode(UdeTelemetry((0.0, 0.0, 0.0))).message.data[1] & 0x0F == 0
    # a failed encode does not consume a counter
    with pytest.raises(CodecError):
        enc.encode(VehicleRates(math.nan, 0.0, 0.0))
    assert enc.encode(VehicleRates(0.0, 0.0, 0.0)).message.data[1] & 0x0F == 2
    # TORQUE_CMD: cycle counter mod 16, whatever the history
    assert enc.encode(TorqueCommand(0x37, (0.0, 0.0, 0.0))).message.data[1] & 0x0F == 7
    assert enc.encode(TorqueCommand(0x37, (0.0, 0.0, 0.0))).message.data[1] & 0x0F == 7
    enc.reset_counters()
    assert enc.encode(VehicleRates(0.0, 0.0, 0.0)).message.data[1] & 0x0F == 0


def test_make_frame_is_pure():
    s = OperatorCommand(False, True, False, Design.FL, (0.0, 0.0, 0.0))
    assert make_frame(s, 4).message.data == make_frame(s, 4).message.data
    assert make_frame(s, 4).message.data == make_frame(s, 20).message.data  # mod 16
    assert make_frame(s, 4).message.data != make_frame(s, 5).message.data


# --- decoder checks --------------------------------------------------------------------


def _frame(fid, data, **kw):
    return can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=kw.pop("ext", False),
                       **kw)


def test_unknown_id_counted_not_raised():
    dec = Decoder()
    for fid in (0x000, 0x7FF, 0x101):
        r = dec.decode(_frame(fid, b"\x01\x02"))
        assert isinstance(r, Rejection) and r.check is RejectReason.UNKNOWN_ID
        assert r.message_name is None and r.frame_id == fid
    assert dec.unknown_count == 3


def test_frame_kind_rejections():
    good = make_frame(VehicleRates(0.0, 0.0, 0.0), 0).message
    dec = Decoder()
    ext = dec.decode(_frame(good.arbitration_id, good.data, ext=True))
    assert ext.check is RejectReason.EXTENDED_ID
    rtr = dec.decode(can.Message(arbitration_id=good.arbitration_id, is_extended_id=False,
                                 is_remote_frame=True, dlc=8))
    assert rtr.check is RejectReason.REMOTE_OR_ERROR_FRAME
    err = dec.decode(can.Message(arbitration_id=0, is_extended_id=False, is_error_frame=True))
    assert err.check is RejectReason.REMOTE_OR_ERROR_FRAME
    fd = dec.decode(_frame(good.arbitration_id, good.data, is_fd=True))
    assert fd.check is RejectReason.FD_FRAME
    assert dec.unknown_count == 0


@pytest.mark.parametrize("length", [0, 1, 7, 9, 64])
def test_wrong_dlc_rejected(length):
    data = (make_frame(VehicleRates(0.0, 0.0, 0.0), 0).message.data * 8)[:length]
    r = Decoder().decode(_frame(0x120, data, is_fd=False) if length <= 8
                         else can.Message(arbitration_id=0x120, is_extended_id=False, data=data))
    assert isinstance(r, Rejection) and r.check is RejectReason.DLC
    assert r.message_name == "VEHICLE_RATES" and "expected 8" in r.detail


def _protected(name, raw_body: bytes, counter=0):
    """A frame with a valid E2E CRC around hand-made signal bytes."""
    return _frame(frame_id(name), e2e.protect(raw_body, counter, codec.data_ids(name)))


def test_range_rejections_with_valid_crc():
    # TORQUE_CMD torque raw -32768 (0x8000) is below the DBC minimum -65534 N.m
    r = Decoder().decode(_protected("TORQUE_CMD", bytes.fromhex("00 00 00 80 00 00 00 00")))
    assert isinstance(r, Rejection) and r.check is RejectReason.RANGE
    assert "TorquePhi" in r.detail and "-32768" in r.detail
    # OPERATOR_CMD Design = 3 (bits 15..16): not in the VAL_ table
    r = Decoder().decode(_protected("OPERATOR_CMD", bytes.fromhex("00 80 01 00 00 00 00 00")))
    assert r.check is RejectReason.RANGE and "Design" in r.detail
    # DRIVE_STATUS DriveState = 3
    r = Decoder().decode(_protected("DRIVE_STATUS_PSI", bytes.fromhex("00 30 00 00 00")))
    assert r.check is RejectReason.RANGE and "DriveState" in r.detail
    # AXIS_FB angle raw max (2097151) beyond +3.141594
    r = Decoder().decode(_protected("AXIS_FB_THETA", (2097151 << 23).to_bytes(8, "little")))
    assert r.check is RejectReason.RANGE and "Angle" in r.detail


def test_range_rejected_frame_consumes_counter():
    dec = Decoder()
    bad = _protected("TORQUE_CMD", bytes.fromhex("00 00 00 80 00 00 00 00"), counter=4)
    assert dec.decode(bad).check is RejectReason.RANGE
    ok = dec.decode(make_frame(TorqueCommand(5, (0.0, 0.0, 0.0)), 0).message)
    assert isinstance(ok, Decoded) and ok.counter_gap == 0


def test_unprotected_sync_accepts_any_byte():
    dec = Decoder()
    got = [dec.decode(_frame(0x080, bytes([v]))) for v in range(256)]
    assert [g.sample.counter for g in got] == list(range(256))


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8), st.booleans())
def test_decoder_never_raises_on_any_bytes(fid, data, ext):
    dec = Decoder()
    fid = fid if not ext else fid | 0x1000000
    r = dec.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=ext))
    assert isinstance(r, (Decoded, Rejection))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(IDS.values())), st.binary(min_size=0, max_size=8))
def test_decoder_never_raises_on_known_ids(fid, data):
    r = Decoder().decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    assert isinstance(r, (Decoded, Rejection))


def test_fault_flags():
    assert int(ControllerFault.FEEDBACK_TIMEOUT) == 1 and int(ControllerFault.IMU_TIMEOUT) == 0x80
    assert int(DriveFault.WATCHDOG) == 1 and int(DriveFault.COMMAND_REJECTED) == 0x20
    assert len(ControllerFault) == 8 and len(DriveFault) == 6


def test_database_loaded_once():
    assert codec.load_database() is codec.load_database()
    assert codec.DBC_PATH.name == "gimbal.dbc" and codec.DBC_PATH.exists()
