"""The direct source's rate prediction over the platform gyro's latency (pure).

The gyro's delta over [t_{k-1}, t_k] is its mean rate over that interval, late by its
preset's group delay D + mu samples (gyro_delays): the rate is D + mu + 1/2 samples old
when the law reads it. Closed on it unchanged, the UDE's estimation loop (bandwidth ~2 /
tau) and the outer loop see that lag: Design-4's peak sensitivity passes 2 at one sample
(`gimbal-hil margins`). A law (controller.laws.inertial) with `gyro_delay_samples` set
closes instead on the rate PREDICTED to t_k (a Smith predictor whose model is the law's
own):

    w_hat_k = dtheta_k / T - b_g - ...  +  sum_i w_i r_{k-i},   r_j = T (B(q_j) T_j + f_j)

with r_j the platform-rate increment over sample j's period that the torque applied then
and the estimated disturbance give, and w_i = `prediction_weights(D + mu)`: 1 for the D
periods wholly after the measured interval, then the part of the measured interval (and,
for mu > 0, of the one before) after its mean (the rate between samples taken piecewise
linear). With the torque's effect alone (f = 0) the prediction would be short by the
disturbance's effect over the latency, h d, a steady rate error the outer loop turns into
an attitude error (k2 / k1) h d; with the estimate itself (f = d_hat) the estimate's own
loop would close through the latency again. f is the estimate through
F(s) = (1 + 2 tp s) / (1 + tp s)^2, tp = `prediction_tau_s` (PREDICTION_TAU_FACTOR times
the UDE's tau): unit gain and no lag to first order below 1 / tp, so the slow disturbance
(the rocking's, the paper's) is predicted, and falling as 1 / s above it, where the
estimate's loop crosses over. The increments are kept in every state and source
(`torque_increments_rad_s`) and, where a law takes over (an engagement, a design
switch to a law that predicts), seeded from the torque and the estimate it takes over, so
that it predicts from its first sample. The prediction trades some
disturbance rejection for margin, so the node sets it only for a design whose direct loop
at its gyro's delay is above the latency fallback's Ms without it
(controller.laws.gyro_prediction); `controller.laws.linear` models it for the margins.
"""

from __future__ import annotations

import math

PREDICTION_TAU_FACTOR = 4.0
"""The time constant of the estimate in the rate prediction, in UDE filter time constants:
the fastest (of 1.5, 2, 3, 4, 6) at which Design-4's direct loop with the presets' sample
of gyro delay still reaches the latency fallback's Ms 2 only beyond the loop's 0.6 ms input
deadline (0.648 ms; 2 would cut the loop's own error by a quarter but fall back from
0.38 ms: `tools/inertial_sketch.py --prediction-scan`, docs/vehicle-motion.md)."""
MAX_GYRO_DELAY_SAMPLES = 10.0
"""The largest platform-gyro group delay (control samples) the rate prediction takes."""


def prediction_weights(delay_samples: float) -> tuple[float, ...]:
    """The weights w_i of the torque increments r_{k-i} (i = 1, 2, ...) in the direct
    source's rate prediction for a gyro delta delayed by D + mu samples (D whole, mu the
    fraction) beyond its own half sample: 1 for i <= D, (1 + mu) / 2 for D + 1, mu / 2 for
    D + 2 (zero weights dropped).  See "Gyro latency" in the module docstring."""
    whole = int(math.floor(delay_samples + 1e-12))
    mu = max(0.0, delay_samples - whole)
    weights = [1.0] * whole + [0.5 * (1.0 + mu)]
    if mu > 0.0:
        weights.append(0.5 * mu)
    return tuple(weights)
