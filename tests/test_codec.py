"""Codec: golden bytes, round trips, clamping, non-finite values, decoder checks (wire v2)."""

from __future__ import annotations

import math
from pathlib import Path

import can
import cantools
import pytest
from crccheck.crc import Crc8Autosar
from hypothesis import given, settings
from hypothesis import strategies as st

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
from controller.errors import CodecError
from controller.wire import e2e
from controller.wire.bindings import message_name_of
from controller.wire.codec import Decoded, Decoder, Encoder, Rejection, RejectReason, make_frame
from controller.wire.freshness import freshness_bytes, has_cycle_freshness
from controller.wire.profiles import DEFAULT_PROFILE, profile_view
from controller.wire.samples import (
    AxisFeedback,
    AxisFeedbackFd,
    CaseRates,
    CaseRatesFd,
    ControllerCounters,
    ControllerCounters2,
    ControllerFault,
    ControllerStatus,
    ControllerStatus2,
    ControllerWarning,
    DriveFault,
    DriveFault2,
    DriveSafety,
    DriveStatus,
    FaultBits2,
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
    WarningBits2,
)
from controller.wire.specs import (
    COUNTER_GROUPS,
    DBC_PATH,
    IDENTITY,
    MESSAGE_NAMES,
    data_ids,
    frame_id,
    is_protected,
    load_database,
)

PI = math.pi
DBC = Path(__file__).resolve().parents[1] / "dbc" / "gimbal.dbc"

# (sample, alive counter, message, expected payload) -- written out literally; every payload
# is re-derived below by an implementation independent of the codec (test_golden_independent)
# and the interesting ones by hand (test_golden_by_hand).  TORQUE_CMD and AXIS_FB_* carry
# the implicit cycle freshness in their CRC (the bits of k they do not send: k >> 4 and
# k >> 8), so their cycles have non-zero high bytes.
GOLDEN = [
    (Sync(counter=0xA5), 0, "SYNC", "a5"),
    (TorqueCommand(cycle=0x12342B, torque_nm=(100.0, -2.0, 65534.0)), 0, "TORQUE_CMD",
     "fe 0b 32 00 ff ff ff 7f"),
    (AxisFeedback(Axis.PHI, 0.5, -1.25, 0x000111, True, True, False), 0, "AXIS_FB_PHI",
     "af b0 88 0a 8b 82 e5 f9"),
    (AxisFeedback(Axis.PSI, -3.0, 20.0, 0xABCDFF, False, True, True), 7, "AXIS_FB_PSI",
     "7e e7 7f c0 bd 10 a8 61"),
    (AxisFeedback(Axis.THETA, 1.5e-6, -1e-4, 0xFFFF00, True, False, False), 15, "AXIS_FB_THETA",
     "80 1f 80 00 00 e0 ff ff"),
    (VehicleRates(0.1, -0.2, 3.2767), 1, "VEHICLE_RATES", "82 01 e8 03 30 f8 ff 7f"),
    (OperatorSetpoint((0.1, -0.2, 1.6383)), 2, "OPERATOR_SETPOINT", "1e 02 d0 07 30 f8 ff 1f"),
    (OperatorAuth(OperatorCommandKind.SELECT_DESIGN, Design.UDE2, 0x123456, 0xDEADBEEF), 0,
     "OPERATOR_AUTH", "34 56 34 12 ef be ad de"),
    (ControllerStatus(LifecycleState.ACTIVE, Design.UDE2,
                      ControllerFault.OVERRUN | ControllerFault.FEEDBACK_TIMEOUT
                      | ControllerFault.CONFIG,
                      ControllerWarning.TORQUE_SATURATED | ControllerWarning.SAMPLE_HELD, 123456),
     3, "CTRL_STATUS", "bc e3 09 10 82 40 e2 01"),
    (ControllerCounters(5, (1, 0xFFFF, 0x1234)), 9, "CTRL_COUNTERS", "36 59 01 00 ff ff 34 12"),
    (DriveStatus(Axis.PHI, DriveState.ENABLED, 0, 200.0), 4, "DRIVE_STATUS_PHI",
     "3b 14 00 64 00"),
    (DriveStatus(Axis.PSI, DriveState.FAULT, DriveFault.WATCHDOG | DriveFault.ENCODER, -65534.0),
     5, "DRIVE_STATUS_PSI", "cc 25 09 01 80"),
    (DriveStatus(Axis.THETA, DriveState.DISABLED, 0, 0.0), 6, "DRIVE_STATUS_THETA",
     "52 06 00 00 00"),
    (UdeTelemetry((1.5, -2.25, 300.0)), 8, "UDE_TELEMETRY", "15 08 96 00 1f ff 30 75"),
    (Identity("CTRL", 2, 0, 0x89ABCDEF), 10, "IDENTITY_CTRL", "a1 0a 02 ef cd ab 89"),
    (Identity("DRV_PHI", 2, 0, 0), 11, "IDENTITY_DRV_PHI", "98 0b 02 00 00 00 00"),
    (Identity("DRV_PSI", 2, 0, 0xFFFFFFFF), 12, "IDENTITY_DRV_PSI", "f3 0c 02 ff ff ff ff"),
    (Identity("DRV_THETA", 255, 0, 1), 13, "IDENTITY_DRV_THETA", "53 0d ff 01 00 00 00"),
    (Identity("OPER", 0, 0, 0x01020304), 14, "IDENTITY_OPER", "a2 0e 00 04 03 02 01"),
    (TruthAngles((0.1, -PI, PI)), 0, "TRUTH_ANGLES", "35 82 40 ac 00 7a ea 3f"),
    (TruthDisturbance((1.0, -2.0, 327.67)), 0, "TRUTH_DISTURBANCE", "64 00 38 ff ff 7f"),
    # wire v3
    (TorqueCommandFd(cycle=0x12342B, torque_nm=(100.0, -2.0, 65534.0), stop_request=(True,
        False, True), stop_immediate=False, mac=0xDEADBEEF), 0,
     "TORQUE_CMD_FD", "2b 5b 32 00 ff ff ff 7f ef be ad de"),
    (PlatformRates(0x00ABC7, (1e-4, -1.6e-3, 0.00163835), True, False, True, False), 0,
     "PLATFORM_RATES", "b5 57 d0 07 00 83 ff 7f"),
    (PlatformRatesFd(0x00ABC8, (-5e-8, 0.0, 1e-3), True, True, False, True, 0x01020304), 0,
     "PLATFORM_RATES_FD", "dc b8 ff ff 00 00 20 4e 04 03 02 01"),
    (CaseRates(0x00ABCA, (2e-4, -0.0065534, 4e-7), True, False, False, False), 0,
     "CASE_RATES", "b9 1a e8 03 01 80 02 00"),
    (CaseRatesFd(0x00ABCB, (1e-7, 0.0032767, -1e-3), False, False, False, True, 0xFFFFFFFF), 0,
     "CASE_RATES_FD", "dd 8b 01 00 ff 7f f0 d8 ff ff ff ff"),
    (AxisFeedbackFd(Axis.PHI, 0.5, -1.25, 0x000111, True, True, False, SafeState.RUN,
        BrakeState.RELEASED, StopSource.NONE, 200.0, 0, 0xCAFEF00D), 3,
     "AXIS_FD_PHI", "cc b3 88 0a 8b 82 e5 f9 01 64 00 00 0d f0 fe ca"),
    (AxisFeedbackFd(Axis.PSI, -3.0, 20.0, 0xABCDFF, False, False, True, SafeState.STO_BRAKED,
        BrakeState.APPLIED, StopSource.COMPROMISED_COMMAND, -65534.0, DriveFault.DOUBLE_COMMAND,
        1), 4,
     "AXIS_FD_PSI", "08 c4 7f c0 bd 10 a8 61 8c 01 80 40 01 00 00 00"),
    (AxisFeedbackFd(Axis.THETA, 1.5e-6, -1e-4, 0xFFFF00, True, True, False, SafeState.SS1,
        BrakeState.NOT_FITTED, StopSource.REQUEST, 0.0, 0, 0), 5,
     "AXIS_FD_THETA", "93 35 80 00 00 e0 ff ff 3a 00 00 00 00 00 00 00"),
    (PointingSetpoint(RefFrame.EARTH_AT_ENGAGE, -3.2767, 1.63835, 0.001), 6,
     "POINTING_SETPOINT", "17 16 01 80 ff 7f 14 00"),
    (ControllerStatus2(StabilizationMode.INERTIAL, StabSource.INDIRECT,
        FaultBits2.GYRO_LOST | FaultBits2.BRAKE_FAULT,
        WarningBits2.FALLBACK | WarningBits2.INPUT_LATE, RefFrame.HEADING_FOLLOW, 1, 0b101,
        True, True), 7,
     "CTRL_STATUS2", "85 97 01 08 a0 12 1d 00"),
    (ControllerCounters2(8, (3, 0xFFFF, 0)), 8,
     "CTRL_COUNTERS2", "43 88 03 00 ff ff 00 00"),
    (FreshnessSync(0xABCDEF, (1 << 40) - 1, 0x12345678), 9,
     "FRESHNESS_SYNC", "60 09 ef cd ab ff ff ff ff ff 00 00 78 56 34 12"),
    (DriveSafety(Axis.PHI, SafeState.RUN, BrakeState.RELEASED, StopSource.NONE, 0, 2.55), 10,
     "DRIVE_SAFETY_PHI", "6d 1a 00 00 ff"),
    (DriveSafety(Axis.PSI, SafeState.SS1, BrakeState.FAULT, StopSource.EXTERNAL_STO,
        DriveFault2.SS1_TIMEOUT | DriveFault2.DUPLICATE_FRAME, 0.37), 11,
     "DRIVE_SAFETY_PSI", "3d 2b 0b 21 25"),
    (DriveSafety(Axis.THETA, SafeState.DISABLED, BrakeState.NOT_FITTED, StopSource.COMMAND_LOSS,
        0, 0.0), 12,
     "DRIVE_SAFETY_THETA", "b7 8c 07 00 00"),
    (Identity("PGYRO", 3, 1, 0x89ABCDEF), 13,
     "IDENTITY_PGYRO", "28 1d 03 ef cd ab 89"),
    (Identity("IMU", 3, 2, 0x00000001), 14,
     "IDENTITY_IMU", "d9 2e 03 01 00 00 00"),
]

