"""The case attitude from the case IMU, with latency prediction (pure: plain floats).

The indirect inertial mode (controller.laws.inertial) needs the case's attitude and rate
at the control instant. The case IMU delivers rate samples at its own rate (500 Hz on the
inertial profile) with a known time of validity, older than the control instant by its
latency.

* Integration between samples: the rate between the last two samples (spacing dt) is the
  quadratic through the last three. Its integral is the trapezoid minus dt^3 wdd / 12
  (with equal spacing the third-order Adams-Moulton rule dt (-w_-2 + 8 w_-1 + 5 w) / 12),
  its coning term (Bortz's rotation vector to second order) dt^2 / 12 w_-1 x w; Earth's
  rate is removed in the current attitude. The trapezoid alone drifts by 0.002 deg in 10 s
  of +-5 deg, 1 Hz three-axis rocking at 200 Hz; this rule by < 1e-5 deg.
* Delta-angle samples (CASE_RATES: the mean rate over an interval of `interval_s`, the
  increment's rotation vector over that interval): successive intervals are composed
  exactly, q_end(k) = q_end(k-1) exp(dtheta_k), the attitude kept at the interval's middle
  as q_end(k) exp(-dtheta_k / 2); the coning is inside each increment already, so the
  rule above (made for point samples) would add its own: 2e-4 deg in 10 s of the +-5 deg
  rocking at 500 Hz. A sample that does not follow its predecessor by one interval
  (a lost frame) takes the rule above.
* Prediction: a sample valid h seconds before the control instant is extrapolated from a
  rate, its derivative and its second derivative at the sample's time: w(now) = w + h wd +
  h^2 wdd / 2, and the attitude (the integral above, up to the newest sample) by the
  integral h w + h^2 wd / 2 + h^3 wdd / 6. Without a RateFilter (and for the first
  SETTLED_SAMPLES samples) the three are the quadratic's through the last three samples:
  exact for a quadratic rate, but 1.5-2 intervals ahead (h = 3-4 ms at 500 Hz) it
  multiplies white rate noise by |(6, -8, 3)| = 10.4 (h = 2 T; 7.1 at 1.5 T), and its
  derivative, FL's feed-forward of the case acceleration, by |(3.5, -6, 2.5)| / T. With a
  RateFilter they are a steady-state Kalman filter's, which weighs the sensor's noise
  against the motion it predicts.

The rate filter (RateFilter: a fixed-gain alpha-beta-gamma filter, derived)
---------------------------------------------------------------------------
State x = (w, wd, wdd) per axis (the three axes alike and uncoupled), sample interval T:

    x_k = F x_(k-1) + G v_k,   F = [[1, T, T^2/2], [0, 1, T], [0, 0, 1]],
    G = (T^2/2, T, 1),         z_k = w_k + n_k

(Bar-Shalom, Li, Kirubarajan, Estimation with Applications to Tracking and Navigation,
2001, Sec. 6.3.3: the discrete Wiener process acceleration model, here on the rate, wdd
taking an increment v_k of variance sigma_v^2 per sample.)

* Measurement noise (measurement_noise_rad_s): one sample's rate error, sigma_n^2 =
  N^2 / T for the preset's angle random walk N (rad/sqrt(s)), plus the quantization of a
  delta angle with its remainder carried (LSB q: the wire's and the sensor's own, in
  quadrature): the rate's error is the difference of two residuals uniform in +-q/2, over
  T, variance 2 q^2 / 12 / T^2 (taken as white; it is high-pass, so this overstates it at
  low frequencies). Bias, its instability, scale factor and misalignment are slow: the
  case integral carries them whatever the prediction does.
* Process noise (CaseMotion, the stated motion model): a case rate of amplitude up to W
  per axis at angular frequencies up to Omega, so |w'''| <= W Omega^3 and wdd changes by
  at most D = W Omega^3 T over a sample; sigma_v = D, the upper end of the book's rule
  0.5 D <= sigma_v <= D (the end that follows the motion rather than smooths). The node
  states W = 1 rad/s (57 deg/s per axis) and Omega = the outer loop's natural frequency
  sqrt(k1) (12.5 rad/s for ts = 0.4 s, zeta = 0.8): the loop follows an error of its
  attitude estimate up to about that frequency and rejects little case motion above it,
  so the prediction is asked to be exact where the loop acts and may smooth above it,
  where the estimate's noise would only become torque.
* Gains: the Kalman filter of this model, one covariance for the three axes (normalized
  to the state (w, T wd, T^2 wdd) and sigma_n^2: a function of the tracking index
  lambda = sigma_v T^2 / sigma_n alone). Each sample: x <- F(dt) x, P <- F P F^T + Q,
  K = P H^T / (H P H^T + 1), x <- x + K (z - x_0), P <- P - K H P, dt the samples' spacing
  (F and G of dt / T: a lost frame's gap is predicted over). Within some hundred samples
  K is the steady-state gain (the Riccati recursion's fixed point, RateFilter.gain: a
  fixed-gain alpha-beta-gamma filter, alpha = K_0, beta = K_1 T, gamma = 2 K_2 T^2),
  whose figures follow. In steady state the filter is exact for a
  quadratic rate (x is the estimate AT the sample's time: no lag of its own to predict
  away); its bandwidth is about (sigma_v / (T^2 sigma_n))^(1/3) = lambda^(1/3) / T rad/s:
  on the inertial profile (T = 2 ms, LSB 2e-7 rad) 58 Hz for the ideal case IMU (the
  wire's quantization alone) and 24 Hz for the ADIS16495 (0.09 deg/rt-h, 5.85e-4 rad/s
  per sample). noise_gain gives the predicted rate's standard deviation for white
  measurement noise, per unit sigma_n (the quadratic's 10.4 at h = 2 T).
* Start-up: the first sample is the rate alone; the filter starts on the second (the
  first left out: a delayed sensor's first output is its delay line's start) at x = (w,
  0, 0) with the stated motion's prior, P = diag(sigma_n^2, (W Omega)^2, (W Omega^2)^2),
  so the first estimates of wd and wdd weigh a few noisy differences against what the
  motion can do instead of taking them whole (the quadratic's wdd carries sqrt(6)
  sigma_n / T^2 of noise: 3.6e2 rad/s^3 for the ADIS16495 at 2 ms, where the stated
  motion's |wdd| is at most 1.6e2).

Time-of-validity requirement: an error dt in the stated time of validity shifts the
estimate by |w_v| dt (`timing_error_budget_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from controller.errors import ConfigError
from controller.laws import kinematics as kin
from controller.laws.kinematics import IDENTITY, Quat
from controller.laws.model import ZERO3, Vec3
from controller.records import builder

SETTLED_SAMPLES = 4
"""From this many samples on, the rate's derivatives come from samples after the first (the
second derivative from the last three): a first sample that is not the case's rate (a
delayed sensor's start-up output, its filter's zeros; the first after a gap) no longer
enters the prediction (with a RateFilter: the filter's, from the second sample on)."""

_RICCATI_ITERATIONS = 200_000
_RICCATI_TOLERANCE = 1e-14


def timing_error_budget_s(error_budget_rad: float, case_rate_peak_rad_s: float) -> float:
    """The largest error in a case-IMU sample's time of validity (s) that keeps the
    indirect attitude within `error_budget_rad`: the estimate uses the case attitude dt
    seconds off, |w_v| dt. E.g. 0.002 deg at 54.4 deg/s (31.4 deg/s per axis, three axes
    in phase) is 36.8 us; at 38.5 deg/s (three axes at 0/120/240 deg) 51.9 us."""
    if not (error_budget_rad > 0.0 and case_rate_peak_rad_s > 0.0):
        raise ConfigError("the error budget and the case rate must be > 0")
    return error_budget_rad / case_rate_peak_rad_s


def measurement_noise_rad_s(interval_s: float, arw_rad_rt_s: float, lsb_rad: float) -> float:
    """1 sigma of one case-IMU rate sample's white error, rad/s (the module docstring):
    the angle random walk over the interval, N / sqrt(T), and the delta angle's
    quantization with its remainder carried, sqrt(2 / 12) q / T (lsb_rad: the wire's and
    the sensor's LSB in quadrature; 0: a floating-point delta)."""
    if not (math.isfinite(interval_s) and interval_s > 0.0):
        raise ConfigError(f"the case IMU's interval must be > 0, got {interval_s!r}")
    if not (math.isfinite(arw_rad_rt_s) and arw_rad_rt_s >= 0.0
            and math.isfinite(lsb_rad) and lsb_rad >= 0.0):
        raise ConfigError("the angle random walk and the LSB must be finite and >= 0")
    return math.sqrt(arw_rad_rt_s ** 2 / interval_s
                     + 2.0 * lsb_rad ** 2 / 12.0 / interval_s ** 2)


@dataclass(frozen=True, slots=True)
class CaseMotion:
    """The case motion the rate filter is built for (the stated motion model): a rate of
    amplitude up to rate_rad_s per axis at angular frequencies up to frequency_rad_s, so
    its second derivative's rate of change is at most rate * frequency^3 (rad/s^4)."""

    rate_rad_s: float
    frequency_rad_s: float

    def __post_init__(self) -> None:
        for name in ("rate_rad_s", "frequency_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"CaseMotion.{name} must be > 0, got {v!r}")

    @property
    def jerk_bound_rad_s4(self) -> float:
        """max |w'''| of the model, rad/s^4."""
        return self.rate_rad_s * self.frequency_rad_s ** 3


def _mat_mul(a, b):
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3))
                 for i in range(3))


