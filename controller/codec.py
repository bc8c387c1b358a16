"""Typed samples <-> ``can.Message`` for the gimbal bus, driven by ``dbc/gimbal.dbc``.

The DBC is the wire contract (IDs, layout, scaling, ranges, cycle times, E2E data IDs);
this module holds no frame ID, bit position or scale of its own.  It is loaded once
(:func:`load_database`, cantools ``strict=True``).

Resolution and range of every signal (all little-endian/Intel; E2E-protected messages
carry the AUTOSAR profile-2 CRC in byte 0 and the 4-bit alive counter in bits 8..11):

=================  ==========  ====  ==========  ==========================  =======
message            signal      bits  LSB         range                       unit
=================  ==========  ====  ==========  ==========================  =======
SYNC               SyncCounter   8   1           0 .. 255 (wraps)            --
TORQUE_CMD         Torque*      16   2           +/-65534                    N.m
AXIS_FB_*          Angle        22   1.5e-6      +/-3.141594 (covers pi)     rad
AXIS_FB_*          Rate         19   1e-4        +/-26.2143                  rad/s
AXIS_FB_*          SyncCounter   8   1           0 .. 255                    --
AXIS_FB_*          3 flags       1   --          EncoderValid/DriveEnabled/  --
                                                 DriveFault
VEHICLE_RATES      RateP/Q/R    16   1e-4        +/-3.2767                   rad/s
OPERATOR_CMD       Setpoint*    15   1e-4        +/-1.6383                   rad
OPERATOR_CMD       Design        2   --          PD / FL / UDE               --
OPERATOR_CMD       3 flags       1   --          Arm / Disarm / ClearFaults  --
CTRL_STATUS        CycleCount   24   1           0 .. 2**24-1 (wraps)        --
CTRL_STATUS        OverrunCount 16   1           0 .. 2**16-1 (wraps)        --
CTRL_STATUS        FaultBits     8   bitmask     :class:`ControllerFault`    --
CTRL_STATUS        state/design  2   --          LifecycleState / Design     --
DRIVE_STATUS_*     AppliedTorq. 16   2           +/-65534                    N.m
DRIVE_STATUS_*     FaultBits     8   bitmask     :class:`DriveFault`         --
DRIVE_STATUS_*     DriveState    2   --          DriveState                  --
UDE_TELEMETRY      DHat*        16   0.01        +/-327.67                   rad/s^2
TRUTH_ANGLES       TrueAngle*   21   3e-6        +/-3.141594                 rad
TRUTH_DISTURBANCE  TrueDist*    16   0.01        +/-327.67                   rad/s^2
=================  ==========  ====  ==========  ==========================  =======

SYNC, TRUTH_ANGLES and TRUTH_DISTURBANCE are not E2E protected (CAN CRC-15 only); the two
TRUTH frames are EMULATION ONLY (IDs 0x700-0x77F).  The truth state is two frames, hence
two sample classes :class:`TruthAngles` and :class:`TruthDisturbance`.

Encoding: physical values outside the DBC ``[minimum, maximum]`` are clamped to the limit
(the raw value that encodes to it) and reported in :attr:`Encoded.clamped`; NaN/inf raise
:class:`~controller.errors.CodecError`.  Counters (SYNC counter, cycle and overrun counts)
wrap modulo their field width; the TORQUE_CMD alive counter is the cycle counter mod 16.
Encoding and decoding go through raw integers, so there is no float comparison at the
range limit (cantools issue #370); every raw value is range-checked or clamped here before
it is packed, so no out-of-range raw value that would corrupt neighbouring signals (issue
#786) can occur.  The packing itself is :mod:`controller.wire_compiled`, compiled from the
same cantools objects at load (the same bytes as cantools ``encode(..., scaling=False,
strict=False)``, several times faster).
"""

from __future__ import annotations

import math
import operator
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum, IntFlag
from functools import lru_cache
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

from controller import e2e, wire_compiled
from controller.enums import Axis, Design, DriveState, LifecycleState
from controller.errors import CodecError

DBC_PATH = Path(__file__).resolve().parents[1] / "dbc" / "gimbal.dbc"

