"""The second encoder channel of one emulated axis drive and its crosswise comparison (a
two-encoder system, as SINAMICS Safety Integrated runs one: the load-side encoder, whose
reading AXIS_FB carries, against the motor encoder through the gear, p9542 the tolerance),
pure functions and one small state record per drive, and the bank's three load encoders
(:class:`LoadEncoders`: which are frozen, what the comparison found), which the drive bank
reads at each sample instant.

The motor channel reads the joint angle through the drive train: the load angle plus the
train's wind-up under the torque it transmits (the motor's and the brake's, both on the
motor side: torque / lock_stiffness_nm_rad; a locked brake holds the motor side still,
so the reading is the lock point), quantized at the motor encoder's LSB at the load
(2 pi / 2^motor_encoder_bits / gear_ratio). The load channel is the drive's load encoder
(wrapped to [-pi, pi), as AXIS_FB carries it).

The comparison: |wrap(load - motor)| beyond encoder_cross_tolerance_rad for
encoder_cross_time_s (0: at the sample it is seen) is a fault. Which channel failed is
judged on the motor channel with the wind-up removed (the drive knows the torque its train
transmits: motor - torque / lock_stiffness_nm_rad, the joint angle as the motor encoder
sees it), so that a torque does not pass for a movement: the load reading bit-identical
since it last changed while that de-wound motor reading has moved meanwhile by more than
the tolerance leaves beside the wind-up of this sample (tolerance - |wind-up|: a load
encoder that read the joint when its reading last changed and froze then is beyond the
tolerance only by such a movement) is the load encoder frozen (LOAD_FROZEN: the motor
encoder is still good, the drive can brake on it); any other disagreement (the channels
apart while neither moved, or the load reading changing) cannot be blamed on one channel
(MISMATCH).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from controller.enums import Axis
from controller.spec.drive_safety import DriveSafetySpec
from plant_emulator.plant.drive import wrap_angle_rad
from plant_emulator.plant.emulator_config import EmulatorStats

TWO_PI = 2.0 * math.pi
AXES = tuple(Axis)


class CrossVerdict(enum.Enum):
    OK = 0
    LOAD_FROZEN = 1  # the load encoder froze: the motor encoder is good
    MISMATCH = 2  # the channels disagree and neither can be blamed


@dataclass(frozen=True, slots=True)
class CrossState:
    """beyond_since_s: when the difference went beyond the tolerance (None: within it);
    load_rad: the load reading of the last sample; still_motor_rad: the de-wound motor
    reading (motor - wind-up) when the load reading last changed (the start of a stillness
    the motor channel may move away from)."""

    beyond_since_s: float | None = None
    load_rad: float | None = None
    still_motor_rad: float = 0.0


def windup_rad(torque_nm: float, spec: DriveSafetySpec) -> float:
    """The drive train's wind-up under the torque it transmits, rad at the load."""
    return torque_nm / spec.lock_stiffness_nm_rad


def motor_reading_rad(angle_rad: float, torque_nm: float, spec: DriveSafetySpec) -> float:
    """The motor channel at the load, rad: the joint angle plus the train's wind-up under
    the torque it transmits, quantized at the motor encoder's LSB at the load."""
    return motor_channel_rad(angle_rad, windup_rad(torque_nm, spec), spec.motor_lsb_rad)


def motor_channel_rad(angle_rad: float, wound_rad: float, lsb_rad: float) -> float:
    """:func:`motor_reading_rad` from the wind-up (:func:`windup_rad`) and the LSB
    (spec.motor_lsb_rad) computed already (LoadEncoders.check, the drive bank's every
    sample, writes it out)."""
    return lsb_rad * round((angle_rad + wound_rad) / lsb_rad)


def difference_rad(load_rad: float, motor_rad: float) -> float:
    """wrap(load - motor) to [-pi, pi): the load channel is wrapped, the motor's is not."""
    d = math.fmod(load_rad - motor_rad + math.pi, TWO_PI)
    if d < 0.0:
        d += TWO_PI
    return d - math.pi


def compare(st: CrossState, spec: DriveSafetySpec, t_s: float, load_rad: float,
            motor_rad: float, wound_rad: float = 0.0) -> tuple[CrossState, CrossVerdict, float]:
    """One sample of the crosswise comparison at t_s (the module docstring; wound_rad: the
    train's wind-up in motor_rad, :func:`windup_rad`): the next state, the verdict and
    |difference| (rad)."""
    since, still, verdict, diff = judge(
        st.beyond_since_s, st.load_rad, st.still_motor_rad, spec.encoder_cross_tolerance_rad,
        round(spec.encoder_cross_time_s * 1e9), t_s, load_rad, motor_rad, wound_rad)
    return CrossState(since, load_rad, still), verdict, diff