def _transpose(a):
    return tuple(tuple(a[j][i] for j in range(3)) for i in range(3))


_F_N = ((1.0, 1.0, 0.5), (0.0, 1.0, 1.0), (0.0, 0.0, 1.0))
"""F in the normalized state (w, T wd, T^2 wdd)."""
_G_N = (0.5, 1.0, 1.0)
"""G in the normalized state, times sigma_v T^2."""


def _steady_gain(tracking_index: float) -> tuple[tuple[float, float, float], tuple]:
    """(K, P) of the model in the normalized state (w, T wd, T^2 wdd), the measurement
    noise's variance 1: the fixed point of the Riccati recursion, P the covariance after
    an update."""
    lam2 = tracking_index * tracking_index
    q = tuple(tuple(lam2 * _G_N[i] * _G_N[j] for j in range(3)) for i in range(3))
    ft = _transpose(_F_N)
    p = tuple(tuple(1e6 * (i == j) for j in range(3)) for i in range(3))
    k = (0.0, 0.0, 0.0)
    for _ in range(_RICCATI_ITERATIONS):
        m = _mat_mul(_mat_mul(_F_N, p), ft)
        m = tuple(tuple(m[i][j] + q[i][j] for j in range(3)) for i in range(3))
        s = m[0][0] + 1.0
        k_new = (m[0][0] / s, m[1][0] / s, m[2][0] / s)
        p = tuple(tuple(m[i][j] - k_new[i] * m[0][j] for j in range(3)) for i in range(3))
        if max(abs(a - b) for a, b in zip(k_new, k, strict=True)) < _RICCATI_TOLERANCE:
            return k_new, p
        k = k_new
    raise ConfigError(f"the rate filter's Riccati recursion did not converge "
                      f"(tracking index {tracking_index!r})")


