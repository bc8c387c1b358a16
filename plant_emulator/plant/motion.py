"""Vehicle (case) motion profiles: the case attitude, body rate and its derivative at any
time, exactly (pure: frozen dataclasses, plain floats in the evaluation path).

Reference frame: local level, NED (x north, y east, z down); case axes x forward,
y right, z down.  Attitudes follow :mod:`plant_emulator.plant.attitude` (scalar first,
case axes into NED axes); Euler angles are the Z-Y-X aircraft sequence,
attitude = Rz(yaw) Ry(pitch) Rx(roll), yaw the heading (positive east of north).

Every profile has ``state(t_s) -> (attitude, w_rad_s, wd_rad_s2)``: the case attitude
relative to NED, the case's angular velocity relative to NED in case axes (p, q, r) and
its time derivative.  :class:`CaseMotion` adds the Earth's rotation (optional, off by
default) and gives what the plant's equations of motion and the gyros need: the case's
angular velocity relative to inertial space.

Profiles:

* :class:`EulerMotion`: each Euler angle a sum of sinusoids plus an offset and a constant
  rate (sinusoidal rocking per axis, sums of it, a constant-rate turn combined with the
  rocking); the body rates and their derivatives from the Euler-rate kinematics,
  analytically.  The forward map from Euler rates to body rates has no singularity, so
  any pitch is allowed.  :func:`superpose` adds profiles angle by angle (a sum of Euler
  angles, not a product of rotations).
* :class:`RandomMotionSpec`: band-limited random motion with a seed, built as an
  :class:`EulerMotion` (a finite sum of sinusoids: exact and deterministic).
* :class:`~plant_emulator.plant.motion_recorded.RecordedRates` and
  :class:`~plant_emulator.plant.motion_recorded.RecordedAttitude`: a recorded motion file
  (:func:`~plant_emulator.plant.motion_recorded.load_motion_file`, CSV or Parquet).

Earth rate (:class:`CaseMotion`, ``latitude_deg``): NED turns relative to inertial space
at the Earth's rate resolved at the latitude, w_ie^n = W (cos L, 0, -sin L), W = 7.292115e-5
rad/s (15.04 deg/h).  The transport rate of a moving vehicle over the curved Earth
(v/R: 1.6e-6 rad/s at 10 m/s) is not modelled.  Default: excluded (latitude_deg None):
NED is then taken as inertial, so a still case is exactly still (w = wd = 0, the plant's
still fast path, the paper's Table 1 unchanged).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from controller.errors import ConfigError
from controller.laws.model import ZERO3, Vec3
from plant_emulator.plant.attitude import (
    Quat,
    quat_exp,
    quat_from_euler_zyx,
    quat_rotate_inverse,
)

CaseState = tuple[Quat, Vec3, Vec3]

# The Earth's rotation rate relative to inertial space, rad/s (WGS 84: 7.292115e-5).
EARTH_RATE_RAD_S = 7.292115e-5

_DEG = math.pi / 180.0


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    return value


def _vec3(name: str, value: Sequence[float]) -> Vec3:
    v = tuple(float(x) for x in value)
    if len(v) != 3:
        raise ConfigError(f"{name} must have 3 entries, got {len(v)}")
    for i, x in enumerate(v):
        _finite(f"{name}[{i}]", x)
    return v  # type: ignore[return-value]


class MotionProfile(Protocol):
    def state(self, t_s: float) -> CaseState: ...


# --------------------------------------------------------------------------- Euler profiles


def euler_zyx_state(roll: Vec3, pitch: Vec3, yaw: Vec3) -> CaseState:
    """The attitude, body rate and its derivative from Z-Y-X Euler angles, each given as
    (angle rad, rate rad/s, acceleration rad/s^2).

    With r, p, y = roll, pitch, yaw (the Euler-rate kinematics, differentiated by the chain
    rule for wd):
        p = r' - y' sin p;  q = p' cos r + y' sin r cos p;  r = -p' sin r + y' cos r cos p
    """
    r, rd, rdd = roll
    p, pd, pdd = pitch
    y, yd, ydd = yaw
    sr, cr = math.sin(r), math.cos(r)
    sp, cp = math.sin(p), math.cos(p)
    w = (rd - yd * sp, pd * cr + yd * sr * cp, -pd * sr + yd * cr * cp)
    wd = (
        rdd - ydd * sp - yd * pd * cp,
        pdd * cr - pd * rd * sr + ydd * sr * cp + yd * (rd * cr * cp - pd * sr * sp),
        -pdd * sr - pd * rd * cr + ydd * cr * cp - yd * (rd * sr * cp + pd * cr * sp),
    )
    return quat_from_euler_zyx(r, p, y), w, wd


@dataclass(frozen=True, slots=True)
class Sinusoid:
    """amplitude_deg * sin(2 pi frequency_hz t + phase_deg)."""

    amplitude_deg: float
    frequency_hz: float
    phase_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("amplitude_deg", "frequency_hz", "phase_deg"):
            object.__setattr__(self, name, _finite(name, getattr(self, name)))
        if self.amplitude_deg < 0.0:
            raise ConfigError(f"amplitude_deg must be >= 0, got {self.amplitude_deg!r}")
        if self.frequency_hz < 0.0:
            raise ConfigError(f"frequency_hz must be >= 0, got {self.frequency_hz!r}")


def sinusoid_sums(terms, t_s: float, angle: float, rate: float) -> Vec3:
    """(angle, rate, 0) plus each term's sinusoid at t_s: terms are rows (omega, phase, a,
    a * omega, a * omega * omega) (a * w * c is (a * w) * c, a * w * w * s ((a * w) * w) * s:
    the same floats as the products formed at the call). Straight-line arithmetic of math
    and its arguments: plant.compiled compiles this same source (a 2-d array of the rows)."""
    accel = 0.0
    sin, cos = math.sin, math.cos
    for w, ph, a, aw, aww in terms:
        x = w * t_s + ph
        s = sin(x)
        angle += a * s
        rate += aw * cos(x)
        accel -= aww * s
    return (angle, rate, accel)


_fast_sums: list[Callable | None] = [None]
"""sinusoid_sums compiled (plant.compiled.enable sets it where numba is there and gives the
pure bits), or None: the pure function."""


def euler_signals_state(rows_r, offset_r, rate_r, rows_p, offset_p, rate_p, rows_y, offset_y,
                        rate_y, t_s: float) -> CaseState:
    """EulerMotion.state from each angle's (rows, offset_deg, rate_deg_s) (AngleSignal's
    _rows and fields): its evaluate's operations for roll, pitch and yaw (no rows: the
    sums add nothing), then euler_zyx_state.  plant.compiled compiles this same source
    (the rows as 2-d arrays), so that a case state is one call."""
    roll = sinusoid_sums(rows_r, t_s, (offset_r + rate_r * t_s) * _DEG, rate_r * _DEG)
    pitch = sinusoid_sums(rows_p, t_s, (offset_p + rate_p * t_s) * _DEG, rate_p * _DEG)
    yaw = sinusoid_sums(rows_y, t_s, (offset_y + rate_y * t_s) * _DEG, rate_y * _DEG)
    return euler_zyx_state(roll, pitch, yaw)


_fast_state: list[Callable | None] = [None]
"""euler_signals_state compiled (set with _fast_sums), or None: EulerMotion.state's pure
path."""


@dataclass(frozen=True, slots=True)
class AngleSignal:
    """One Euler angle: offset_deg + rate_deg_s t + sum of sinusoids, deg."""

    offset_deg: float = 0.0
    rate_deg_s: float = 0.0
    sinusoids: tuple[Sinusoid, ...] = ()
    # (amplitude rad, omega rad/s, phase rad) of each sinusoid with a nonzero amplitude
    _terms: tuple[tuple[float, float, float], ...] = field(init=False, repr=False, compare=False)
    # each term as (omega, phase, a, a * omega, a * omega * omega): evaluate's products of
    # the constants, formed once in its order of operations (the same floats)
    _products: tuple[tuple[float, float, float, float, float], ...] = field(
        init=False, repr=False, compare=False)
    _rows: np.ndarray = field(init=False, repr=False, compare=False)  # the same, an array

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset_deg", _finite("offset_deg", self.offset_deg))
        object.__setattr__(self, "rate_deg_s", _finite("rate_deg_s", self.rate_deg_s))
        sines = tuple(self.sinusoids)
        for s in sines:
            if not isinstance(s, Sinusoid):
                raise ConfigError(f"sinusoids must be Sinusoid, got {type(s).__name__}")
        object.__setattr__(self, "sinusoids", sines)
        terms = tuple(
            (s.amplitude_deg * _DEG, 2.0 * math.pi * s.frequency_hz, s.phase_deg * _DEG)
            for s in sines
            if s.amplitude_deg != 0.0
        )
        object.__setattr__(self, "_terms", terms)
        products = tuple((w, ph, a, a * w, a * w * w) for a, w, ph in terms)
        object.__setattr__(self, "_products", products)
        object.__setattr__(self, "_rows", np.array(products, dtype=np.float64).reshape(-1, 5))

    @property
    def is_constant(self) -> bool:
        """True when the angle never changes (its rate and acceleration are 0 always)."""
        return self.rate_deg_s == 0.0 and all(w == 0.0 for _, w, _ in self._terms)

    def evaluate(self, t_s: float) -> Vec3:
        """(angle rad, rate rad/s, acceleration rad/s^2) at t_s."""
        angle = (self.offset_deg + self.rate_deg_s * t_s) * _DEG
        rate = self.rate_deg_s * _DEG
        products = self._products
        if not products:
            return (angle, rate, 0.0)
        fast = _fast_sums[0]
        if fast is not None:
            out = fast(self._rows, t_s, angle, rate)
            if math.isfinite(out[0] + out[1] + out[2]):
                return out  # else Python's raise (the sine of an infinity) or value
        return sinusoid_sums(products, t_s, angle, rate)


_STILL = AngleSignal()


@dataclass(frozen=True, slots=True)
class EulerMotion:
    """The case attitude Rz(yaw) Ry(pitch) Rx(roll) with each angle an :class:`AngleSignal`.

    Body rates and their derivatives analytically (:func:`euler_zyx_state`).
    """

    roll: AngleSignal = _STILL
    pitch: AngleSignal = _STILL
    yaw: AngleSignal = _STILL
    # euler_signals_state's arguments but the time: each angle's (rows, offset, rate)
    _signals: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "yaw"):
            if not isinstance(getattr(self, name), AngleSignal):
                raise ConfigError(f"{name} must be an AngleSignal")
        object.__setattr__(self, "_signals", tuple(
            x for a in (self.roll, self.pitch, self.yaw)
            for x in (a._rows, a.offset_deg, a.rate_deg_s)))

    @property
    def is_still(self) -> bool:
        """True when the case never moves relative to NED (w = wd = 0 at all times)."""
        return self.roll.is_constant and self.pitch.is_constant and self.yaw.is_constant

    def state(self, t_s: float) -> CaseState:
        fast = _fast_state[0]
        if fast is not None:
            out = fast(*self._signals, t_s)
            (a, b, c, d), (e, f, g), (h, i, j) = out
            if math.isfinite(a + b + c + d + e + f + g + h + i + j):
                return out  # else Python's raise (the sine of an infinity) or value
        return euler_zyx_state(
            self.roll.evaluate(t_s), self.pitch.evaluate(t_s), self.yaw.evaluate(t_s)
        )


def rocking(
    amplitude_deg: Sequence[float],
    frequency_hz: Sequence[float],
    phase_deg: Sequence[float] = ZERO3,
    *,
    heading_deg: float = 0.0,
    heading_rate_deg_s: float = 0.0,
) -> EulerMotion:
    """Sinusoidal rocking per axis, roll/pitch/yaw_j = A_j sin(2 pi f_j t + phase_j), deg,
    about a heading that turns at a constant heading_rate_deg_s (a constant-rate turn)."""
    a = _vec3("amplitude_deg", amplitude_deg)
    f = _vec3("frequency_hz", frequency_hz)
    ph = _vec3("phase_deg", phase_deg)
    roll, pitch, yaw = (AngleSignal(sinusoids=(Sinusoid(a[j], f[j], ph[j]),)) for j in range(3))
    yaw = AngleSignal(
        offset_deg=heading_deg, rate_deg_s=heading_rate_deg_s, sinusoids=yaw.sinusoids
    )
    return EulerMotion(roll=roll, pitch=pitch, yaw=yaw)


def superpose(*motions: EulerMotion) -> EulerMotion:
    """The profile whose Euler angles are the sums of the given profiles' angles."""

    def add(signals: Sequence[AngleSignal]) -> AngleSignal:
        return AngleSignal(
            offset_deg=sum(s.offset_deg for s in signals),
            rate_deg_s=sum(s.rate_deg_s for s in signals),
            sinusoids=tuple(x for s in signals for x in s.sinusoids),
        )

    return EulerMotion(
        roll=add([m.roll for m in motions]),
        pitch=add([m.pitch for m in motions]),
        yaw=add([m.yaw for m in motions]),
    )


