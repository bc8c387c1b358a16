"""Inertial sensors: a gyro triad with a seeded error model, delta-angle output (pure core:
a frozen, validated :class:`GyroSpec`; a small stateful :class:`Gyro` whose per-sample
path is plain floats).

One model serves the platform gyro (mounted on the inner body, the platform) and the case
IMU.  Each call :meth:`Gyro.sample` is one output sample on the controller's SYNC: it
takes the TRUE rotation increment of the body since the previous sample (rad, body axes)
and returns the emitted delta angles with a saturation flag.

Why the increment and not the rate: the emulator knows the body's exact attitude at every
SYNC (the case attitude from its motion profile times the gimbal rotation of the
integrated joint angles); ``attitude.rotation_increment(q_prev, q_now)`` is the exact
angle the body turned through, so an ideal sensor integrated by the controller as
``q <- q exp(delta)`` reproduces the true attitude to rounding, with no sub-rate to choose
and no integration error of a rate sampled once per SYNC.  (A real delta-angle gyro sums
the rate per axis, which differs from the rotation vector by the coning term
1/2 int(alpha x w) dt: second order in the rate, below 1e-10 rad per 1 ms sample at the
platform's rates.)  Range and saturation are checked on the mean rate over the sample,
delta / dt.

The chain, per axis, per sample of period dt (the precomputed period; another dt,
e.g. after a stall, takes the same model with its own coefficients):

1. sensing axes: m = (I + diag(s)) (I + E) delta_true; s the scale-factor errors, E the
   misalignment (zero diagonal, six independent small angles: a small rotation and the
   non-orthogonality), each drawn once at turn-on from the seed, N(0, 1 sigma);
2. rate errors: + (b0 + b_bi(t)) dt with b0 the turn-on bias (N(0, 1 sigma)) and b_bi the
   bias instability, a sum of first-order Gauss-Markov processes (below); + the angle random
   walk, N(0, (N^2 dt)) with N = arw_deg_rt_h in rad/sqrt(s);
3. range: a sample whose rate exceeds range_deg_s is clipped to the range and flagged;
4. bandwidth: an optional first- or second-order Butterworth low-pass (bilinear transform
   prewarped to bandwidth_hz) on the delta-angle sequence (DC gain 1: the angle is kept,
   only delayed);
5. group delay: delay_samples = D + mu, D integer: out_k = (1 - mu) x_{k-D} + mu x_{k-D-1}
   (linear interpolation: DC gain 1, low-frequency delay exactly D + mu samples), on top of
   the half sample that a delta angle over [t_{k-1}, t_k] has by itself;
6. quantization with remainder carry: out = LSB round((x + r) / LSB), r <- x + r - out, so
   the sum of the outputs follows the sum of the inputs within LSB/2.

Bias instability: data sheets quote it as the floor (the minimum) of the Allan deviation
of the rate ("In run bias stability is the lowest point of the Allan Variance", Analog
Devices EngineerZone DOC-16082; "Bias Stability and Angle Random Walk determined by Allan
variance method", KVH DSP-3000 manual 54-0215 Rev. C).  Flicker noise with that flat floor
is approximated over the band bias_instability_band_s = (tau_lo, tau_hi) by one
Gauss-Markov process per decade, correlation times Tc_k = tau_lo / 1.89 * 10^k (a GM
process's Allan deviation peaks at tau = 1.89 Tc), k = 0 .. log10(tau_hi/tau_lo), with
variances fitted by least squares so that the sum of their Allan variances equals
floor^2 on a log grid of the band: flat within +-2 % there (``allan_deviation_rad_s``
gives the model's exact curve).  Above the band the bias instability decays as
1/sqrt(tau) (no rate random walk is modelled: none of the data sheets here gives one).

Random numbers: numpy.random.default_rng(seed), drawn at turn-on for the constants and
then in blocks of standard normals consumed in order: the same seed gives the same output,
bit for bit.  Use distinct seeds for the platform gyro and the case IMU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from controller.errors import ConfigError
from controller.laws.gyro_delays import GYRO_GROUP_DELAY_SAMPLES
from controller.laws.gyro_figures import GYRO_FIGURES
from controller.laws.model import Vec3
from controller.spec.vehicle import GYRO_PRESETS

_DEG = math.pi / 180.0
_DEG_H = _DEG / 3600.0  # 1 deg/h in rad/s
_DEG_RT_H = _DEG / 60.0  # 1 deg/sqrt(h) in rad/sqrt(s)

# A Gauss-Markov process's Allan deviation peaks at tau = 1.89 Tc (IEEE Std 952 Annex C)
_GM_PEAK_TAU_PER_TC = 1.89
# white-noise normals are drawn in blocks of this many samples (3 normals each), consumed
# in order
_NOISE_BLOCK_SAMPLES = 8192
# the bias-instability bank's update step, as a fraction of its shortest correlation time:
# holding a process for Tc/64 changes its Allan variance at tau >= 1.89 Tc by < 1 %
_BANK_STEP_PER_TC = 1.0 / 64.0
# a sample period within this fraction of the nominal uses the precomputed coefficients
# (k T - (k - 1) T differs from T by rounding only)
_PERIOD_REL_TOL = 1.0e-6


def _gm_allan_var(tau_s: float, tc_s: float) -> float:
    """Allan variance of a unit-variance first-order Gauss-Markov rate (IEEE 952 C.6)."""
    x = tau_s / tc_s
    return (2.0 * x - 3.0 + 4.0 * math.exp(-x) - math.exp(-2.0 * x)) / (x * x)


def _nonneg(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0:
        raise ConfigError(f"{name} must be finite and >= 0, got {value!r}")
    return value


def _positive_or_none(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ConfigError(f"{name} must be finite and > 0 (or None), got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class GyroSpec:
    """A gyro triad's error model (1 sigma figures per axis unless said otherwise).

    sample_period_s: the output period (the SYNC rate it is sampled on), s.
    arw_deg_rt_h: angle random walk, deg/sqrt(h) (the Allan deviation at tau = 1 s, in
        deg/h, is 60x this).
    bias_instability_deg_h: the Allan-deviation floor of the rate, deg/h, over
        bias_instability_band_s (tau_lo, tau_hi), s.
    turn_on_bias_deg_h: constant bias drawn once at turn-on, deg/h.
    scale_factor_ppm: scale-factor error of each axis.
    misalignment_mrad: each of the six off-diagonal terms of the axis misalignment.
    range_deg_s: input range; beyond it the output clips and flags (None: unlimited).
    delta_angle_lsb_rad: output resolution (None: floating-point output).
    bandwidth_hz / filter_order: output low-pass, -3 dB, order 1 or 2 (None: none).
    delay_samples: group delay of the output, samples (integer plus fractional).
    """

    name: str
    sample_period_s: float
    arw_deg_rt_h: float = 0.0
    bias_instability_deg_h: float = 0.0
    bias_instability_band_s: tuple[float, float] = (1.0, 1.0e4)
    turn_on_bias_deg_h: float = 0.0
    scale_factor_ppm: float = 0.0
    misalignment_mrad: float = 0.0
    range_deg_s: float | None = None
    delta_angle_lsb_rad: float | None = None
    bandwidth_hz: float | None = None
    filter_order: int = 1
    delay_samples: float = 0.0
    # the fitted bias-instability bank: ((Tc_s, sigma_rad_s), ...)
    bias_bank: tuple[tuple[float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError("a gyro spec needs a name")
        period = _positive_or_none("sample_period_s", self.sample_period_s)
        if period is None:
            raise ConfigError("sample_period_s is required")
        object.__setattr__(self, "sample_period_s", period)
        for name in (
            "arw_deg_rt_h",
            "bias_instability_deg_h",
            "turn_on_bias_deg_h",
            "scale_factor_ppm",
            "misalignment_mrad",
            "delay_samples",
        ):
            object.__setattr__(self, name, _nonneg(name, getattr(self, name)))
        for name in ("range_deg_s", "delta_angle_lsb_rad", "bandwidth_hz"):
            object.__setattr__(self, name, _positive_or_none(name, getattr(self, name)))
        band = tuple(float(x) for x in self.bias_instability_band_s)
        if len(band) != 2 or not all(math.isfinite(x) and x > 0.0 for x in band):
            raise ConfigError(f"bias_instability_band_s must be two times > 0, got {band!r}")
        if band[1] < 10.0 * band[0]:
            raise ConfigError(f"bias_instability_band_s must span at least a decade, got {band!r}")
        object.__setattr__(self, "bias_instability_band_s", band)
        if self.filter_order not in (1, 2):
            raise ConfigError(f"filter_order must be 1 or 2, got {self.filter_order!r}")
        nyquist = 0.5 / period
        if self.bandwidth_hz is not None and self.bandwidth_hz >= nyquist:
            raise ConfigError(
                f"bandwidth_hz {self.bandwidth_hz!r} must be below the Nyquist frequency "
                f"{nyquist!r} Hz of sample_period_s"
            )
        object.__setattr__(self, "bias_bank", self._fit_bias_bank())

    def _fit_bias_bank(self) -> tuple[tuple[float, float], ...]:
        floor = self.bias_instability_deg_h * _DEG_H
        if floor == 0.0:
            return ()
        import numpy as np

        lo, hi = self.bias_instability_band_s
        n = int(math.ceil(math.log10(hi / lo) - 1e-9)) + 1
        tcs = [lo / _GM_PEAK_TAU_PER_TC * 10.0**k for k in range(n)]
        taus = np.logspace(math.log10(lo), math.log10(hi), 200)
        a = np.array([[_gm_allan_var(float(t), tc) for tc in tcs] for t in taus])
        weights, *_ = np.linalg.lstsq(a, np.ones(len(taus)), rcond=None)
        if not all(w > 0.0 for w in weights):
            raise ConfigError(
                f"{self.name}: no positive Gauss-Markov fit of the band "
                f"{self.bias_instability_band_s}"
            )
        return tuple((tc, floor * math.sqrt(float(w))) for tc, w in zip(tcs, weights, strict=True))

    def allan_deviation_rad_s(self, tau_s: float) -> float:
        """The model's Allan deviation of the rate at tau_s (white rate noise and the bias
        bank; without quantization, filter and saturation, which are negligible or absent at
        tau >> the sample period)."""
        n = self.arw_deg_rt_h * _DEG_RT_H
        var = n * n / tau_s
        for tc, sigma in self.bias_bank:
            var += sigma * sigma * _gm_allan_var(tau_s, tc)
        return math.sqrt(var)

    def filter_coefficients(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(b, a) of the low-pass, a[0] = 1 ((1,), (1,) without one)."""
        if self.bandwidth_hz is None:
            return (1.0,), (1.0,)
        k = math.tan(math.pi * self.bandwidth_hz * self.sample_period_s)
        if self.filter_order == 1:
            return (k / (1.0 + k), k / (1.0 + k)), (1.0, (k - 1.0) / (k + 1.0))
        norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
        b0 = k * k * norm
        return (
            (b0, 2.0 * b0, b0),
            (1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm),
        )

    def group_delay_s(self) -> float:
        """Low-frequency group delay of the output beyond the delta angle's own half
        sample: delay_samples plus the low-pass's DC group delay, s."""
        b, a = self.filter_coefficients()
        filt = sum(i * x for i, x in enumerate(b)) / sum(b) - sum(
            i * x for i, x in enumerate(a)
        ) / sum(a)
        return (self.delay_samples + filt) * self.sample_period_s

    def with_period(self, sample_period_s: float) -> GyroSpec:
        return replace(self, sample_period_s=sample_period_s)