# The same frames described by DBC signal values only (physical units, as cantools takes
# them), with the alive counter and, for the Cycle24 messages, the cycle k.
INDEPENDENT = {
    "SYNC": ({"SyncCounter": 0xA5}, 0, None),
    "TORQUE_CMD": ({"TorquePhi": 100, "TorquePsi": -2, "TorqueTheta": 65534, "StopReqPhi": 0,
                    "StopReqPsi": 0, "StopReqTheta": 0, "StopImmediate": 0}, 0xB, 0x12342B),
    "AXIS_FB_PHI": ({"Angle": 0.5, "Rate": -1.25, "SyncCounter": 0x11, "EncoderValid": 1,
                     "DriveEnabled": 1, "DriveFault": 0}, 0, 0x000111),
    "AXIS_FB_PSI": ({"Angle": -3.0, "Rate": 20.0, "SyncCounter": 0xFF, "EncoderValid": 0,
                     "DriveEnabled": 1, "DriveFault": 1}, 7, 0xABCDFF),
    "AXIS_FB_THETA": ({"Angle": 1.5e-6, "Rate": -1e-4, "SyncCounter": 0, "EncoderValid": 1,
                       "DriveEnabled": 0, "DriveFault": 0}, 15, 0xFFFF00),
    "VEHICLE_RATES": ({"RateP": 0.1, "RateQ": -0.2, "RateR": 3.2767}, 1, None),
    "OPERATOR_SETPOINT": ({"SetpointPhi": 0.1, "SetpointPsi": -0.2, "SetpointTheta": 1.6383},
                          2, None),
    "OPERATOR_AUTH": ({"Command": 4, "Design": 3, "FreshnessLow": 0x123456, "Mac": 0xDEADBEEF},
                      0, None),
    "CTRL_STATUS": ({"LifecycleState": 2, "ActiveDesign": 3, "FaultBits": 0x1009,
                     "WarningBits": 0x82, "CycleCount": 123456}, 3, None),
    "CTRL_COUNTERS": ({"CounterGroup": 5, "Count0": 1, "Count1": 0xFFFF, "Count2": 0x1234}, 9,
                      None),
    "DRIVE_STATUS_PHI": ({"DriveState": 1, "FaultBits": 0, "AppliedTorque": 200}, 4, None),
    "DRIVE_STATUS_PSI": ({"DriveState": 2, "FaultBits": 9, "AppliedTorque": -65534}, 5, None),
    "DRIVE_STATUS_THETA": ({"DriveState": 0, "FaultBits": 0, "AppliedTorque": 0}, 6, None),
    "UDE_TELEMETRY": ({"DHatPhi": 1.5, "DHatPsi": -2.25, "DHatTheta": 300.0}, 8, None),
    "IDENTITY_CTRL": ({"ProtocolVersion": 2, "WireProfile": 0, "WireHash": 0x89ABCDEF}, 10, None),
    "IDENTITY_DRV_PHI": ({"ProtocolVersion": 2, "WireProfile": 0, "WireHash": 0}, 11, None),
    "IDENTITY_DRV_PSI": ({"ProtocolVersion": 2, "WireProfile": 0, "WireHash": 0xFFFFFFFF}, 12,
        None),
    "IDENTITY_DRV_THETA": ({"ProtocolVersion": 255, "WireProfile": 0, "WireHash": 1}, 13, None),
    "IDENTITY_OPER": ({"ProtocolVersion": 0, "WireProfile": 0, "WireHash": 0x01020304}, 14, None),
    "TRUTH_ANGLES": ({"TrueAnglePhi": 0.1, "TrueAnglePsi": -PI, "TrueAngleTheta": PI}, 0, None),
    "TRUTH_DISTURBANCE": ({"TrueDistPhi": 1.0, "TrueDistPsi": -2.0, "TrueDistTheta": 327.67}, 0,
                          None),
    "TORQUE_CMD_FD": ({"TorquePhi": 100, "TorquePsi": -2, "TorqueTheta": 65534, "StopReqPhi": 1,
        "StopReqPsi": 0, "StopReqTheta": 1, "StopImmediate": 0, "Mac": 3735928559}, 11, 1193003),
    "PLATFORM_RATES": ({"DeltaAngleX": 0.0001, "DeltaAngleY": -0.0016,
        "DeltaAngleZ": 0.00163835, "GyroValid": 1, "GyroSaturated": 0, "GyroBitFail": 1,
        "GyroRestart": 0}, 7, 43975),
    "PLATFORM_RATES_FD": ({"DeltaAngleX": -5e-08, "DeltaAngleY": 0.0, "DeltaAngleZ": 0.001,
        "GyroValid": 1, "GyroSaturated": 1, "GyroBitFail": 0, "GyroRestart": 1,
        "Mac": 16909060}, 8, 43976),
    "CASE_RATES": ({"DeltaAngleP": 0.0002, "DeltaAngleQ": -0.0065534, "DeltaAngleR": 4e-07,
        "ImuValid": 1, "ImuSaturated": 0, "ImuBitFail": 0, "ImuRestart": 0}, 10, 43978),
    "CASE_RATES_FD": ({"DeltaAngleP": 1e-07, "DeltaAngleQ": 0.0032767, "DeltaAngleR": -0.001,
        "ImuValid": 0, "ImuSaturated": 0, "ImuBitFail": 0, "ImuRestart": 1, "Mac": 4294967295},
        11, 43979),
    "AXIS_FD_PHI": ({"Angle": 0.5, "Rate": -1.25, "SyncCounter": 17, "EncoderValid": 1,
        "DriveEnabled": 1, "DriveFault": 0, "SafeState": 1, "BrakeState": 0, "StopSource": 0,
        "AppliedTorque": 200, "DriveFaultBits": 0, "Mac": 3405705229}, 3, 273),
    "AXIS_FD_PSI": ({"Angle": -3.0, "Rate": 20.0, "SyncCounter": 255, "EncoderValid": 0,
        "DriveEnabled": 0, "DriveFault": 1, "SafeState": 4, "BrakeState": 1, "StopSource": 4,
        "AppliedTorque": -65534, "DriveFaultBits": 64, "Mac": 1}, 4, 11259391),
    "AXIS_FD_THETA": ({"Angle": 1.5e-06, "Rate": -0.0001, "SyncCounter": 0, "EncoderValid": 1,
        "DriveEnabled": 1, "DriveFault": 0, "SafeState": 2, "BrakeState": 3, "StopSource": 1,
        "AppliedTorque": 0, "DriveFaultBits": 0, "Mac": 0}, 5, 16776960),
    "POINTING_SETPOINT": ({"RefFrame": 1, "PointYaw": -3.2767, "PointPitch": 1.63835,
        "PointRoll": 0.001}, 6, None),
    "CTRL_STATUS2": ({"StabMode": 1, "StabSource": 2, "FaultBits2": 2049, "WarningBits2": 160,
        "RefFrame": 2, "WireProfile": 1, "StopRequest": 5, "StopImmediate": 1,
        "EngageWait": 1}, 7, None),
    "CTRL_COUNTERS2": ({"CounterGroup": 8, "Count0": 3, "Count1": 65535, "Count2": 0}, 8, None),
    "FRESHNESS_SYNC": ({"ResetCounter": 11259375, "CycleNumber": 1099511627775,
        "Mac": 305419896}, 9, None),
    "DRIVE_SAFETY_PHI": ({"SafeState": 1, "BrakeState": 0, "StopSource": 0, "FaultBits2": 0,
        "Ss1Remaining": 2.55}, 10, None),
    "DRIVE_SAFETY_PSI": ({"SafeState": 2, "BrakeState": 2, "StopSource": 5, "FaultBits2": 33,
        "Ss1Remaining": 0.37}, 11, None),
    "DRIVE_SAFETY_THETA": ({"SafeState": 0, "BrakeState": 3, "StopSource": 3, "FaultBits2": 0,
        "Ss1Remaining": 0.0}, 12, None),
    "IDENTITY_PGYRO": ({"ProtocolVersion": 3, "WireProfile": 1, "WireHash": 2309737967}, 13, None),
    "IDENTITY_IMU": ({"ProtocolVersion": 3, "WireProfile": 2, "WireHash": 1}, 14, None),
}

