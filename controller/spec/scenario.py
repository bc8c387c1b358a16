"""Scenario files (TOML): the paper's Sec. V as data, validated on load.

Every key carries its unit in its name (`_rad`, `_deg`, `_s`, `_nm`, `_kgm2`, ...);
degrees are converted to radians here, once. The file is read through controller.tables:
unknown keys (with the near miss: a wrong unit suffix, a misspelling), missing keys,
non-finite or out-of-range values are one ConfigError line naming the file and the key,
e.g. ``scenarios/x.toml: control.ude_tau_s must be > 0.0, got -0.005``.

Bounds that are physics, not taste: a run is at most MAX_RUN_DURATION_S (24 h of simulated
time) and MAX_RUN_CYCLES cycles; the initial angles and rates lie within the encoder's
range and the vehicle's rocking and turn within the IMU's (the sum of their Euler-rate
amplitudes, a bound of every case-axis rate), as the DBC's signals carry them
(:class:`WireLimits`). A random or recorded motion beyond the IMU's range is clipped in
VEHICLE_RATES, like a saturated IMU.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

from controller.enums import WireProfile
from controller.errors import ConfigError
from controller.laws.design import (
    DESIGN_NAMES,
    GO_ENTRIES,
    GO_SIGNS,
    INERTIAL_SOURCES,
    STABILIZATION_MODES,
    UDE2_FILTER_ORDERS,
    ControlSpec,
    InertialSpec,
)
from controller.laws.model import GimbalParams, Vec3
from controller.numbers import (  # noqa: F401 (re-exported: the scenario's bounds)
    MAX_DAMPING_RATIO,
    MAX_RUN_CYCLES,
    MAX_RUN_DURATION_S,
    MAX_SAMPLE_PERIOD_S,
)
from controller.resources import SCENARIO_PACKAGE, package_dir
from controller.spec.drive_safety import (
    DriveSafetySpec,
    check_cross_tolerance,
    check_standstill,
    drive_safety_from_table,
)
from controller.spec.vehicle import (
    DEFAULT_SENSORS,
    SensorsSpec,
    VehicleSpec,
    sensors_from_table,
    vehicle_from_table,
)
from controller.tables import Table, check_mode_profile, check_number, in_file, read_toml
from controller.wire import specs
from controller.wire.contract import signal_range

SCENARIO_DIR = package_dir(SCENARIO_PACKAGE)  # package data, see controller/resources.py

DISTURBANCE_MODES = ("acceleration", "torque")


@dataclass(frozen=True, slots=True)
class DisturbanceSpec:
    """External disturbance on each joint: amplitude_i * sin(2 pi f t + phase).

    mode "acceleration" (default, the paper's Sec. V reading): the angular-acceleration
    disturbance a_i = amplitude_nm_i / axis_inertia_kgm2_i (rad/s^2) is imposed on each
    joint; the emulator applies the generalized torque M_true(q) a(t) so that exactly a(t)
    appears in qdd. Mode "torque": amplitude_nm_i sin(...) is applied directly as a
    generalized joint torque.
    """

    mode: str
    amplitude_nm: Vec3
    axis_inertia_kgm2: Vec3
    frequency_hz: float
    phase_rad: float

    def acceleration_amplitude_rad_s2(self) -> Vec3:
        """a_i = amplitude_nm_i / axis_inertia_kgm2_i, rad/s^2."""
        return tuple(a / m for a, m in zip(self.amplitude_nm, self.axis_inertia_kgm2, strict=True))  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class Scenario:
    """One run's complete description.

    nominal: the controller's model (matrix 35). plant: the true plant (nominal scaled by
    1 + inertia_fraction and 1 + friction_fraction). initial_angle_rad / initial_rate_rad_s:
    plant state at t = 0. steady_state_window_s: (start, end) of the window in which the
    peak steady-state error is measured. vehicle / sensors: the case motion and the inertial
    sensors (controller.spec.vehicle).
    """

    name: str
    duration_s: float
    sample_period_s: float
    nominal: GimbalParams
    inertia_fraction: float
    friction_fraction: float
    initial_angle_rad: Vec3
    initial_rate_rad_s: Vec3
    disturbance: DisturbanceSpec
    vehicle: VehicleSpec
    control: ControlSpec
    steady_state_window_s: tuple[float, float]
    faults: Mapping[str, Any] | None = None  # raw [faults]: plant_emulator.faults.spec parses it
    sensors: SensorsSpec = DEFAULT_SENSORS  # [sensors]: the case IMU and platform gyro
    drive_safety: DriveSafetySpec | None = None  # [drive_safety]: stop functions, brakes
    wire_profile: WireProfile = WireProfile.RELATIVE  # [bus] wire_profile
    design: str | None = None  # [scenario] design: what `gimbal-hil run` runs by default

    def __post_init__(self) -> None:
        # with_overrides (a --duration) comes through here too
        check_number("scenario.sample_period_s", self.sample_period_s, low=0.0,
                     high=MAX_SAMPLE_PERIOD_S,
                     low_open=True)
        check_run_duration("scenario.duration_s", self.duration_s, self.sample_period_s)

    @property
    def plant(self) -> GimbalParams:
        """The true plant's parameters."""
        return self.nominal.scaled(1.0 + self.inertia_fraction, 1.0 + self.friction_fraction)

    @property
    def cycles(self) -> int:
        """Number of control cycles in the run."""
        return int(round(self.duration_s / self.sample_period_s))


