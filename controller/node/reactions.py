"""The reaction table: one row per fault, what the controller does once the fault is known
(pure data and functions; the lifecycle looks the reaction up, docs/safety.md renders the
table and a test checks the page against :func:`render`).

The reactions keep what is still good: a fault on one axis stops that axis (SS1 by its
drive: TORQUE_CMD StopReq) while the other axes hold the measured angles with their good
feedback for controlled_stop_s, then stop too (SS1: the drive brakes on its own encoder, its
holding brake engages at standstill, then STO). A drive that does not apply its torque cannot
brake its axis: that axis goes to STO with its brake at once, the others hold as above. A
fault that leaves no axis to trust stops every axis at once; commands that cannot be
trusted are stopped by the drives themselves (DOUBLE_COMMAND: SS1 on their own encoders); a
stop that fails is forced (StopImmediate: STO and the brakes at once).

Worst-case figures per row (:func:`bounds`), from the detection time and the cited drive and
brake figures (controller.spec.drive_safety): the faulty axis is pushed by at most a_u (the
torque limit plus the disturbance over the axis inertia) until the frame that asks its stop
(the detection and one cycle); from then on its drive applies the torque of that frame (none)
until it starts braking, so only the disturbance pushes it; then it decelerates at the SS1
ramp. A drive that stops on its own (compromised or lost commands) holds the torque it
applied until it brakes: a_u over the braking start too. An axis stopped from a held state
starts with at most the disturbance's acceleration unbalanced; an axis under STO coasts with
the disturbance until its brake engages; a locked brake adds the drive train's wind-up
(holding torque / stiffness). Where the controller cannot send (CAN bus-off), no frame
carries a stop: the drives' command watchdog engages it command_timeout_s after the last
command and one sample instant (engaged), and they hold that command's torque (a_u) until
then and over their braking start (travel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from controller.spec.drive_safety import DriveSafetySpec


class Reaction(Enum):
    """What the controller does (the stop functions are IEC 61800-5-2's)."""

    AXIS_SS1_HOLD = ("SS1 on the faulty axis; the others hold the measured angles for the "
                     "controlled stop, then SS1")
    AXIS_STO_HOLD = ("STO and the holding brake on the faulty axis at once (its drive cannot "
                     "brake it: SS1 needs its torque); the others hold the measured angles for "
                     "the controlled stop, then SS1")
    SS1_ALL = "SS1 on every axis at once"
    DRIVES_SS1 = "the drives run SS1 on their own encoders; the controller asks SS1 on every axis"
    HOLD_ALL_SS1 = "every axis holds the measured angles for the controlled stop, then SS1"
    STO_SBC_ALL = "STO and the holding brakes on every axis at once (StopImmediate)"
    INDIRECT = ("the inertial loop runs on the case IMU and the encoders at once (StabSource "
                "INDIRECT, FALLBACK warned, the bit latched) until CLEAR_FAULTS; no stop")
    RELATIVE_HOLD = ("the relative law holds the measured gimbal angles of that instant "
                     "(StabSource ENCODERS, FALLBACK warned); no stop")
    WARN = "a warning: no stop"


@dataclass(frozen=True, slots=True)
class Row:
    """fault: the latched bit (CTRL_STATUS FaultBits, CTRL_STATUS2 FaultBits2, or a
    warning); detection: what detects it and when; detect_cycles: its worst-case detection
    time in cycles from the fault's first cycle (as the detecting check states it; None: not
    bounded by a cycle count); reaction: what follows (None: a named row without a
    reaction, the table's default SS1 on every axis); via_watchdog: the controller cannot
    send, so the drives learn of the fault only from their command watchdog (the stop
    engages command_timeout_s after the last command, not the next cycle)."""

    fault: str
    detection: str
    detect_cycles: int | None
    reaction: Reaction | None
    via_watchdog: bool = False


COMMS_ROW = "COMMS"  # FaultBits2 0x0380 (DUPLICATE_FRAME, MAC_FAILURE, FRESHNESS): one row
# the detection times of tests/test_reactions.py: H = max_hold_cycles (3) + 1, the frozen
# encoder's n >= 3 cycles at steady state (4 with the UDE), one cycle for a sample check
_H1 = 4
ROWS: tuple[Row, ...] = (
    Row("FEEDBACK_TIMEOUT (one axis)", "AXIS_FB missing: held max_hold_cycles, then latched", _H1,
        Reaction.AXIS_SS1_HOLD),
    Row("FEEDBACK_TIMEOUT (every axis)", "no AXIS_FB at all: held, then latched", _H1,
        Reaction.SS1_ALL),
    Row("FEEDBACK_IMPLAUSIBLE", "angle or rate step beyond the acceleration bound, more than "
        "max_hold_cycles in a row", _H1, Reaction.AXIS_SS1_HOLD),
    Row("FEEDBACK_FROZEN", "bit-identical samples whose own rate says they moved 4 LSB", 4,
        Reaction.AXIS_SS1_HOLD),
    Row("DRIVE_FAULT", "a drive disabled or faulted (AXIS_FB flags of that cycle); a drive "
        "with a second encoder channel faults ENCODER when its load and motor encoders "
        "differ beyond the crosswise tolerance (a load encoder frozen inside it: the drive "
        "runs SS1 on its motor encoder)", 1, Reaction.AXIS_SS1_HOLD),
    Row("DRIVE_FAULT (torque)", "a drive that does not apply the torque it is commanded: "
        "the innovation gate finds its axis moving as with none of its torque and not as "
        "commanded, more than max_hold_cycles in a row, or its AppliedTorque (DRIVE_STATUS, "
        "100 ms) off the commands by more than following_torque_nm; both wait until the "
        "torque the loop asks is beyond what the disturbance allowance explains", None,
        Reaction.AXIS_STO_HOLD),
    Row("TRAVEL_LIMIT", "an angle beyond its travel limit", 1, Reaction.SS1_ALL),
    Row("NONFINITE_INPUT", "a NaN/inf in a measurement or a law output", 1, Reaction.SS1_ALL),
    Row("ESTIMATOR_UNHEALTHY", "|d_hat| beyond what actuator and disturbance explain", 1,
        Reaction.SS1_ALL),
    Row("FOLLOWING_ERROR", "|setpoint - angle| beyond the following-error limit", 1,
        Reaction.SS1_ALL),
    Row("OVERRUN", "a stall beyond max_hold_cycles while ACTIVE", _H1 + 1, Reaction.SS1_ALL),
    Row("INTERNAL_ERROR", "an exception in the cycle", 1, Reaction.SS1_ALL),
    Row("INTRUSION (TORQUE_CMD)", "a TORQUE_CMD the controller did not send; the drives see "
        "two commands for one cycle: DOUBLE_COMMAND", 1, Reaction.DRIVES_SS1),
    Row("INTRUSION (another own ID)", "a frame with a controller ID it did not send", 1,
        Reaction.HOLD_ALL_SS1),
    Row("PROTOCOL_MISMATCH", "a node's IDENTITY with another version or wire hash", 1,
        Reaction.HOLD_ALL_SS1),
    Row("CONFIG", "reserved: no check latches it at run time (a configuration is checked "
        "before the bus opens, a bad one refused there)", 1, Reaction.HOLD_ALL_SS1),
    Row(COMMS_ROW, "commands or feedback compromised: two different frames of one ID and "
        "counter in a cycle (DUPLICATE_FRAME); fd: MAC failures beyond the limit "
        "(MAC_FAILURE), the reset counter not persisted or no FRESHNESS_SYNC (FRESHNESS)", 1,
        Reaction.HOLD_ALL_SS1),
    # BUS_OFF latches FEEDBACK_TIMEOUT (every axis) in the code (drive_watch: the wire has
    # no bus-off bit), whose row ranks with this one: the same stop
    Row("BUS_OFF", "the CAN controller reports bus-off (an error frame with CAN_ERR_BUSOFF); "
        "it cannot send, the drives' command watchdog stops them", 1, Reaction.DRIVES_SS1,
        via_watchdog=True),
    Row("SAFE_STOP_FAILED", "a drive still follows commands stop_ack_cycles after its stop "
        "request, or reports SS1_TIMEOUT", 3, Reaction.STO_SBC_ALL),
    Row("BRAKE_FAULT", "a drive reports its brake not engaged within brake_monitor_s (it "
        "keeps the axis at standstill on its speed loop, no STO)", None, Reaction.SS1_ALL),
    Row("IMU_TIMEOUT", "VEHICLE_RATES silent beyond imu_timeout_s", None, Reaction.WARN),
    Row("GYRO_LOST", "PLATFORM_RATES missing or unusable: held max_hold_cycles, then the "
        "fallback (back to DIRECT after 50 good frames in a row)", _H1, Reaction.INDIRECT),
    Row("GYRO_STUCK", "the gyro's deltas bit-identical over the cross-check's 10-cycle "
        "window while the encoders and the case IMU say the platform turned beyond its gate "
        "(2 windows in a row; a platform at rest shows no stuck gyro)", None,
        Reaction.INDIRECT),
    Row("GYRO_SATURATED", "a delta at the gyro's range (its preset's or the frame's, the "
        "smaller, less one LSB) or its GyroSaturated flag", 1, Reaction.INDIRECT),
    Row("GYRO_NOISY", "the cross-check's innovation over 5 windows of 0.1 s: its mean "
        "square, normalized by the variance of the presets' ARW and the wire's resolution, "
        "beyond the chi-square gate (3.19); a noise below the gate's sensitivity goes "
        "unseen", None, Reaction.INDIRECT),
    Row("CASE_IMU_LOST", "no usable CASE_RATES for 10 cycles where the loop needs it (the "
        "gyro lost or distrusted: the indirect source), or the case IMU at its range or "
        "stuck (its deltas bit-identical over the cross-check's window beyond its gate): "
        "distrusted, the direct loop goes on without it", 11, Reaction.RELATIVE_HOLD),
    Row("CROSS_CHECK", "the platform gyro against the encoders and the case IMU (eq. 4 over "
        "10 ms) beyond its gate 2 windows in a row, the gyro's deltas changing: the encoder "
        "of the largest component of J^-1 times the innovation is the faulty axis (in the "
        "inertial mode its brake then locks the platform to the moving case)", None,
        Reaction.AXIS_SS1_HOLD),
    Row("GYRO_BIT", "PLATFORM_RATES' GyroBitFail (the gyro's built-in test)", 1,
        Reaction.INDIRECT),
)
BY_FAULT = {row.fault: row for row in ROWS}
_NO_STOP = (None, Reaction.WARN, Reaction.INDIRECT, Reaction.RELATIVE_HOLD)
ONE_AXIS = (Reaction.AXIS_SS1_HOLD, Reaction.AXIS_STO_HOLD)
"""The reactions that stop the faulty axis and hold the others (every axis when the fault
names none)."""


def row(fault: str) -> Row:
    """The row of `fault` (KeyError: a fault the table does not name, a bug)."""
    return BY_FAULT[fault]


@dataclass(frozen=True, slots=True)
class Figures:
    """What the bounds are derived from. period_s: T; stop_s: controlled_stop_s;
    accel_max_rad_s2: a_u, the most an axis can be pushed (torque limit and disturbance over
    the inertia: SupervisionConfig.max_accel_rad_s2's largest); disturbance_rad_s2: the
    disturbance's acceleration amplitude; rate0_rad_s: the axis rate at the injection;
    drive: the drives' figures; command_timeout_s: the drives' command watchdog (no valid
    TORQUE_CMD that long: they stop on their own); hold_torque_nm: the most torque that
    holds an axis still against the disturbance, (1 + model error) M_ii(q) times its
    amplitude, the largest of the axes (0: not stated); torque_limit_nm: the drives' torque
    limit."""

    period_s: float
    stop_s: float
    accel_max_rad_s2: float
    disturbance_rad_s2: float
    rate0_rad_s: float
    drive: DriveSafetySpec
    command_timeout_s: float
    hold_torque_nm: float = 0.0
    torque_limit_nm: float = 0.0


@dataclass(frozen=True, slots=True)
class Bound:
    """engaged_s: the fault's first cycle to its stop function engaged (the drive leaves
    RUN); safe_s: to every stopped axis at STO with its brake applied; travel_rad: the
    faulty axis' largest travel from the injection (held axes: `held_travel_rad`);
    torque_step_nm: the largest step of a stopping drive's motor torque from one cycle to
    the next. A stop takes off at once the torque that holds its axis: STO removes the
    torque-generating energy without a ramp (IEC 61800-5-2), at the end of SS1 at standstill
    with the brake applied and at the STO of a drive that cannot brake; the SS1 the
    controller asks starts from its frame's torque (none) and the drive's speed loop takes
    the disturbance back from there. At steady state that torque is the one that holds the
    axis against the disturbance (hold_torque_nm); a stop whose SS1 failed (the drive's
    speed loop may be at its limit when STO comes) or whose drive does not apply what it is
    commanded steps by up to the torque limit (:func:`step_bound`)."""

    engaged_s: float
    safe_s: float
    travel_rad: float
    held_travel_rad: float
    torque_step_nm: float = 0.0


def _pushed(v0: float, a: float, t: float) -> tuple[float, float]:
    """(rate, travel) after t at acceleration a from rate v0 (magnitudes)."""
    return abs(v0) + a * t, abs(v0) * t + a * t * t / 2.0


def _ss1_travel(v0: float, a_push: float, push_s: float, fig: Figures,
                a_wait: float | None = None) -> float:
    """Travel of an axis pushed at a_push for push_s from rate v0, then at a_wait (default
    a_push) until its drive starts braking, ramped to standstill at the SS1 deceleration,
    then locked by its brake (wind-up)."""
    d = fig.drive
    v1, x1 = _pushed(v0, a_push, push_s)
    v2, x2 = _pushed(v1, a_push if a_wait is None else a_wait, d.ss1_braking_start_s)
    x = x1 + x2 + v2 * v2 / (2.0 * d.ss1_decel_rad_s2)
    return x + d.holding_torque_nm / d.lock_stiffness_nm_rad


def _sto_travel(v0: float, fig: Figures) -> float:
    """Travel of an axis under STO: pushed at a_u until the torque is off, then coasting
    with the disturbance until its brake engages (SBC reaction + t1), then the wind-up."""
    d = fig.drive
    t_on = d.sto_reaction_s
    v1 = abs(v0) + fig.accel_max_rad_s2 * t_on
    x = abs(v0) * t_on + fig.accel_max_rad_s2 * t_on * t_on / 2.0
    coast = max(0.0, d.sbc_reaction_s + d.brake_engage_s - t_on)
    x += v1 * coast + fig.disturbance_rad_s2 * coast * coast / 2.0
    return x + d.holding_torque_nm / d.lock_stiffness_nm_rad


def bounds(r: Row, fig: Figures) -> Bound | None:
    """The row's worst-case times and travel (None: no stop, or no bounded detection)."""
    if r.reaction in _NO_STOP or r.detect_cycles is None:
        return None
    d, t = fig.drive, fig.period_s
    detect_s = r.detect_cycles * t
    engaged = detect_s + t  # the next TORQUE_CMD carries the request; the drive latches it
    if r.via_watchdog:
        # no frame can carry the request: the last command went out in the cycle before the
        # fault, the drives' watchdog trips command_timeout_s after it, at the sample instant
        # that follows; until then they apply the torque of that last command (a_u)
        engaged = fig.command_timeout_s + t
    if r.reaction is Reaction.STO_SBC_ALL:
        travel = _sto_travel(fig.rate0_rad_s + fig.accel_max_rad_s2 * detect_s, fig)
        safe = engaged + d.sbc_reaction_s + d.brake_engage_s
        return Bound(engaged, safe, travel, travel, step_bound(r, fig))
    own = r.reaction is Reaction.DRIVES_SS1  # the drive holds its torque until it brakes
    travel = _ss1_travel(fig.rate0_rad_s, fig.accel_max_rad_s2, engaged, fig,
                         None if own else fig.disturbance_rad_s2)
    held = _ss1_travel(fig.rate0_rad_s, fig.disturbance_rad_s2, 0.0, fig)
    safe = engaged + d.ss1_delay_s
    if r.reaction in (Reaction.AXIS_SS1_HOLD, Reaction.HOLD_ALL_SS1):
        safe += fig.stop_s
    if r.reaction is Reaction.HOLD_ALL_SS1:
        travel = held
    return Bound(engaged, safe, travel, held, step_bound(r, fig))


def step_bound(r: Row, fig: Figures) -> float | None:
    """The row's largest step of a stopping drive's motor torque, N.m (Bound.torque_step_nm;
    None: the row stops nothing). It does not depend on the detection: the torque a stop
    takes off is the one that holds the axis, or, where the drive that stops is one that
    cannot brake or does not follow its commands (STO_SBC_ALL, AXIS_STO_HOLD), up to the
    torque limit."""
    if r.reaction in _NO_STOP:
        return None
    if r.reaction in (Reaction.STO_SBC_ALL, Reaction.AXIS_STO_HOLD):
        return max(fig.hold_torque_nm, fig.torque_limit_nm)
    return fig.hold_torque_nm


def render(fig: Figures) -> str:
    """The table as docs/safety.md shows it (markdown), with the bounds for `fig`."""
    lines = ["| fault | detected by | detection (cycles) | reaction | engaged (ms) | "
             "safe, braked (ms) | travel, faulty axis (deg) | travel, held axes (deg) | "
             "torque step (kN.m) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in ROWS:
        b = bounds(r, fig)
        reaction = (r.reaction.value if r.reaction is not None
                    else "(to be filled with its detection)")
        cycles = str(r.detect_cycles) if r.detect_cycles is not None else "-"
        if b is None:
            figures = "- | - | - | -"
        else:
            figures = (f"{b.engaged_s * 1e3:.0f} | {b.safe_s * 1e3:.0f} | "
                       f"{math.degrees(b.travel_rad):.2f} | {math.degrees(b.held_travel_rad):.2f}")
        step = step_bound(r, fig)
        figures += " | -" if step is None else f" | {step / 1e3:.1f}"
        lines.append(f"| {r.fault} | {r.detection} | {cycles} | {reaction} | {figures} |")
    return "\n".join(lines) + "\n"
