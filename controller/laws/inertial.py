"""Inertial stabilization: the platform holds a commanded attitude in space (pure).

In the `relative` mode (controller.laws.ude, pd, fl) the loops regulate the gimbal angles,
so the platform turns with the case. Here the loop closes on the platform's attitude in
a reference frame, in PLATFORM axes, for every design:

    w_p_dot = J(q) qdd + c(q, qd, w_v, wd_v)                    (kinematics, eq. 4)
    v_p     = -k2 (w_p - w_ref) - k1 e + a_transfer             (eq. 14 in platform axes)

with e the attitude error (below), w_ref the reference's own rate (the follow mode),
a_transfer the bumpless-transfer offset (below), k1, k2 from the same spec as the
relative laws (controller.laws.gains: ts = 0.4 s, zeta = 0.8).

The designs
-----------
* UDE (Design-3, order 1; Design-4, order 2): the input matrix becomes B(q) = J(q)
  diag(b) with b the relative UDE's g_o diagonal, so the lumped uncertainty is estimated
  in platform axes, d_p = w_p_dot - B(q) T, by the same observer as the relative law
  (ude.estimate / ude.advance, the measured rate being w_p), and

      T = B(q)^-1 (v_p - d_hat_p) = diag(1/b) J^-1 (v_p - d_hat_p)

  with J^-1 the damped inverse of kinematics.joint_rates. Anti-windup as in the relative
  law: the observer integrates B(q) T_applied.
* FL (Design-2): qdd_des = J^-1 (v_p - c), T = M_n(q) qdd_des + h_n(q, qd, w_v, wd_v) +
  D_n qd with the case's rate AND acceleration from the case IMU (its rate extrapolated to
  the control instant, its derivative from successive samples): in inertial mode the
  vehicle's motion is the disturbance itself, so its feed-forward is not dropped (the
  relative FL passes wd_v = 0). Without a case IMU, w_v = wd_v = 0.
* PD (Design-1): the outer loop only, T = diag(1/b) J^-1 v_p: an attitude PD in platform
  axes whose gains are those of the spec through the nominal inertia, no model terms.

Sensors and the two sources
---------------------------
* direct: the platform gyro's delta-angles dtheta (platform axes, per control sample)
  give w_p = dtheta / T - b_g - R(q_hat)^T w_ie and the attitude estimate

      q_hat_{k+1} = q_hat_k * exp(phi / 2),   phi = dtheta - b_g T - R(q_hat)^T w_ie T
                                                      + dtheta_prev x dtheta / 12

  (the last term: the coning correction of Bortz's rotation vector for two successive
  increments). The encoders serve the Jacobian; with `blend_per_s` = K > 0 ([control.
  inertial] case_blend_hz) the estimate is also a complementary filter,

      q_hat <- q_hat * exp(K T r),   r = rotation vector of q_hat^-1 (q_case * G(q))

  with q_case the case IMU's integral predicted to the control instant (below) and G(q)
  the encoders' gimbal rotation: the gyro's integral above K, the case IMU's below it, so
  the gyro's angle random walk and bias are bounded (to N / sqrt(2 K) and b / K per axis)
  by the case IMU's own (controller.laws.case_blend: when the case integral is re-based on
  the gyro's, and the gyro alone without a case IMU sample).
* indirect (the fallback without a platform gyro): the case IMU's rate w_v, sampled at
  its own rate (200 Hz) with a known time of validity, is integrated to the case attitude
  (CASE_RATES' delta angles composed exactly; point rates by the trapezoid between samples
  and a coning term: case_estimate; bias and Earth rate removed) and EXTRAPOLATED
  to the control instant with its derivatives (latency prediction): for a sample valid h
  seconds ago, w_v(now) = w_s + h wd_s + h^2 wdd_s / 2 and the case attitude now is the
  integral to the sample times exp of the prediction's integral, (w_s, wd_s, wdd_s) the
  case rate filter's (`case_filter`: a Kalman filter, settling to fixed gains, that weighs the
  case IMU's noise against a stated case motion) or, without one, the quadratic through
  the last three samples. Then q_hat = q_case * gimbal_rotation(encoders)
  and w_p = J qd + R^T w_v (controller.laws.case_estimate). Time-of-validity requirement:
  an error dt in the stated time of validity tilts the estimate by |w_v| dt
  (case_estimate.timing_error_budget_s): at 31 deg/s per axis on three axes in phase
  (|w_v| = 54 deg/s) 37 us is already 0.002 deg.
A measurement with a gyro delta is direct, one without is indirect; the source switches
bumplessly (below) when that changes.

Attitude reference and error
----------------------------
The reference frame is local level (x north, y east, z down) when the Earth's rate in it,
`earth_rate_ref_rad_s` = Omega_ie (cos L, 0, -sin L), is configured from a latitude L; with
zeros (no latitude) it is inertial, and the platform then turns by Earth's rate (15.04
deg/h) relative to the ground: said so, never learned as a gyro bias. The operator
commands a pointing attitude q_cmd in that frame (`pointing_from_angles`: the gimbal's
X-Z-Y order, so on a level case at the start the angles are the gimbal angles); the
reference is q_ref = qz(eta) * q_cmd, eta the follow mode's heading offset. The error is

    q_e = q_ref^-1 * q_hat,   e = 2 sign(w_e) vec(q_e)  (platform axes, rad)

positive when the platform is turned positively about that axis past the reference (so
-k1 e turns it back); 2 vec(q_e) = 2 sin(angle/2) axis saturates smoothly at large errors.

Follow mode (hold, then follow): with `follow_hold_rad` set, while |psi| <= hold the
reference holds; beyond, the reference heading follows the case by a washout,
eta_dot = -(psi - clamp(psi, -hold, hold)) / tau_follow, so a steady turn at r rad/s settles
at |psi| = hold + r tau_follow (choose hold + r_max tau_follow below the travel limit).

Bumpless transfer
-----------------
A state carrying `bumpless_torque_nm` (set by `initial_state` from the previous law's last
applied torque, and by the step itself when the source changes) makes the first sample
solve for the offset a_transfer with which its demand equals that torque; the offset then
decays with `transfer_time_constant_s` (default the outer loop's 1/(zeta wn) = 2/k2). The
UDE's estimate is mapped between joint and platform axes (d_p = J d + c), so it stays
continuous too (`initial_state`; controller.laws.ude_frames for the way back).

Near gimbal lock (psi -> +/-90 deg) the damped inverse (kinematics.damped_secant, onset at
`lock_onset_rad`, default the 85 deg travel limit) bounds every joint demand to
1/cos(onset) times its platform-axis image; the torque saturates as everywhere.

Gyro latency: a law with `gyro_delay_samples` set closes the direct source on the gyro's
rate predicted over its latency (controller.laws.rate_prediction: the derivation, the
weights, the estimate's filter; controller.laws.gyro_prediction: which laws predict).

Per-cycle cost: plain floats, no numpy except in FL (the nominal model's matrices).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from controller.enums import Design
from controller.errors import ConfigError
from controller.laws import _model_generated as gen
from controller.laws import case_blend, case_estimate, ude, ude_frames
from controller.laws import kinematics as kin
from controller.laws.case_estimate import CaseEstimate
from controller.laws.common import saturate
from controller.laws.inertial_params import (
    EARTH_RATE_RAD_S,
    InertialParams,
    ReferenceParams,
    Source,
    earth_rate_local_level,
    make_laws,
    make_params,
    pointing_from_angles,
    pointing_from_euler,
    reference_from_spec,
)
from controller.laws.kinematics import IDENTITY, Quat
from controller.laws.model import ZERO3, GimbalParams, Vec3, solve3
from controller.laws.rate_prediction import prediction_weights

__all__ = [
    "EARTH_RATE_RAD_S", "InertialMeasurement", "InertialOutput", "InertialParams",
    "InertialState", "ReferenceParams", "Source", "earth_rate_local_level", "handed_over",
    "initial_state", "make_laws", "make_params", "pointing_from_angles", "pointing_from_euler",
    "prediction_weights", "reference_from_spec", "step",
]

@dataclass(frozen=True, slots=True)
class InertialMeasurement:
    """What the loop hands the inertial law each cycle.

    angle_rad / rate_rad_s: encoder joint angles and rates (phi, psi, theta).
    pointing: the commanded platform attitude in the reference frame (quaternion).
    gyro_delta_rad: the platform gyro's angle increment over the last control period,
    platform axes, rad (the newest the bus delivered); None when no platform gyro answers
    (then the law runs indirect).
    case_rate_rad_s: the newest case-IMU rate sample, case axes, rad/s, or None.
    case_rate_age_s: how long before this cycle's instant that sample was valid, s.
    case_rate_new: True in the cycle in which that sample arrived.
    case_interval_s: > 0: that sample is a delta angle over this interval divided by it
    (CASE_RATES), composed exactly (case_estimate.book); 0: a point sample of the rate.
    torque_bounds_nm: (lower, upper) per axis or None, as in common.Measurement.
    """

    angle_rad: Vec3
    rate_rad_s: Vec3
    pointing: Quat = IDENTITY
    gyro_delta_rad: Vec3 | None = None
    case_rate_rad_s: Vec3 | None = None
    case_rate_age_s: float = 0.0
    case_rate_new: bool = False
    torque_bounds_nm: tuple[Vec3, Vec3] | None = None
    case_interval_s: float = 0.0

    def __post_init__(self) -> None:
        if self.gyro_delta_rad is None and self.case_rate_rad_s is None:
            raise ConfigError("an inertial measurement needs the platform gyro or the case IMU")


@dataclass(frozen=True, slots=True)
class InertialState:
    """The inertial law's memory.

    t_s: the law's own time (samples times the period), s. source: of the last sample.
    attitude: platform attitude estimate in the reference frame (at t_s).
    case: the case attitude estimate from the case IMU (case_estimate.CaseEstimate).
    gyro_dtheta_rad: the previous gyro increment (coning correction).
    gyro_bias_rad_s, case_bias_rad_s: the sensors' biases (gyro_bias.BiasAverage).
    heading_offset_rad: the follow mode's eta. transfer_rad_s2: the bumpless offset.
    torque_nm: the last applied torque. bumpless_torque_nm: if set, the torque the next
    sample must start from (consumed there). ude: the observer's state (platform axes).
    error_rad: the last attitude error e (telemetry). torque_increments_rad_s: the
    platform-rate increments T (B(q) T_applied + f) of the last samples, newest first, and
    d_hat_slow_rad_s2: the two stages (X, Y) of the estimate's filter, f = 2 X - Y (the gyro
    latency's prediction, controller.laws.rate_prediction; as many increments as
    params.predict_weights).
    """

    t_s: float = 0.0
    source: Source | None = None
    attitude: Quat = IDENTITY
    case: CaseEstimate = field(default_factory=CaseEstimate)
    gyro_dtheta_rad: Vec3 = ZERO3
    gyro_bias_rad_s: Vec3 = ZERO3
    case_bias_rad_s: Vec3 = ZERO3
    heading_offset_rad: float = 0.0
    transfer_rad_s2: Vec3 = ZERO3
    torque_nm: Vec3 = ZERO3
    bumpless_torque_nm: Vec3 | None = None
    ude: ude.UdeState = field(default_factory=ude.UdeState)
    error_rad: Vec3 = ZERO3
    torque_increments_rad_s: tuple[Vec3, ...] = ()
    d_hat_slow_rad_s2: tuple[Vec3, Vec3] = (ZERO3, ZERO3)


@dataclass(frozen=True, slots=True)
class InertialOutput:
    """torque_nm / saturated / d_hat_rad_s2 as in common.LawOutput (d_hat in platform
    axes); error_rad: the attitude error e, platform axes; source: direct or indirect."""

    torque_nm: Vec3
    saturated: tuple[bool, bool, bool]
    d_hat_rad_s2: Vec3
    error_rad: Vec3
    source: Source


def _replace(state: InertialState, **changes) -> InertialState:
    values = {name: getattr(state, name) for name in InertialState.__slots__}
    values.update(changes)
    return InertialState(**values)


def step(
    params: InertialParams, state: InertialState, meas: InertialMeasurement, period_s: float
) -> tuple[InertialState, InertialOutput]:
    """One sample of the inertial law at period `period_s` (s). Written out on local
    floats (the loop calls it every cycle): the trigonometry of J is taken once, the Earth
    rate and the follow mode's terms only when configured or active."""
    t_s = state.t_s
    q = meas.angle_rad
    qd = meas.rate_rad_s
    ref = params.reference
    earth = ref.earth_rate_ref_rad_s
    has_earth = params.has_earth_rate
    dth = meas.gyro_delta_rad
    blend = params.blend_per_s
    source = Source.DIRECT if dth is not None else Source.INDIRECT
    bumpless = state.bumpless_torque_nm
    switched = state.source is not None and source is not state.source
    if switched:
        bumpless = state.torque_nm  # a source switch starts from the torque applied
        if source is Source.INDIRECT:  # the case integral takes over the estimate
            q_case = kin.multiply(state.attitude, kin.conjugate(kin.gimbal_rotation(q)))
            state = _replace(state, case=case_estimate.anchored(state.case, q_case, t_s))
    w_raw = meas.case_rate_rad_s
    settled = new_pair = False  # the case estimate's derivatives settled; two samples or more
    if w_raw is not None and meas.case_rate_new:
        bc = state.case_bias_rad_s
        w_c = (w_raw[0] - bc[0], w_raw[1] - bc[1], w_raw[2] - bc[2])
        t_valid = t_s - meas.case_rate_age_s
        booked = case_estimate.book(state.case, w_c, t_valid, earth,
                                    dth is None or blend > 0.0, meas.case_interval_s,
                                    params.case_filter)
        settled = (state.case.samples == case_estimate.SETTLED_SAMPLES - 1
                   and booked.samples == case_estimate.SETTLED_SAMPLES)
        new_pair = booked.samples >= 2
        state = _replace(state, case=booked)
    case_est = state.case

    # the platform's attitude and rate relative to the reference frame
    if dth is not None:
        bg = state.gyro_bias_rad_s
        if has_earth:
            e0, e1, e2 = kin.rotate_inverse(state.attitude, earth)
            bg = (bg[0] + e0, bg[1] + e1, bg[2] + e2)
        i0 = dth[0] - bg[0] * period_s
        i1 = dth[1] - bg[1] * period_s
        i2 = dth[2] - bg[2] * period_s
        p0, p1, p2 = state.gyro_dtheta_rad  # coning: dtheta_prev x dtheta / 12
        phi = (
            i0 + (p1 * dth[2] - p2 * dth[1]) / 12.0,
            i1 + (p2 * dth[0] - p0 * dth[2]) / 12.0,
            i2 + (p0 * dth[1] - p1 * dth[0]) / 12.0,
        )
        attitude = kin.normalize(kin.multiply(state.attitude, kin.from_rotation_vector(phi)))
        w_p = (i0 / period_s, i1 / period_s, i2 / period_s)
        if params.predict_weights:  # the rate predicted to t_k ("Gyro latency")
            c0 = c1 = c2 = 0.0
            for w, r in zip(params.predict_weights, state.torque_increments_rad_s, strict=False):
                c0 += w * r[0]
                c1 += w * r[1]
                c2 += w * r[2]
            w_p = (w_p[0] + c0, w_p[1] + c1, w_p[2] + c2)
        gyro_dtheta = dth
        if blend > 0.0:  # the complementary filter with the case IMU (case_blend)
            attitude, case_est = case_blend.blend(
                attitude, case_est, q, t_s, (i0, i1, i2), period_s, blend, w_raw is not None,
                settled, new_pair)
        if state.case.samples and params.design is Design.FL:
            _, w_case, wd_case = case_estimate.predict(state.case, t_s)
        else:
            w_case, wd_case = ZERO3, ZERO3
    else:
        q_case, w_case, wd_case = case_estimate.predict(state.case, t_s)
        attitude = kin.platform_attitude(q_case, q)
        w_p = kin.platform_rate(q, qd, w_case)
        if has_earth:
            e0, e1, e2 = kin.rotate_inverse(attitude, earth)
            w_p = (w_p[0] - e0, w_p[1] - e1, w_p[2] - e2)
        gyro_dtheta = ZERO3

    # the reference: the pointing command turned by the follow offset about reference z
    eta = state.heading_offset_rad
    q_ref = meas.pointing if eta == 0.0 else kin.multiply(kin.about_z(eta), meas.pointing)
    rw, rx, ry, rz = q_ref
    aw, ax, ay, az = attitude
    # q_e = conj(q_ref) * attitude, vector part; e = 2 sign(w_e) vec(q_e)
    ew = rw * aw + rx * ax + ry * ay + rz * az
    sgn = 2.0 if ew >= 0.0 else -2.0
    err = (
        sgn * (rw * ax - rx * aw - ry * az + rz * ay),
        sgn * (rw * ay + rx * az - ry * aw - rz * ax),
        sgn * (rw * az - rx * ay + ry * ax - rz * aw),
    )
    hold = ref.follow_hold_rad
    eta_dot = 0.0
    wr0 = wr1 = wr2 = 0.0
    if hold is not None:
        psi = q[1]
        excess = psi - hold if psi > hold else (psi + hold if psi < -hold else 0.0)
        if excess != 0.0:
            eta_dot = -excess / ref.follow_time_constant_s
            wr0, wr1, wr2 = kin.rotate_inverse(attitude, (0.0, 0.0, eta_dot))

    k1, k2 = params.gains.k1_per_s2, params.gains.k2_per_s
    tr = state.transfer_rad_s2
    v0 = -k2 * (w_p[0] - wr0) - k1 * err[0] + tr[0]
    v1 = -k2 * (w_p[1] - wr1) - k1 * err[1] + tr[1]
    v2 = -k2 * (w_p[2] - wr2) - k1 * err[2] + tr[2]
    obs = params.observer
    if obs is not None:
        u_state = state.ude
        if switched:  # the new sensor's rate takes the old innovation: no jump of d_hat
            u_state = ude.rebased(obs, u_state, w_p, period_s)
        z, nu, d_hat = ude.estimate(obs, u_state, w_p)
        a0, a1, a2 = v0 - d_hat[0], v1 - d_hat[1], v2 - d_hat[2]
    else:
        d_hat = ZERO3
        a0, a1, a2 = v0, v1, v2
    # J and its damped inverse (kinematics.jacobian, joint_rates) on one set of sines
    cps, sps = math.cos(q[1]), math.sin(q[1])
    cth, sth = math.cos(q[2]), math.sin(q[2])
    sec = kin.damped_secant(cps, params.onset_cos)
    b0, b1, b2 = params.b_per_kgm2
    if params.design is Design.FL:
        c = kin.platform_acceleration_bias(q, qd, w_case, wd_case)
        a0, a1, a2 = a0 - c[0], a1 - c[1], a2 - c[2]
        fd = (cth * a0 + sth * a2) * sec
        qdd = (fd, -sth * a0 + cth * a2, a1 + sps * fd)
        demand = _fl_torque(params.nominal, q, qd, qdd, w_case, wd_case)
    else:
        fd = (cth * a0 + sth * a2) * sec
        demand = (fd / b0, (-sth * a0 + cth * a2) / b1, (a1 + sps * fd) / b2)
    if bumpless is not None:  # solve for the offset that makes the demand `bumpless`
        delta = _platform_accel(params, q, bumpless, demand)
        tr = (tr[0] + delta[0], tr[1] + delta[1], tr[2] + delta[2])
        demand = bumpless
    torque, sat = saturate(demand, params.torque_limit_nm, meas.torque_bounds_nm)
    increments = state.torque_increments_rad_s
    d_slow = state.d_hat_slow_rad_s2
    if obs is not None:
        u0, u1, u2 = b0 * torque[0], b1 * torque[1], b2 * torque[2]  # B(q) T = J diag(b) T
        bt0, bt1, bt2 = cth * cps * u0 - sth * u1, -sps * u0 + u2, sth * cps * u0 + cth * u1
        accel = (bt0 + d_hat[0], bt1 + d_hat[1], bt2 + d_hat[2])
        ude_next = ude.advance(obs, u_state, z, nu, d_hat, accel, period_s)
        n_inc = len(params.predict_weights)
        if n_inc:
            (x0, x1, x2), (y0, y1, y2) = d_slow = state.d_hat_slow_rad_s2
            # F(s) = (1 + 2 tp s) / (1 + tp s)^2 = 2 X - Y: no lag to first order
            increments = ((period_s * (bt0 + 2.0 * x0 - y0), period_s * (bt1 + 2.0 * x1 - y1),
                           period_s * (bt2 + 2.0 * x2 - y2)), *increments[:n_inc - 1])
            al = period_s / params.prediction_tau_s
            al = al if al < 1.0 else 1.0
            d_slow = ((x0 + al * (d_hat[0] - x0), x1 + al * (d_hat[1] - x1),
                       x2 + al * (d_hat[2] - x2)),
                      (y0 + al * (x0 - y0), y1 + al * (x1 - y1), y2 + al * (x2 - y2)))
    else:
        ude_next = state.ude
    decay = 1.0 - period_s / params.transfer_tau_s
    decay = decay if decay > 0.0 else 0.0
    # positional, in the field order (keyword arguments cost a frozen dataclass more)
    new_state = InertialState(
        t_s + period_s,
        source,
        attitude,
        case_est,
        gyro_dtheta,
        state.gyro_bias_rad_s,
        state.case_bias_rad_s,
        eta + period_s * eta_dot,
        (tr[0] * decay, tr[1] * decay, tr[2] * decay) if tr is not ZERO3 else ZERO3,
        torque,
        None,
        ude_next,
        err,
        increments,
        d_slow,
    )
    return new_state, InertialOutput(torque, sat, d_hat, err, source)


