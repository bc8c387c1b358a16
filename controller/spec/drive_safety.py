"""The drives' stop functions (IEC 61800-5-2: STO, SS1, SBC) and holding brakes, as a
scenario states them in its optional ``[drive_safety]`` table (one set for the three axis
drives). Every figure is a data sheet's or derived from one; docs/safety.md cites them:

* SINAMICS S210 Safety Integrated Basic Functions via terminals, default debounce
  (t_E = 8 ms, monitoring cycle 4 ms, manual 4.5.2 Table 4-1): STO 2*4 + 8 = 16 ms, SBC
  4*4 + 8 = 24 ms, SS1 braking starts 3*4 + 2 + 8 = 22 ms after selection (the fault-present
  figures: 20 / 40 / 26 ms); time-controlled SS1 (S150 5.2): braking, then STO/SBC once the
  delay p9652 has elapsed, p9652 >= ramp + brake closing time (S110).
* INTORQ BFK458-16 spring-applied brake (BA 14.0217, Tab. 9, DC switching): 80 N.m, engagement
  t1 = 57 ms, release t2 = 220 ms, on a drive train of total ratio N ~ 1100 (a gearbox
  i = 110 and a ring stage of 10): holding torque at the load = 80 N.m x 1100 = 88 kN.m.
* Beckhoff AG2400 TP300 (WITTENSTEIN TP+): torsional rigidity 700 N.m/arcmin at the gearbox
  output, backlash <= 3 arcmin; through the ring stage (ratio 10) the stiffness at the load
  is 700 / 2.909e-4 x 10^2 = 2.41e8 N.m/rad and the backlash 0.3 arcmin = 8.7e-5 rad.
* The second encoder channel (a two-encoder system, as SINAMICS Safety Integrated runs one:
  the load-side encoder that AXIS_FB carries and the motor encoder through the gear,
  compared crosswise against a tolerance, p9542, in every cross-check cycle): the
  tolerance is the drive train's play and wind-up plus both resolutions, backlash +
  max(torque limit, brake holding torque) / stiffness + the AXIS_FB angle LSB + the motor
  encoder's LSB at the load.

Without the table the drives have STO only (no SS1, no brake fitted): any stop takes the
torque off at once, the emulator's behaviour of the paper's bench.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from controller.errors import ConfigError
from controller.tables import Table, dataclass_from_table, in_file, read_toml

ARCMIN_RAD = math.pi / (180.0 * 60.0)
_CROSS_FIELDS = ("encoder_cross_tolerance_rad", "encoder_cross_time_s", "motor_encoder_bits")


@dataclass(frozen=True, slots=True)
class DriveSafetySpec:
    """Per drive (the same for phi, psi, theta). Times in s, rates in rad/s at the load.

    sto_reaction_s: selection of STO to torque off (S210: 16 ms).
    sbc_reaction_s: selection of STO to the brake's command (S210: 24 ms).
    ss1_braking_start_s: selection of SS1 to the start of braking (S210: 22 ms); until then
    the drive holds the torque it applied at the selection.
    ss1_delay_s: p9652, selection of SS1 to STO (time-controlled SS1): at least the braking
    start, the ramp from the largest rate and the brake's engagement time.
    ss1_decel_rad_s2: the SS1 ramp (OFF3, p1135) at the load.
    speed_loop_bandwidth_rad_s: the drive's speed controller (a PI on its own encoder) in
    SS1; proportional gain M_ii w, integral gain M_ii w^2 / 4 (M_ii: the axis inertia the
    drive is commissioned with).
    standstill_rate_rad_s: below it the axis is at standstill and the brake is commanded.
    brake_torque_nm: the brake's rated torque at the motor (0: no brake fitted).
    gear_ratio: motor turns per load turn (the holding torque at the load is
    brake_torque_nm x gear_ratio; efficiency ignored, which is conservative for holding).
    brake_engage_s / brake_release_s: t1 / t2 of the brake.
    brake_monitor_s: a brake commanded that has not engaged after this time is BRAKE.
    lock_stiffness_nm_rad: the drive train's torsional stiffness at the load (wind-up of a
    locked axis); lock_damping_ratio: its damping (a model assumption: no data sheet
    gives it).

    The second encoder channel (all three or none; none: no crosswise comparison):
    encoder_cross_tolerance_rad: the largest difference at the load between the load
    encoder and the motor encoder through the gear that is no fault (p9542; < pi: the
    difference is wrapped);
    encoder_cross_time_s: how long the difference must stay beyond it before the drive
    latches ENCODER (0: at once, at the sample it is seen);
    motor_encoder_bits: the motor encoder's single-turn resolution (its LSB at the load is
    2 pi / 2^bits / gear_ratio).
    """

    sto_reaction_s: float
    sbc_reaction_s: float
    ss1_braking_start_s: float
    ss1_delay_s: float
    ss1_decel_rad_s2: float
    speed_loop_bandwidth_rad_s: float
    standstill_rate_rad_s: float
    brake_torque_nm: float
    gear_ratio: float
    brake_engage_s: float
    brake_release_s: float
    brake_monitor_s: float
    lock_stiffness_nm_rad: float
    lock_damping_ratio: float
    encoder_cross_tolerance_rad: float | None = None
    encoder_cross_time_s: float | None = None
    motor_encoder_bits: int | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in _CROSS_FIELDS:
                continue
            if f.name == "motor_encoder_bits":
                if isinstance(value, bool) or not isinstance(value, int) \
                        or not 8 <= value <= 32:
                    raise ValueError(f"{f.name} must be an integer in [8, 32], got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{f.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{f.name} must be finite and >= 0, got {value!r}")
            if value == 0.0 and f.name not in ("brake_torque_nm", "encoder_cross_time_s"):
                raise ValueError(f"{f.name} must be > 0, got {value!r}")
        if self.gear_ratio < 1.0:
            raise ValueError(f"gear_ratio must be >= 1, got {self.gear_ratio!r}")
        if self.lock_damping_ratio > 2.0:
            raise ValueError(f"lock_damping_ratio must be <= 2, got {self.lock_damping_ratio!r}")
        floor = self.ss1_braking_start_s + (self.brake_engage_s if self.brake_fitted else 0.0)
        if self.ss1_delay_s < floor:
            raise ValueError(
                f"ss1_delay_s must be at least ss1_braking_start_s + brake_engage_s "
                f"({floor:g} s: p9652 >= ramp + brake closing time), got {self.ss1_delay_s!r}")
        if self.brake_fitted and self.brake_monitor_s <= self.brake_engage_s:
            raise ValueError(f"brake_monitor_s must be > brake_engage_s "
                             f"({self.brake_engage_s:g} s), got {self.brake_monitor_s!r}")
        given = [n for n in _CROSS_FIELDS if getattr(self, n) is not None]
        if given and len(given) != len(_CROSS_FIELDS):
            missing = [n for n in _CROSS_FIELDS if n not in given]
            raise ValueError(f"{missing[0]} is missing: {', '.join(_CROSS_FIELDS)} come "
                             f"together (the second encoder channel), got only "
                             f"{', '.join(given)}")
        if given and self.encoder_cross_tolerance_rad >= math.pi:
            # the comparison is of wrapped angles, |wrap(load - motor)| <= pi: never beyond
            raise ValueError(f"encoder_cross_tolerance_rad must be < pi (the difference of "
                             f"the two encoders is wrapped to [-pi, pi): a tolerance of half a "
                             f"turn never trips), got {self.encoder_cross_tolerance_rad!r}")
        if given:
            floor = self.cross_floor_rad(self.holding_torque_nm)
            if self.encoder_cross_tolerance_rad <= floor:
                raise ValueError(
                    f"encoder_cross_tolerance_rad must exceed the braked drive train's wind-up "
                    f"(holding torque / lock_stiffness_nm_rad) and two motor encoder LSBs "
                    f"({floor:.3g} rad), got {self.encoder_cross_tolerance_rad!r}")

    @property
    def brake_fitted(self) -> bool:
        return self.brake_torque_nm > 0.0

    @property
    def holding_torque_nm(self) -> float:
        """The brake's holding torque at the load, N.m (0: no brake)."""
        return self.brake_torque_nm * self.gear_ratio

    @property
    def cross_check(self) -> bool:
        """The drive compares its two encoders (the second channel is stated)."""
        return self.encoder_cross_tolerance_rad is not None

    @property
    def motor_lsb_rad(self) -> float:
        """The motor encoder's LSB at the load, rad (0 without the second channel)."""
        if self.motor_encoder_bits is None:
            return 0.0
        return 2.0 * math.pi / float(2 ** self.motor_encoder_bits) / self.gear_ratio

    def cross_floor_rad(self, torque_nm: float) -> float:
        """The smallest difference of the two encoders that torque_nm can cause in normal
        operation, rad: the drive train's wind-up under it and two motor encoder LSBs (a
        crosswise tolerance must exceed it at the brake's hold and the torque limit)."""
        return torque_nm / self.lock_stiffness_nm_rad + 2.0 * self.motor_lsb_rad

    def ramp_s(self, rate_rad_s: float) -> float:
        """The SS1 ramp's length from |rate_rad_s| to standstill, s."""
        return abs(rate_rad_s) / self.ss1_decel_rad_s2

    def hold_rate_error_rad_s(self, terms: Iterable[tuple[float, float]]) -> float:
        """A bound of the rate an axis keeps, relative to the case, while the SS1 speed PI
        holds it at zero on a case that rocks with angular accelerations a sin(omega t)
        (``terms``: (a rad/s^2, omega rad/s) pairs; their sum bounds every case axis):
        sum of a |s / (s^2 + w s + w^2 / 4)| at s = j omega, the closed loop of the PI
        (gains M_ii w, M_ii w^2 / 4) from the base's acceleration to the rate.  The
        standstill window must exceed it, or the brake is never commanded and SS1 ends in
        SS1_TIMEOUT whenever the rocking's phase keeps the rate out of the window."""
        w = self.speed_loop_bandwidth_rad_s
        return sum(a * omega / math.hypot(w * w / 4.0 - omega * omega, w * omega)
                   for a, omega in terms)