IDS = {
    "SYNC": 0x080, "TORQUE_CMD": 0x100, "AXIS_FB_PHI": 0x110, "AXIS_FB_PSI": 0x111,
    "AXIS_FB_THETA": 0x112, "VEHICLE_RATES": 0x120, "OPERATOR_SETPOINT": 0x180,
    "OPERATOR_AUTH": 0x181, "CTRL_STATUS": 0x240, "CTRL_COUNTERS": 0x241,
    "DRIVE_STATUS_PHI": 0x250, "DRIVE_STATUS_PSI": 0x251, "DRIVE_STATUS_THETA": 0x252,
    "UDE_TELEMETRY": 0x360,
    # the DBC has BO_ 1680..1684 = 0x690..0x694 (the brief says 0x680..0x684: see the report)
    "IDENTITY_CTRL": 0x690, "IDENTITY_DRV_PHI": 0x691, "IDENTITY_DRV_PSI": 0x692,
    "IDENTITY_DRV_THETA": 0x693, "IDENTITY_OPER": 0x694,
    "TRUTH_ANGLES": 0x700, "TRUTH_DISTURBANCE": 0x701,
    "TORQUE_CMD_FD": 0x101, "PLATFORM_RATES": 0x108, "PLATFORM_RATES_FD": 0x109,
    "AXIS_FD_PHI": 0x114, "AXIS_FD_PSI": 0x115, "AXIS_FD_THETA": 0x116, "CASE_RATES": 0x121,
    "CASE_RATES_FD": 0x123, "POINTING_SETPOINT": 0x182, "CTRL_STATUS2": 0x242,
    "CTRL_COUNTERS2": 0x243, "FRESHNESS_SYNC": 0x244, "DRIVE_SAFETY_PHI": 0x253,
    "DRIVE_SAFETY_PSI": 0x254, "DRIVE_SAFETY_THETA": 0x255, "IDENTITY_PGYRO": 0x695,
    "IDENTITY_IMU": 0x696,
}
# the Cycle24 messages whose low bits of k are the alive counter (4 bits; the others: SyncCounter)
COUNTER_IS_CYCLE = {"TORQUE_CMD", "TORQUE_CMD_FD", "PLATFORM_RATES", "PLATFORM_RATES_FD",
                    "CASE_RATES", "CASE_RATES_FD"}