def _fl_torque(
    nominal: GimbalParams, q: Vec3, qd: Vec3, qdd: Vec3, w_case: Vec3, wd_case: Vec3
) -> Vec3:
    """T = M_n(q) qdd + h_n(q, qd, w_v, wd_v) + D_n qd (the nominal inverse dynamics)."""
    m = gen.mass_matrix(q, nominal.inertia)
    h = gen.bias_vector(q, qd, w_case, wd_case, nominal.inertia)
    d = nominal.friction_nms_rad
    return tuple(  # type: ignore[return-value]
        m[i][0] * qdd[0] + m[i][1] * qdd[1] + m[i][2] * qdd[2] + h[i] + d[i] * qd[i]
        for i in range(3)
    )


def _platform_accel(params: InertialParams, q: Vec3, target_nm: Vec3, demand_nm: Vec3) -> Vec3:
    """The change of v_p (rad/s^2, platform axes) that moves this sample's demand from
    `demand_nm` to `target_nm`: every design's torque is affine in v_p with the joint
    matrix diag(1/b) J^-1 (PD, UDE) or M_n(q) J^-1 (FL), so the change is J diag(b) dT
    or J M_n^-1 dT. (J itself, not its damped inverse: exact inside the travel limit.)"""
    dt = (target_nm[0] - demand_nm[0], target_nm[1] - demand_nm[1], target_nm[2] - demand_nm[2])
    if params.design is Design.FL:
        a = solve3(gen.mass_matrix(q, params.nominal.inertia), dt)
    else:
        b = params.b_per_kgm2
        a = (b[0] * dt[0], b[1] * dt[1], b[2] * dt[2])
    (j00, j01, _), (j10, _, _), (j20, j21, _) = kin.jacobian(q)
    return (j00 * a[0] + j01 * a[1], j10 * a[0] + a[2], j20 * a[0] + j21 * a[1])


