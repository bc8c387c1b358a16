"""Closed-loop poles of a design's sampled loop, with numpy alone (pure functions).

The loop as it runs: the law (the real ``Law.step`` code, whatever its design and states)
samples angle and rate at t_k and commands a torque held over the period (zero-order
hold) on the nominal model linearized at q = 0, qd = 0 with a still case,
M(0) qdd + D qd = T. The law is linearized by central differences about its zero
operating point (so a new design or a new law state needs no change here); the plant is
discretized exactly with the matrix exponential. The closed-loop matrix over
[q (3), qd (3), law states] gives the z-plane poles; each is also shown as its
continuous equivalent s = ln(z) / T (natural frequency, damping).

Not modelled: the drives' actuation delay (a fraction of the period), quantization,
saturation, the true plant's deviation from the nominal (the UDE's purpose).
"""

from __future__ import annotations

import cmath
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from controller.laws.common import Measurement
from controller.laws.design import Law
from controller.model import ZERO3, GimbalParams, mass_matrix

_EPS = 1e-6  # rad, rad/s and law-state units: small against every limit


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(a), axis=1))) if a.size else 0.0
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    m = a / (2.0**squarings)
    term = np.eye(a.shape[0])
    out = term.copy()
    for k in range(1, 20):
        term = term @ m / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def zoh(a: np.ndarray, b: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization (Phi, Gamma) of x' = A x + B u."""
    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a, b
    e = expm(big * period_s)
    return e[:n, :n], e[:n, n:]


def _flatten(state) -> list[float]:
    values: list[float] = []
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if isinstance(v, tuple):
            values.extend(float(x) for x in v)
        elif isinstance(v, int | float) and not isinstance(v, bool):
            values.append(float(v))
    return values


def _rebuild(template, values: np.ndarray):
    changes, i = {}, 0
    for f in dataclasses.fields(template):
        v = getattr(template, f.name)
        if isinstance(v, tuple):
            changes[f.name] = tuple(float(x) for x in values[i : i + len(v)])
            i += len(v)
        elif isinstance(v, int | float) and not isinstance(v, bool):
            changes[f.name] = float(values[i])
            i += 1
    return dataclasses.replace(template, **changes)


def closed_loop_matrix(law: Law, nominal: GimbalParams, period_s: float) -> np.ndarray:
    """F of X_{k+1} = F X_k, X = [q, qd, law states]."""
    phi, gam, jac_t, jac_s = _linear_parts(law, nominal, period_s)
    n = jac_t.shape[1]
    f = np.zeros((n, n))
    f[0:6, 0:6] = phi
    f[0:6, :] += gam @ jac_t
    if n > 6:
        f[6:, :] = jac_s
    return f


def _linear_parts(
    law: Law, nominal: GimbalParams, period_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(Phi, Gamma) of the plant and the law's Jacobians: torque T_k = Jt X_k and law
    state s_{k+1} - s0 = Js X_k, X = [q, qd, s - s0]."""
    zero = Measurement(ZERO3, ZERO3, ZERO3, ZERO3)
    # the operating state: the law's state after one sample at rest (initialised)
    state0, _ = law.step(law.initial_state(), zero, period_s)
    s0 = np.array(_flatten(state0))
    ns = len(s0)
    n = 6 + ns

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        meas = Measurement(tuple(x[0:3]), tuple(x[3:6]), ZERO3, ZERO3)  # type: ignore[arg-type]
        state = _rebuild(state0, s0 + x[6:]) if ns else state0
        nxt, out = law.step(state, meas, period_s)
        return np.array(out.torque_nm), (np.array(_flatten(nxt)) - s0 if ns else np.zeros(0))

    jac_t = np.zeros((3, n))
    jac_s = np.zeros((ns, n))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = _EPS
        tp, sp = evaluate(dx)
        tm, sm = evaluate(-dx)
        jac_t[:, j] = (tp - tm) / (2 * _EPS)
        if ns:
            jac_s[:, j] = (sp - sm) / (2 * _EPS)
    m = mass_matrix(nominal, ZERO3)
    m_inv = np.linalg.inv(m)
    a = np.zeros((6, 6))
    a[0:3, 3:6] = np.eye(3)
    a[3:6, 3:6] = -m_inv @ np.diag(nominal.friction_nms_rad)
    b = np.zeros((6, 3))
    b[3:6, :] = m_inv
    phi, gam = zoh(a, b, period_s)
    return phi, gam, jac_t, jac_s


@dataclass(frozen=True, slots=True)
class AxisMargins:
    """Stability margins of one axis, the loop broken at the drive's torque input
    (negative-feedback convention, 1e-3 rad/s up to Nyquist pi/T).
    gain_margin: factor the loop gain may grow by before instability (inf: none), at
    phase_crossover_rad_s. gain_reduction_margin: factor it may shrink to (0: any; a
    value > 0 means conditionally stable, e.g. the UDE's estimator loop), at
    reduction_crossover_rad_s. phase_margin_deg at crossover_rad_s. delay_margin_s: extra
    delay the loop tolerates at the crossover (phase margin / crossover frequency)."""

    gain_margin: float
    phase_crossover_rad_s: float
    gain_reduction_margin: float
    reduction_crossover_rad_s: float
    phase_margin_deg: float
    crossover_rad_s: float
    delay_margin_s: float

    @property
    def gain_margin_db(self) -> float:
        return 20.0 * math.log10(self.gain_margin) if math.isfinite(self.gain_margin) else math.inf


def loop_frequency_response(
    law: Law, nominal: GimbalParams, period_s: float, w_rad_s: np.ndarray
) -> np.ndarray:
    """G(e^{jwT}) per axis, shape (3, len(w)): the loop gain seen from the torque input
    (u -> plant -> law -> T, sign flipped to the negative-feedback convention)."""
    phi, gam, jac_t, jac_s = _linear_parts(law, nominal, period_s)
    n = jac_t.shape[1]
    a = np.zeros((n, n))
    a[0:6, 0:6] = phi
    if n > 6:
        a[6:, :] = jac_s
    b = np.zeros((n, 3))
    b[0:6, :] = gam
    out = np.zeros((3, len(w_rad_s)), dtype=complex)
    eye = np.eye(n)
    for i, w in enumerate(w_rad_s):
        z = cmath.exp(1j * w * period_s)
        resp = jac_t @ np.linalg.solve(z * eye - a, b)  # 3 x 3
        out[:, i] = -np.diag(resp)
    return out


def loop_margins(
    law: Law, nominal: GimbalParams, period_s: float, points: int = 4000
) -> list[AxisMargins]:
    """Gain, phase and delay margins per axis (phi, psi, theta), numerically on a
    logarithmic frequency grid from 1e-3 rad/s to just below Nyquist."""
    nyquist = math.pi / period_s
    w = np.append(np.logspace(-3, math.log10(nyquist), points)[:-1], nyquist)
    g = loop_frequency_response(law, nominal, period_s, w)
    margins = []
    for axis in range(3):
        gains = g[axis]
        # phase crossovers: G crosses the negative real axis (Im changes sign, Re < 0);
        # at Nyquist G is real, so a negative value there is one too
        gm, w_pc, gr, w_r = math.inf, math.nan, 0.0, math.nan
        im = gains.imag
        for i in range(len(w) - 1):
            if not (im[i] * im[i + 1] < 0.0 or im[i + 1] == 0.0):
                continue
            frac = 1.0 if im[i + 1] == 0.0 else im[i] / (im[i] - im[i + 1])
            re = gains[i].real + frac * (gains[i + 1].real - gains[i].real)
            if re >= 0.0:
                continue
            factor, w_x = 1.0 / -re, float(w[i] + frac * (w[i + 1] - w[i]))
            if factor >= 1.0 and factor < gm:
                gm, w_pc = factor, w_x
            elif factor < 1.0 and factor > gr:
                gr, w_r = factor, w_x
        # gain crossovers: |G| crosses 1; the phase margin is the angle to -180 deg
        mag = np.abs(gains)
        pm, w_c = math.inf, math.nan
        for i in np.nonzero(np.diff(np.sign(mag - 1.0)))[0]:
            frac = (1.0 - mag[i]) / (mag[i + 1] - mag[i])
            point = gains[i] + frac * (gains[i + 1] - gains[i])
            margin = 180.0 - abs(math.degrees(cmath.phase(point)))
            if margin < pm:
                pm, w_c = margin, float(w[i] + frac * (w[i + 1] - w[i]))
        delay = math.radians(pm) / w_c if math.isfinite(pm) and w_c > 0 else math.inf
        margins.append(AxisMargins(float(gm), w_pc, float(gr), w_r, float(pm), w_c, float(delay)))
    return margins


@dataclass(frozen=True, slots=True)
class Pole:
    """A closed-loop pole: z (z-plane), its continuous equivalent s = ln(z)/T (1/s),
    natural frequency |s| (rad/s) and damping -Re(s)/|s|."""

    z: complex
    s_per_s: complex
    natural_frequency_rad_s: float
    damping_ratio: float

    @property
    def magnitude(self) -> float:
        return abs(self.z)


def closed_loop_poles(law: Law, nominal: GimbalParams, period_s: float) -> list[Pole]:
    """Poles of the sampled loop, sorted by magnitude (largest, the slowest, first)."""
    eig = np.linalg.eigvals(closed_loop_matrix(law, nominal, period_s))
    poles = []
    for z in eig:
        z = complex(z)
        s = cmath.log(z) / period_s if z != 0 else complex(-math.inf, 0.0)
        wn = abs(s)
        zeta = -s.real / wn if wn > 0 and math.isfinite(wn) else 1.0
        poles.append(Pole(z, s, wn, zeta))
    return sorted(poles, key=lambda p: (-p.magnitude, p.z.imag))


def spectral_radius(poles: list[Pole]) -> float:
    """max |z|: the loop is stable when it is < 1."""
    return max(p.magnitude for p in poles)


def unique_poles(poles: list[Pole], tol: float = 1e-6) -> list[tuple[Pole, int]]:
    """Poles with their multiplicity (the three axes share poles when decoupled)."""
    out: list[tuple[Pole, int]] = []
    for p in poles:
        for i, (q, count) in enumerate(out):
            if abs(q.z - p.z) <= tol * max(1.0, abs(q.z)):
                out[i] = (q, count + 1)
                break
        else:
            out.append((p, 1))
    return out