@dataclass(frozen=True, slots=True)
class RandomMotionSpec:
    """Band-limited random rocking with a seed, as a finite sum of sinusoids.

    Each Euler angle (independently) has the one-sided PSD of a damped oscillator driven by
    white noise (a vehicle's roll and pitch response to waves or terrain),
        S(f) ~ 1 / ((1 - (f/natural_hz)^2)^2 + (2 damping_ratio f/natural_hz)^2),
    cut off above cutoff_hz, and the RMS rms_deg[j].  The band (0, cutoff_hz] is cut into
    `components` equal bins of width df; component k has a frequency drawn uniformly in its
    bin (so the sum does not repeat with period 1/df), a phase uniform in [0, 360) deg and
    the amplitude sqrt(2 S(f_k) df), all scaled so that the RMS is rms_deg exactly.  Drawn
    once with numpy.random.default_rng(seed): the same seed gives the same motion.
    """

    seed: int
    rms_deg: Vec3
    natural_hz: float
    damping_ratio: float
    cutoff_hz: float
    components: int = 24

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        rms = _vec3("rms_deg", self.rms_deg)
        if any(x < 0.0 for x in rms):
            raise ConfigError(f"rms_deg must be >= 0, got {rms!r}")
        object.__setattr__(self, "rms_deg", rms)
        for name in ("natural_hz", "damping_ratio", "cutoff_hz"):
            v = _finite(name, getattr(self, name))
            if v <= 0.0:
                raise ConfigError(f"{name} must be > 0, got {v!r}")
            object.__setattr__(self, name, v)
        if (
            not isinstance(self.components, int)
            or isinstance(self.components, bool)
            or self.components < 1
        ):
            raise ConfigError(f"components must be an integer >= 1, got {self.components!r}")

    def psd_shape(self, frequency_hz: float) -> float:
        """The unscaled PSD S(f) (0 above cutoff_hz)."""
        if frequency_hz > self.cutoff_hz:
            return 0.0
        x = frequency_hz / self.natural_hz
        return 1.0 / ((1.0 - x * x) ** 2 + (2.0 * self.damping_ratio * x) ** 2)

    def euler(self) -> EulerMotion:
        """The profile (numpy only here, at construction)."""
        import numpy as np

        rng = np.random.default_rng(self.seed)
        n = self.components
        df = self.cutoff_hz / n
        signals = []
        for rms in self.rms_deg:
            u = rng.uniform(0.0, 1.0, n)
            phase = rng.uniform(0.0, 360.0, n)
            f = (np.arange(n) + u) * df
            amp = np.sqrt(2.0 * np.array([self.psd_shape(float(x)) for x in f]) * df)
            total = math.sqrt(float(np.sum(amp * amp)) / 2.0)
            amp = amp * (rms / total)
            signals.append(
                AngleSignal(
                    sinusoids=tuple(
                        Sinusoid(float(a), float(fk), float(p))
                        for a, fk, p in zip(amp, f, phase, strict=True)
                    )
                )
            )
        return EulerMotion(roll=signals[0], pitch=signals[1], yaw=signals[2])


