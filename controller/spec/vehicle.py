"""The scenario's vehicle (case) motion and inertial sensors, as validated data.

Pure specification: what the TOML says, checked and in the units of its keys. The emulator
turns it into a motion profile (plant_emulator.plant.vehicle.case_motion) and gyro models
(plant_emulator.plant.sensors); this layer does not import them.

Frames (those of plant_emulator.plant.motion): the reference frame is local level, NED
(x north, y east, z down); the case axes are x forward, y right, z down; the case attitude
is Rz(yaw) Ry(pitch) Rx(roll) (Z-Y-X Euler angles, yaw the heading).

``[vehicle]`` keys, every one optional (an empty table is the paper's still case):

* ``[[vehicle.rocking]]`` (any number, summed angle by angle): ``amplitude_deg`` = [roll,
  pitch, yaw] (>= 0), ``frequency_hz`` (one for all three axes, or three), ``phase_deg``
  (three; default [0, 0, 0]): each Euler angle A sin(2 pi f t + phase). The motion is an
  attitude, symmetric about the heading: +-5 deg rocks from -5 to +5 deg.
* ``heading_deg``, ``heading_rate_deg_s``: the yaw offset and a constant-rate turn.
* ``[vehicle.random]``: band-limited random rocking with a seed: ``seed``, ``rms_deg`` (three),
  ``corner_hz``, ``cutoff_hz``, optional ``damping_ratio`` (default 1/sqrt 2: the PSD is
  then 1/(1 + (f/corner_hz)^4), a second-order Butterworth whose -3 dB point is corner_hz)
  and ``components`` (sinusoids per angle, default 24).
* ``[vehicle.file]``: a recorded motion, ``path`` (CSV or Parquet; relative to the scenario
  file's directory) and optional ``kind`` (auto, rates, quaternion, euler; see
  plant_emulator.plant.motion_recorded.load_motion_file). Excludes the keys above.
* ``latitude_deg``: the Earth's rotation at this latitude is added to the case's inertial
  rate (15.04 deg/h). Absent: the Earth rate is EXCLUDED: NED is then taken as inertial, and
  a still case is exactly still.

The keys of an earlier version, ``rate_amplitude_rad_s`` / ``rate_frequency_hz`` (case rates
a sin(2 pi f t)), are refused with a pointer to ``[[vehicle.rocking]]``: their attitude was
one-sided (a "+-5 deg" rocking tilted 0 .. 10 deg) and no shipped scenario moved with them.

``[sensors]`` (optional): ``case_imu`` = a gyro preset (GYRO_PRESETS) for the vehicle IMU whose
output VEHICLE_RATES carries (absent: the true case rate at the sample instant, as an ideal
rate sensor), ``case_imu_seed``; ``platform_gyro`` (default "ideal") and
``platform_gyro_seed`` for the gyro on the platform (inner body).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.errors import ConfigError
from controller.laws.model import ZERO3, Vec3

# The gyro presets of plant_emulator.plant.sensors (which checks at import that its table
# has exactly these names): listed here so that a scenario is validated on load.
GYRO_PRESETS = ("tactical_fog", "adis16495", "industrial_mems", "ideal")
MOTION_FILE_KINDS = ("auto", "rates", "quaternion", "euler")
BUTTERWORTH_DAMPING = 1.0 / math.sqrt(2.0)
LEGACY_RATE_KEYS = ("rate_amplitude_rad_s", "rate_frequency_hz")


def _finite_vec(name: str, value: Any, low: float | None = None) -> Vec3:
    v = tuple(float(x) for x in value)
    if len(v) != 3:
        raise ConfigError(f"{name} must have 3 entries, got {len(v)}")
    for i, x in enumerate(v):
        if not math.isfinite(x) or (low is not None and x < low):
            bound = f" and >= {low}" if low is not None else ""
            raise ConfigError(f"{name}[{i}] must be finite{bound}, got {x!r}")
    return v  # type: ignore[return-value]


def _finite(name: str, value: Any, low: float | None = None, low_open: bool = False) -> float:
    x = float(value)
    bad = not math.isfinite(x) or (
        low is not None and (x < low or (low_open and x == low))
    )
    if bad:
        bound = "" if low is None else f" and {'>' if low_open else '>='} {low}"
        raise ConfigError(f"{name} must be finite{bound}, got {value!r}")
    return x


@dataclass(frozen=True, slots=True)
class RockingSpec:
    """One sinusoidal rocking: Euler angle j = amplitude_deg[j] sin(2 pi frequency_hz[j] t +
    phase_deg[j]), deg (j: roll, pitch, yaw)."""

    amplitude_deg: Vec3
    frequency_hz: Vec3
    phase_deg: Vec3 = ZERO3

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude_deg", _finite_vec("amplitude_deg",
                                                              self.amplitude_deg, 0.0))
        object.__setattr__(self, "frequency_hz", _finite_vec("frequency_hz",
                                                             self.frequency_hz, 0.0))
        object.__setattr__(self, "phase_deg", _finite_vec("phase_deg", self.phase_deg))

    @property
    def moves(self) -> bool:
        return any(a > 0.0 and f > 0.0
                   for a, f in zip(self.amplitude_deg, self.frequency_hz, strict=True))


@dataclass(frozen=True, slots=True)
class RandomSpec:
    """Band-limited random rocking (plant_emulator.plant.motion.RandomMotionSpec with
    natural_hz = corner_hz)."""

    seed: int
    rms_deg: Vec3
    corner_hz: float
    cutoff_hz: float
    damping_ratio: float = BUTTERWORTH_DAMPING
    components: int = 24

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        object.__setattr__(self, "rms_deg", _finite_vec("rms_deg", self.rms_deg, 0.0))
        for name in ("corner_hz", "cutoff_hz", "damping_ratio"):
            object.__setattr__(self, name, _finite(name, getattr(self, name), 0.0, True))
        if (isinstance(self.components, bool) or not isinstance(self.components, int)
                or self.components < 1):
            raise ConfigError(f"components must be an integer >= 1, got {self.components!r}")

    @property
    def moves(self) -> bool:
        return any(r > 0.0 for r in self.rms_deg)


@dataclass(frozen=True, slots=True)
class MotionFileSpec:
    """A recorded vehicle motion file (CSV or Parquet) and its column kind."""

    path: Path
    kind: str = "auto"

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        if self.kind not in MOTION_FILE_KINDS:
            raise ConfigError(f"kind must be one of {MOTION_FILE_KINDS}, got {self.kind!r}")


@dataclass(frozen=True, slots=True)
class VehicleSpec:
    """The case's motion relative to NED, and whether the Earth's rotation is modelled
    (latitude_deg None: excluded). See the module docstring for the frames."""

    rocking: tuple[RockingSpec, ...] = ()
    heading_deg: float = 0.0
    heading_rate_deg_s: float = 0.0
    random: RandomSpec | None = None
    file: MotionFileSpec | None = None
    latitude_deg: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "rocking", tuple(self.rocking))
        for r in self.rocking:
            if not isinstance(r, RockingSpec):
                raise ConfigError(f"rocking must hold RockingSpec, got {type(r).__name__}")
        object.__setattr__(self, "heading_deg", _finite("heading_deg", self.heading_deg))
        object.__setattr__(self, "heading_rate_deg_s",
                           _finite("heading_rate_deg_s", self.heading_rate_deg_s))
        if self.latitude_deg is not None:
            lat = _finite("latitude_deg", self.latitude_deg)
            if not -90.0 <= lat <= 90.0:
                raise ConfigError(f"latitude_deg must be in [-90, 90], got {lat!r}")
            object.__setattr__(self, "latitude_deg", lat)
        if self.file is not None and (self.rocking or self.random is not None
                                      or self.heading_deg or self.heading_rate_deg_s):
            raise ConfigError("file: a recorded motion replaces rocking, random and heading "
                              "(give either the file or the profiles)")

    def rate_bound_rad_s(self) -> float:
        """A bound of every case-axis rate of the rocking and the turn, rad/s: the sum of
        their Euler-rate amplitudes, 2 pi f A per term plus |heading rate| (the body rate is
        the sum of the three Euler rates along unit vectors). The random and recorded
        motions are not included."""
        total = abs(self.heading_rate_deg_s)
        for r in self.rocking:
            total += sum(2.0 * math.pi * f * a
                         for a, f in zip(r.amplitude_deg, r.frequency_hz, strict=True))
        return math.radians(total)

    def acceleration_terms(self) -> tuple[tuple[float, float], ...]:
        """The rocking's Euler-angle accelerations as (amplitude rad/s^2, omega rad/s)
        pairs, (2 pi f)^2 A and 2 pi f per term (their sum bounds every case axis's, the
        Euler rates' products aside); the turn at a constant rate adds none. The random and
        recorded motions are not included."""
        return tuple(((2.0 * math.pi * f) ** 2 * math.radians(a), 2.0 * math.pi * f)
                     for r in self.rocking
                     for a, f in zip(r.amplitude_deg, r.frequency_hz, strict=True) if a and f)

    @property
    def is_still(self) -> bool:
        """True when the case never turns relative to inertial space (w = wd = 0 always)."""
        return (
            self.latitude_deg is None
            and self.file is None
            and self.heading_rate_deg_s == 0.0
            and not any(r.moves for r in self.rocking)
            and (self.random is None or not self.random.moves)
        )


STILL = VehicleSpec()


@dataclass(frozen=True, slots=True)
class SensorsSpec:
    """The inertial sensors' presets and seeds (see the module docstring)."""

    case_imu: str | None = None
    case_imu_seed: int = 1
    platform_gyro: str = "ideal"
    platform_gyro_seed: int = 2

    def __post_init__(self) -> None:
        for name in ("case_imu", "platform_gyro"):
            value = getattr(self, name)
            if value is not None and value not in GYRO_PRESETS:
                raise ConfigError(f"{name} must be one of {GYRO_PRESETS}, got {value!r}")
        for name in ("case_imu_seed", "platform_gyro_seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ConfigError(f"{name} must be an integer >= 0, got {value!r}")


DEFAULT_SENSORS = SensorsSpec()


def _frequency(table, key: str) -> Vec3:
    """One frequency for the three axes, or three."""
    if isinstance(table.raw(key), list):
        return table.vec3(key, low=0.0)
    f = table.number(key, low=0.0)
    return (f, f, f)


def vehicle_from_table(veh, base_dir: Path) -> VehicleSpec:
    """The [vehicle] table (a controller table: its typed getters name the keys), closed
    here. A motion file's relative path is taken from `base_dir`."""
    for key in LEGACY_RATE_KEYS:
        if veh.raw(key, default=None) is not None:
            raise ConfigError(
                f"{veh.key(key)} is no longer read: the case motion is an attitude now; "
                f"write [[vehicle.rocking]] amplitude_deg = [...], frequency_hz = ..., "
                f"phase_deg = [...] (or leave [vehicle] empty for a still case)"
            )
    rocking = []
    for t in veh.tables("rocking", default=()):
        rocking.append(_construct(t, RockingSpec, amplitude_deg=t.vec3("amplitude_deg", low=0.0),
                                  frequency_hz=_frequency(t, "frequency_hz"),
                                  phase_deg=t.vec3("phase_deg", default=ZERO3)))
    random = None
    if veh.raw("random", default=None) is not None:
        t = veh.table("random")
        random = _construct(
            t, RandomSpec,
            seed=t.integer("seed", low=0),
            rms_deg=t.vec3("rms_deg", low=0.0),
            corner_hz=t.number("corner_hz", low=0.0, low_open=True),
            cutoff_hz=t.number("cutoff_hz", low=0.0, low_open=True),
            damping_ratio=t.number("damping_ratio", default=BUTTERWORTH_DAMPING, low=0.0,
                                   low_open=True),
            components=t.integer("components", default=24, low=1),
        )
    file = None
    if veh.raw("file", default=None) is not None:
        t = veh.table("file")
        path = Path(t.string("path"))
        file = _construct(t, MotionFileSpec, path=path if path.is_absolute() else base_dir / path,
                          kind=t.choice("kind", MOTION_FILE_KINDS, default="auto"))
    spec = _construct(
        veh, VehicleSpec,
        rocking=tuple(rocking),
        heading_deg=veh.number("heading_deg", default=0.0),
        heading_rate_deg_s=veh.number("heading_rate_deg_s", default=0.0),
        random=random,
        file=file,
        latitude_deg=veh.number("latitude_deg", default=None, low=-90.0, high=90.0),
    )
    return spec


def sensors_from_table(sen) -> SensorsSpec:
    """The [sensors] table, closed here."""
    return _construct(
        sen, SensorsSpec,
        case_imu=sen.choice("case_imu", GYRO_PRESETS, default=None),
        case_imu_seed=sen.integer("case_imu_seed", default=1, low=0),
        platform_gyro=sen.choice("platform_gyro", GYRO_PRESETS, default="ideal"),
        platform_gyro_seed=sen.integer("platform_gyro_seed", default=2, low=0),
    )


def installed_sensors_from_table(sen) -> SensorsSpec:
    """A deployment's [sensors], closed here: the installed units' presets only (the seeds
    draw the bench emulator's noise and are unknown keys on a deployment)."""
    return _construct(
        sen, SensorsSpec,
        case_imu=sen.choice("case_imu", GYRO_PRESETS, default=None),
        platform_gyro=sen.choice("platform_gyro", GYRO_PRESETS, default="ideal"),
    )


def _construct(table, cls, **kwargs):
    """cls(**kwargs) from `table` (closed first); its validation errors name the table."""
    table.close()
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise ConfigError(f"{table.path or 'scenario'}: {err}") from err


PRESET_KEYS = {"case_imu": "case IMU", "platform_gyro": "platform gyro"}
"""The [sensors] keys a deployment on a real bus with an inertial profile must state."""


def require_presets(sensors, profile: str, interface: str) -> None:
    """A deployment whose profile carries the inertial sensors (inertial, fd) on a real bus
    (`profile` on `interface`) states [sensors] case_imu and platform_gyro (`sensors`: the
    raw table, None if absent): the presets are what the indirect prediction's rate filter
    weighs the case IMU's noise by and what the cross-check's gates are made of, and a key
    left out would make that sensor an ideal one ("ideal" stated is the integrator's
    call). One ConfigError line naming the first key missing."""
    for key, what in PRESET_KEYS.items():
        if not isinstance(sensors, dict) or key not in sensors:
            raise ConfigError(
                f'sensors.{key}: bus.wire_profile "{profile}" on {interface} needs [sensors] '
                f"{key}, the installed {what}'s preset ({', '.join(GYRO_PRESETS)}): the "
                f"inertial modes and the cross-check weigh its noise")