def judge(beyond_since_s: float | None, last_load_rad: float | None, still_motor_rad: float,
          tol_rad: float, time_ns: int, t_s: float, load_rad: float, motor_rad: float,
          wound_rad: float) -> tuple[float | None, float, CrossVerdict, float]:
    """:func:`compare` on the state's fields and the spec's figures (tol_rad: the
    tolerance; time_ns: encoder_cross_time_s on a 1 ns grid), as the drive bank runs it at
    every sample without a record built: (beyond_since_s, still_motor_rad) of the next
    state (its load_rad is load_rad), the verdict, |difference| (rad)."""
    d = math.fmod(load_rad - motor_rad + math.pi, TWO_PI)  # difference_rad, written out
    if d < 0.0:
        d += TWO_PI
    diff = abs(d - math.pi)
    changed = last_load_rad is None or load_rad != last_load_rad
    unwound = motor_rad - wound_rad
    still = unwound if changed else still_motor_rad
    if diff <= tol_rad:
        return None, still, _OK, diff
    since = t_s if beyond_since_s is None else beyond_since_s
    if round((t_s - since) * 1e9) < time_ns:
        return since, still, _OK, diff
    frozen = not changed and abs(unwound - still) > tol_rad - abs(wound_rad)
    return since, still, CrossVerdict.LOAD_FROZEN if frozen else CrossVerdict.MISMATCH, diff


_OK = CrossVerdict.OK


class LoadEncoders:
    """The three drives' load encoders as the bank reads them. frozen: per axis whose load
    encoder is frozen inside its drive (the node fault encoder_frozen), the reading it
    holds (AXIS_FB carries it, rate 0). cross: per axis the crosswise comparison where
    `spec` states a second encoder channel, else None; tripped: the axes it has found apart
    since the last clear (their verdict). stats: the node's counts (encoder_cross_trips,
    and encoder_cross_peak_rad, the largest difference while the channels agreed and no
    load encoder was frozen: the margin of normal operation)."""

    def __init__(self, spec: DriveSafetySpec | None, stats: EmulatorStats) -> None:
        self.spec = spec if spec is not None and spec.cross_check else None
        self.stats = stats
        self.frozen: dict[Axis, float] = {}
        # per axis (beyond_since_s, load_rad, still_motor_rad): CrossState's fields, kept
        # as a tuple (no record built per sample per axis)
        self.cross: list[tuple[float | None, float | None, float]] | None = (
            [(None, None, 0.0)] * len(AXES) if self.spec is not None else None)
        self.tripped: dict[Axis, CrossVerdict] = {}
        if self.spec is not None:  # the spec's figures the comparison reads every sample
            self._tol_rad = self.spec.encoder_cross_tolerance_rad
            self._lsb_rad = self.spec.motor_lsb_rad
            self._stiffness_nm_rad = self.spec.lock_stiffness_nm_rad
            self._time_ns = round(self.spec.encoder_cross_time_s * 1e9)

    def freeze(self, angles_rad, frozen: frozenset[Axis]) -> None:
        """The outputs at this sample: on an axis in `frozen` the reading of its first
        sample in the fault, held; elsewhere released."""
        for axis in AXES:
            if axis not in frozen:
                self.frozen.pop(axis, None)
            elif axis not in self.frozen:
                self.frozen[axis] = wrap_angle_rad(angles_rad[axis])

    def check(self, axis: Axis, angle_rad: float, torque_nm: float,
              t_s: float) -> tuple[bool, CrossVerdict | None]:
        """axis' two encoders compared at t_s (angle_rad: the joint's; torque_nm: the
        torque its train transmits): (the reading valid, the verdict of a trip found now,
        else None). Once apart, invalid until :meth:`clear`."""
        frozen = self.frozen
        load = frozen.get(axis) if frozen else None
        if load is None:
            load = wrap_angle_rad(angle_rad)
        wound = torque_nm / self._stiffness_nm_rad  # windup_rad, written out
        lsb = self._lsb_rad
        motor = lsb * round((angle_rad + wound) / lsb)  # motor_channel_rad
        since, last_load, still = self.cross[axis]
        since, still, verdict, diff = judge(since, last_load, still, self._tol_rad,
                                            self._time_ns, t_s, load, motor, wound)
        self.cross[axis] = (since, load, still)
        if self.tripped and axis in self.tripped:
            return False, None
        if verdict is _OK:
            stats = self.stats
            if diff > stats.encoder_cross_peak_rad and axis not in frozen:
                stats.encoder_cross_peak_rad = diff
            return True, None
        self.tripped[axis] = verdict
        self.stats.encoder_cross_trips += 1
        return False, verdict

    def clear(self) -> None:
        """The drives cleared: compared afresh (the comparison's history is kept, so a
        load encoder still frozen is found again at once)."""
        self.tripped.clear()
