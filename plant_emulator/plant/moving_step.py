"""One RK4 step of the plant on a moving case, as plain functions of floats (pure).

:class:`plant_emulator.plant.dynamics.Dynamics` integrates a moving case (a case that
turns, or replayed inputs) with :func:`rk4_moving`, step by step; where a process enables
it (a campaign worker) :mod:`plant_emulator.plant.compiled` compiles this same source with
numba, its callees (the generated model's mass matrix and biases, ``solve3``) with it: the
same floats (see that module).  Straight-line arithmetic of math and the arguments, every
value a float or a tuple of floats, so that numba can type it; the model's mass matrix
holds int 0 at its structural zeros, which both paths convert to float exactly where a
float meets them, as Python does.
"""

from __future__ import annotations

from controller.laws._model_generated import bias_vector, mass_matrix
from controller.laws.model import solve3
from plant_emulator.plant._still_generated import bias_vector_still


def accel_moving(inertia, d0, d1, d2, q, qd, torque, env, torque_mode):
    """qdd = M^-1 (T - D qd - h), rad/s^2, under the time-only inputs env = (w, wdot,
    disturbance) at the stage's time: a torque disturbance (torque_mode) adds to T, an
    acceleration one to qdd.  The still bias where w and wdot are zero (the same floats:
    zero_fold)."""
    w, wd, dist = env
    if torque_mode:
        torque = (torque[0] + dist[0], torque[1] + dist[1], torque[2] + dist[2])
    if (w[0] == 0.0 and w[1] == 0.0 and w[2] == 0.0
            and wd[0] == 0.0 and wd[1] == 0.0 and wd[2] == 0.0):
        h = bias_vector_still(q, qd, w, wd, inertia)
    else:
        h = bias_vector(q, qd, w, wd, inertia)
    x = solve3(
        mass_matrix(q, inertia),
        (
            torque[0] - d0 * qd[0] - h[0],
            torque[1] - d1 * qd[1] - h[1],
            torque[2] - d2 * qd[2] - h[2],
        ),
    )
    if torque_mode:
        return x
    return (x[0] + dist[0], x[1] + dist[1], x[2] + dist[2])


def rk4_moving(inertia, d0, d1, d2, torque_mode, q, qd, torque, e0, e_mid, e_end, h):
    """One RK4 step of h s from (q, qd) under the held torque, N m; e0, e_mid, e_end: the
    env of :func:`accel_moving` at t, t + h/2, t + h.  Returns the new (q, qd).  The plant
    (inertia, d0..d2, torque_mode) first, to be bound once."""
    hh = 0.5 * h
    h6 = h / 6.0
    a1 = accel_moving(inertia, d0, d1, d2, q, qd, torque, e0, torque_mode)
    q2 = (q[0] + hh * qd[0], q[1] + hh * qd[1], q[2] + hh * qd[2])
    qd2 = (qd[0] + hh * a1[0], qd[1] + hh * a1[1], qd[2] + hh * a1[2])
    a2 = accel_moving(inertia, d0, d1, d2, q2, qd2, torque, e_mid, torque_mode)
    q3 = (q[0] + hh * qd2[0], q[1] + hh * qd2[1], q[2] + hh * qd2[2])
    qd3 = (qd[0] + hh * a2[0], qd[1] + hh * a2[1], qd[2] + hh * a2[2])
    a3 = accel_moving(inertia, d0, d1, d2, q3, qd3, torque, e_mid, torque_mode)
    q4 = (q[0] + h * qd3[0], q[1] + h * qd3[1], q[2] + h * qd3[2])
    qd4 = (qd[0] + h * a3[0], qd[1] + h * a3[1], qd[2] + h * a3[2])
    a4 = accel_moving(inertia, d0, d1, d2, q4, qd4, torque, e_end, torque_mode)
    q_next = (
        q[0] + h6 * (qd[0] + 2.0 * qd2[0] + 2.0 * qd3[0] + qd4[0]),
        q[1] + h6 * (qd[1] + 2.0 * qd2[1] + 2.0 * qd3[1] + qd4[1]),
        q[2] + h6 * (qd[2] + 2.0 * qd2[2] + 2.0 * qd3[2] + qd4[2]),
    )
    qd_next = (
        qd[0] + h6 * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0]),
        qd[1] + h6 * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1]),
        qd[2] + h6 * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2]),
    )
    return q_next, qd_next