@dataclass(frozen=True, slots=True)
class RateFilter:
    """The steady-state Kalman filter of the case rate (the module docstring).
    interval_s: the case IMU's sample interval T, s; noise_rad_s: one sample's rate noise
    sigma_n (measurement_noise_rad_s), rad/s; motion: the stated motion model. Derived:
    tracking_index (sigma_v T^2 / sigma_n), gain (the steady-state K for w, wd, wdd: 1,
    1/s, 1/s^2), covariance_n (the steady-state error covariance after an update in the
    normalized state (w, T wd, T^2 wdd), per unit sigma_n^2) and prior_n (the start's,
    the same six entries as CaseEstimate.pred_cov_n)."""

    interval_s: float
    noise_rad_s: float
    motion: CaseMotion
    tracking_index: float = field(init=False)
    gain: Vec3 = field(init=False)
    covariance_n: tuple = field(init=False, repr=False, compare=False)
    prior_n: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t, sn = self.interval_s, self.noise_rad_s
        if not (math.isfinite(t) and t > 0.0):
            raise ConfigError(f"RateFilter.interval_s must be > 0, got {t!r}")
        if not (math.isfinite(sn) and sn > 0.0):
            raise ConfigError(f"RateFilter.noise_rad_s must be > 0, got {sn!r}")
        lam = self.motion.jerk_bound_rad_s4 * t * t * t / sn  # sigma_v = |w'''| T
        k, p = _steady_gain(lam)
        object.__setattr__(self, "tracking_index", lam)
        object.__setattr__(self, "gain", (k[0], k[1] / t, k[2] / (t * t)))
        object.__setattr__(self, "covariance_n", p)
        m = self.motion  # the start: |wd| <= W Omega, |wdd| <= W Omega^2, as 1 sigma
        pd = m.rate_rad_s * m.frequency_rad_s * t / sn
        pdd = m.rate_rad_s * m.frequency_rad_s ** 2 * t * t / sn
        object.__setattr__(self, "prior_n", (1.0, 0.0, 0.0, pd * pd, 0.0, pdd * pdd))

    @property
    def bandwidth_rad_s(self) -> float:
        """The filter's characteristic frequency lambda^(1/3) / T, rad/s."""
        return self.tracking_index ** (1.0 / 3.0) / self.interval_s