CYCLE24 = COUNTER_IS_CYCLE | {"AXIS_FB_PHI", "AXIS_FB_PSI", "AXIS_FB_THETA", "AXIS_FD_PHI",
                              "AXIS_FD_PSI", "AXIS_FD_THETA"}


def _decoder_at(cycle: int, name: str | None = None) -> Decoder:
    """A decoder whose own cycle is ``cycle`` (the time master's view: it never follows), on
    the first profile that has message ``name`` (default: the default profile)."""
    profile = DEFAULT_PROFILE if name is None else next(
        p for p in WireProfile if name in profile_view(p).by_name)
    dec = Decoder(follow_bus=False, profile=profile)
    dec.cycle = cycle
    return dec


def _cycle_of(sample) -> int:
    return sample.cycle if has_cycle_freshness(message_name_of(sample)) else 0


def test_golden_covers_every_message():
    assert {g[2] for g in GOLDEN} == set(MESSAGE_NAMES) == set(IDS) == set(INDEPENDENT)
    assert {n for n in IDS if is_protected(n) and has_cycle_freshness(n)} == CYCLE24


@pytest.mark.parametrize(("sample", "counter", "name", "payload"), GOLDEN,
                         ids=[g[2] for g in GOLDEN])
def test_golden_bytes(sample, counter, name, payload):
    enc = make_frame(sample, counter, timestamp_s=12.5)
    msg = enc.message
    assert msg.data == bytes.fromhex(payload)
    assert msg.arbitration_id == IDS[name] == frame_id(name)
    assert msg.is_extended_id is False and not msg.is_remote_frame
    assert msg.is_fd is _INDEPENDENT_DB.get_message_by_name(name).is_fd
    assert msg.bitrate_switch is msg.is_fd  # every FD frame switches to the data rate
    assert msg.dlc == len(bytes.fromhex(payload))
    assert msg.timestamp == 12.5
    assert enc.clamped == ()
    assert message_name_of(sample) == name


# --- an implementation of the wire format independent of the codec ------------------------

_INDEPENDENT_DB = cantools.database.load_file(str(DBC), database_format="dbc", strict=True)


def _dbc_attr(msg, name):
    attrs = msg.dbc.attributes
    if name in attrs:
        value, definition = attrs[name].value, attrs[name].definition
    else:
        definition = _INDEPENDENT_DB.dbc.attribute_definitions[name]
        value = definition.default_value
    if definition.type_name == "ENUM" and isinstance(value, int):
        return definition.choices[value]
    return value


def _independent_low_bits(msg) -> int:
    """How many low bits of k a Cycle24 message sends: the length of the signal its
    E2EFreshnessLowBits attribute names (AliveCounter 4, SyncCounter 8)."""
    return int(msg.get_signal_by_name(_dbc_attr(msg, "E2EFreshnessLowBits")).length)


def independent_frame(name: str, signals: dict, counter: int, cycle: int | None) -> bytes:
    """cantools' own (scaled, strict) encoding, then E2E profile 2 by crccheck: CRC-8/AUTOSAR
    over data[1:] + the data ID the counter selects (from the DBC attribute text) + for
    E2EFreshness = Cycle24 messages the 3 little-endian bytes of the bits of k the frame
    does not send, (k mod 2**24) >> low_bits."""
    msg = _INDEPENDENT_DB.get_message_by_name(name)
    protected = _dbc_attr(msg, "E2EProfile") == "Profile2"
    values = dict(signals)
    if protected:
        values.update({"CRC": 0, "AliveCounter": counter})
    data = bytearray(msg.encode(values, scaling=True, strict=True))
    if protected:
        ids = [int(x, 16) for x in _dbc_attr(msg, "E2EDataIDs").split(",")]
        fresh = b""
        if _dbc_attr(msg, "E2EFreshness") == "Cycle24":
            assert cycle is not None
            fresh = ((cycle % (1 << 24)) >> _independent_low_bits(msg)).to_bytes(3, "little")
        # a MAC'd message: the CRC covers the bytes before the 4-byte Mac
        end = len(data) - (4 if _dbc_attr(msg, "SecOCProfile") == "CMAC32" else 0)
        data[0] = Crc8Autosar.calc(bytes(data[1:end]) + bytes([ids[counter]]) + fresh)
    return bytes(data)


@pytest.mark.parametrize(("sample", "counter", "name", "payload"), GOLDEN,
                         ids=[g[2] for g in GOLDEN])