def _prediction_seed(params: InertialParams, q: Vec3, torque_nm: Vec3, d_hat_rad_s2: Vec3,
                     period_s: float) -> tuple[tuple[Vec3, ...], tuple[Vec3, Vec3]]:
    """The rate prediction's memory of a law that takes over (increments, the estimate's
    filter states) as if `torque_nm` and the platform-axis estimate `d_hat_rad_s2` had
    been held over its span: the filter at rest on the estimate (2 X - Y = d_hat), each
    increment Ts (B(q) T + d_hat). ((), zeros) for a law that does not predict."""
    n = len(params.predict_weights)
    if not n:
        return (), (ZERO3, ZERO3)
    bt = _platform_accel(params, q, torque_nm, ZERO3)
    d = (float(d_hat_rad_s2[0]), float(d_hat_rad_s2[1]), float(d_hat_rad_s2[2]))
    inc = (period_s * (bt[0] + d[0]), period_s * (bt[1] + d[1]), period_s * (bt[2] + d[2]))
    return (inc,) * n, (d, d)


def handed_over(params: InertialParams, old: InertialParams, state: InertialState,
                q_rad: Vec3, period_s: float) -> InertialState:
    """`state` (the last of law `old`) for law `params` taking over at gimbal angles
    `q_rad` (a design switch): the UDE's state in the new law's order with its estimate
    (ude.handover_state), the torque applied last (or still pending) the first demand
    (bumpless) and, where the new law predicts the gyro's rate over other weights than the
    old one kept (a law that does not predict leaves its increments and filter where they
    stood when it took over), the prediction's memory starting from that torque and the
    estimate held (`_prediction_seed`)."""
    obs = params.observer
    u = ude.UdeState() if obs is None else ude.handover_state(obs, state.ude, period_s)
    torque = state.torque_nm if state.bumpless_torque_nm is None else state.bumpless_torque_nm
    state = _replace(state, ude=u, bumpless_torque_nm=torque)
    if params.predict_weights == old.predict_weights:
        return state
    increments, d_slow = _prediction_seed(params, q_rad, torque, state.ude.d_hat_rad_s2,
                                          period_s)
    return _replace(state, torque_increments_rad_s=increments, d_hat_slow_rad_s2=d_slow)