def noise_gain(filt: RateFilter, h_s: float) -> float:
    """The standard deviation of the rate predicted h_s after a sample's time, per unit
    of the samples' white noise, in steady state: sqrt(c S c^T) for S the fixed point of
    S = A S A^T + K K^T, A = (I - K H) F (normalized), c = (1, h/T, (h/T)^2 / 2)."""
    t = filt.interval_s
    kn = (filt.gain[0], filt.gain[1] * t, filt.gain[2] * t * t)
    ikh = tuple(tuple((i == j) - (kn[i] if j == 0 else 0.0) for j in range(3))
                for i in range(3))
    a = _mat_mul(ikh, _F_N)
    at = _transpose(a)
    s = tuple(tuple(kn[i] * kn[j] for j in range(3)) for i in range(3))
    for _ in range(_RICCATI_ITERATIONS):
        n = _mat_mul(_mat_mul(a, s), at)
        n = tuple(tuple(n[i][j] + kn[i] * kn[j] for j in range(3)) for i in range(3))
        done = max(abs(n[i][j] - s[i][j]) for i in range(3) for j in range(3)) < 1e-15
        s = n
        if done:
            break
    x = h_s / t
    c = (1.0, x, 0.5 * x * x)
    return math.sqrt(sum(c[i] * s[i][j] * c[j] for i in range(3) for j in range(3)))


def quadratic_noise_gain(h_s: float, interval_s: float) -> float:
    """The same for the quadratic through the last three samples (no filter): the norm of
    its Lagrange weights at h/T after the newest sample."""
    x = h_s / interval_s
    return math.sqrt((0.5 * (x + 1.0) * (x + 2.0)) ** 2 + (x * (x + 2.0)) ** 2
                     + (0.5 * x * (x + 1.0)) ** 2)


@dataclass(frozen=True, slots=True)
class CaseEstimate:
    """attitude: the case attitude in the reference frame, valid at t_s (s): the newest
    sample's time of validity once samples > 0, else the start or a hand-over instant.
    samples: how many samples are booked (0 to SETTLED_SAMPLES, that many or more). rate_rad_s,
    rate_dot_rad_s2, rate_ddot_rad_s3: the newest sample (bias removed) and the
    quadratic's first and second derivative through the last three (the integration's).
    secant_rad_s2, dt_s: the last two samples' difference quotient and spacing.
    pred_rate_rad_s, pred_rate_dot_rad_s2, pred_rate_ddot_rad_s3: the rate and its
    derivatives at t_s the prediction extrapolates (the rate filter's, or the three
    above); pred_cov_n: the rate filter's error covariance after the newest sample,
    normalized ((p00, p01, p02, p11, p12, p22) of (w, T wd, T^2 wdd) per unit sigma_n^2;
    empty before the filter starts or without one)."""

    attitude: Quat = IDENTITY
    t_s: float = 0.0
    samples: int = 0
    rate_rad_s: Vec3 = ZERO3
    rate_dot_rad_s2: Vec3 = ZERO3
    rate_ddot_rad_s3: Vec3 = ZERO3
    secant_rad_s2: Vec3 = ZERO3
    dt_s: float = 0.0
    pred_rate_rad_s: Vec3 = ZERO3
    pred_rate_dot_rad_s2: Vec3 = ZERO3
    pred_rate_ddot_rad_s3: Vec3 = ZERO3
    pred_cov_n: tuple = ()


_estimate = builder(CaseEstimate)
"""CaseEstimate(...) built through its slots (controller.records): the same object in half
the time, for :func:`book`, which the node runs on every case-IMU sample in every mode."""


def predicted_increment(est: CaseEstimate, h: float) -> Vec3:
    """The case's rotation over the h seconds after est.t_s, rad: the integral h w +
    h^2 wd / 2 + h^3 wdd / 6 of the extrapolated rate."""
    w, wd, wdd = est.pred_rate_rad_s, est.pred_rate_dot_rad_s2, est.pred_rate_ddot_rad_s3
    h2, h3 = 0.5 * h * h, h * h * h / 6.0
    return (
        h * w[0] + h2 * wd[0] + h3 * wdd[0],
        h * w[1] + h2 * wd[1] + h3 * wdd[1],
        h * w[2] + h2 * wd[2] + h3 * wdd[2],
    )