def check_standstill(spec: DriveSafetySpec, terms: Iterable[tuple[float, float]],
                     path: str = "drive_safety") -> None:
    """The standstill window above the rate the SS1 speed PI leaves on the moving case
    (:meth:`DriveSafetySpec.hold_rate_error_rad_s` of the vehicle's rocking ``terms``):
    below it, stops on the moving vehicle end in SS1_TIMEOUT and SAFE_STOP_FAILED (STO with
    the brakes closing on moving axes) as often as not. ConfigError naming the key."""
    floor = spec.hold_rate_error_rad_s(terms)
    if spec.standstill_rate_rad_s <= floor:
        raise ConfigError(
            f"{path}.standstill_rate_rad_s must exceed the rate the SS1 speed loop leaves on "
            f"the rocking case ({floor:.3g} rad/s at speed_loop_bandwidth_rad_s "
            f"{spec.speed_loop_bandwidth_rad_s:g}), got {spec.standstill_rate_rad_s!r}: SS1 "
            f"could not reach standstill before ss1_delay_s")


def drive_safety_from_table(table: Table) -> DriveSafetySpec:
    """The ``[drive_safety]`` table (closed here; one ConfigError line per bad key)."""
    return dataclass_from_table(DriveSafetySpec, table)


def check_cross_tolerance(spec: DriveSafetySpec, torque_limit_nm: float,
                          path: str = "drive_safety") -> None:
    """The crosswise comparison's tolerance against the drive train's wind-up at the
    drives' torque limit (the drive's largest torque twists the train by
    torque_limit_nm / lock_stiffness_nm_rad between the two encoders): a tolerance within it
    would trip in normal operation. ConfigError naming the key."""
    if not spec.cross_check:
        return
    floor = spec.cross_floor_rad(torque_limit_nm)
    if spec.encoder_cross_tolerance_rad <= floor:
        raise ConfigError(
            f"{path}.encoder_cross_tolerance_rad must exceed the drive train's wind-up at the "
            f"torque limit ({torque_limit_nm:g} N.m / lock_stiffness_nm_rad) and two motor "
            f"encoder LSBs ({floor:.3g} rad), got {spec.encoder_cross_tolerance_rad!r}")


def drive_safety_from_dict(data: dict[str, Any], path: str = "drive_safety") -> DriveSafetySpec:
    return drive_safety_from_table(Table(data, path))


def load_drive_safety(path: str | Path) -> tuple[DriveSafetySpec, dict[str, Any]]:
    """The drive safety of a file whose only table is [drive_safety]
    (configs/drive-safety-*.toml): the validated spec and a copy of the table as written
    (for a scenario that takes it in); a bad key is one ConfigError line naming the file."""
    data = read_toml(path, "drive-safety")
    with in_file(path):
        root = Table(data)
        spec = drive_safety_from_table(root.table("drive_safety"))
        root.close()
    return spec, copy.deepcopy(data["drive_safety"])
