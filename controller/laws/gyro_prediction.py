"""Which inertial laws predict the platform gyro's rate over its latency (pure; numpy).

The direct source's rate prediction (controller.laws.inertial, "Gyro latency") buys
stability margin at the price of some disturbance rejection: it feeds the estimate through
a slow filter instead of the measurement's fresh view of it. So a law predicts only where
its loop needs it: when the direct loop at the gyro's group delay, on the nominal model at
q = 0 without the prediction, has a peak sensitivity above MS_PREDICT (the latency
fallback's Ms limit, controller.node.fallback), the law gets `gyro_delay_samples` = that
delay; otherwise none. One rule for the node, the margins (`gimbal-hil margins`, `check`),
the fallback's limits and the sketches, so each closes the loop the node runs.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

from controller.laws.inertial import InertialParams
from controller.laws.margins import ms_worst
from controller.laws.model import ZERO3

MS_PREDICT = 2.0
"""The peak sensitivity above which a design's direct loop predicts the gyro's rate."""


def needs_prediction(bare: InertialParams, period_s: float, delay_samples: float) -> bool:
    """`bare` (a law without the prediction) is above MS_PREDICT at that delay on its own
    nominal model (uncached: `configured` asks it through `_needs`)."""
    return ms_worst(bare, bare.nominal, ZERO3, period_s, 0.0,
                    gyro_delay_samples=delay_samples) > MS_PREDICT


# a call, not a decorator: mutation testing (make mutation) leaves decorated functions out
_needs = lru_cache(maxsize=64)(needs_prediction)


def configured(params: InertialParams, period_s: float,
               delay_samples: float) -> InertialParams:
    """`params` as the node runs it with a platform gyro of `delay_samples` group delay:
    with the rate prediction for that delay if its loop (on the law's own nominal model)
    needs it (module docstring), else without. Designs without an observer (PD, FL) never
    predict."""
    if params.observer is None:
        return replace(params, gyro_delay_samples=None)
    bare = replace(params, gyro_delay_samples=None, case_filter=None)  # the cache's key
    needs = _needs(bare, float(period_s), float(delay_samples))
    return replace(params, gyro_delay_samples=float(delay_samples) if needs else None)
