"""The codec compiled from the DBC against cantools: random raw values for every message,
every frame of the golden logs, byte orders and layouts the gimbal DBC does not use."""

from __future__ import annotations

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.wire import wire_compiled
from controller.wire.codec import make_frame
from controller.wire.samples import Sync, VehicleRates
from controller.wire.specs import DBC_PATH, load_database, message_specs
from controller.wire.wire_compiled import CantoolsMessageCodec, CompiledMessage, compile_message
from plant_emulator.log_io import read_log

DB = load_database()
CODECS = wire_compiled.compile_database(DB.messages)
GOLDEN = sorted((DBC_PATH.parents[1] / "tests" / "data").glob("golden_*.asc"))

# Layouts the gimbal DBC lacks: Motorola signals (one crossing bytes, one at the frame's
# end), both orders in one frame, signed fields of 1..64 bits, a negative scale, an offset,
# a 3-byte frame, and a multiplexed message (cantools does it).
OTHER_DBC = """VERSION ""
BS_:
BU_: A B
BO_ 10 MOTOROLA: 8 A
 SG_ Big12 : 7|12@0- (0.5,-3) [-1027|1020.5] "" B
 SG_ Big20 : 11|20@0+ (1,0) [0|1048575] "" B
 SG_ Tail8 : 63|8@0- (1,0) [-128|127] "" B
 SG_ Mid1 : 39|1@0+ (1,0) [0|1] "" B
BO_ 11 MIXED: 8 A
 SG_ LittleLow : 0|10@1- (-0.25,0) [-127.75|128] "" B
 SG_ BigMid : 23|16@0+ (1,100) [100|65635] "" B
 SG_ LittleHigh : 40|24@1+ (1,0) [0|16777215] "" B
BO_ 12 SHORT: 3 A
 SG_ All : 0|24@1- (1,0) [-8388608|8388607] "" B
BO_ 13 WIDE: 8 A
 SG_ Whole : 0|64@1- (1,0) [0|0] "" B
BO_ 14 MUXED: 8 A
 SG_ Sel M : 0|8@1+ (1,0) [0|1] "" B
 SG_ ValA m0 : 8|16@1- (1,0) [-32768|32767] "" B
 SG_ ValB m1 : 8|32@1+ (1,0) [0|4294967295] "" B
"""
OTHER = cantools.database.load_string(OTHER_DBC, database_format="dbc", strict=True)
OTHER_CODECS = wire_compiled.compile_database(OTHER.messages)
PLAIN_MESSAGES = [*DB.messages, *(m for m in OTHER.messages if not m.is_multiplexed())]
PLAIN_CODECS = {**CODECS, **OTHER_CODECS}


def _raw_strategy(msg) -> st.SearchStrategy[dict[str, int]]:
    """Any raw value each signal's bits can hold (not only the DBC range)."""
    fields = {}
    for s in msg.signals:
        if s.is_signed:
            fields[s.name] = st.integers(-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1)
        else:
            fields[s.name] = st.integers(0, (1 << s.length) - 1)
    return st.fixed_dictionaries(fields)


def _cantools_encode(msg, raw) -> bytes:
    return bytes(msg.encode(raw, scaling=False, padding=False, strict=False))


def _cantools_decode(msg, data) -> dict[str, int]:
    return dict(msg.decode(data, decode_choices=False, scaling=False))


def test_every_gimbal_message_is_compiled():
    assert set(CODECS) == {m.name for m in DB.messages}
    assert all(isinstance(c, CompiledMessage) for c in CODECS.values())
    assert isinstance(OTHER_CODECS["MUXED"], CantoolsMessageCodec)


@pytest.mark.parametrize("msg", PLAIN_MESSAGES, ids=lambda m: m.name)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_compiled_matches_cantools_on_random_raw_values(msg, data):
    raw = data.draw(_raw_strategy(msg))
    compiled = PLAIN_CODECS[msg.name]
    payload = compiled.encode(raw)
    assert payload == _cantools_encode(msg, raw)
    assert compiled.decode(payload) == _cantools_decode(msg, payload) == raw