def test_golden_independent(sample, counter, name, payload):
    signals, alive, cycle = INDEPENDENT[name]
    assert independent_frame(name, signals, alive, cycle) == bytes.fromhex(payload)
    if name in CYCLE24:  # the freshness is in the CRC: another cycle, another CRC byte
        other = independent_frame(name, signals, alive, cycle + 256)
        assert other[1:] == bytes.fromhex(payload)[1:] and other[0] != bytes.fromhex(payload)[0]
        # ... but only its unsent high bits: the sent low bits are not in it a second time
        low_bits = _independent_low_bits(_INDEPENDENT_DB.get_message_by_name(name))
        assert low_bits == (4 if name in COUNTER_IS_CYCLE else 8)
        unsent = ((cycle % (1 << 24)) >> low_bits).to_bytes(3, "little")
        for k in (cycle, cycle + (1 << 24), cycle + 2 * (1 << 24)):
            assert freshness_bytes(k, low_bits) == unsent


@pytest.mark.parametrize(("sample", "counter", "name", "payload"), GOLDEN,
                         ids=[g[2] for g in GOLDEN])
def test_golden_decodes(sample, counter, name, payload):
    frame = can.Message(arbitration_id=IDS[name], is_extended_id=False,
                        is_fd=_INDEPENDENT_DB.get_message_by_name(name).is_fd,
                        data=bytes.fromhex(payload), timestamp=3.0)
    result = _decoder_at(_cycle_of(sample), name).decode(frame)
    assert isinstance(result, Decoded), result
    assert result.timestamp_s == 3.0 and result.counter_gap == 0
    got = result.sample
    assert type(got) is type(sample)
    for field in sample.__slots__:
        want, have = getattr(sample, field), getattr(got, field)
        if isinstance(want, tuple):
            assert have == pytest.approx(want, abs=2e-6), field
        elif isinstance(want, float):
            assert have == pytest.approx(want, abs=1e-6), field
        else:
            assert have == want, field  # cycle included: the decoder rebuilt k in full


def test_golden_by_hand():
    # TORQUE_CMD: raw 50 = 0x0032, -1 = 0xFFFF, 32767 = 0x7FFF little endian; counter
    # 0x12342B mod 16 = 0xB; data ID = 0x00 ^ L(1) ^ L(2) ^ L(8) = 0xA0 ^ 0x82 ^ 0xF5 = 0xD7;
    # freshness = the 20 bits the counter does not send, 0x12342B >> 4 = 0x012342, as 3
    # bytes little endian = 42 23 01.
    body = bytes.fromhex("0b 32 00 ff ff ff 7f")
    assert bytes.fromhex(GOLDEN[1][3]) == bytes([0xFE]) + body
    assert Crc8Autosar.calc(body + bytes([0xD7]) + bytes.fromhex("42 23 01")) == 0xFE
    assert Crc8Autosar.calc(body + bytes([0xD7])) != 0xFE  # v1 (no freshness) differs
    # the first v2 draft (all 24 bits of k, 2B 34 12) gave A5
    assert Crc8Autosar.calc(body + bytes([0xD7]) + bytes.fromhex("2b 34 12")) == 0xA5
    # AXIS_FB_THETA: counter 15 | EncoderValid (bit 12) = 0x1F; SyncCounter 0; angle raw 1 at
    # bit 23 -> byte 2 = 0x80; rate raw -1 (19 ones) from bit 45 -> 0xE0 0xFF 0xFF; data ID
    # of counter 15 = 0x12 ^ 0xA0 ^ 0x82 ^ 0x47 ^ 0xF5 = 0x82; freshness = 0xFFFF00 >> 8 =
    # 0x00FFFF (SyncCounter sends the low byte) = FF FF 00.
    theta = bytes.fromhex(GOLDEN[4][3])
    assert theta == bytes([0x80, 0x1F, 0x80, 0x00, 0x00, 0xE0, 0xFF, 0xFF])
    assert Crc8Autosar.calc(theta[1:] + bytes([0x82]) + bytes.fromhex("ff ff 00")) == 0x80
    assert Crc8Autosar.calc(theta[1:] + bytes([0x82]) + bytes.fromhex("00 ff ff")) == 0xAB
    # OPERATOR_AUTH (no CRC): Command 4 | Design 3 << 4 = 0x34; FreshnessLow 56 34 12; Mac LE.
    assert bytes.fromhex(GOLDEN[7][3]) == bytes([0x34, 0x56, 0x34, 0x12, 0xEF, 0xBE, 0xAD, 0xDE])
    # CTRL_STATUS: counter 3 | ACTIVE (2) << 4 | UDE2 (3) << 6 = 0xE3; FaultBits 0x1009 LE;
    # WarningBits 0x82; CycleCount 123456 = 0x01E240 LE.
    assert bytes.fromhex(GOLDEN[8][3])[1:] == bytes([0xE3, 0x09, 0x10, 0x82, 0x40, 0xE2, 0x01])
    # DRIVE_STATUS_PSI: counter 5 | state FAULT (2) << 4 = 0x25; faults 0x09; -65534/2 = -32767.
    assert bytes.fromhex(GOLDEN[11][3])[1:] == bytes([0x25, 0x09]) + (-32767).to_bytes(
        2, "little", signed=True)
    # IDENTITY_CTRL: counter 10; version 2 in byte 2; hash LE in bytes 3..6.
    assert bytes.fromhex(GOLDEN[14][3])[1:] == bytes([0x0A, 0x02, 0xEF, 0xCD, 0xAB, 0x89])


# --- round trips ---------------------------------------------------------------------


def _roundtrip(sample):
    enc = make_frame(sample, 0)
    assert enc.clamped == ()
    res = _decoder_at(_cycle_of(sample), message_name_of(sample)).decode(enc.message)
    assert isinstance(res, Decoded), res
    return res.sample


def finite(lo, hi):
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


CYCLES = st.integers(0, 2**24 - 1)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(list(Axis)), finite(-3.141594, 3.141594), finite(-26.2143, 26.2143),
       CYCLES, st.booleans(), st.booleans(), st.booleans())
def test_axis_feedback_roundtrip(axis, angle, rate, cycle, ev, de, df):
    got = _roundtrip(AxisFeedback(axis, angle, rate, cycle, ev, de, df))
    assert got.axis is axis and got.cycle == cycle
    assert (got.encoder_valid, got.drive_enabled, got.drive_fault) == (ev, de, df)
    assert abs(got.angle_rad - angle) <= 0.75e-6 + 1e-12
    assert abs(got.rate_rad_s - rate) <= 0.5e-4 + 1e-12