class GyroSample(NamedTuple):
    """One output: delta angles (rad, sensor axes) over the last sample, and a bit mask of
    the axes that saturated in it (bit j = axis j)."""

    delta_angle_rad: Vec3
    saturated: int


class Gyro:
    """A gyro triad's state: sample it once per output period (see the module docstring)."""

    __slots__ = (
        "spec",
        "seed",
        "_rng",
        "_t",
        "_m",
        "_bias",
        "_bank",
        "_gm",
        "_coef",
        "_noise",
        "_ni",
        "_max_delta",
        "_b",
        "_a",
        "_xh",
        "_yh",
        "_dbuf",
        "_di",
        "_dint",
        "_mu",
        "_lsb",
        "_res",
        "_bias_now",
        "_bank_step",
        "_bank_elapsed",
        "_factors_step",
        "_factors",
        "_order",
        "_delayed",
        "_ideal",
    )

    def __init__(self, spec: GyroSpec, seed: int, *, start_s: float = 0.0) -> None:
        import numpy as np

        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {seed!r}")
        if not math.isfinite(start_s):
            raise ConfigError(f"start_s must be finite, got {start_s!r}")
        self.spec = spec
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._t = float(start_s)
        # turn-on constants, in this order: bias (3), scale factors (3), misalignment (6)
        bias = self._rng.standard_normal(3) * (spec.turn_on_bias_deg_h * _DEG_H)
        sf = self._rng.standard_normal(3) * (spec.scale_factor_ppm * 1e-6)
        e = self._rng.standard_normal(6) * (spec.misalignment_mrad * 1e-3)
        mis = ((1.0, e[0], e[1]), (e[2], 1.0, e[3]), (e[4], e[5], 1.0))
        self._m = tuple(tuple(float((1.0 + sf[i]) * mis[i][j]) for j in range(3)) for i in range(3))
        self._bias = tuple(float(x) for x in bias)
        self._bank = spec.bias_bank
        # each GM process starts in its stationary distribution
        self._gm = [
            [float(self._rng.standard_normal()) * sigma for _, sigma in self._bank]
            for _ in range(3)
        ]
        self._bias_now = [self._bias[j] + sum(self._gm[j]) for j in range(3)]
        # the bank is advanced every _BANK_STEP_PER_TC of its shortest correlation time
        # (the bias held in between): its processes are >= 0.5 s slow, the rate's samples
        # ms apart, so updating them every sample would only cost time
        self._bank_step = (
            min(tc for tc, _ in self._bank) * _BANK_STEP_PER_TC if self._bank else math.inf
        )
        self._bank_elapsed = 0.0
        self._factors_step = math.nan  # the step the bank's factors are of (_update_bank)
        self._factors: list[tuple[float, float]] = []
        self._noise: list[float] = []
        self._ni = 0
        self._coef = self._coefficients(spec.sample_period_s)
        b, a = spec.filter_coefficients()
        self._b, self._a = b, a
        self._xh = [[0.0, 0.0] for _ in range(3)]
        self._yh = [[0.0, 0.0] for _ in range(3)]
        self._dint = int(math.floor(spec.delay_samples))
        self._mu = spec.delay_samples - self._dint
        self._dbuf = [[0.0] * (self._dint + 2) for _ in range(3)]
        self._di = 0
        self._lsb = spec.delta_angle_lsb_rad
        self._res = [0.0, 0.0, 0.0]
        self._order = 0 if spec.bandwidth_hz is None else spec.filter_order
        self._delayed = spec.delay_samples != 0.0
        self._ideal = (
            spec.arw_deg_rt_h == spec.bias_instability_deg_h == spec.turn_on_bias_deg_h == 0.0
            and spec.scale_factor_ppm == spec.misalignment_mrad == spec.delay_samples == 0.0
            and spec.range_deg_s is None
            and spec.delta_angle_lsb_rad is None
            and spec.bandwidth_hz is None
        )

    def _coefficients(self, dt: float) -> tuple[float, float, float]:
        """(dt, arw sigma per sample (rad), max |delta| (rad)) for a sample of dt."""
        spec = self.spec
        arw = spec.arw_deg_rt_h * _DEG_RT_H * math.sqrt(dt)
        max_delta = math.inf if spec.range_deg_s is None else spec.range_deg_s * _DEG * dt
        return (dt, arw, max_delta)

    def _update_bank(self) -> None:
        """Advance the bias-instability processes by the time elapsed since their last
        update (exact discretization of each Gauss-Markov process over that step)."""
        step = self._bank_elapsed
        self._bank_elapsed = 0.0
        bank = self._bank
        drawn = self._rng.standard_normal(3 * len(bank)).tolist()
        if step != self._factors_step:  # the steps repeat: each process's two factors,
            self._factors_step = step  # computed once per step length (the same floats)
            self._factors = [(math.exp(-step / tc), sigma * math.sqrt(-math.expm1(
                -2.0 * step / tc))) for tc, sigma in bank]
        factors = self._factors
        i = 0
        for j in range(3):
            gm = self._gm[j]
            for k, (decay, gain) in enumerate(factors):
                # exp(-step / tc) * gm + sigma * sqrt(-expm1(-2 step / tc)) * drawn
                gm[k] = decay * gm[k] + gain * drawn[i]
                i += 1
        self._bias_now = [self._bias[j] + sum(self._gm[j]) for j in range(3)]

    def _refill(self) -> None:
        self._noise = self._rng.standard_normal(3 * _NOISE_BLOCK_SAMPLES).tolist()
        self._ni = 0

    @property
    def time_s(self) -> float:
        """Time of the last sample (or the start)."""
        return self._t

    def sample(self, t_s: float, delta_angle_rad: Vec3) -> GyroSample:
        """The output at t_s, given the body's true rotation increment (rad, body axes)
        since the previous sample (or since start_s)."""
        dt = t_s - self._t
        coef = self._coef
        if abs(dt - coef[0]) > _PERIOD_REL_TOL * coef[0]:
            if not dt > 0.0:
                raise ConfigError(f"gyro sample times must increase: {self._t!r} then {t_s!r}")
            coef = self._coefficients(dt)
        self._t = t_s
        if self._ideal:
            return GyroSample((delta_angle_rad[0], delta_angle_rad[1], delta_angle_rad[2]), 0)
        _, arw, max_delta = coef
        noise, ni = self._noise, self._ni
        if ni + 3 > len(noise):
            self._refill()
            noise, ni = self._noise, 0
        self._ni = ni + 3
        if self._bank:
            self._bank_elapsed += dt
            if self._bank_elapsed >= self._bank_step:
                self._update_bank()
        bias = self._bias_now
        dx, dy, dz = delta_angle_rad
        m0, m1, m2 = self._m
        out = [
            m0[0] * dx + m0[1] * dy + m0[2] * dz + bias[0] * dt + arw * noise[ni],
            m1[0] * dx + m1[1] * dy + m1[2] * dz + bias[1] * dt + arw * noise[ni + 1],
            m2[0] * dx + m2[1] * dy + m2[2] * dz + bias[2] * dt + arw * noise[ni + 2],
        ]
        saturated = 0
        if abs(out[0]) > max_delta or abs(out[1]) > max_delta or abs(out[2]) > max_delta:
            for j in range(3):
                x = out[j]
                if x > max_delta:
                    out[j], saturated = max_delta, saturated | (1 << j)
                elif x < -max_delta:
                    out[j], saturated = -max_delta, saturated | (1 << j)
        order = self._order
        if order:
            b, a = self._b, self._a
            for j in range(3):
                x = out[j]
                xh, yh = self._xh[j], self._yh[j]
                if order == 1:
                    y = b[0] * x + b[1] * xh[0] - a[1] * yh[0]
                else:
                    y = b[0] * x + b[1] * xh[0] + b[2] * xh[1] - a[1] * yh[0] - a[2] * yh[1]
                xh[1], xh[0] = xh[0], x
                yh[1], yh[0] = yh[0], y
                out[j] = y
        if self._delayed:
            mu, dint, di = self._mu, self._dint, self._di
            nbuf = dint + 2
            i0, i1 = (di - dint) % nbuf, (di - dint - 1) % nbuf
            b0, b1, b2 = self._dbuf
            b0[di], b1[di], b2[di] = out
            if mu:
                nu = 1.0 - mu
                out = [
                    nu * b0[i0] + mu * b0[i1],
                    nu * b1[i0] + mu * b1[i1],
                    nu * b2[i0] + mu * b2[i1],
                ]
            else:
                out = [b0[i0], b1[i0], b2[i0]]
            self._di = (di + 1) % nbuf
        lsb = self._lsb
        if lsb is not None:
            res = self._res
            for j in range(3):
                acc = out[j] + res[j]
                x = lsb * round(acc / lsb)
                res[j] = acc - x
                out[j] = x
        return GyroSample((out[0], out[1], out[2]), saturated)


