"""The typed samples of the gimbal bus: one frozen dataclass per message (family), and the
bit masks the status frames carry.

A sample holds physical values in SI units (``_rad``, ``_rad_s``, ``_nm``) and the integers
of its counters; :mod:`controller.wire.bindings` says which DBC signal each field is, the
resolution and range of every signal are in :mod:`controller.wire.specs`, and
:mod:`controller.wire.codec` turns samples into frames and back.  Nothing here reads the DBC.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag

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

# --------------------------------------------------------------------------- fault bits


class ControllerFault(IntFlag):
    """Latched controller fault bits (CTRL_STATUS.FaultBits, 16 bits): torque off or a
    controlled stop (see the README's reaction table); cleared only by CLEAR_FAULTS."""

    FEEDBACK_TIMEOUT = 0x0001  # AXIS_FB missing for more than max_hold_cycles
    FEEDBACK_IMPLAUSIBLE = 0x0002  # angle step vs rate, or rate vs acceleration limit
    NONFINITE_INPUT = 0x0004  # a NaN/inf reached the control law
    OVERRUN = 0x0008  # deadlines missed beyond the configured limit
    FEEDBACK_FROZEN = 0x0010  # angle and rate bit-identical for N cycles under torque
    INTERNAL_ERROR = 0x0020  # an exception inside the cycle (e.g. in a law): zero torque
    DRIVE_FAULT = 0x0040  # a drive disabled, faulted or absent while ACTIVE
    ESTIMATOR_UNHEALTHY = 0x0080  # |d_hat| or its rate beyond the plausible uncertainty
    TRAVEL_LIMIT = 0x0100  # an angle beyond its travel limit
    FOLLOWING_ERROR = 0x0200  # |setpoint - angle| beyond the following-error limit
    INTRUSION = 0x0400  # a frame with one of the controller's IDs it did not send
    PROTOCOL_MISMATCH = 0x0800  # a node's IDENTITY has another protocol version / wire hash
    CONFIG = 0x1000  # reserved: no run-time check latches it (checked before the bus opens)
    # summaries of CTRL_STATUS2.FaultBits2 (:func:`fault_summary`), for a console that reads
    # only CTRL_STATUS
    SENSOR = 0x2000  # FaultBits2 & FAULT2_SENSOR
    COMMS = 0x4000  # FaultBits2 & FAULT2_COMMS
    SAFE_STOP = 0x8000  # FaultBits2 & FAULT2_SAFE_STOP


class FaultBits2(IntFlag):
    """Latched controller fault bits, second word (CTRL_STATUS2.FaultBits2, 16 bits; bits
    12..15 reserved), summarized in :class:`ControllerFault` bits 13..15."""

    GYRO_LOST = 0x0001  # PLATFORM_RATES missing or invalid beyond the hold
    GYRO_STUCK = 0x0002  # bit-identical deltas while encoders + case IMU show motion
    GYRO_SATURATED = 0x0004  # the gyro's or the wire's range exceeded
    GYRO_NOISY = 0x0008  # cross-check residual beyond the data-sheet ARW bound
    CASE_IMU_LOST = 0x0010  # the case IMU lost where the indirect mode needs it
    CROSS_CHECK = 0x0020  # gyro vs encoders + case IMU disagree
    GYRO_BIT = 0x0040  # the gyro's built-in test failed
    DUPLICATE_FRAME = 0x0080  # two different frames of one ID and counter in one cycle
    MAC_FAILURE = 0x0100  # MAC failures beyond the limit (fd)
    FRESHNESS = 0x0200  # reset counter not persisted, or no FRESHNESS_SYNC (fd)
    SAFE_STOP_FAILED = 0x0400  # a drive not in its safe state within t_SS1 + margin
    BRAKE_FAULT = 0x0800  # a holding brake reported a fault


FAULT2_SENSOR = (FaultBits2.GYRO_LOST | FaultBits2.GYRO_STUCK | FaultBits2.GYRO_SATURATED
                 | FaultBits2.GYRO_NOISY | FaultBits2.CASE_IMU_LOST | FaultBits2.CROSS_CHECK
                 | FaultBits2.GYRO_BIT)
"""FaultBits2 & 0x007F: summarized as :attr:`ControllerFault.SENSOR`."""
FAULT2_COMMS = FaultBits2.DUPLICATE_FRAME | FaultBits2.MAC_FAILURE | FaultBits2.FRESHNESS
"""FaultBits2 & 0x0380: summarized as :attr:`ControllerFault.COMMS`."""
FAULT2_SAFE_STOP = FaultBits2.SAFE_STOP_FAILED | FaultBits2.BRAKE_FAULT
"""FaultBits2 & 0x0C00: summarized as :attr:`ControllerFault.SAFE_STOP`."""


def fault_summary(fault_bits2: int) -> ControllerFault:
    """CTRL_STATUS.FaultBits bits 13..15 for a CTRL_STATUS2.FaultBits2 word."""
    out = ControllerFault(0)
    for group, bit in ((FAULT2_SENSOR, ControllerFault.SENSOR),
                       (FAULT2_COMMS, ControllerFault.COMMS),
                       (FAULT2_SAFE_STOP, ControllerFault.SAFE_STOP)):
        if fault_bits2 & group:
            out |= bit
    return out


class WarningBits2(IntFlag):
    """Controller warning bits, second byte (CTRL_STATUS2.WarningBits2): never latching,
    set if the condition happened since the previous CTRL_STATUS2."""

    GYRO_REJECTED = 0x01  # a PLATFORM_RATES frame failed E2E / range / counter
    GYRO_HELD = 0x02  # a missing or rejected gyro sample replaced by the last good one
    CASE_IMU_REJECTED = 0x04  # a CASE_RATES frame failed E2E / range / counter
    REPLAY_REJECTED = 0x08  # a MAC'd frame's freshness not above the last accepted (fd)
    SETPOINT_KIND_REJECTED = 0x10  # a setpoint of the wrong kind for the mode, ignored
    INPUT_LATE = 0x20  # an awaited input after the input deadline (held one cycle)
    STOP_REQUESTED = 0x40  # a per-axis stop was requested
    FALLBACK = 0x80  # the inertial stabilization fell back (indirect or encoders)


class ControllerWarning(IntFlag):
    """Controller warning bits (CTRL_STATUS.WarningBits, 8 bits): never latching; a bit is
    set if its condition happened since the previous CTRL_STATUS (IMU_TIMEOUT: while the IMU
    is silent)."""

    FEEDBACK_REJECTED = 0x01  # an AXIS_FB frame failed E2E / range / counter / plausibility
    TORQUE_SATURATED = 0x02  # the torque command hit its limit
    IMU_TIMEOUT = 0x04  # VEHICLE_RATES missing beyond its timeout: zero vehicle rates used
    OPERATOR_LOST = 0x08  # no verified OPERATOR_AUTH within the heartbeat timeout: disarmed
    AUTH_REJECTED = 0x10  # an OPERATOR_AUTH failed its MAC or freshness
    SETPOINT_LIMITED = 0x20  # a setpoint was clamped to the envelope or rate limited
    DEADLINE_MISSED = 0x40  # a cycle woke a period or more late
    SAMPLE_HELD = 0x80  # a missing or rejected sample was replaced by the last good one


class DriveFault(IntFlag):
    """Latched drive fault bits (DRIVE_STATUS_*.FaultBits)."""

    WATCHDOG = 0x01  # no valid TORQUE_CMD within the watchdog timeout
    LATE_COMMAND = 0x02  # TORQUE_CMD arrived after its cycle's deadline
    OVER_TORQUE = 0x04  # commanded torque beyond the drive's limit
    ENCODER = 0x08  # encoder reading invalid
    OVER_SPEED = 0x10  # axis rate beyond the drive's limit
    COMMAND_REJECTED = 0x20  # TORQUE_CMD failed the E2E check
    DOUBLE_COMMAND = 0x40  # two different TORQUE_CMD for one cycle (another sender)
    PROTOCOL_MISMATCH = 0x80  # the controller's IDENTITY differs from the drive's


class DriveFault2(IntFlag):
    """Latched drive fault bits, second byte (DRIVE_SAFETY_*.FaultBits2; bits 6..7 reserved)."""

    SS1_TIMEOUT = 0x01  # not at standstill within t_SS1: STO forced
    BRAKE = 0x02  # the holding brake did not engage or release as commanded
    STO_CIRCUIT = 0x04  # the STO circuit's self-test failed
    MAC_FAILURE = 0x08  # TORQUE_CMD_FD failed its MAC (fd)
    FRESHNESS = 0x10  # no verified FRESHNESS_SYNC (fd)
    DUPLICATE_FRAME = 0x20  # two different CTRL_STATUS/STATUS2/FRESHNESS_SYNC for one counter


# --------------------------------------------------------------------------- samples


@dataclass(frozen=True, slots=True)
class Sync:
    """SYNC: control cycle counter 0..255 (wraps modulo 256 on encode)."""

    counter: int


@dataclass(frozen=True, slots=True)
class AxisFeedback:
    """AXIS_FB_<axis>: encoder angle (rad, [-pi, pi]), rate (rad/s), the cycle answered.

    ``cycle`` is the number k of the cycle (the SYNC) this sample answers: on the wire as
    SyncCounter = k mod 256 and, its other bits (mod 2**24), in the CRC's implicit freshness; a
    decoded sample carries the k the receiver rebuilt (see :class:`controller.wire.codec.Decoder`).
    """

    axis: Axis
    angle_rad: float
    rate_rad_s: float
    cycle: int
    encoder_valid: bool
    drive_enabled: bool
    drive_fault: bool


@dataclass(frozen=True, slots=True)
class TorqueCommand:
    """TORQUE_CMD: torques (N.m) for (phi, psi, theta).

    ``cycle`` is the number k of the control cycle: on the wire as the E2E alive counter
    k mod 16 and, its other bits (mod 2**24), in the CRC's implicit freshness; a decoded command
    carries the k the receiver rebuilt from its own cycle (see
    :class:`controller.wire.codec.Decoder`).
    """

    cycle: int
    torque_nm: tuple[float, float, float]
    stop_request: tuple[bool, bool, bool] = (False, False, False)  # (phi, psi, theta): SS1
    stop_immediate: bool = False  # the requested axes STO + SBC at once


@dataclass(frozen=True, slots=True)
class TorqueCommandFd:
    """TORQUE_CMD_FD (fd profile): :class:`TorqueCommand`'s fields and the 32-bit MAC
    (the unsigned integer of bytes 8..11, little-endian; :mod:`controller.wire.secoc`)."""

    cycle: int
    torque_nm: tuple[float, float, float]
    stop_request: tuple[bool, bool, bool]
    stop_immediate: bool
    mac: int


@dataclass(frozen=True, slots=True)
class PlatformRates:
    """PLATFORM_RATES (inertial profile): the platform gyro's delta angles (rad) about the
    platform axes (x, y, z) over the control period that ends at SYNC(``cycle``); the sum of
    the frames is the sensor's integral (the remainder of the quantization carried)."""

    cycle: int
    delta_angle_rad: tuple[float, float, float]
    valid: bool
    saturated: bool
    bit_fail: bool
    restart: bool


@dataclass(frozen=True, slots=True)
class PlatformRatesFd:
    """PLATFORM_RATES_FD (fd profile): :class:`PlatformRates` and the 32-bit MAC."""

    cycle: int
    delta_angle_rad: tuple[float, float, float]
    valid: bool
    saturated: bool
    bit_fail: bool
    restart: bool
    mac: int


@dataclass(frozen=True, slots=True)
class CaseRates:
    """CASE_RATES (inertial profile): the case IMU's delta angles (rad) about the body axes
    (x, y, z = p, q, r) over its 2 ms interval ending at SYNC(``cycle``)."""

    cycle: int
    delta_angle_rad: tuple[float, float, float]
    valid: bool
    saturated: bool
    bit_fail: bool
    restart: bool


@dataclass(frozen=True, slots=True)
class CaseRatesFd:
    """CASE_RATES_FD (fd profile): the case IMU's delta angles over 1 ms and the 32-bit MAC."""

    cycle: int
    delta_angle_rad: tuple[float, float, float]
    valid: bool
    saturated: bool
    bit_fail: bool
    restart: bool
    mac: int


@dataclass(frozen=True, slots=True)
class VehicleRates:
    """VEHICLE_RATES: vehicle body angular rates p, q, r (rad/s)."""

    p_rad_s: float
    q_rad_s: float
    r_rad_s: float


@dataclass(frozen=True, slots=True)
class ControllerStatus:
    """CTRL_STATUS heartbeat.

    ``fault_bits``: a :class:`ControllerFault` mask (16 bits); ``warning_bits``: a
    :class:`ControllerWarning` mask (8 bits); ``cycle_count``: the cycle k, wraps modulo
    2**24 on encode.
    """

    state: LifecycleState
    design: Design
    fault_bits: int
    warning_bits: int
    cycle_count: int


@dataclass(frozen=True, slots=True)
class ControllerStatus2:
    """CTRL_STATUS2: stabilization mode and source, :class:`FaultBits2` and
    :class:`WarningBits2` masks, the pointing frame, the wire profile number, the stop
    requests in force (``stop_request``: bit 0 phi, 1 psi, 2 theta, TORQUE_CMD's bits 12..14),
    StopImmediate, and ``engage_wait``: an inertial engagement holds the torque while it
    waits for the case rate filter (controller.node.case_track; the source is INDIRECT)."""

    mode: StabilizationMode
    source: StabSource
    fault_bits2: int
    warning_bits2: int
    ref_frame: RefFrame
    wire_profile: int
    stop_request: int
    stop_immediate: bool
    engage_wait: bool


@dataclass(frozen=True, slots=True)
class ControllerCounters2:
    """CTRL_COUNTERS2: counter group ``group`` (6..8,
    :data:`controller.wire.specs.COUNTER_GROUPS2`) and its three counts."""

    group: int
    counts: tuple[int, int, int]


@dataclass(frozen=True, slots=True)
class ControllerCounters:
    """CTRL_COUNTERS: counter group ``group`` (0..5,
    :data:`controller.wire.specs.COUNTER_GROUPS`) and its three counts (each wraps modulo 2**16
    on encode)."""

    group: int
    counts: tuple[int, int, int]


@dataclass(frozen=True, slots=True)
class DriveStatus:
    """DRIVE_STATUS_<axis>: drive state, :class:`DriveFault` mask, applied torque (N.m)."""

    axis: Axis
    state: DriveState
    fault_bits: int
    applied_torque_nm: float


@dataclass(frozen=True, slots=True)
class DriveSafety:
    """DRIVE_SAFETY_<axis>: the drive's safe-stop state, brake, stop source,
    :class:`DriveFault2` mask and the time left in SS1 (s; 2.55 = not in SS1)."""

    axis: Axis
    safe_state: SafeState
    brake_state: BrakeState
    stop_source: StopSource
    fault_bits2: int
    ss1_remaining_s: float


@dataclass(frozen=True, slots=True)
class AxisFeedbackFd:
    """AXIS_FD_<axis> (fd profile): :class:`AxisFeedback`'s fields, the drive's safe-stop
    state, the torque applied in this cycle (N.m), its :class:`DriveFault` mask and the
    32-bit MAC."""

    axis: Axis
    angle_rad: float
    rate_rad_s: float
    cycle: int
    encoder_valid: bool
    drive_enabled: bool
    drive_fault: bool
    safe_state: SafeState
    brake_state: BrakeState
    stop_source: StopSource
    applied_torque_nm: float
    drive_fault_bits: int
    mac: int


@dataclass(frozen=True, slots=True)
class FreshnessSync:
    """FRESHNESS_SYNC (fd profile): the controller's persisted reset counter (24 bits), the
    cycle number k (40 bits) and the 32-bit MAC; FV = reset_counter << 40 | cycle_number."""

    reset_counter: int
    cycle_number: int
    mac: int


@dataclass(frozen=True, slots=True)
class UdeTelemetry:
    """UDE_TELEMETRY: estimated lumped disturbance (rad/s^2) for (phi, psi, theta)."""

    d_hat_rad_s2: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class OperatorSetpoint:
    """OPERATOR_SETPOINT: angle setpoints (rad, +/-1.6383) for (phi, psi, theta); acted on
    only when a verified :class:`OperatorAuth` covers them."""

    setpoint_rad: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class OperatorAuth:
    """OPERATOR_AUTH: command, design, the low 24 bits of the freshness, the 32-bit MAC
    (as an unsigned integer of the frame's bytes 4..7, little-endian)."""

    command: OperatorCommandKind
    design: Design
    freshness_low: int
    mac: int


@dataclass(frozen=True, slots=True)
class PointingSetpoint:
    """POINTING_SETPOINT: the platform's Z-Y-X Euler attitude (rad: yaw +/-3.2767, pitch and
    roll +/-1.63835) in ``ref_frame``; acted on only when a verified :class:`OperatorAuth`
    covers it and ``ref_frame`` is the one the controller holds (CTRL_STATUS2's RefFrame:
    one in another is not taken, controller.node.lifecycle)."""

    ref_frame: RefFrame
    yaw_rad: float
    pitch_rad: float
    roll_rad: float


@dataclass(frozen=True, slots=True)
class Identity:
    """IDENTITY_<node>: the node's protocol version, its wire profile number
    (:class:`controller.enums.WireProfile`) and that profile's wire hash
    (:func:`controller.wire.wire_hash.wire_hash`)."""

    node: str
    protocol_version: int
    wire_profile: int
    wire_hash: int


@dataclass(frozen=True, slots=True)
class TruthAngles:
    """TRUTH_ANGLES (EMULATION ONLY): true angles (rad) for (phi, psi, theta)."""

    angle_rad: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class TruthDisturbance:
    """TRUTH_DISTURBANCE (EMULATION ONLY): true disturbance (rad/s^2) for (phi, psi, theta)."""

    disturbance_rad_s2: tuple[float, float, float]


Sample = (
    Sync | AxisFeedback | TorqueCommand | VehicleRates | ControllerStatus | ControllerCounters
    | DriveStatus | UdeTelemetry | OperatorSetpoint | OperatorAuth | Identity | TruthAngles
    | TruthDisturbance | TorqueCommandFd | PlatformRates | PlatformRatesFd | CaseRates
    | CaseRatesFd | ControllerStatus2 | ControllerCounters2 | DriveSafety | AxisFeedbackFd
    | FreshnessSync | PointingSetpoint
)