@settings(max_examples=100, deadline=None)
@given(CYCLES, st.tuples(*[finite(-65534, 65534)] * 3))
def test_torque_roundtrip(cycle, torque):
    got = _roundtrip(TorqueCommand(cycle, torque))
    assert got.cycle == cycle
    assert all(abs(a - b) <= 1.0 for a, b in zip(got.torque_nm, torque, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.tuples(*[finite(-3.2767, 3.2767)] * 3))
def test_vehicle_rates_roundtrip(pqr):
    got = _roundtrip(VehicleRates(*pqr))
    got_t = (got.p_rad_s, got.q_rad_s, got.r_rad_s)
    assert all(abs(a - b) <= 0.5e-4 + 1e-12 for a, b in zip(got_t, pqr, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(list(LifecycleState)), st.sampled_from(list(Design)),
       st.integers(0, 2**16 - 1), st.integers(0, 255), CYCLES)
def test_controller_status_roundtrip(state, design, faults, warnings, cycles):
    got = _roundtrip(ControllerStatus(state, design, faults, warnings, cycles))
    assert got == ControllerStatus(state, design, faults, warnings, cycles)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, len(COUNTER_GROUPS) - 1),
       st.tuples(*[st.integers(0, 2**16 - 1)] * 3))
def test_controller_counters_roundtrip(group, counts):
    assert _roundtrip(ControllerCounters(group, counts)) == ControllerCounters(group, counts)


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
@given(st.tuples(*[finite(-1.6383, 1.6383)] * 3))
def test_operator_setpoint_roundtrip(sp):
    got = _roundtrip(OperatorSetpoint(sp))
    assert all(abs(x - y) <= 0.5e-4 + 1e-12 for x, y in zip(got.setpoint_rad, sp, strict=True))


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(list(OperatorCommandKind)), st.sampled_from(list(Design)), CYCLES,
       st.integers(0, 2**32 - 1))
def test_operator_auth_roundtrip(command, design, fresh, mac):
    got = _roundtrip(OperatorAuth(command, design, fresh, mac))
    assert got == OperatorAuth(command, design, fresh, mac)
    assert type(got.command) is OperatorCommandKind and type(got.design) is Design


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(sorted(IDENTITY)), st.integers(0, 255), st.integers(0, 2),
       st.integers(0, 2**32 - 1))
def test_identity_roundtrip(node, version, profile, wire_hash):
    sample = Identity(node, version, profile, wire_hash)
    assert _roundtrip(sample) == sample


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
    (lambda v: OperatorSetpoint((0.0, v, 0.0)), "SetpointPsi", 1.6383, 1e-4,
     lambda s: s.setpoint_rad[1]),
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
        res = _decoder_at(0).decode(enc.message)
        assert isinstance(res, Decoded)
        assert get(res.sample) == pytest.approx(v, abs=1e-9)


@pytest.mark.parametrize(("make", "signal", "vmax", "lsb", "get"), LIMITS, ids=LIMIT_IDS)
def test_one_lsb_beyond_is_clamped_and_reported(make, signal, vmax, lsb, get):
    for v, limit in ((vmax + lsb, vmax), (-vmax - lsb, -vmax), (1e9, vmax), (-1e9, -vmax)):
        enc = make_frame(make(v), 0)
        assert enc.clamped == (signal,)
        assert enc.message.data == make_frame(make(limit), 0).message.data
        res = _decoder_at(0).decode(enc.message)
        assert isinstance(res, Decoded)
        assert get(res.sample) == pytest.approx(limit, abs=1e-9)