@pytest.mark.parametrize("msg", PLAIN_MESSAGES, ids=lambda m: m.name)
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_compiled_decodes_any_payload_like_cantools(msg, data):
    payload = data.draw(st.binary(min_size=msg.length, max_size=msg.length + 2))
    assert PLAIN_CODECS[msg.name].decode(payload) == _cantools_decode(msg, payload)


def test_multiplexed_message_goes_through_cantools():
    msg, c = OTHER.get_message_by_name("MUXED"), OTHER_CODECS["MUXED"]
    for raw in ({"Sel": 0, "ValA": -5}, {"Sel": 1, "ValB": 4000000000}):
        payload = c.encode(raw)
        assert payload == _cantools_encode(msg, raw)
        assert c.decode(payload) == raw


@pytest.mark.parametrize("path", GOLDEN, ids=lambda p: p.name)
def test_compiled_matches_cantools_on_every_golden_frame(path):
    frames = read_log(path).frames
    assert len(frames) > 2000
    for f in frames:
        msg = DB.get_message_by_frame_id(f.msg.arbitration_id)
        data = bytes(f.msg.data)
        raw = CODECS[msg.name].decode(data)
        assert raw == _cantools_decode(msg, data)
        assert CODECS[msg.name].encode(raw) == data  # and back, byte for byte
        assert CODECS[msg.name].out_of_range(raw) is None


def test_layout_of_a_motorola_signal():
    """DBC start 7 of a 12-bit big-endian signal: MSB = bit 7 of byte 0, LSB = bit 4 of
    byte 1, so in the 64-bit big-endian integer of the frame its LSB has weight 2**52."""
    big12 = next(s for s in CODECS_OTHER_LAYOUTS if s.name == "Big12")
    assert (big12.big_endian, big12.shift, big12.mask, big12.sign_bit) == (True, 52, 0xFFF, 0x800)
    payload = OTHER_CODECS["MOTOROLA"].encode({"Big12": -1, "Big20": 0, "Tail8": 0, "Mid1": 0})
    assert payload == bytes([0xFF, 0xF0, 0, 0, 0, 0, 0, 0])


CODECS_OTHER_LAYOUTS = OTHER_CODECS["MOTOROLA"].layouts


def test_raw_limits_follow_the_dbc_range():
    sig = DB.get_message_by_name("AXIS_FB_PHI").get_signal_by_name("Angle")
    # 3.141594 / 1.5e-6 = 2094396.0000000002: the printed limit is kept on its integer
    assert wire_compiled.raw_limits(sig) == (-2094396, 2094396)
    neg = OTHER.get_message_by_name("MIXED").get_signal_by_name("LittleLow")
    assert wire_compiled.raw_limits(neg) == (-512, 511)  # scale -0.25: [-127.75, 128]
    offset = OTHER.get_message_by_name("MOTOROLA").get_signal_by_name("Big12")
    assert wire_compiled.raw_limits(offset) == (-2048, 2047)  # (x + 3) / 0.5
    wide = OTHER.get_message_by_name("WIDE").get_signal_by_name("Whole")
    # [0|0] is "no range given" in a DBC (cantools: None): the 64-bit width
    assert wire_compiled.raw_limits(wide) == (-(1 << 63), (1 << 63) - 1)
    for name, spec in message_specs().items():
        for sig in DB.get_message_by_name(name).signals:
            assert (spec.signals[sig.name].raw_lo, spec.signals[sig.name].raw_hi) == (
                wire_compiled.raw_limits(sig)
            )