def predict(est: CaseEstimate, t_s: float) -> tuple[Quat, Vec3, Vec3]:
    """The case attitude, rate (rad/s) and acceleration (rad/s^2) at t_s."""
    h = t_s - est.t_s
    w, wd, wdd = est.pred_rate_rad_s, est.pred_rate_dot_rad_s2, est.pred_rate_ddot_rad_s3
    q = kin.multiply(est.attitude, kin.from_rotation_vector(predicted_increment(est, h)))
    h2 = 0.5 * h * h
    rate = (
        w[0] + h * wd[0] + h2 * wdd[0],
        w[1] + h * wd[1] + h2 * wdd[1],
        w[2] + h * wd[2] + h2 * wdd[2],
    )
    return q, rate, (wd[0] + h * wdd[0], wd[1] + h * wdd[1], wd[2] + h * wdd[2])


def _filtered(est: CaseEstimate, filt: RateFilter, w: Vec3, dt: float
              ) -> tuple[Vec3, Vec3, Vec3, tuple]:
    """One sample w, dt after est.t_s, through the rate filter: (w, wd, wdd) at its time
    and the error covariance after it (normalized, (p00, p01, p02, p11, p12, p22)): the
    Kalman filter's time and measurement updates, on the three axes with one covariance
    (the same noise and model on each)."""
    t = filt.interval_s
    r = dt / t
    a, b = r, 0.5 * r * r
    p00, p01, p02, p11, p12, p22 = est.pred_cov_n
    u00 = p00 + a * p01 + b * p02  # F P, then (F P) F^T + Q, F = [[1, a, b], [0, 1, a], ...]
    u01 = p01 + a * p11 + b * p12
    u02 = p02 + a * p12 + b * p22
    u11 = p11 + a * p12
    u12 = p12 + a * p22
    lam2 = filt.tracking_index * filt.tracking_index
    g0, g1 = 0.5 * r * r, r  # G = (r^2 / 2, r, 1) for this spacing
    m00 = u00 + a * u01 + b * u02 + lam2 * g0 * g0
    m01 = u01 + a * u02 + lam2 * g0 * g1
    m02 = u02 + lam2 * g0
    m11 = u11 + a * u12 + lam2 * g1 * g1
    m12 = u12 + lam2 * g1
    m22 = p22 + lam2
    s = m00 + 1.0
    k0, k1, k2 = m00 / s, m01 / s, m02 / s
    cov = (m00 - k0 * m00, m01 - k0 * m01, m02 - k0 * m02, m11 - k1 * m01, m12 - k1 * m02,
           m22 - k2 * m02)
    k1, k2 = k1 / t, k2 / (t * t)
    # the three axes' state as scalars (no tuple built and indexed between the steps)
    x00, x01, x02 = est.pred_rate_rad_s
    x10, x11, x12 = est.pred_rate_dot_rad_s2
    x20, x21, x22 = est.pred_rate_ddot_rad_s3
    w0, w1, w2 = w
    h2 = 0.5 * dt * dt
    p00 = x00 + dt * x10 + h2 * x20  # the prediction to the sample's time
    p01 = x01 + dt * x11 + h2 * x21
    p02 = x02 + dt * x12 + h2 * x22
    nu0, nu1, nu2 = w0 - p00, w1 - p01, w2 - p02  # the innovation
    return (
        (p00 + k0 * nu0, p01 + k0 * nu1, p02 + k0 * nu2),
        (x10 + dt * x20 + k1 * nu0, x11 + dt * x21 + k1 * nu1, x12 + dt * x22 + k1 * nu2),
        (x20 + k2 * nu0, x21 + k2 * nu1, x22 + k2 * nu2),
        cov,
    )