@pytest.mark.parametrize(("make", "signal", "vmax", "lsb", "get"), LIMITS, ids=LIMIT_IDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_raises_naming_message_and_signal(make, signal, vmax, lsb, get, bad):
    sample = make(bad)
    with pytest.raises(CodecError) as info:
        make_frame(sample, 0)
    assert signal in str(info.value)
    assert message_name_of(sample) in str(info.value)


def test_clamping_one_signal_leaves_neighbours_intact():
    enc = make_frame(AxisFeedback(Axis.PHI, 1e3, -1e3, 0x5432AB, True, False, True), 0)
    assert enc.clamped == ("Angle", "Rate")
    res = _decoder_at(0x5432AB).decode(enc.message)
    assert isinstance(res, Decoded)
    s = res.sample
    assert (s.cycle, s.encoder_valid, s.drive_enabled, s.drive_fault) == (
        0x5432AB, True, False, True)
    assert s.angle_rad == pytest.approx(3.141594) and s.rate_rad_s == pytest.approx(-26.2143)


def test_counters_wrap_modulo_field_width():
    s = Decoder().decode(make_frame(ControllerStatus(
        LifecycleState.READY, Design.PD, 0, 0, 2**24 + 5), 0).message).sample
    assert s.cycle_count == 5
    c = Decoder().decode(make_frame(ControllerCounters(1, (2**16 + 7, 2**17, -1)),
                                    0).message).sample
    assert c.counts == (7, 0, 0xFFFF)
    a = Decoder().decode(make_frame(OperatorAuth(OperatorCommandKind.ARM, Design.PD, 2**24 + 9,
                                                 0), 0).message).sample
    assert a.freshness_low == 9
    assert make_frame(Sync(256), 0).message.data == b"\x00"
    assert make_frame(Sync(-1), 0).message.data == b"\xff"
    # AXIS_FB: SyncCounter = k mod 256 on the wire, k in full in the CRC
    msg = make_frame(AxisFeedback(Axis.PHI, 0.0, 0.0, 300, True, True, False), 0).message
    assert (int.from_bytes(msg.data, "little") >> 15) & 0xFF == 300 % 256
    assert _decoder_at(300).decode(msg).sample.cycle == 300
    # a cycle beyond 2**24 is the same frame as its value mod 2**24
    big = make_frame(TorqueCommand(2**24 + 0x37, (0.0, 0.0, 0.0)), 0).message
    assert big.data == make_frame(TorqueCommand(0x37, (0.0, 0.0, 0.0)), 0).message.data


@pytest.mark.parametrize("sample", [
    ControllerStatus(LifecycleState.READY, Design.PD, 2**16, 0, 0),
    ControllerStatus(LifecycleState.READY, Design.PD, -1, 0, 0),
    ControllerStatus(LifecycleState.READY, Design.PD, 0, 256, 0),
    ControllerStatus(LifecycleState.READY, 4, 0, 0, 0),  # type: ignore[arg-type]
    ControllerCounters(len(COUNTER_GROUPS), (0, 0, 0)),
    ControllerCounters(0, (0, 0)),  # type: ignore[arg-type]
    DriveStatus(Axis.PHI, DriveState.ENABLED, -1, 0.0),
    DriveStatus(Axis.PHI, DriveState.ENABLED, 256, 0.0),
    DriveStatus(Axis.PHI, 7, 0, 0.0),  # type: ignore[arg-type]
    DriveStatus(5, DriveState.ENABLED, 0, 0.0),  # type: ignore[arg-type]
    OperatorSetpoint((0.0, 0.0)),  # type: ignore[arg-type]
    OperatorAuth(6, Design.PD, 0, 0),  # type: ignore[arg-type]
    OperatorAuth(OperatorCommandKind.ARM, 4, 0, 0),  # type: ignore[arg-type]
    OperatorAuth(OperatorCommandKind.ARM, Design.PD, 0, 2**32),
    OperatorAuth(OperatorCommandKind.ARM, Design.PD, 0, -1),
    Identity("EMU", 2, 0, 0),
    Identity("CTRL", 256, 0, 0),
    Identity("CTRL", 2, 0, 2**32),
    Identity("CTRL", 3, 3, 0),  # no profile 3
    TorqueCommand(0, (0.0, 0.0, 0.0), (False, False), False),  # type: ignore[arg-type]
    ControllerStatus2(StabilizationMode.RELATIVE, StabSource.NONE, 0, 0, RefFrame.SPACE_AT_ENGAGE,
                      0, 8, False, False),  # StopRequest is 3 bits
    ControllerCounters2(5, (0, 0, 0)),  # groups 6..8
    DriveSafety(Axis.PHI, 5, BrakeState.RELEASED, StopSource.NONE, 0, 0.0),
         # type: ignore[arg-type]
    FreshnessSync(1 << 24, 0, 0),
    Sync(1.5),  # type: ignore[arg-type]
    TorqueCommand(0, (0.0, "x", 0.0)),  # type: ignore[arg-type]
    TorqueCommand(1.5, (0.0, 0.0, 0.0)),  # type: ignore[arg-type]
    AxisFeedback(Axis.PHI, 0.0, 0.0, "k", True, True, False),  # type: ignore[arg-type]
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
    # TORQUE_CMD: cycle mod 16, whatever the history
    assert enc.encode(TorqueCommand(0x37, (0.0, 0.0, 0.0))).message.data[1] & 0x0F == 7
    assert enc.encode(TorqueCommand(0x37, (0.0, 0.0, 0.0))).message.data[1] & 0x0F == 7
    # AXIS_FB: its own alive counter, independent of the cycle it answers
    fb = [enc.encode(AxisFeedback(Axis.PSI, 0.0, 0.0, 99, True, True, False)).message.data[1]
          & 0x0F for _ in range(3)]
    assert fb == [0, 1, 2]
    # OPERATOR_AUTH has no alive counter: the same sample, the same frame
    auth = OperatorAuth(OperatorCommandKind.HEARTBEAT, Design.PD, 1, 2)
    assert enc.encode(auth).message.data == enc.encode(auth).message.data
    enc.reset_counters()
    assert enc.encode(VehicleRates(0.0, 0.0, 0.0)).message.data[1] & 0x0F == 0


def test_make_frame_is_pure():
    s = OperatorSetpoint((0.0, 0.0, 0.0))
    assert make_frame(s, 4).message.data == make_frame(s, 4).message.data
    assert make_frame(s, 4).message.data == make_frame(s, 20).message.data  # mod 16
    assert make_frame(s, 4).message.data != make_frame(s, 5).message.data


# --- decoder checks --------------------------------------------------------------------


def _frame(fid, data, **kw):
    return can.Message(arbitration_id=fid, data=bytes(data), is_extended_id=kw.pop("ext", False),
                       **kw)


def test_unknown_id_counted_not_raised():
    dec = Decoder()
    for fid in (0x000, 0x7FF, 0x101, 0x6FF):
        r = dec.decode(_frame(fid, b"\x01\x02"))
        assert isinstance(r, Rejection) and r.check is RejectReason.UNKNOWN_ID
        assert r.message_name is None and r.frame_id == fid
    assert dec.unknown_count == 4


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


def test_identity_wrong_dlc_rejected():
    good = make_frame(Identity("CTRL", 2, 0, 5), 0).message
    r = Decoder().decode(_frame(good.arbitration_id, bytes(good.data) + b"\x00"))
    assert isinstance(r, Rejection) and r.check is RejectReason.DLC and "expected 7" in r.detail


def _protected(name, raw_body: bytes, counter=0, cycle=0):
    """A frame with a valid E2E CRC (and the freshness of ``cycle`` for the Cycle24 messages)
    around hand-made signal bytes."""
    fresh = b""
    if has_cycle_freshness(name):
        low_bits = _independent_low_bits(_INDEPENDENT_DB.get_message_by_name(name))
        fresh = freshness_bytes(cycle, low_bits)
    return _frame(frame_id(name), e2e.protect(raw_body, counter, data_ids(name), fresh))


def test_range_rejections_with_valid_crc():
    # TORQUE_CMD torque raw -32768 (0x8000) is below the DBC minimum -65534 N.m
    r = _decoder_at(0).decode(_protected("TORQUE_CMD", bytes.fromhex("00 00 00 80 00 00 00 00")))
    assert isinstance(r, Rejection) and r.check is RejectReason.RANGE
    assert "TorquePhi" in r.detail and "-32768" in r.detail
    # OPERATOR_SETPOINT SetpointPhi raw -16384 (bits 17..31) below -1.6383 rad
    r = Decoder().decode(_protected("OPERATOR_SETPOINT", (0x4000 << 17).to_bytes(8, "little")))
    assert r.check is RejectReason.RANGE and "SetpointPhi" in r.detail
    # OPERATOR_AUTH (no CRC): Command 6 and Design 4 are not in their VAL_ tables
    r = Decoder().decode(_frame(0x181, bytes.fromhex("06 00 00 00 00 00 00 00")))
    assert r.check is RejectReason.RANGE and "Command" in r.detail
    r = Decoder().decode(_frame(0x181, bytes.fromhex("40 00 00 00 00 00 00 00")))
    assert r.check is RejectReason.RANGE and "Design" in r.detail
    # CTRL_COUNTERS CounterGroup 6 (bits 12..15): no such group
    r = Decoder().decode(_protected("CTRL_COUNTERS", bytes.fromhex("00 60 00 00 00 00 00 00")))
    assert r.check is RejectReason.RANGE and "CounterGroup" in r.detail
    # DRIVE_STATUS DriveState = 3
    r = Decoder().decode(_protected("DRIVE_STATUS_PSI", bytes.fromhex("00 30 00 00 00")))
    assert r.check is RejectReason.RANGE and "DriveState" in r.detail
    # AXIS_FB angle raw max (2097151) beyond +3.141594 (cycle 0x20000: SyncCounter 0)
    r = _decoder_at(0x20000).decode(
        _protected("AXIS_FB_THETA", (2097151 << 23).to_bytes(8, "little"), cycle=0x20000))
    assert r.check is RejectReason.RANGE and "Angle" in r.detail


def test_range_rejected_frame_consumes_counter():
    dec = _decoder_at(4)
    bad = _protected("TORQUE_CMD", bytes.fromhex("00 00 00 80 00 00 00 00"), counter=4, cycle=4)
    assert dec.decode(bad).check is RejectReason.RANGE
    dec.cycle = 5
    ok = dec.decode(make_frame(TorqueCommand(5, (0.0, 0.0, 0.0)), 0).message)
    assert isinstance(ok, Decoded) and ok.counter_gap == 0 and ok.sample.cycle == 5


def test_unprotected_sync_accepts_any_byte():
    dec = Decoder()
    got = [dec.decode(_frame(0x080, bytes([v]))) for v in range(256)]
    assert [g.sample.counter for g in got] == list(range(256))


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8), st.booleans(), CYCLES)
def test_decoder_never_raises_on_any_bytes(fid, data, ext, cycle):
    dec = _decoder_at(cycle)
    fid = fid if not ext else fid | 0x1000000
    r = dec.decode(can.Message(arbitration_id=fid, data=data, is_extended_id=ext))
    assert isinstance(r, (Decoded, Rejection))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(IDS.values())), st.binary(min_size=0, max_size=8),
       st.integers(-(2**25), 2**25))