# --------------------------------------------------------------------------- presets
def _from_figures(name: str, sample_period_s: float) -> GyroSpec:
    """The preset `name` from its figures (controller.laws.gyro_figures, cited below)."""
    f = GYRO_FIGURES[name]
    return GyroSpec(
        name=name,
        sample_period_s=sample_period_s,
        arw_deg_rt_h=f.arw_deg_rt_h,
        bias_instability_deg_h=f.bias_instability_deg_h,
        turn_on_bias_deg_h=f.turn_on_bias_deg_h,
        scale_factor_ppm=f.scale_factor_ppm,
        misalignment_mrad=f.misalignment_mrad,
        range_deg_s=f.range_deg_s,
        delta_angle_lsb_rad=f.delta_angle_lsb_rad,
        bandwidth_hz=None,
        delay_samples=GYRO_GROUP_DELAY_SAMPLES[name],
    )


# Grades: A = the manufacturer's own text; B = a third party quoting it (driver code, an
# issue thread); C = not found, an ASSUMPTION stated as such.  A "+-" bound of a data sheet
# is used as the 1 sigma of the draw (conservative).


def tactical_fog(sample_period_s: float = 1.0e-3) -> GyroSpec:
    """KVH DSP-1760 class fibre-optic gyro (the platform gyro of the inertial mode).

    * ARW 0.012 deg/sqrt(h) (B): "<=0.7 deg/hr/(Hz^1/2) (or <=0.012 deg/(hr^1/2))", the
      DSP-1760 data sheet (EMCORE DS_DSP1760) as quoted in tim-balloon/TIMflight issue 77.
    * Bias instability 0.1 deg/h (C, assumption): the one figure found, "Gyro bias
      stability: 0.05 deg/hr" (a code comment, B-), doubled as the conservative case.
    * Turn-on bias 0 (C): not found for the DSP-1760 (a KVH FOG in NovAtel's SPAN-CPT
      quotes "Turn On To Turn On Bias Repeatability (Compensated) +-3 deg/hr"); the
      controller learns the bias at rest; set turn_on_bias_deg_h to exercise that.
    * Scale factor 500 ppm (C for the DSP-1760): the older KVH DSP-3000's "Linearity (room
      temp) ... 500 ppm, 1 sigma of full scale for +-375 deg/sec" (A, manual 54-0215 Rev. C).
    * Misalignment 0.1 mrad (C, assumption).
    * Range 375 deg/s (C for the DSP-1760): the DSP-3000's linearity range (A, 54-0215).
    * Output: delta angle as IEEE-754 float (B, ESA-PRL drivers-dsp1760: "=rotfmt,delta"),
      so no quantization; data rates 1 ... 1000 Hz (B, same driver).
    * Bandwidth: not found (C; the manual says only "high-bandwidth"): no extra filter;
      group delay 1 sample (C, assumption: no KVH latency figure was found).
    """
    return _from_figures("tactical_fog", sample_period_s)


