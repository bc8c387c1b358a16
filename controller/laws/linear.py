"""The sampled, delayed loop of every design, linearized: a few states, numpy only.

Linearized about a joint configuration q0 with qd = 0 and a still case, the plant is
M_t(q0) xdd + D_t xd = T (+ M_t a(t) for an imposed acceleration a): h is quadratic in
the rates and drops out, and the model has no gravity. Per sample period Ts the laws are
linear while they do not saturate; this module gives

* `law_realization`: each design as a discrete state space from the measurement
  y_k = [x_k (3), xd_k (3)] (rad, rad/s) to the torque T_k (N m, 3) and, for the UDE, to
  its estimate d_hat_k (rad/s^2, 3), exactly the arithmetic of the `step` functions;
* `sampled_loop`: the plant sampled exactly (matrix exponential) with a per-axis
  actuation delay of any length (a torque computed at t_k acts from t_k + delay_j on,
  held), an optional sinusoidal exosystem for the disturbance, and the law, as one
  discrete system with the loop open at the actuator input (u_k = torque entering the
  drives, T_k = the law's output) and closed (u = T).

Stabilization modes. In `relative` the law reads the encoders, y_k = [x_k, xd_k]. In
`inertial` direct (controller.laws.inertial, `InertialParams`) it reads the platform
gyro: with a still case, linearized, the platform turns by J(q0) x (eq. 4), the law's
attitude error is J(q0) times the gyro's delayed angle and its rate J(q0) times the
delta angle over the period divided by Ts, and every design maps its platform-axis demand
back through J(q0)^-1, so in joint coordinates the law reads

    x_m,k  = (1 - mu) x_{k-D} + mu x_{k-D-1}         (the gyro's group delay D + mu samples,
    xd_m,k = (x_m,k - x_m,k-1) / Ts                    sensors.GyroSpec's interpolation)

i.e. the angle D + mu samples late and the rate a backward difference of it, half a sample
later still. FL's friction term D_n qd keeps reading the encoders (`LinearLaw.d_encoder`).
The UDE designs close on that rate predicted to t_k by their own torque's effect over the
latency the law is configured for (InertialParams.gyro_delay_samples, `_with_prediction`),
which may differ from the loop's true gyro_delay_samples.

Axis order (phi, psi, theta) everywhere; torque positive about the positive joint axis.
Used by the linear theory (plant_emulator.bench.theory) and the margins
(controller.laws.margins); no scipy so that the controller's `check` can use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.enums import Design
from controller.errors import ConfigError
from controller.laws import fl, inertial, pd, ude
from controller.laws.model import GimbalParams, Vec3, mass_matrix

LawParams = pd.PdParams | fl.FlParams | ude.UdeParams | inertial.InertialParams

# Pade(13) coefficients of Higham (2005), "The scaling and squaring method for the matrix
# exponential revisited", the algorithm behind scipy.linalg.expm.
_PADE13 = (
    64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
    129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
    40840800.0, 960960.0, 16380.0, 182.0, 1.0,
)  # fmt: skip
_THETA13 = 5.371920351148152


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential e^a (scaling and squaring with a Pade(13) approximant)."""
    a = np.asarray(a, dtype=float)
    n = a.shape[0]
    norm = float(np.max(np.sum(np.abs(a), axis=0))) if n else 0.0
    s = max(0, int(math.ceil(math.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    a = a / (2.0**s)
    b = _PADE13
    ident = np.eye(n)
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    u = a @ (
        a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2)
        + b[7] * a6
        + b[5] * a4
        + b[3] * a2
        + b[1] * ident
    )
    v = (
        a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2)
        + b[6] * a6
        + b[4] * a4
        + b[2] * a2
        + b[0] * ident
    )
    r = np.linalg.solve(v - u, v + u)
    for _ in range(s):
        r = r @ r
    return r


@dataclass(frozen=True, slots=True)
class LinearLaw:
    """xi_{k+1} = a xi_k + b y_k;  T_k = c xi_k + d y_k + d_encoder e_k;
    d_hat_k = c_est xi_k + d_est y_k.

    y_k = [x (3), xd (3)] the law's loop measurement, x = angle - setpoint (rad), xd the
    rate (rad/s): the encoders in `relative`, the platform gyro in `inertial` direct;
    e_k = [x_k, xd_k] the encoders (d_encoder: FL's friction term in the inertial mode,
    zeros otherwise); T_k in N m; d_hat_k in rad/s^2 (zero rows for PD and FL). Arrays of
    shapes (n, n), (n, 6), (3, n), (3, 6), (3, n), (3, 6), (3, 6); n = 0 (PD, FL),
    3 (UDE order 1) or 6 (order 2), plus 6 + 3 M with the rate prediction over M increments.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    c_est: np.ndarray
    d_est: np.ndarray
    d_encoder: np.ndarray

    @property
    def order(self) -> int:
        return int(self.a.shape[0])


def _static_law(d: np.ndarray, d_encoder: np.ndarray | None = None) -> LinearLaw:
    """A law without state (PD, FL): T = d y (+ d_encoder e)."""
    zeros = np.zeros((3, 6))
    return LinearLaw(
        np.zeros((0, 0)),
        np.zeros((0, 6)),
        np.zeros((3, 0)),
        d,
        np.zeros((3, 0)),
        zeros,
        zeros if d_encoder is None else d_encoder,
    )


def _inertial_realization(
    params: inertial.InertialParams, q0_rad: Vec3, period_s: float
) -> LinearLaw:
    """The inertial law linearized (still case, q0 inside the lock onset), in joint
    coordinates with y the gyro's image of the joint motion (module docstring): PD
    T = diag(1/b) (-k1 x - k2 xd); FL T = M_n(q0) (-k1 x - k2 xd) + D_n xd_encoder; UDE the
    relative UDE's observer (its platform-axis estimate is J(q0) times the joint one) on
    the rate predicted over the gyro's latency (`_with_prediction`)."""
    g = params.gains
    if params.observer is not None:
        base = law_realization(params.observer, q0_rad, period_s)
        return _with_prediction(base, params, period_s)
    if params.design is Design.FL:
        m_n = mass_matrix(params.nominal, q0_rad)
        d_enc = np.hstack((np.zeros((3, 3)), np.diag(params.nominal.friction_nms_rad)))
        return _static_law(np.hstack((-g.k1_per_s2 * m_n, -g.k2_per_s * m_n)), d_enc)
    inv_b = np.diag([1.0 / v for v in params.b_per_kgm2])
    return _static_law(np.hstack((-g.k1_per_s2 * inv_b, -g.k2_per_s * inv_b)))


def _with_prediction(
    base: LinearLaw, params: inertial.InertialParams, period_s: float
) -> LinearLaw:
    """`base` (the UDE on y = [x, xd]) closed on the rate predicted over the gyro's latency
    (controller.laws.inertial, "Gyro latency"): xd_hat = xd + sum_i w_i r_{k-i} with the
    increments r_j = Ts (diag(b) T_j + f_j) (J(q0)^-1 of the platform-axis Ts (B(q0) T_j +
    f_j)) and f = 2 X - Y the estimate through (1 + 2 tp s) / (1 + tp s)^2, X and Y two
    first-order stages of a = Ts / tp (tp = prediction_tau_s), kept as states
    [xi, X, Y, r_{k-1}, ..., r_{k-M}], M = len(weights); the angle is read as measured."""
    weights = params.predict_weights
    m = len(weights)
    if not m:
        return base
    nb = base.order
    i_r = nb + 6
    n = i_r + 3 * m
    eye = np.eye(3)
    # y_hat = y_x s + y (s = the new state), only the rate rows move
    y_x = np.zeros((6, n))
    for i, w in enumerate(weights):
        y_x[3:6, i_r + 3 * i : i_r + 3 * i + 3] = w * eye
    c = np.zeros((3, n))
    c[:, :nb] = base.c
    c += base.d @ y_x
    d = base.d
    c_est = np.zeros((3, n))
    c_est[:, :nb] = base.c_est
    c_est += base.d_est @ y_x
    a = np.zeros((n, n))
    b = np.zeros((n, 6))
    a[:nb, :nb] = base.a
    a[:nb] += base.b @ y_x
    b[:nb] = base.b
    alpha = min(1.0, period_s / params.prediction_tau_s)
    ix, iy = nb, nb + 3  # X_{k+1} = (1 - a) X_k + a d_hat_k, Y_{k+1} = (1 - a) Y_k + a X_k
    a[ix:iy] = alpha * c_est
    a[ix:iy, ix:iy] += (1.0 - alpha) * eye
    b[ix:iy] = alpha * base.d_est
    a[iy:i_r, iy:i_r] = (1.0 - alpha) * eye
    a[iy:i_r, ix:iy] = alpha * eye
    gain = period_s * np.diag(np.asarray(params.b_per_kgm2, dtype=float))
    a[i_r : i_r + 3] = gain @ c  # r_k = Ts (diag(b) T_k + 2 X_k - Y_k), T_k = c s + d y
    a[i_r : i_r + 3, ix:iy] += 2.0 * period_s * eye
    a[i_r : i_r + 3, iy:i_r] -= period_s * eye
    b[i_r : i_r + 3] = gain @ d
    for i in range(1, m):  # r_{k-i-1} <- r_{k-i}
        a[i_r + 3 * i : i_r + 3 * i + 3, i_r + 3 * (i - 1) : i_r + 3 * i] = eye
    return LinearLaw(a, b, c, d, c_est, base.d_est, base.d_encoder)


def law_realization(params: LawParams, q0_rad: Vec3, period_s: float) -> LinearLaw:
    """The unsaturated law of `params` linearized at q0 (only FL depends on it) as a
    discrete state space at sample period `period_s` (s); see LinearLaw."""
    if isinstance(params, inertial.InertialParams):
        return _inertial_realization(params, q0_rad, period_s)
    if isinstance(params, pd.PdParams):
        g = params.gains
        return _static_law(np.hstack((-np.diag(g.kp_nm_rad), -np.diag(g.kd_nms_rad))))
    if isinstance(params, fl.FlParams):
        g = params.gains
        m_n = mass_matrix(params.nominal, q0_rad)
        d_n = np.diag(params.nominal.friction_nms_rad)
        return _static_law(np.hstack((-g.k1_per_s2 * m_n, -g.k2_per_s * m_n + d_n)))
    if not isinstance(params, ude.UdeParams):
        raise ConfigError(f"no linear realization for {type(params).__name__}")
    if not params.anti_windup:
        raise ConfigError("the linear realization assumes anti_windup = True")
    g, tau, ts = params.gains, params.tau_s, period_s
    eye = np.eye(3)
    inv_b = np.diag([1.0 / v for v in params.b_per_kgm2])
    v_row = np.hstack((-g.k1_per_s2 * eye, -g.k2_per_s * eye))  # v = v_row y
    rate = np.hstack((np.zeros((3, 3)), eye))  # xd = rate y
    if params.filter_order == 1:
        # d_hat = (xd - z)/tau; z+ = z + Ts (b T + d_hat) = z + Ts v (unsaturated)
        c_est, d_est = -eye / tau, rate / tau
        a, b = eye.copy(), ts * v_row
    else:
        # xi = [z, q]; nu = xd - z; d_hat = 2 nu/tau + q; z+ = z + Ts v; q+ = q + Ts/tau^2 nu
        c_est = np.hstack((-2.0 * eye / tau, eye))
        d_est = 2.0 * rate / tau
        c2 = ts / (tau * tau)
        a = np.block([[eye, np.zeros((3, 3))], [-c2 * eye, eye]])
        b = np.vstack((ts * v_row, c2 * rate))
    # T = (v - d_hat) / b
    c = -inv_b @ c_est
    d = inv_b @ (v_row - d_est)
    return LinearLaw(a, b, c, d, c_est, d_est, np.zeros((3, 6)))


def _delays(actuation_delay_s: float | Vec3, period_s: float) -> tuple[list[int], list[float]]:
    delays = (
        (float(actuation_delay_s),) * 3
        if isinstance(actuation_delay_s, int | float)
        else tuple(float(v) for v in actuation_delay_s)
    )
    if len(delays) != 3 or not all(math.isfinite(v) and v >= 0.0 for v in delays):
        raise ConfigError(f"actuation_delay_s must be finite and >= 0, got {actuation_delay_s!r}")
    whole = [int(math.floor(v / period_s + 1e-12)) for v in delays]
    frac = [max(0.0, v - n * period_s) for v, n in zip(delays, whole, strict=True)]
    return whole, frac


@dataclass(frozen=True, slots=True)
class SampledLoop:
    """The linearized sampled loop as one discrete system, opened at the actuator input.

    State s_k = [x (3), xd (3), u_{k-1}, ..., u_{k-L} (3 each), x_{k-1}, ..., x_{k-G}
    (3 each, the gyro's history; G = 0 in `relative`), xi (law), e (2, exosystem: sin, cos
    of w t_k; absent without a disturbance)].  Open loop: s_{k+1} = a s_k + b u_k,
    T_k = c s_k (the law's torque; no feedthrough: the law reads the state at t_k).
    Closed loop u = T: `closed` = a + b c.  Rows: `x_rows` (3, x_k), `est_rows` (3, the UDE's
    estimation error d - d_hat at t_k with T_k applied, zero for PD/FL), `dhat_rows` (3, the
    estimate d_hat_k) over s.  Measurement noise n_k = [angle (3), rate (3)] added to what
    the law reads enters the closed loop as s_{k+1} += noise_b n_k, T_k += noise_torque n_k,
    d_hat_k += noise_dhat n_k.  plant_a_c (6, 6), plant_b_c (6, 3): the continuous plant
    d/dt [x, xd] = plant_a_c [x, xd] + plant_b_c torque (controller.laws.margins' jitter
    margin needs it between the samples).
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    est_rows: np.ndarray
    n_exo: int
    period_s: float
    dhat_rows: np.ndarray
    noise_b: np.ndarray
    noise_torque: np.ndarray
    noise_dhat: np.ndarray
    plant_a_c: np.ndarray
    plant_b_c: np.ndarray

    @property
    def closed(self) -> np.ndarray:
        return self.a + self.b @ self.c

    @property
    def x_rows(self) -> np.ndarray:
        rows = np.zeros((3, self.a.shape[0]))
        rows[:, :3] = np.eye(3)
        return rows


def _gyro_delay(gyro_delay_samples: float | None) -> tuple[int, float, int]:
    """(D, mu, G): whole and fractional samples of the gyro's group delay and the length
    of the angle history the measurement needs (0: `relative`, the encoders)."""
    if gyro_delay_samples is None:
        return 0, 0.0, 0
    delay = float(gyro_delay_samples)
    if not (math.isfinite(delay) and delay >= 0.0):
        raise ConfigError(f"gyro_delay_samples must be finite and >= 0, got {gyro_delay_samples!r}")
    whole = int(math.floor(delay + 1e-12))
    return whole, max(0.0, delay - whole), whole + 2


def _measurement_rows(n: int, i_gyro: int, period_s: float, gyro: tuple[int, float, int]):
    """The rows (6, n) over s of what the law reads as y_k: [x_k, xd_k] with the encoders,
    the delayed gyro angle and its backward difference in the direct mode."""
    whole, mu, n_gyro = gyro
    y = np.zeros((6, n))
    if not n_gyro:
        y[:, 0:6] = np.eye(6)
        return y

    def col(lag: int) -> int:  # x_{k-lag}: lag 0 is the state itself
        return 0 if lag == 0 else i_gyro + 3 * (lag - 1)

    angle_now = ((whole, 1.0 - mu), (whole + 1, mu))
    angle_before = ((whole + 1, 1.0 - mu), (whole + 2, mu))
    for lag, w in angle_now:
        y[0:3, col(lag) : col(lag) + 3] += w * np.eye(3)
        y[3:6, col(lag) : col(lag) + 3] += w / period_s * np.eye(3)
    for lag, w in angle_before:
        y[3:6, col(lag) : col(lag) + 3] -= w / period_s * np.eye(3)
    return y


def sampled_loop(
    params: LawParams,
    plant: GimbalParams,
    q0_rad: Vec3,
    period_s: float,
    actuation_delay_s: float | Vec3 = 0.0,
    *,
    disturbance_rad_s2: Vec3 | None = None,
    disturbance_w_rad_s: float = 0.0,
    gyro_delay_samples: float | None = None,
) -> SampledLoop:
    """The loop of law `params` on the true `plant` linearized at q0, sampled at
    `period_s` (s) with the drives' actuation delay (s, one value or one per axis, any
    length >= 0). With `disturbance_rad_s2` (amplitudes A_j, rad/s^2) the acceleration
    A_j sin(w t) (w = `disturbance_w_rad_s`) acts on every joint (an exosystem of 2 states).
    gyro_delay_samples: None, the law reads the encoders (`relative`); a number, it reads
    the platform gyro with that group delay in samples (`inertial` direct, module
    docstring)."""
    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ConfigError(f"period_s must be finite and > 0, got {period_s!r}")
    law = law_realization(params, q0_rad, period_s)
    whole, frac = _delays(actuation_delay_s, period_s)
    gyro = _gyro_delay(gyro_delay_samples)
    n_lag = max(whole) + 1  # u_{k-1} .. u_{k-n_lag}
    m_t = mass_matrix(plant, q0_rad)
    m_inv = np.linalg.inv(m_t)
    n_exo = 0 if disturbance_rad_s2 is None else 2
    # continuous [x, xd, e] with the torque input
    nc = 6 + n_exo
    a_c = np.zeros((nc, nc))
    a_c[0:3, 3:6] = np.eye(3)
    a_c[3:6, 3:6] = -m_inv @ np.diag(plant.friction_nms_rad)
    if n_exo:
        a_c[3:6, 6] = np.asarray(disturbance_rad_s2, dtype=float)
        w = disturbance_w_rad_s
        a_c[6, 7], a_c[7, 6] = w, -w
    b_c = np.zeros((nc, 3))
    b_c[3:6] = m_inv

    def psi(h: float) -> tuple[np.ndarray, np.ndarray]:
        """e^{A h} and int_0^h e^{A s} ds B."""
        big = np.zeros((nc + 3, nc + 3))
        big[:nc, :nc], big[:nc, nc:] = a_c, b_c
        e = expm(big * h)
        return e[:nc, :nc], e[:nc, nc:]

    phi, psi_full = psi(period_s)
    # a torque held from t_k + frac_j: the part over [t_k + frac_j, t_{k+1}] is the new one
    g_new = np.zeros((nc, 3))
    g_old = np.zeros((nc, 3))
    for j in range(3):
        _, psi_part = psi(period_s - frac[j])
        g_new[:, j] = psi_part[:, j]
        g_old[:, j] = psi_full[:, j] - psi_part[:, j]
    n_hist = 3 * n_lag
    n_gyro = 3 * gyro[2]
    n = 6 + n_hist + n_gyro + law.order + n_exo
    i_hist, i_gyro = 6, 6 + n_hist
    i_xi = i_gyro + n_gyro
    i_exo = i_xi + law.order
    plant_idx = list(range(6)) + list(range(i_exo, i_exo + n_exo))
    a = np.zeros((n, n))
    b = np.zeros((n, 3))
    a[np.ix_(plant_idx, plant_idx)] = phi
    # u_{k-l} lives at i_hist + 3 (l - 1) + j; lag 0 is the input u_k itself
    for j in range(3):
        for lag, g in ((whole[j], g_new), (whole[j] + 1, g_old)):
            if lag == 0:
                b[plant_idx, j] += g[:, j]
            else:
                a[plant_idx, i_hist + 3 * (lag - 1) + j] += g[:, j]
    b[i_hist : i_hist + 3] = np.eye(3)
    for lag in range(2, n_lag + 1):
        dst = i_hist + 3 * (lag - 1)
        a[dst : dst + 3, dst - 3 : dst] = np.eye(3)
    # the gyro's angle history: x_{k-1} <- x_k, x_{k-l} <- x_{k-l+1}
    if n_gyro:
        a[i_gyro : i_gyro + 3, 0:3] = np.eye(3)
        for lag in range(2, gyro[2] + 1):
            dst = i_gyro + 3 * (lag - 1)
            a[dst : dst + 3, dst - 3 : dst] = np.eye(3)
    y_rows = _measurement_rows(n, i_gyro, period_s, gyro)
    if law.order:
        a[i_xi:i_exo] += law.b @ y_rows
        a[i_xi:i_exo, i_xi:i_exo] += law.a
    c = law.d @ y_rows
    c[:, 0:6] += law.d_encoder
    c[:, i_xi:i_exo] += law.c
    # estimation error d - d_hat at t_k: d = qdd - b T with qdd from T_k (as the reference
    # simulation computes it), i.e. (M^-1 - B) T - M^-1 D xd + a(t_k)
    est = np.zeros((3, n))
    dhat = law.d_est @ y_rows
    dhat[:, i_xi:i_exo] += law.c_est
    observer = params.observer if isinstance(params, inertial.InertialParams) else params
    if isinstance(observer, ude.UdeParams):
        b_o = np.diag(observer.b_per_kgm2)
        est[:, 3:6] = -m_inv @ np.diag(plant.friction_nms_rad)
        if n_exo:
            est[:, i_exo] = np.asarray(disturbance_rad_s2, dtype=float)
        est += (m_inv - b_o) @ c
        est -= dhat
    noise_b = b @ law.d
    noise_b[i_xi:i_exo] += law.b
    return SampledLoop(
        a=a,
        b=b,
        c=c,
        est_rows=est,
        n_exo=n_exo,
        period_s=period_s,
        dhat_rows=dhat,
        noise_b=noise_b,
        noise_torque=law.d,
        noise_dhat=law.d_est,
        plant_a_c=a_c[0:6, 0:6].copy(),
        plant_b_c=b_c[0:6].copy(),
    )


def spectral_radius(matrix: np.ndarray) -> float:
    """max |eigenvalue|: the sampled loop is stable when it is < 1."""
    return float(np.max(np.abs(np.linalg.eigvals(matrix)))) if matrix.size else 0.0


def loop_poles(loop: SampledLoop) -> np.ndarray:
    """Closed-loop poles (z-plane) of the loop without its exosystem."""
    n = loop.a.shape[0] - loop.n_exo
    return np.linalg.eigvals(loop.closed[:n, :n])