_DURATION_WHY = "at most MAX_RUN_DURATION_S = 24 h of simulated time"


def check_run_duration(name: str, duration_s: Any, period_s: float) -> float:
    """A run's length: finite, > 0, at least one period, at most MAX_RUN_DURATION_S and
    MAX_RUN_CYCLES cycles of `period_s`; ConfigError naming `name` otherwise."""
    duration = check_number(name, duration_s, low=0.0, high=MAX_RUN_DURATION_S, low_open=True,
                            why=_DURATION_WHY)
    cycles = duration / period_s
    if round(cycles) < 1:
        raise ConfigError(f"{name} must be at least one sample period ({period_s} s), "
                          f"got {duration_s!r}")
    if cycles > MAX_RUN_CYCLES:
        raise ConfigError(f"{name} = {duration_s!r} at a period of {period_s} s is "
                          f"{cycles:.3g} cycles, over the limit of {MAX_RUN_CYCLES} cycles of "
                          f"a run (MAX_RUN_CYCLES: 24 h at 1 kHz)")
    return duration


@dataclass(frozen=True, slots=True)
class WireLimits:
    """What the wire can carry, from the DBC's signal ranges: the encoder's angle and rate
    (AXIS_FB_* Angle, Rate) and the vehicle IMU's rates (VEHICLE_RATES RateP/Q/R), per axis.
    A scenario that starts or drives the plant beyond them is refused: the controller could
    not even see it."""

    angle_rad: tuple[tuple[float, float], ...]
    rate_rad_s: tuple[tuple[float, float], ...]
    vehicle_rate_rad_s: tuple[tuple[float, float], ...]

    @classmethod
    def from_dbc(cls) -> WireLimits:
        def ranges(messages, signal):
            return tuple(signal_range(m, signal)[:2] for m in messages)

        feedback = tuple(specs.AXIS_FB.values())
        return cls(
            angle_rad=ranges(feedback, "Angle"),
            rate_rad_s=ranges(feedback, "Rate"),
            vehicle_rate_rad_s=tuple(signal_range(specs.VEHICLE_RATES, s)[:2]
                                     for s in ("RateP", "RateQ", "RateR")),
        )


def _deg_bounds(ranges, what: str, messages, signal: str):
    low = tuple(math.degrees(lo) for lo, _ in ranges)
    high = tuple(math.degrees(hi) for _, hi in ranges)
    why = tuple(f"{what}, {m}.{signal}" for m in messages)
    return {"low": low, "high": high, "why": why}


def _deg3(values: Vec3) -> Vec3:
    return tuple(math.radians(v) for v in values)  # type: ignore[return-value]


def nominal_from_table(plant: Table) -> GimbalParams:
    """The nominal model from a table with ``friction_nms_rad`` and an ``inertia``
    sub-table (outer/inner/platform_kgm2); takes those keys, leaves the table open.
    Shared by the scenario's [plant] and the deployment configuration's [design.model]."""
    body = plant.table("inertia")
    nominal = GimbalParams(
        outer_kgm2=body.vec3("outer_kgm2", low=0.0, low_open=True),
        inner_kgm2=body.vec3("inner_kgm2", low=0.0, low_open=True),
        platform_kgm2=body.vec3("platform_kgm2", low=0.0, low_open=True),
        friction_nms_rad=plant.vec3("friction_nms_rad", low=0.0),
    )
    body.close()
    return nominal