# --- message names (the only identifiers used outside the DBC; IDs come from frame_id) ---
SYNC = "SYNC"
TORQUE_CMD = "TORQUE_CMD"
AXIS_FB_PHI = "AXIS_FB_PHI"
AXIS_FB_PSI = "AXIS_FB_PSI"
AXIS_FB_THETA = "AXIS_FB_THETA"
VEHICLE_RATES = "VEHICLE_RATES"
OPERATOR_CMD = "OPERATOR_CMD"
CTRL_STATUS = "CTRL_STATUS"
DRIVE_STATUS_PHI = "DRIVE_STATUS_PHI"
DRIVE_STATUS_PSI = "DRIVE_STATUS_PSI"
DRIVE_STATUS_THETA = "DRIVE_STATUS_THETA"
UDE_TELEMETRY = "UDE_TELEMETRY"
TRUTH_ANGLES = "TRUTH_ANGLES"
TRUTH_DISTURBANCE = "TRUTH_DISTURBANCE"

AXIS_FB: Mapping[Axis, str] = {
    Axis.PHI: AXIS_FB_PHI,
    Axis.PSI: AXIS_FB_PSI,
    Axis.THETA: AXIS_FB_THETA,
}
DRIVE_STATUS: Mapping[Axis, str] = {
    Axis.PHI: DRIVE_STATUS_PHI,
    Axis.PSI: DRIVE_STATUS_PSI,
    Axis.THETA: DRIVE_STATUS_THETA,
}
MESSAGE_NAMES: tuple[str, ...] = (
    SYNC, TORQUE_CMD, AXIS_FB_PHI, AXIS_FB_PSI, AXIS_FB_THETA, VEHICLE_RATES, OPERATOR_CMD,
    CTRL_STATUS, DRIVE_STATUS_PHI, DRIVE_STATUS_PSI, DRIVE_STATUS_THETA, UDE_TELEMETRY,
    TRUTH_ANGLES, TRUTH_DISTURBANCE,
)

_CRC = "CRC"
_COUNTER = "AliveCounter"
_AXIS_SUFFIX = ("Phi", "Psi", "Theta")


@lru_cache(maxsize=1)
def load_database() -> Database:
    """The parsed ``dbc/gimbal.dbc`` (cantools, strict), loaded once per process."""
    db = cantools.database.load_file(str(DBC_PATH), database_format="dbc", strict=True)
    assert isinstance(db, Database)
    return db


def frame_id(name: str) -> int:
    """11-bit CAN ID of message ``name``, read from the DBC (``KeyError`` if unknown)."""
    return int(load_database().get_message_by_name(name).frame_id)


def frame_ids_sent_by(*nodes: str) -> frozenset[int]:
    """IDs of the messages whose DBC sender is one of `nodes` (e.g. "CTRL"): what a node
    transmits, so that it can drop the echoes of its own frames before decoding them."""
    db = load_database()
    unknown = set(nodes) - {node.name for node in db.nodes}
    if unknown:
        raise KeyError(f"not a node of the DBC: {sorted(unknown)}")
    return frozenset(
        int(m.frame_id) for m in db.messages if any(s in nodes for s in m.senders)
    )


# --------------------------------------------------------------------------- fault bits


def cycle_time_s(name: str) -> float:
    """The message's GenMsgCycleTime from the DBC, in seconds."""
    msg = load_database().get_message_by_name(name)
    if msg.cycle_time is None:
        raise KeyError(f"{name} has no GenMsgCycleTime")
    return msg.cycle_time / 1000.0


def every_cycles(name: str, period_s: float) -> int:
    """How many control cycles of `period_s` between two frames of `name` (>= 1)."""
    return max(1, round(cycle_time_s(name) / period_s))


class ControllerFault(IntFlag):
    """Latched controller fault bits (CTRL_STATUS.FaultBits)."""

    FEEDBACK_TIMEOUT = 0x01  # an AXIS_FB frame missing for the current cycle
    FEEDBACK_REJECTED = 0x02  # an AXIS_FB frame failed E2E / range / counter checks
    NONFINITE_INPUT = 0x04  # a NaN/inf reached the control law
    OVERRUN = 0x08  # a control cycle missed its deadline
    TORQUE_SATURATED = 0x10  # the torque command hit its limit
    INTERNAL_ERROR = 0x20  # an exception inside the cycle (e.g. in a law): zero torque
    DRIVE_FAULT = 0x40  # a drive reported DriveFault / FAULT state
    IMU_TIMEOUT = 0x80  # VEHICLE_RATES missing beyond its timeout