def initial_state(
    params: InertialParams,
    q_rad: Vec3,
    case_attitude: Quat = IDENTITY,
    *,
    last_torque_nm: Vec3 | None = None,
    relative_ude: ude.UdeState | None = None,
    qd_rad_s: Vec3 = ZERO3,
    w_case_rad_s: Vec3 = ZERO3,
    wd_case_rad_s2: Vec3 = ZERO3,
    gyro_bias_rad_s: Vec3 = ZERO3,
    case_bias_rad_s: Vec3 = ZERO3,
    period_s: float = 0.001,
) -> InertialState:
    """The state with which the inertial law starts (or takes over).

    The attitude estimate starts at case_attitude * gimbal_rotation(q) (the case's
    attitude in the reference frame from the vehicle, identity: level and aligned).
    last_torque_nm: the torque the previous law applied last (None: a cold start): the
    first sample then starts from it (bumpless). relative_ude: the relative UDE's state,
    mapped into platform axes with the case motion and joint rates given
    (ude_frames.to_platform). Biases from gyro_bias.BiasAverage while READY. The gyro
    latency's memory starts from last_torque_nm and the mapped estimate held over its span
    (`_prediction_seed`; none from a cold start)."""
    obs = params.observer
    if obs is None:
        u = ude.UdeState()
    elif relative_ude is None:
        u = ude.initial_state(obs)
    else:
        u = ude_frames.to_platform(
            obs, relative_ude, q_rad, qd_rad_s, w_case_rad_s, wd_case_rad_s2, period_s
        )
    increments: tuple[Vec3, ...] = ()
    d_slow: tuple[Vec3, Vec3] = (ZERO3, ZERO3)
    if last_torque_nm is not None:
        increments, d_slow = _prediction_seed(params, q_rad, last_torque_nm, u.d_hat_rad_s2,
                                              period_s)
    return InertialState(
        torque_increments_rad_s=increments,
        d_hat_slow_rad_s2=d_slow,
        attitude=kin.platform_attitude(case_attitude, q_rad),
        case=CaseEstimate(attitude=case_attitude),
        gyro_bias_rad_s=gyro_bias_rad_s,
        case_bias_rad_s=case_bias_rad_s,
        bumpless_torque_nm=last_torque_nm,
        ude=u,
    )