def control_from_table(ctl: Table) -> ControlSpec:
    """The validated design specification (a whole table, closed here). Shared by the
    scenario's [control] and the deployment configuration's [design.control], so that
    both select a design through the same checks."""
    control = ControlSpec(
        settling_time_s=ctl.number("settling_time_s", low=0.0, low_open=True),
        damping_ratio=ctl.number("damping_ratio", low=0.0, high=MAX_DAMPING_RATIO, low_open=True),
        ude_tau_s=ctl.number("ude_tau_s", low=0.0, low_open=True),
        go_sign=ctl.choice("go_sign", GO_SIGNS),
        go_entries=ctl.choice("go_entries", GO_ENTRIES),
        torque_limit_nm=ctl.vec3("torque_limit_nm", low=0.0, low_open=True),
        ude2_filter_order=ctl.integer("ude2_filter_order", choices=UDE2_FILTER_ORDERS,
                                      default=2),
        stabilization=ctl.choice("stabilization", STABILIZATION_MODES, default="relative"),
        inertial=inertial_from_table(ctl.table("inertial", default={})),
    )
    ctl.close()
    return control


def inertial_from_table(t: Table) -> InertialSpec:
    """[control.inertial] (every key optional), closed here."""
    hold = t.number("follow_hold_deg", default=None, low=0.0, high=85.0, low_open=True,
                    why="below the 85 deg travel limit of the middle gimbal")
    spec = InertialSpec(
        source=t.choice("source", INERTIAL_SOURCES, default="direct"),
        follow_hold_deg=hold,
        follow_time_constant_s=t.number("follow_time_constant_s", default=10.0, low=0.0,
                                        low_open=True),
        gyro_bias_window_s=t.number("gyro_bias_window_s", default=10.0, low=0.0,
                                    low_open=True),
        case_imu_latency_s=t.number("case_imu_latency_s", default=0.0, low=0.0, high=0.1),
        latitude_deg=t.number("latitude_deg", default=None, low=-90.0, high=90.0),
        case_blend_hz=t.number("case_blend_hz", default=0.0, low=0.0, high=10.0),
    )
    t.close()
    return spec