# --------------------------------------------------------------------------- Earth rate


@dataclass(frozen=True, slots=True)
class CaseMotion:
    """A profile relative to NED, plus the Earth's rotation (latitude_deg None: excluded).

    ``state`` gives the case attitude relative to NED, and its angular velocity and
    acceleration relative to inertial space in case axes (what the plant's eqs. of motion
    and gyros see): w_ib = w_nb + C_bn w_ie^n, wd_ib = wd_nb - w_nb x (C_bn w_ie^n)
    (w_ie^n is constant in NED for a vehicle that stays at its latitude).
    """

    profile: MotionProfile
    latitude_deg: float | None = None
    _earth_n: Vec3 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not callable(getattr(self.profile, "state", None)):
            raise ConfigError("profile must have a state(t_s) method")
        if self.latitude_deg is None:
            object.__setattr__(self, "_earth_n", ZERO3)
            return
        lat = _finite("latitude_deg", self.latitude_deg)
        if not -90.0 <= lat <= 90.0:
            raise ConfigError(f"latitude_deg must be in [-90, 90], got {lat!r}")
        object.__setattr__(self, "latitude_deg", lat)
        object.__setattr__(
            self,
            "_earth_n",
            (
                EARTH_RATE_RAD_S * math.cos(lat * _DEG),
                0.0,
                -EARTH_RATE_RAD_S * math.sin(lat * _DEG),
            ),
        )

    @property
    def is_still(self) -> bool:
        """True when w = wd = 0 at all times (no Earth rate and a still Euler profile)."""
        return (
            self.latitude_deg is None
            and isinstance(self.profile, EulerMotion)
            and self.profile.is_still
        )

    def state(self, t_s: float) -> CaseState:
        q, w, wd = self.profile.state(t_s)
        if self.latitude_deg is None:
            return q, w, wd
        e = quat_rotate_inverse(q, self._earth_n)
        return (
            q,
            (w[0] + e[0], w[1] + e[1], w[2] + e[2]),
            (
                wd[0] - (w[1] * e[2] - w[2] * e[1]),
                wd[1] - (w[2] * e[0] - w[0] * e[2]),
                wd[2] - (w[0] * e[1] - w[1] * e[0]),
            ),
        )

    def reference_attitude(self, t_s: float) -> Quat:
        """NED's attitude relative to the inertial frame that coincides with NED at t = 0:
        a turn of W t about the Earth's axis (identity when the Earth rate is excluded)."""
        e = self._earth_n
        return quat_exp((e[0] * t_s, e[1] * t_s, e[2] * t_s))
