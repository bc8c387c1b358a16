"""How each sample class maps onto its DBC message(s): one table (:data:`BINDINGS`), read
in both directions by the generic codec (:mod:`controller.wire.codec`) and by the source
generator of the compiled one (:mod:`controller.wire.codegen`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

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
)
from controller.errors import CodecError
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
    Sample,
    Sync,
    TorqueCommand,
    TorqueCommandFd,
    TruthAngles,
    TruthDisturbance,
    UdeTelemetry,
    VehicleRates,
)
from controller.wire.specs import (
    AXIS_FB,
    AXIS_FD,
    CASE_RATES,
    CASE_RATES_FD,
    CTRL_COUNTERS,
    CTRL_COUNTERS2,
    CTRL_STATUS,
    CTRL_STATUS2,
    DRIVE_SAFETY,
    DRIVE_STATUS,
    FRESHNESS_SYNC,
    IDENTITY,
    MAC_SIGNAL,
    OPERATOR_AUTH,
    OPERATOR_SETPOINT,
    PLATFORM_RATES,
    PLATFORM_RATES_FD,
    POINTING_SETPOINT,
    SYNC,
    TORQUE_CMD,
    TORQUE_CMD_FD,
    TRUTH_ANGLES,
    TRUTH_DISTURBANCE,
    UDE_TELEMETRY,
    VEHICLE_RATES,
)

_AXIS_SUFFIX = ("Phi", "Psi", "Theta")

# A field to encode: (kind, value) with kind in
#   "phys"  physical float, clamped into [min, max]
#   "wrap"  integer counter, wraps modulo 2**length
#   "bool"  flag
#   "int"   integer that must lie within the signal's raw range (bitmask, enum)
Field = tuple[str, Any]


def _triple(values: Any, message: str, what: str) -> tuple[Any, Any, Any]:
    try:
        a, b, c = values
    except (TypeError, ValueError):
        raise CodecError(f"{message}.{what}: expected 3 values (phi, psi, theta), "
                         f"got {values!r}") from None
    return a, b, c


@dataclass(frozen=True, slots=True)
class Bind:
    """One signal of a sample class: the DBC signal, its :data:`Field` kind, the sample
    attribute it comes from (``index``: its place in a (phi, psi, theta) triple attribute)
    and, for an enumerated "int" signal, the enum it decodes to."""

    signal: str
    kind: str
    attr: str
    index: int | None = None
    enum: type[Enum] | None = None


@dataclass(frozen=True, slots=True)
class Binding:
    """How one sample class maps onto its message(s), in both directions (the one table of
    it: the generic :func:`sample_fields` / :func:`controller.wire.codec._build` and the
    compiled per-message functions are read from it).

    ``select`` names the attribute that chooses the message (``messages`` by its value,
    converted by ``key`` first; error text prefixed ``family``), or is None for a single
    message (``messages = {None: name}``).  A decoded sample's ``select`` attribute is the
    key of its message and its ``cycle``, for a Cycle24 message, the rebuilt k.

    ``view``: a sample class whose fields are some of ``sample``'s, of the same meaning
    (AXIS_FD's AxisFeedback: what the controller reads of it).  A receiver that reads only
    those decodes the frame straight into it (the same checks: a
    :class:`~controller.wire.codec.Decoder` made with ``views``).
    """

    sample: type
    binds: tuple[Bind, ...]
    messages: Mapping[Any, str]
    select: str | None = None
    key: Any = None  # e.g. Axis: the select value's conversion
    family: str = ""
    view: type | None = None

    def __post_init__(self) -> None:
        if self.view is not None and not set(self.view.__dataclass_fields__) <= set(
                self.sample.__dataclass_fields__):
            raise CodecError(f"{self.view.__name__} is no view of {self.sample.__name__}: "
                             "its fields must be some of the sample's")


def _triple_binds(prefix: str, kind: str, attr: str) -> tuple[Bind, ...]:
    return tuple(Bind(prefix + s, kind, attr, i) for i, s in enumerate(_AXIS_SUFFIX))


_STOP_BINDS = (*_triple_binds("StopReq", "bool", "stop_request"),
               Bind("StopImmediate", "bool", "stop_immediate"))
_MAC_BIND = Bind(MAC_SIGNAL, "int", "mac")
_AXIS_FB_BINDS = (
    Bind("Angle", "phys", "angle_rad"),
    Bind("Rate", "phys", "rate_rad_s"),
    Bind("SyncCounter", "wrap", "cycle"),
    Bind("EncoderValid", "bool", "encoder_valid"),
    Bind("DriveEnabled", "bool", "drive_enabled"),
    Bind("DriveFault", "bool", "drive_fault"),
)
_SAFETY_BINDS = (
    Bind("SafeState", "int", "safe_state", enum=SafeState),
    Bind("BrakeState", "int", "brake_state", enum=BrakeState),
    Bind("StopSource", "int", "stop_source", enum=StopSource),
)


def _rate_binds(flag: str, suffixes: str) -> tuple[Bind, ...]:
    """A delta-angle frame's signals (PLATFORM_RATES: Gyro*, XYZ; CASE_RATES: Imu*, PQR);
    its ``cycle`` is its alive counter and implicit freshness, as TORQUE_CMD's."""
    return (*(Bind(f"DeltaAngle{s}", "phys", "delta_angle_rad", i)
              for i, s in enumerate(suffixes)),
            Bind(f"{flag}Valid", "bool", "valid"), Bind(f"{flag}Saturated", "bool", "saturated"),
            Bind(f"{flag}BitFail", "bool", "bit_fail"), Bind(f"{flag}Restart", "bool", "restart"))

BINDINGS: tuple[Binding, ...] = (
    Binding(Sync, (Bind("SyncCounter", "wrap", "counter"),), {None: SYNC}),
    Binding(TorqueCommand, (*_triple_binds("Torque", "phys", "torque_nm"), *_STOP_BINDS),
            {None: TORQUE_CMD}),
    Binding(AxisFeedback, _AXIS_FB_BINDS, AXIS_FB, "axis", Axis, "AXIS_FB"),
    Binding(VehicleRates, (
        Bind("RateP", "phys", "p_rad_s"),
        Bind("RateQ", "phys", "q_rad_s"),
        Bind("RateR", "phys", "r_rad_s"),
    ), {None: VEHICLE_RATES}),
    Binding(ControllerStatus, (
        Bind("LifecycleState", "int", "state", enum=LifecycleState),
        Bind("ActiveDesign", "int", "design", enum=Design),
        Bind("FaultBits", "int", "fault_bits"),
        Bind("WarningBits", "int", "warning_bits"),
        Bind("CycleCount", "wrap", "cycle_count"),
    ), {None: CTRL_STATUS}),
    Binding(ControllerCounters, (
        Bind("CounterGroup", "int", "group"),
        *(Bind(f"Count{i}", "wrap", "counts", i) for i in range(3)),
    ), {None: CTRL_COUNTERS}),
    Binding(DriveStatus, (
        Bind("DriveState", "int", "state", enum=DriveState),
        Bind("FaultBits", "int", "fault_bits"),
        Bind("AppliedTorque", "phys", "applied_torque_nm"),
    ), DRIVE_STATUS, "axis", Axis, "DRIVE_STATUS"),
    Binding(UdeTelemetry, _triple_binds("DHat", "phys", "d_hat_rad_s2"), {None: UDE_TELEMETRY}),
    Binding(OperatorSetpoint, _triple_binds("Setpoint", "phys", "setpoint_rad"),
             {None: OPERATOR_SETPOINT}),
    Binding(OperatorAuth, (
        Bind("Command", "int", "command", enum=OperatorCommandKind),
        Bind("Design", "int", "design", enum=Design),
        Bind("FreshnessLow", "wrap", "freshness_low"),
        Bind("Mac", "int", "mac"),
    ), {None: OPERATOR_AUTH}),
    Binding(Identity, (
        Bind("ProtocolVersion", "int", "protocol_version"),
        Bind("WireProfile", "int", "wire_profile"),
        Bind("WireHash", "int", "wire_hash"),
    ), IDENTITY, "node", None, "IDENTITY"),
    Binding(TruthAngles, _triple_binds("TrueAngle", "phys", "angle_rad"), {None: TRUTH_ANGLES}),
    Binding(TruthDisturbance, _triple_binds("TrueDist", "phys", "disturbance_rad_s2"),
             {None: TRUTH_DISTURBANCE}),
    # wire v3
    Binding(TorqueCommandFd, (*_triple_binds("Torque", "phys", "torque_nm"), *_STOP_BINDS,
                              _MAC_BIND), {None: TORQUE_CMD_FD}),
    Binding(PlatformRates, _rate_binds("Gyro", "XYZ"), {None: PLATFORM_RATES}),
    Binding(PlatformRatesFd, (*_rate_binds("Gyro", "XYZ"), _MAC_BIND),
            {None: PLATFORM_RATES_FD}),
    Binding(CaseRates, _rate_binds("Imu", "PQR"), {None: CASE_RATES}),
    Binding(CaseRatesFd, (*_rate_binds("Imu", "PQR"), _MAC_BIND), {None: CASE_RATES_FD}),
    Binding(AxisFeedbackFd, (
        *_AXIS_FB_BINDS, *_SAFETY_BINDS,
        Bind("AppliedTorque", "phys", "applied_torque_nm"),
        Bind("DriveFaultBits", "int", "drive_fault_bits"),
        _MAC_BIND,
    ), AXIS_FD, "axis", Axis, "AXIS_FD", view=AxisFeedback),
    Binding(PointingSetpoint, (
        Bind("RefFrame", "int", "ref_frame", enum=RefFrame),
        Bind("PointYaw", "phys", "yaw_rad"),
        Bind("PointPitch", "phys", "pitch_rad"),
        Bind("PointRoll", "phys", "roll_rad"),
    ), {None: POINTING_SETPOINT}),
    Binding(ControllerStatus2, (
        Bind("StabMode", "int", "mode", enum=StabilizationMode),
        Bind("StabSource", "int", "source", enum=StabSource),
        Bind("FaultBits2", "int", "fault_bits2"),
        Bind("WarningBits2", "int", "warning_bits2"),
        Bind("RefFrame", "int", "ref_frame", enum=RefFrame),
        Bind("WireProfile", "int", "wire_profile"),
        Bind("StopRequest", "int", "stop_request"),
        Bind("StopImmediate", "bool", "stop_immediate"),
        Bind("EngageWait", "bool", "engage_wait"),
    ), {None: CTRL_STATUS2}),
    Binding(ControllerCounters2, (
        Bind("CounterGroup", "int", "group"),
        *(Bind(f"Count{i}", "wrap", "counts", i) for i in range(3)),
    ), {None: CTRL_COUNTERS2}),
    Binding(DriveSafety, (
        *_SAFETY_BINDS,
        Bind("FaultBits2", "int", "fault_bits2"),
        Bind("Ss1Remaining", "phys", "ss1_remaining_s"),
    ), DRIVE_SAFETY, "axis", Axis, "DRIVE_SAFETY"),
    Binding(FreshnessSync, (
        Bind("ResetCounter", "int", "reset_counter"),
        Bind("CycleNumber", "int", "cycle_number"),
        _MAC_BIND,
    ), {None: FRESHNESS_SYNC}),
)
_BINDING_OF_TYPE: Mapping[type, Binding] = {b.sample: b for b in BINDINGS}
# message name -> (binding, the value of its select attribute)
BINDING_OF_MESSAGE: Mapping[str, tuple[Binding, Any]] = {
    name: (b, key) for b in BINDINGS for key, name in b.messages.items()
}


def _binding(sample: Sample) -> Binding:
    b = _BINDING_OF_TYPE.get(type(sample))
    if b is not None:
        return b
    for b in BINDINGS:  # an instance of a subclass of a sample class
        if isinstance(sample, b.sample):
            return b
    raise CodecError(f"not a codec sample: {type(sample).__name__}")


def _message_of(b: Binding, sample: Sample) -> str:
    if b.select is None:
        return b.messages[None]
    value = getattr(sample, b.select)
    try:
        return b.messages[b.key(value) if b.key is not None else value]
    except (ValueError, KeyError):
        raise CodecError(f"{b.family}: unknown {b.select} {value!r}") from None


def sample_fields(sample: Sample) -> tuple[str, dict[str, Field]]:
    """Message name and signal fields for one sample (no E2E signals)."""
    b = _binding(sample)
    name = _message_of(b, sample)
    triples: dict[str, tuple[Any, Any, Any]] = {}
    fields: dict[str, Field] = {}
    for bind in b.binds:
        if bind.index is None:
            fields[bind.signal] = (bind.kind, getattr(sample, bind.attr))
            continue
        if bind.attr not in triples:
            triples[bind.attr] = _triple(getattr(sample, bind.attr), name, bind.attr)
        fields[bind.signal] = (bind.kind, triples[bind.attr][bind.index])
    return name, fields


def message_name_of(sample: Sample) -> str:
    """DBC message name a sample encodes to (``CodecError`` if not a sample)."""
    return sample_fields(sample)[0]
