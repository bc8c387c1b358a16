"""Gyro bias estimated at rest, and the attitude reference's drift budget (pure).

While the controller is READY and the vehicle at rest, a gyro measures its bias plus
Earth's rate. `BiasAverage` averages the increments over the last stated window (it
slides while the rest goes on: the estimate handed to the hold is the latest) and removes
the known Earth rate resolved in the sensor's current attitude, so Earth's rate is never
learned as bias (with no latitude configured the Earth rate is zero: the reference is
then inertial, and the "bias" keeps Earth's rate in it: a ground-fixed reference then
drifts by 15.04 deg/h at most, the inertial one does not).

The residual of an average over T_w seconds of white rate noise with angle random walk N
(rad/sqrt(s)) is N / sqrt(T_w) (1 sigma per axis); the bias then wanders by the gyro's
bias instability B (rad/s, the flat floor of its Allan deviation). Over a hold of t
seconds the attitude drifts, 1 sigma per axis, by

    drift(t) = sqrt((N / sqrt(T_w) t)^2 + (B t)^2 + N^2 t)

(bias residual, bias instability taken as a constant over t, random walk), which is
`drift_budget_rad`. Example, a tactical fibre-optic class (ARW 0.012 deg/sqrt(h), bias
instability 0.1 deg/h; the sensor presets carry their data sheets' figures): a 60 s window
leaves 0.093 deg/h of residual bias, and a 600 s hold drifts by 0.023 deg (1 sigma per
axis: 0.0155 from the residual, 0.0167 from the instability, 0.0049 from the random walk).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.errors import ConfigError
from controller.laws import kinematics as kin
from controller.laws.kinematics import Quat
from controller.laws.model import ZERO3, Vec3

BIAS_BLOCKS = 10
"""The window's blocks: the estimate is the mean over the last BIAS_BLOCKS full blocks of
window_s / BIAS_BLOCKS, so the window slides with the rest and ends at most a tenth of it
before the engagement (a window frozen at the start of a long rest would hand the hold a
bias as old as the rest: the bias wanders by its instability meanwhile).  An engagement
does not empty it (only motion does): a rest shorter than a window after a disarm hands the
next engagement the blocks of the rests before, as old as the time since, rather than no
bias at all."""


@dataclass(frozen=True, slots=True)
class BiasAverage:
    """The running average of a gyro's increments at rest, over the last window.

    window_s: the averaging window, s (the estimate is `ready` once it is full).
    blocks: the full blocks in the window, oldest first: (their increments summed minus
        the Earth rate's, sensor axes, rad; the time they cover, s).
    part_rad, part_s: the block being filled.
    bias_rad_s: the estimate over the full blocks, rad/s (zeros before the first one),
        made once as a block enters: the node reads it every cycle.
    """

    window_s: float
    blocks: tuple[tuple[Vec3, float], ...] = ()
    part_rad: Vec3 = ZERO3
    part_s: float = 0.0
    bias_rad_s: Vec3 = ZERO3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.window_s) and self.window_s > 0.0):
            raise ConfigError(f"bias window_s must be finite and > 0, got {self.window_s!r}")

    def add(
        self, delta_rad: Vec3, interval_s: float, attitude: Quat, earth_rate_ref_rad_s: Vec3
    ) -> BiasAverage:
        """Add one increment over `interval_s` of a sensor at `attitude` (in the reference
        frame in which Earth's rate is `earth_rate_ref_rad_s`); a block once full enters the
        window, and the window's oldest block leaves it (call `restart` when the vehicle
        moves: measure again)."""
        e = kin.rotate_inverse(attitude, earth_rate_ref_rad_s)
        p = self.part_rad
        part = (p[0] + delta_rad[0] - e[0] * interval_s,
                p[1] + delta_rad[1] - e[1] * interval_s,
                p[2] + delta_rad[2] - e[2] * interval_s)
        part_s = self.part_s + interval_s
        # one part in 1e9 of slack for summed periods
        if part_s < self.window_s / BIAS_BLOCKS * (1.0 - 1e-9):
            return BiasAverage(self.window_s, self.blocks, part, part_s, self.bias_rad_s)
        blocks = (*self.blocks, (part, part_s))[-BIAS_BLOCKS:]
        t = sum(b[1] for b in blocks)
        return BiasAverage(self.window_s, blocks, bias_rad_s=(
            sum(b[0][0] for b in blocks) / t, sum(b[0][1] for b in blocks) / t,
            sum(b[0][2] for b in blocks) / t))

    def restart(self) -> BiasAverage:
        """An empty average with the same window (the vehicle moved: measure again)."""
        return BiasAverage(self.window_s)

    @property
    def ready(self) -> bool:
        """Whether the window is full (BIAS_BLOCKS full blocks)."""
        return len(self.blocks) == BIAS_BLOCKS

    @property
    def elapsed_s(self) -> float:
        """The time averaged so far, the block being filled included, s."""
        return sum(t for _, t in self.blocks) + self.part_s


def drift_budget_rad(
    hold_s: float, window_s: float, arw_rad_sqrt_s: float, bias_instability_rad_s: float
) -> float:
    """The attitude drift after `hold_s` seconds, 1 sigma per axis, rad (see the module
    docstring), for a bias averaged over `window_s` seconds."""
    for name, v in (("hold_s", hold_s), ("window_s", window_s)):
        if not (math.isfinite(v) and v > 0.0):
            raise ConfigError(f"{name} must be finite and > 0, got {v!r}")
    for name, v in (("arw", arw_rad_sqrt_s), ("bias_instability", bias_instability_rad_s)):
        if not (math.isfinite(v) and v >= 0.0):
            raise ConfigError(f"{name} must be finite and >= 0, got {v!r}")
    residual = arw_rad_sqrt_s / math.sqrt(window_s) * hold_s
    return math.sqrt(
        residual * residual
        + (bias_instability_rad_s * hold_s) ** 2
        + arw_rad_sqrt_s * arw_rad_sqrt_s * hold_s
    )