def test_decoder_never_raises_on_known_ids(fid, data, cycle):
    r = Decoder().decode(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
    assert isinstance(r, (Decoded, Rejection))
    r = _decoder_at(cycle).decode(can.Message(arbitration_id=fid, data=data,
                                              is_extended_id=False))
    assert isinstance(r, (Decoded, Rejection))


def test_fault_flags():
    """Names and values as the brief's wire contract v2 lists them (the DBC comments are
    checked against the same enums in test_wire_v2)."""
    assert {f.name: int(f) for f in ControllerFault} == {
        "FEEDBACK_TIMEOUT": 1 << 0, "FEEDBACK_IMPLAUSIBLE": 1 << 1, "NONFINITE_INPUT": 1 << 2,
        "OVERRUN": 1 << 3, "FEEDBACK_FROZEN": 1 << 4, "INTERNAL_ERROR": 1 << 5,
        "DRIVE_FAULT": 1 << 6, "ESTIMATOR_UNHEALTHY": 1 << 7, "TRAVEL_LIMIT": 1 << 8,
        "FOLLOWING_ERROR": 1 << 9, "INTRUSION": 1 << 10, "PROTOCOL_MISMATCH": 1 << 11,
        "CONFIG": 1 << 12, "SENSOR": 1 << 13, "COMMS": 1 << 14, "SAFE_STOP": 1 << 15}
    assert {f.name: int(f) for f in ControllerWarning} == {
        "FEEDBACK_REJECTED": 1 << 0, "TORQUE_SATURATED": 1 << 1, "IMU_TIMEOUT": 1 << 2,
        "OPERATOR_LOST": 1 << 3, "AUTH_REJECTED": 1 << 4, "SETPOINT_LIMITED": 1 << 5,
        "DEADLINE_MISSED": 1 << 6, "SAMPLE_HELD": 1 << 7}
    assert {f.name: int(f) for f in DriveFault} == {
        "WATCHDOG": 1 << 0, "LATE_COMMAND": 1 << 1, "OVER_TORQUE": 1 << 2, "ENCODER": 1 << 3,
        "OVER_SPEED": 1 << 4, "COMMAND_REJECTED": 1 << 5, "DOUBLE_COMMAND": 1 << 6,
        "PROTOCOL_MISMATCH": 1 << 7}
    assert {f.name: int(f) for f in FaultBits2} == {
        "GYRO_LOST": 1 << 0, "GYRO_STUCK": 1 << 1, "GYRO_SATURATED": 1 << 2, "GYRO_NOISY": 1 << 3,
        "CASE_IMU_LOST": 1 << 4, "CROSS_CHECK": 1 << 5, "GYRO_BIT": 1 << 6,
        "DUPLICATE_FRAME": 1 << 7, "MAC_FAILURE": 1 << 8, "FRESHNESS": 1 << 9,
        "SAFE_STOP_FAILED": 1 << 10, "BRAKE_FAULT": 1 << 11}
    assert {f.name: int(f) for f in WarningBits2} == {
        "GYRO_REJECTED": 1 << 0, "GYRO_HELD": 1 << 1, "CASE_IMU_REJECTED": 1 << 2,
        "REPLAY_REJECTED": 1 << 3, "SETPOINT_KIND_REJECTED": 1 << 4, "INPUT_LATE": 1 << 5,
        "STOP_REQUESTED": 1 << 6, "FALLBACK": 1 << 7}
    assert {f.name: int(f) for f in DriveFault2} == {
        "SS1_TIMEOUT": 1 << 0, "BRAKE": 1 << 1, "STO_CIRCUIT": 1 << 2, "MAC_FAILURE": 1 << 3,
        "FRESHNESS": 1 << 4, "DUPLICATE_FRAME": 1 << 5}
    assert len(ControllerFault) == 16 and len(ControllerWarning) == 8 and len(DriveFault) == 8


def test_fault_summary_bits():
    """CTRL_STATUS bits 13..15 summarize FaultBits2's groups 0x007F, 0x0380, 0x0C00."""
    from controller.wire.samples import fault_summary

    assert fault_summary(0) == ControllerFault(0)
    for bit in range(12):
        want = (ControllerFault.SENSOR if bit < 7 else ControllerFault.COMMS if bit < 10
                else ControllerFault.SAFE_STOP)
        assert fault_summary(1 << bit) == want, bit
    assert fault_summary(0xF000) == ControllerFault(0)  # reserved bits summarize nothing
    assert fault_summary(0x0FFF) == (ControllerFault.SENSOR | ControllerFault.COMMS
                                     | ControllerFault.SAFE_STOP)
    assert int(Design.UDE2) == 3


def test_database_loaded_once():
    assert load_database() is load_database()
    assert DBC_PATH.name == "gimbal.dbc" and DBC_PATH.exists()