class DriveFault(IntFlag):
    """Latched drive fault bits (DRIVE_STATUS_*.FaultBits); bits 6..7 reserved."""

    WATCHDOG = 0x01  # no valid TORQUE_CMD within the watchdog timeout
    LATE_COMMAND = 0x02  # TORQUE_CMD arrived after its cycle's deadline
    OVER_TORQUE = 0x04  # commanded torque beyond the drive's limit
    ENCODER = 0x08  # encoder reading invalid
    OVER_SPEED = 0x10  # axis rate beyond the drive's limit
    COMMAND_REJECTED = 0x20  # TORQUE_CMD failed the E2E check


# --------------------------------------------------------------------------- samples


@dataclass(frozen=True, slots=True)
class Sync:
    """SYNC: control cycle counter 0..255 (wraps modulo 256 on encode)."""

    counter: int


@dataclass(frozen=True, slots=True)
class AxisFeedback:
    """AXIS_FB_<axis>: encoder angle (rad, [-pi, pi]), rate (rad/s), SYNC counter answered."""

    axis: Axis
    angle_rad: float
    rate_rad_s: float
    sync_counter: int
    encoder_valid: bool
    drive_enabled: bool
    drive_fault: bool


@dataclass(frozen=True, slots=True)
class TorqueCommand:
    """TORQUE_CMD: torques (N.m) for (phi, psi, theta).

    ``counter`` is the cycle counter 0..255 on encode; it goes on the wire modulo 16 as the
    E2E alive counter, so a decoded command carries the 0..15 value.
    """

    counter: int
    torque_nm: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class VehicleRates:
    """VEHICLE_RATES: vehicle body angular rates p, q, r (rad/s)."""

    p_rad_s: float
    q_rad_s: float
    r_rad_s: float


@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """CTRL_STATUS heartbeat.

    ``fault_bits`` is a :class:`ControllerFault` mask (8 bits); ``cycle_count`` wraps modulo
    2**24 and ``overrun_count`` modulo 2**16 on encode.
    """

    state: LifecycleState
    design: Design
    fault_bits: int
    cycle_count: int
    overrun_count: int


@dataclass(frozen=True, slots=True)
class DriveStatus:
    """DRIVE_STATUS_<axis>: drive state, :class:`DriveFault` mask, applied torque (N.m)."""

    axis: Axis
    state: DriveState
    fault_bits: int
    applied_torque_nm: float


@dataclass(frozen=True, slots=True)
class UdeTelemetry:
    """UDE_TELEMETRY: estimated lumped disturbance (rad/s^2) for (phi, psi, theta)."""

    d_hat_rad_s2: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class OperatorCommand:
    """OPERATOR_CMD: arm/disarm/clear requests, design selection, setpoints (rad, +/-1.6383)."""

    arm: bool
    disarm: bool
    clear_faults: bool
    design: Design
    setpoint_rad: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class TruthAngles:
    """TRUTH_ANGLES (EMULATION ONLY): true angles (rad) for (phi, psi, theta)."""

    angle_rad: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class TruthDisturbance:
    """TRUTH_DISTURBANCE (EMULATION ONLY): true disturbance (rad/s^2) for (phi, psi, theta)."""

    disturbance_rad_s2: tuple[float, float, float]