def scenario_from_dict(
    data: dict[str, Any], limits: WireLimits | None = None, base_dir: Path | None = None
) -> Scenario:
    """Build and validate a Scenario from parsed TOML; `limits` (default: the DBC's) bound
    the initial state and the vehicle's rates by what the wire can carry; relative file
    names in it (a vehicle motion file) are taken from `base_dir` (default: the working
    directory)."""
    base_dir = Path(".") if base_dir is None else base_dir
    limits = limits if limits is not None else WireLimits.from_dbc()
    feedback = tuple(specs.AXIS_FB.values())
    root = Table(data, "")
    sc = root.table("scenario")
    name = sc.string("name")
    design = sc.choice("design", DESIGN_CHOICES, default=None)
    period_s = sc.number("sample_period_s", low=0.0, high=MAX_SAMPLE_PERIOD_S, low_open=True)
    duration_s = check_run_duration(sc.key("duration_s"), sc.raw("duration_s"), period_s)
    sc.close()

    plant = root.table("plant")
    nominal = nominal_from_table(plant)
    unc = plant.table("uncertainty")
    inertia_fraction = unc.number("inertia_fraction", low=-0.9, high=10.0)
    friction_fraction = unc.number("friction_fraction", low=-1.0, high=10.0)
    unc.close()
    init = plant.table("initial")
    initial_angle = _deg3(init.vec3(
        "angle_deg", **_deg_bounds(limits.angle_rad, "the encoder's range", feedback, "Angle")))
    initial_rate = _deg3(init.vec3(
        "rate_deg_s", **_deg_bounds(limits.rate_rad_s, "the encoder's rate range", feedback,
                                    "Rate")))
    init.close()
    plant.close()

    dist = root.table("disturbance")
    disturbance = DisturbanceSpec(
        mode=dist.choice("mode", DISTURBANCE_MODES),
        amplitude_nm=dist.vec3("amplitude_nm"),
        axis_inertia_kgm2=dist.vec3("axis_inertia_kgm2", low=0.0, low_open=True),
        frequency_hz=dist.number("frequency_hz", low=0.0),
        phase_rad=dist.number("phase_rad"),
    )
    dist.close()

    vehicle = vehicle_from_table(root.table("vehicle"), base_dir)
    _check_vehicle_rate(vehicle, limits)
    sensors = (sensors_from_table(root.table("sensors"))
               if root.raw("sensors", default=None) is not None else DEFAULT_SENSORS)

    control = control_from_table(root.table("control"))
    drive_safety = (drive_safety_from_table(root.table("drive_safety"))
                    if root.raw("drive_safety", default=None) is not None else None)
    if drive_safety is not None:
        check_cross_tolerance(drive_safety, max(control.torque_limit_nm))
        check_standstill(drive_safety, vehicle.acceleration_terms())
    bus = root.table("bus", default={})
    profile = bus.choice("wire_profile", PROFILE_NAMES, default=WireProfile.RELATIVE.profile_name)
    bus.close()
    check_mode_profile("control.stabilization", control.stabilization, "bus.wire_profile",
                       profile)

    met = root.table("metrics")
    start = met.number("steady_state_start_s", low=0.0)
    met.close()
    faults = root.raw("faults", default=None)  # plant_emulator.faults.spec parses it
    root.close()
    if start >= duration_s:
        raise ConfigError(
            f"metrics.steady_state_start_s ({start}) must be < scenario.duration_s ({duration_s})"
        )
    return Scenario(
        name=name,
        duration_s=duration_s,
        sample_period_s=period_s,
        nominal=nominal,
        inertia_fraction=inertia_fraction,
        friction_fraction=friction_fraction,
        initial_angle_rad=initial_angle,
        initial_rate_rad_s=initial_rate,
        disturbance=disturbance,
        vehicle=vehicle,
        control=control,
        steady_state_window_s=(start, duration_s),
        faults=MappingProxyType(faults) if isinstance(faults, dict) else faults,
        sensors=sensors,
        drive_safety=drive_safety,
        wire_profile=profile_of(profile),
        design=design,
    )


DESIGN_CHOICES = tuple(DESIGN_NAMES)
"""[scenario] design: the design names of the command line."""
PROFILE_NAMES = tuple(p.profile_name for p in WireProfile)
"""The wire profiles a [bus] wire_profile names (the DBC's WireProfileNames, in order)."""


def profile_of(name: str) -> WireProfile:
    """The WireProfile of a validated name."""
    return next(p for p in WireProfile if p.profile_name == name)


def _check_vehicle_rate(vehicle: VehicleSpec, limits: WireLimits) -> None:
    """The rocking and the turn within the IMU's range on every case axis."""
    bound = vehicle.rate_bound_rad_s()
    lo, hi = min(limits.vehicle_rate_rad_s, key=lambda r: r[1] - r[0])
    reach = min(-lo, hi)
    if bound > reach:
        raise ConfigError(
            f"vehicle: the rocking and turn can reach {bound:.4g} rad/s on a case axis (the sum "
            f"of their Euler-rate amplitudes), beyond the IMU's range +-{reach:g} rad/s "
            f"({specs.VEHICLE_RATES}.RateP/Q/R)"
        )


def scenario_path(name_or_path: str | Path) -> Path:
    """A path as given, or a shipped scenario's by name (scenarios/<name>.toml)."""
    path = Path(name_or_path)
    return SCENARIO_DIR / f"{name_or_path}.toml" if not path.suffix and not path.exists() \
        else path


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario by name (scenarios/<name>.toml) or by path; every error is one
    ConfigError line naming the file and the key."""
    path = scenario_path(name_or_path)
    data = read_toml(path, "scenario")
    with in_file(path):
        return scenario_from_dict(data, base_dir=path.parent)


def with_overrides(scenario: Scenario, **changes: Any) -> Scenario:
    """A copy of the scenario with top-level fields replaced (validated by the types)."""
    return replace(scenario, **changes)