def test_out_of_range_names_the_first_bad_signal():
    c = CODECS["AXIS_FB_PHI"]
    good = {"CRC": 0, "AliveCounter": 0, "EncoderValid": 1, "DriveEnabled": 1,
            "DriveFault": 0, "SyncCounter": 255, "Angle": 2094396, "Rate": -262143}
    assert c.out_of_range(good) is None
    assert c.out_of_range({**good, "Angle": 2094397}) == "Angle"
    assert c.out_of_range({**good, "Angle": -2094397, "Rate": -262144}) == "Angle"
    assert c.out_of_range({**good, "Rate": -262144}) == "Rate"
    counters = CODECS["CTRL_COUNTERS"]  # range: CounterGroup 0..5 in a 4-bit field
    base = dict.fromkeys(counters.signal_names, 0)
    assert counters.out_of_range(base) is None
    assert counters.out_of_range({**base, "CounterGroup": 6}) == "CounterGroup"
    auth = CODECS["OPERATOR_AUTH"]  # VAL_ table: Command 0..5 in a 4-bit field
    base = dict.fromkeys(auth.signal_names, 0)
    assert auth.out_of_range(base) is None
    assert auth.out_of_range({**base, "Command": 5}) is None  # SELECT_MODE (wire v3)
    assert auth.out_of_range({**base, "Command": 6}) == "Command"
    # through cantools (multiplexed), the same rule
    assert OTHER_CODECS["MUXED"].out_of_range({"Sel": 2, "ValA": 0}) == "Sel"


def test_short_payload_is_an_error_and_extra_bytes_are_ignored():
    c = CODECS["AXIS_FB_PHI"]
    data = bytes(range(8))
    with pytest.raises(ValueError, match="AXIS_FB_PHI: 7 bytes"):
        c.decode(data[:7])
    assert c.decode(data + b"\xff\xff") == c.decode(data)
    motorola = OTHER_CODECS["MOTOROLA"]
    assert motorola.decode(data + b"\xff") == motorola.decode(data)


def test_generated_source_has_no_names_of_its_own():
    """Every constant of the generated code comes from the DBC: a changed DBC is a changed
    codec (no hand-written layout to forget)."""
    changed = DB_TEXT.replace("SG_ Rate : 45|19@1-", "SG_ Rate : 46|18@1-", 1)
    db2 = cantools.database.load_string(changed, database_format="dbc", strict=True)
    c2 = compile_message(db2.get_message_by_name("AXIS_FB_PHI"))
    assert "& 0x3ffff) << 46" in c2.source and "& 0x7ffff) << 45" in CODECS["AXIS_FB_PHI"].source
    assert "<< 46" not in CODECS["AXIS_FB_PHI"].source


DB_TEXT = DBC_PATH.read_text()


def test_codec_frames_are_what_cantools_builds():
    """The project codec, now packing through the compiled code, still builds what cantools
    builds from the same raw values (E2E bytes included)."""
    frame = make_frame(Sync(counter=7), 0).message
    assert bytes(frame.data) == _cantools_encode(DB.get_message_by_name("SYNC"), {"SyncCounter": 7})
    rates = make_frame(VehicleRates(0.1, -0.2, 3.2767), 1).message
    msg = DB.get_message_by_name("VEHICLE_RATES")
    raw = _cantools_decode(msg, bytes(rates.data))
    assert (raw["RateP"], raw["RateQ"], raw["RateR"]) == (1000, -2000, 32767)
    assert _cantools_encode(msg, raw) == bytes(rates.data)


@pytest.mark.parametrize(("choices", "refuses"), [
    (None, False),                          # no VAL_ table
    (frozenset({0, 1, 2, 3, 4}), False),    # names every value of the limits 0..4
    (frozenset({0, 1, 3, 4}), True),        # leaves 2 out
    (frozenset({0, 1, 2, 3, 4, 6}), True),  # names a value beyond the limits too
])
def test_choices_refuse_only_where_the_table_leaves_out_a_value_of_the_limits(choices,
                                                                              refuses):
    lay = wire_compiled.SignalLayout(name="S", big_endian=False, shift=0, mask=0x7,
                                     sign_bit=0, raw_lo=0, raw_hi=4, choices=choices)
    assert wire_compiled.choices_refuse(lay) is refuses
    # what the compiled decoders test of such a signal refuses the same values as the
    # generic range check (controller.wire.wire_compiled._in_range)
    tested = [v for v in range(8) if not 0 <= v <= 4 or (refuses and v not in choices)]
    assert tested == [v for v in range(8) if not wire_compiled._in_range(lay, v)]