def adis16495(sample_period_s: float = 1.0e-3) -> GyroSpec:
    """Analog Devices ADIS16495-1 tactical-grade MEMS IMU (data sheet Rev. C).

    * ARW 0.09 deg/sqrt(h) (A): "0.09 deg/sqrt(hr) angular random walk (ADIS16495-1)".
    * Bias instability 0.8 deg/h (A): "0.8 deg/hr in-run bias stability (ADIS16495-1)".
    * Misalignment 0.87 mrad (A): "+-0.05 deg axis to axis misalignment error"; the
      "+-0.25 deg (maximum) axis to package" term (4.36 mrad) is taken as calibrated out
      at installation (add it to misalignment_mrad otherwise).
    * Range 125 deg/s (A): "+-125 deg/sec ... range options" (the -1).
    * Delta-angle LSB 360/2^31 deg (B, Linux drivers/iio/imu/adis16480.c, the -1).
    * Turn-on bias 0 (C): "Factory calibrated ... bias" and "Automatic and manual bias
      correction controls" (A) but no figure found; the controller learns it at rest.
    * Scale factor 500 ppm (C, assumption): "Factory calibrated sensitivity" (A), no figure.
    * Bandwidth, group delay (C): not found; no extra filter (the FIR banks are off by
      default), 1 sample of delay (assumption).  Output rate 4250/(DEC_RATE + 1) SPS
      (B, Linux driver): sample it at such a rate.
    """
    return _from_figures("adis16495", sample_period_s)