Sample = (
    Sync | AxisFeedback | TorqueCommand | VehicleRates | ControllerStatus | DriveStatus
    | UdeTelemetry | OperatorCommand | TruthAngles | TruthDisturbance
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


@dataclass(frozen=True, slots=True)
class Rejection:
    """A rejected frame: its ID, message name (None if unknown), the failed check, details."""

    frame_id: int
    message_name: str | None
    check: RejectReason
    detail: str


# --------------------------------------------------------------------------- message specs


@dataclass(frozen=True, slots=True)
class _SignalSpec:
    name: str
    scale: float
    offset: float
    minimum: float  # physical, from the DBC
    maximum: float
    raw_lo: int  # raw limits equivalent to [minimum, maximum] and within the bit width
    raw_hi: int
    length: int
    choices: frozenset[int] | None  # VAL_ table raw values, if any


@dataclass(frozen=True, slots=True)
class _MessageSpec:
    name: str
    frame_id: int
    dlc: int
    protected: bool
    data_ids: tuple[int, ...]
    signals: Mapping[str, _SignalSpec]
    dbc: DbcMessage
    wire: wire_compiled.MessageCodec  # raw <-> bytes, compiled from `dbc` at load


def _signal_spec(sig: Any) -> _SignalSpec:
    scale = sig.scale
    offset = sig.offset
    raw_lo, raw_hi = wire_compiled.raw_limits(sig)
    minimum = sig.minimum if sig.minimum is not None else raw_lo * scale + offset
    maximum = sig.maximum if sig.maximum is not None else raw_hi * scale + offset
    choices = frozenset(int(k) for k in sig.choices) if sig.choices else None
    return _SignalSpec(sig.name, scale, offset, float(minimum), float(maximum),
                       raw_lo, raw_hi, sig.length, choices)


def _attr_value(msg: DbcMessage, name: str) -> Any:
    """A message attribute's value (ENUM attributes resolved to their label)."""
    db = load_database()
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    if name in attrs:
        value = attrs[name].value
        definition = attrs[name].definition
    else:
        definition = db.dbc.attribute_definitions[name]
        value = definition.default_value
    if definition.type_name == "ENUM" and isinstance(value, int):
        return definition.choices[value]
    return value


@lru_cache(maxsize=1)
def _specs() -> Mapping[str, _MessageSpec]:
    specs: dict[str, _MessageSpec] = {}
    for msg in load_database().messages:
        protected = _attr_value(msg, e2e.E2E_PROFILE_ATTRIBUTE) == "Profile2"
        data_ids = (e2e.parse_data_ids(str(_attr_value(msg, e2e.E2E_DATA_IDS_ATTRIBUTE)))
                    if protected else ())
        specs[msg.name] = _MessageSpec(
            name=msg.name, frame_id=int(msg.frame_id), dlc=int(msg.length), protected=protected,
            data_ids=data_ids, signals={s.name: _signal_spec(s) for s in msg.signals}, dbc=msg,
            wire=wire_compiled.compile_message(msg))
    return specs


@lru_cache(maxsize=1)
def _specs_by_id() -> Mapping[int, _MessageSpec]:
    return {spec.frame_id: spec for spec in _specs().values()}


def data_ids(name: str) -> tuple[int, ...]:
    """The 16 E2E data IDs of message ``name`` from the DBC (empty if unprotected)."""
    return _specs()[name].data_ids


def is_protected(name: str) -> bool:
    """True if message ``name`` is AUTOSAR E2E profile-2 protected."""
    return _specs()[name].protected


# --------------------------------------------------------------------------- encoding

# A field to encode: (kind, value) with kind in
#   "phys"  physical float, clamped into [min, max]
#   "wrap"  integer counter, wraps modulo 2**length
#   "bool"  flag
#   "int"   integer that must lie within the signal's raw range (bitmask, enum)
_Field = tuple[str, Any]


def _as_int(value: Any, message: str, signal: str) -> int:
    try:
        return operator.index(value)
    except TypeError:
        raise CodecError(f"{message}.{signal}: expected an integer, got {value!r}") from None


def _triple(values: Any, message: str, what: str) -> tuple[Any, Any, Any]:
    try:
        a, b, c = values
    except (TypeError, ValueError):
        raise CodecError(f"{message}.{what}: expected 3 values (phi, psi, theta), "
                         f"got {values!r}") from None
    return a, b, c


def _axis(value: Any, message: str) -> Axis:
    try:
        return Axis(value)
    except ValueError:
        raise CodecError(f"{message}: unknown axis {value!r}") from None


def _fields(sample: Sample) -> tuple[str, dict[str, _Field]]:
    """Message name and signal fields for one sample (no E2E signals)."""
    if isinstance(sample, Sync):
        return SYNC, {"SyncCounter": ("wrap", sample.counter)}
    if isinstance(sample, TorqueCommand):
        t = _triple(sample.torque_nm, TORQUE_CMD, "torque_nm")
        return TORQUE_CMD, {f"Torque{s}": ("phys", v) for s, v in zip(_AXIS_SUFFIX, t, strict=True)}
    if isinstance(sample, AxisFeedback):
        name = AXIS_FB[_axis(sample.axis, "AXIS_FB")]
        return name, {
            "Angle": ("phys", sample.angle_rad),
            "Rate": ("phys", sample.rate_rad_s),
            "SyncCounter": ("wrap", sample.sync_counter),
            "EncoderValid": ("bool", sample.encoder_valid),
            "DriveEnabled": ("bool", sample.drive_enabled),
            "DriveFault": ("bool", sample.drive_fault),
        }
    if isinstance(sample, VehicleRates):
        return VEHICLE_RATES, {"RateP": ("phys", sample.p_rad_s), "RateQ": ("phys", sample.q_rad_s),
                               "RateR": ("phys", sample.r_rad_s)}
    if isinstance(sample, ControllerStatus):
        return CTRL_STATUS, {
            "LifecycleState": ("int", sample.state),
            "ActiveDesign": ("int", sample.design),
            "FaultBits": ("int", sample.fault_bits),
            "CycleCount": ("wrap", sample.cycle_count),
            "OverrunCount": ("wrap", sample.overrun_count),
        }
    if isinstance(sample, DriveStatus):
        name = DRIVE_STATUS[_axis(sample.axis, "DRIVE_STATUS")]
        return name, {
            "DriveState": ("int", sample.state),
            "FaultBits": ("int", sample.fault_bits),
            "AppliedTorque": ("phys", sample.applied_torque_nm),
        }
    if isinstance(sample, UdeTelemetry):
        d = _triple(sample.d_hat_rad_s2, UDE_TELEMETRY, "d_hat_rad_s2")
        return UDE_TELEMETRY, {f"DHat{s}": ("phys", v)
                               for s, v in zip(_AXIS_SUFFIX, d, strict=True)}
    if isinstance(sample, OperatorCommand):
        sp = _triple(sample.setpoint_rad, OPERATOR_CMD, "setpoint_rad")
        fields: dict[str, _Field] = {
            "Arm": ("bool", sample.arm),
            "Disarm": ("bool", sample.disarm),
            "ClearFaults": ("bool", sample.clear_faults),
            "Design": ("int", sample.design),
        }
        fields.update({f"Setpoint{s}": ("phys", v) for s, v in zip(_AXIS_SUFFIX, sp, strict=True)})
        return OPERATOR_CMD, fields
    if isinstance(sample, TruthAngles):
        a = _triple(sample.angle_rad, TRUTH_ANGLES, "angle_rad")
        return TRUTH_ANGLES, {f"TrueAngle{s}": ("phys", v)
                              for s, v in zip(_AXIS_SUFFIX, a, strict=True)}
    if isinstance(sample, TruthDisturbance):
        d = _triple(sample.disturbance_rad_s2, TRUTH_DISTURBANCE, "disturbance_rad_s2")
        return TRUTH_DISTURBANCE, {f"TrueDist{s}": ("phys", v)
                                   for s, v in zip(_AXIS_SUFFIX, d, strict=True)}
    raise CodecError(f"not a codec sample: {type(sample).__name__}")


def _raw(spec: _SignalSpec, kind: str, value: Any, message: str) -> tuple[int, bool]:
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
    for TORQUE_CMD, whose E2E counter is ``sample.counter % 16``, and for the unprotected
    SYNC/TRUTH_* messages.  ``timestamp_s`` (s) becomes ``can.Message.timestamp``.
    Raises :class:`CodecError` (naming message and signal) for NaN/inf or unrepresentable
    values.
    """
    name, fields = _fields(sample)
    return _frame(name, fields, sample, alive_counter, timestamp_s)


def _frame(name: str, fields: dict[str, _Field], sample: Sample, alive_counter: int,
           timestamp_s: float) -> Encoded:
    spec = _specs()[name]
    raw: dict[str, int] = {}
    clamped: list[str] = []
    for signal_name, (kind, value) in fields.items():
        r, was_clamped = _raw(spec.signals[signal_name], kind, value, name)
        raw[signal_name] = r
        if was_clamped:
            clamped.append(signal_name)
    if spec.protected:
        if isinstance(sample, TorqueCommand):
            counter = _as_int(sample.counter, name, "counter") % e2e.COUNTER_MODULUS
        else:
            counter = _as_int(alive_counter, name, _COUNTER) % e2e.COUNTER_MODULUS
        raw[_CRC] = 0
        raw[_COUNTER] = counter
    # every raw value was range-checked or clamped by _raw above (the compiled codec, like
    # cantools with strict=False, does not check)
    data = spec.wire.encode(raw)
    if spec.protected:
        data = e2e.protect(data, raw[_COUNTER], spec.data_ids)
    frame = can.Message(timestamp=float(timestamp_s), arbitration_id=spec.frame_id,
                        is_extended_id=False, is_fd=False, dlc=spec.dlc, data=data)
    return Encoded(frame, tuple(clamped))


def message_name_of(sample: Sample) -> str:
    """DBC message name a sample encodes to (``CodecError`` if not a sample)."""
    return _fields(sample)[0]


class Encoder:
    """Builds frames with deterministic per-message E2E alive counters.

    Each protected message's counter starts at 0 and advances by 1 (mod 16) per frame
    successfully built; TORQUE_CMD uses the cycle counter mod 16 instead.
    """

    def __init__(self) -> None:
        self._counters: dict[str, int] = {}
        _specs()  # the compiled codec is built here, not in a real-time node's first cycle

    def encode(self, sample: Sample, timestamp_s: float = 0.0) -> Encoded:
        """Build the next frame for ``sample`` (see :func:`make_frame`)."""
        name, fields = _fields(sample)
        counter = self._counters.get(name, 0)
        encoded = _frame(name, fields, sample, counter, timestamp_s)
        self._counters[name] = (counter + 1) % e2e.COUNTER_MODULUS
        return encoded

    def reset_counters(self) -> None:
        """Restart every alive counter at 0."""
        self._counters.clear()


# --------------------------------------------------------------------------- decoding


def _phys(spec: _SignalSpec, raw: int) -> float:
    return float(raw * spec.scale + spec.offset)


def _triple_phys(spec: _MessageSpec, raw: Mapping[str, int], prefix: str) -> tuple[float, ...]:
    return tuple(_phys(spec.signals[prefix + s], raw[prefix + s]) for s in _AXIS_SUFFIX)


def _build(spec: _MessageSpec, raw: Mapping[str, int]) -> Sample:
    """Sample from range-checked raw values."""
    n = spec.name
    s = spec.signals
    if n == SYNC:
        return Sync(raw["SyncCounter"])
    if n == TORQUE_CMD:
        t = _triple_phys(spec, raw, "Torque")
        return TorqueCommand(raw[_COUNTER], (t[0], t[1], t[2]))
    if n in (AXIS_FB_PHI, AXIS_FB_PSI, AXIS_FB_THETA):
        axis = next(a for a, m in AXIS_FB.items() if m == n)
        return AxisFeedback(axis, _phys(s["Angle"], raw["Angle"]), _phys(s["Rate"], raw["Rate"]),
                            raw["SyncCounter"], bool(raw["EncoderValid"]),
                            bool(raw["DriveEnabled"]), bool(raw["DriveFault"]))
    if n == VEHICLE_RATES:
        p, q, r = (_phys(s[k], raw[k]) for k in ("RateP", "RateQ", "RateR"))
        return VehicleRates(p, q, r)
    if n == CTRL_STATUS:
        return ControllerStatus(LifecycleState(raw["LifecycleState"]), Design(raw["ActiveDesign"]),
                                raw["FaultBits"], raw["CycleCount"], raw["OverrunCount"])
    if n in (DRIVE_STATUS_PHI, DRIVE_STATUS_PSI, DRIVE_STATUS_THETA):
        axis = next(a for a, m in DRIVE_STATUS.items() if m == n)
        return DriveStatus(axis, DriveState(raw["DriveState"]), raw["FaultBits"],
                           _phys(s["AppliedTorque"], raw["AppliedTorque"]))
    if n == UDE_TELEMETRY:
        d = _triple_phys(spec, raw, "DHat")
        return UdeTelemetry((d[0], d[1], d[2]))
    if n == OPERATOR_CMD:
        sp = _triple_phys(spec, raw, "Setpoint")
        return OperatorCommand(bool(raw["Arm"]), bool(raw["Disarm"]), bool(raw["ClearFaults"]),
                               Design(raw["Design"]), (sp[0], sp[1], sp[2]))
    if n == TRUTH_ANGLES:
        a = _triple_phys(spec, raw, "TrueAngle")
        return TruthAngles((a[0], a[1], a[2]))
    if n == TRUTH_DISTURBANCE:
        d = _triple_phys(spec, raw, "TrueDist")
        return TruthDisturbance((d[0], d[1], d[2]))
    raise KeyError(n)  # pragma: no cover - every DBC message is handled above


class Decoder:
    """Checks and decodes received frames; never raises on any frame content.

    Checks, in order: frame kind (remote/error, extended ID, FD), known ID, DLC, E2E CRC,
    alive-counter continuity per message (a repeated counter is rejected; a skip is
    accepted and reported as :attr:`Decoded.counter_gap`), then every signal's raw value
    against the DBC range and VAL_ table.  A frame that passes the CRC but fails the range
    check still consumes its counter.  The first frame of a message after construction or
    :meth:`reset_counters` is accepted with any counter.
    """

    def __init__(self) -> None:
        self._last_counter: dict[int, int] = {}
        _specs()  # the compiled codec is built here, not in a real-time node's first cycle
        self.unknown_count: int = 0
        self.rejection_counts: Counter[RejectReason] = Counter()

    def reset_counters(self) -> None:
        """Forget the last alive counter of every message (next frame starts afresh)."""
        self._last_counter.clear()

    def decode(self, msg: can.Message) -> Decoded | Rejection:
        """Decode one frame into :class:`Decoded` or explain its :class:`Rejection`."""
        result = self._decode(msg)
        if isinstance(result, Rejection):
            self.rejection_counts[result.check] += 1
            if result.check is RejectReason.UNKNOWN_ID:
                self.unknown_count += 1
        return result

    def _decode(self, msg: can.Message) -> Decoded | Rejection:
        fid = int(msg.arbitration_id)
        if msg.is_error_frame or msg.is_remote_frame:
            return Rejection(fid, None, RejectReason.REMOTE_OR_ERROR_FRAME,
                             "error frame" if msg.is_error_frame else "remote frame")
        if msg.is_extended_id:
            return Rejection(fid, None, RejectReason.EXTENDED_ID, f"extended ID 0x{fid:08X}")
        if msg.is_fd:
            return Rejection(fid, None, RejectReason.FD_FRAME, "CAN FD frame on a classical bus")
        spec = _specs_by_id().get(fid)
        if spec is None:
            return Rejection(fid, None, RejectReason.UNKNOWN_ID, f"unknown ID 0x{fid:03X}")
        data = bytes(msg.data) if msg.data is not None else b""
        if len(data) != spec.dlc or msg.dlc != spec.dlc:
            return Rejection(fid, spec.name, RejectReason.DLC,
                             f"DLC {msg.dlc} / {len(data)} data bytes, expected {spec.dlc}")
        gap = 0
        if spec.protected:
            chk = e2e.check(data, spec.data_ids)
            if chk.status is not e2e.E2EStatus.OK:
                return Rejection(fid, spec.name, RejectReason.CRC,
                                 f"CRC 0x{chk.received_crc:02X}, expected 0x{chk.expected_crc:02X} "
                                 f"for counter {chk.counter}")
            last = self._last_counter.get(fid)
            if last is not None:
                delta = e2e.counter_delta(last, chk.counter)
                if delta == 0:
                    return Rejection(fid, spec.name, RejectReason.COUNTER_REPEATED,
                                     f"counter {chk.counter} repeated")
                gap = delta - 1
            self._last_counter[fid] = chk.counter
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
        sample = _build(spec, raw)
        return Decoded(sample, float(msg.timestamp), gap)