def book(
    est: CaseEstimate, w: Vec3, t_valid_s: float, earth_rate_ref_rad_s: Vec3, integrate: bool,
    interval_s: float = 0.0, filt: RateFilter | None = None,
) -> CaseEstimate:
    """A new sample w (rad/s, case axes, bias removed) valid at t_valid_s: the derivatives
    from the samples before it, and (if `integrate`) the attitude advanced to its time.
    interval_s > 0: w is a delta angle over that interval divided by it (the module
    docstring); 0: a point sample of the rate. filt: the rate filter the prediction takes
    its rate and derivatives from once settled (None: the quadratic's)."""
    n = est.samples
    if n == 0:  # the first sample: take the attitude to its time
        q0 = est.attitude
        if integrate:
            h = t_valid_s - est.t_s
            q0 = kin.multiply(q0, kin.from_rotation_vector((w[0] * h, w[1] * h, w[2] * h)))
        return _estimate(q0, t_valid_s, 1, w, pred_rate_rad_s=w)
    dt = t_valid_s - est.t_s
    if dt <= 0.0:  # not newer than the booked one: ignore
        return est
    w0 = est.rate_rad_s
    s0, s1, s2 = sec = ((w[0] - w0[0]) / dt, (w[1] - w0[1]) / dt,
                        (w[2] - w0[2]) / dt)  # wd mid-interval
    half = 0.5 * dt
    if n >= 2:
        sp = est.secant_rad_s2
        span = 0.5 * (dt + est.dt_s)
        a0, a1, a2 = wdd = ((s0 - sp[0]) / span, (s1 - sp[1]) / span, (s2 - sp[2]) / span)
    else:
        wdd = ZERO3
        a0 = a1 = a2 = 0.0
    wd = (s0 + half * a0, s1 + half * a1, s2 + half * a2)  # at t_valid
    q_case = est.attitude
    if integrate:  # Earth's rate in the current attitude, removed
        e = kin.rotate_inverse(q_case, earth_rate_ref_rad_s)
    if integrate and interval_s > 0.0 and abs(dt - interval_s) < 0.25 * interval_s:
        h, hh = interval_s, 0.5 * interval_s
        q_end = kin.multiply(q_case, kin.from_rotation_vector(
            ((w0[0] - e[0]) * hh, (w0[1] - e[1]) * hh, (w0[2] - e[2]) * hh)))
        d = ((w[0] - e[0]) * h, (w[1] - e[1]) * h, (w[2] - e[2]) * h)
        q_end = kin.multiply(q_end, kin.from_rotation_vector(d))
        q_case = kin.normalize(kin.multiply(q_end, kin.from_rotation_vector(
            (-0.5 * d[0], -0.5 * d[1], -0.5 * d[2]))))
    elif integrate:
        k3 = dt * dt * dt / 12.0
        k2 = dt * dt / 12.0
        c0 = w0[1] * w[2] - w0[2] * w[1]  # w_-1 x w
        c1 = w0[2] * w[0] - w0[0] * w[2]
        c2 = w0[0] * w[1] - w0[1] * w[0]
        phi = (
            0.5 * (w0[0] + w[0]) * dt - k3 * wdd[0] - e[0] * dt + k2 * c0,
            0.5 * (w0[1] + w[1]) * dt - k3 * wdd[1] - e[1] * dt + k2 * c1,
            0.5 * (w0[2] + w[2]) * dt - k3 * wdd[2] - e[2] * dt + k2 * c2,
        )
        q_case = kin.normalize(kin.multiply(q_case, kin.from_rotation_vector(phi)))
    cov = ()
    if filt is None:  # the quadratic's
        pw, pwd, pwdd = w, wd, wdd
    elif n == 1:  # the filter starts on the second sample, from the motion's prior
        pw, pwd, pwdd, cov = w, ZERO3, ZERO3, filt.prior_n
    else:
        pw, pwd, pwdd, cov = _filtered(est, filt, w, dt)
    return _estimate(q_case, t_valid_s, min(n + 1, SETTLED_SAMPLES), w, wd, wdd, sec, dt,
                     pw, pwd, pwdd, cov)


def anchored(est: CaseEstimate, q_case_now: Quat, t_s: float) -> CaseEstimate:
    """The estimate re-based on a case attitude known at t_s (from the platform's and the
    encoders' at a hand-over): before the first sample valid at t_s, after it taken back
    to est.t_s by the prediction, so the derivatives and the prediction carry on."""
    if est.samples == 0:
        return CaseEstimate(q_case_now, t_s)
    inc = predicted_increment(est, t_s - est.t_s)
    back = kin.multiply(q_case_now, kin.from_rotation_vector((-inc[0], -inc[1], -inc[2])))
    return CaseEstimate(
        back,
        est.t_s,
        est.samples,
        est.rate_rad_s,
        est.rate_dot_rad_s2,
        est.rate_ddot_rad_s3,
        est.secant_rad_s2,
        est.dt_s,
        est.pred_rate_rad_s,
        est.pred_rate_dot_rad_s2,
        est.pred_rate_ddot_rad_s3,
        est.pred_cov_n,
    )