def industrial_mems(sample_period_s: float = 1.0e-3) -> GyroSpec:
    """Analog Devices ADIS16465-1 class industrial MEMS IMU.

    * ARW 0.15 deg/sqrt(h), bias instability 2 deg/h, axis-to-axis misalignment +-0.05 deg
      (0.87 mrad), range +-125 deg/s (A, ADIS16465 data sheet features, the -1).
    * Delta-angle LSB 360/2^31 deg (B, Linux adis16480.c driver, the -1); 2000 SPS
      internal (B, same driver).
    * Everything else as :func:`adis16495` (turn-on bias 0, scale factor 500 ppm, no
      extra filter, 1 sample of delay: C, the same assumptions).
    """
    return _from_figures("industrial_mems", sample_period_s)


def ideal(sample_period_s: float = 1.0e-3) -> GyroSpec:
    """No error at all: the true increment, undelayed, unquantized, unlimited."""
    delay = GYRO_GROUP_DELAY_SAMPLES["ideal"]
    return GyroSpec(name="ideal", sample_period_s=sample_period_s, delay_samples=delay)


PRESETS = {
    "tactical_fog": tactical_fog,
    "adis16495": adis16495,
    "industrial_mems": industrial_mems,
    "ideal": ideal,
}
# a scenario's [sensors] is validated against the names the specification lists
assert tuple(PRESETS) == GYRO_PRESETS, "controller.spec.vehicle.GYRO_PRESETS is stale"
assert tuple(GYRO_GROUP_DELAY_SAMPLES) == GYRO_PRESETS, "gyro_delays lists other presets"


def preset(name: str, sample_period_s: float = 1.0e-3) -> GyroSpec:
    """A named preset at the given output period."""
    try:
        make = PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown gyro preset {name!r} (known: {', '.join(PRESETS)})") from None
    return make(sample_period_s)
