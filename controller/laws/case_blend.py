"""The direct source's complementary filter with the case IMU (pure: plain floats).

With [control.inertial] case_blend_hz > 0 the direct source's attitude estimate (the
platform gyro's integral, controller.laws.inertial) is pulled towards the attitude the
case IMU and the encoders give, with gain K = 2 pi case_blend_hz:

    q_hat <- q_hat * exp(K T r),   r = rotation vector of q_hat^-1 (q_case * G(q))

with q_case the case IMU's integral predicted to the control instant
(controller.laws.case_estimate) and G(q) the encoders' gimbal rotation: the gyro's
integral above K, the case IMU's below it, so the gyro's angle random walk and bias are
bounded (to N / sqrt(2 K) and b / K per axis) by the case IMU's own, which must therefore
be the better of the two at low frequencies (docs/vehicle-motion.md measures it for each
case IMU preset).
"""

from __future__ import annotations

from controller.laws import case_estimate
from controller.laws import kinematics as kin
from controller.laws.case_estimate import CaseEstimate
from controller.laws.kinematics import Quat
from controller.laws.model import Vec3

ANCHOR_RATE_RAD_S = 0.01
"""Above this platform rate in space (0.57 deg/s) the direct source's complementary filter
re-bases the case integral on the gyro's instead of blending: a platform engaged while it
turns (a switch from the relative mode under way) carries that rate times the gyro's
latency (1.5 ms: 8.6e-4 deg at this rate) in the gyro's integral; held still in space
under the rocking it turns at about 1e-4 rad/s (0.0014 deg at 1 Hz). Twelve times the
ADIS16495's per-sample rate noise at 1 kHz (8.3e-4 rad/s)."""


def blend(attitude: Quat, case: CaseEstimate, q: Vec3, t_s: float, increment_rad: Vec3,
          period_s: float, blend_per_s: float, case_present: bool, settled: bool,
          new_pair: bool) -> tuple[Quat, CaseEstimate]:
    """One control sample of the filter: (the attitude estimate, the case estimate).

    attitude: the gyro's integral this sample; case: the case estimate after this sample's
    case IMU sample (if any); q: the encoders' gimbal angles; increment_rad: the gyro's
    bias-corrected delta angle of the sample; case_present: a case IMU sample exists;
    settled: the case estimate's derivatives settled in this sample
    (case_estimate.SETTLED_SAMPLES); new_pair: it holds two samples or more.

    The case integral is re-based on the gyro's once its derivatives have settled (the
    prediction takes the attitude back to the sample's time within h^3 wdd / 6; the gyro
    alone until then), and while the platform turns in space faster than
    ANCHOR_RATE_RAD_S: the gyro's integral carries the rate at engagement times the gyro's
    latency, unknown here, until it comes to rest. Without a case IMU sample the gyro runs
    alone and the case integral follows it (the case's motion in a gap is unknown)."""
    i0, i1, i2 = increment_rad
    anchor = settled or (new_pair and max(abs(i0), abs(i1), abs(i2))
                         > ANCHOR_RATE_RAD_S * period_s)
    if not case_present or anchor:  # no case IMU now, or re-based: the gyro alone
        q_c = kin.multiply(attitude, kin.conjugate(kin.gimbal_rotation(q)))
        return attitude, (case_estimate.anchored(case, q_c, t_s) if anchor
                          else CaseEstimate(attitude=q_c, t_s=t_s))
    if case.samples < case_estimate.SETTLED_SAMPLES:
        return attitude, case
    q_case, _, _ = case_estimate.predict(case, t_s)
    q_ind = kin.platform_attitude(q_case, q)
    r = kin.to_rotation_vector(kin.multiply(kin.conjugate(attitude), q_ind))
    g = blend_per_s * period_s
    return kin.normalize(kin.multiply(
        attitude, kin.from_rotation_vector((g * r[0], g * r[1], g * r[2])))), case
