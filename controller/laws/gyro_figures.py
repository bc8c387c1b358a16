"""The data-sheet figures of each gyro preset (one truth for the emulator's sensor model,
plant_emulator.plant.sensors, and the controller's sensor checks, controller.node.cross_check).

The sources and their grades (A: the manufacturer's text; B: a third party quoting it; C: an
assumption, stated) are cited at each preset in plant_emulator/plant/sensors.py; the group
delays are in controller.laws.gyro_delays.  Units as named: deg/sqrt(h), deg/h, ppm, mrad,
deg/s, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

from controller.laws.gyro_delays import GYRO_GROUP_DELAY_SAMPLES

_DEG = math.pi / 180.0


@dataclass(frozen=True, slots=True)
class GyroFigures:
    """One preset's error figures (1 sigma per axis; a data sheet's "+-" bound taken as
    the 1 sigma). range_deg_s / delta_angle_lsb_rad None: unlimited / floating point."""

    arw_deg_rt_h: float
    bias_instability_deg_h: float
    turn_on_bias_deg_h: float
    scale_factor_ppm: float
    misalignment_mrad: float
    range_deg_s: float | None
    delta_angle_lsb_rad: float | None

    def __post_init__(self) -> None:
        for name in ("arw_deg_rt_h", "bias_instability_deg_h", "turn_on_bias_deg_h",
                     "scale_factor_ppm", "misalignment_mrad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")

    @property
    def arw_rad_rt_s(self) -> float:
        """The angle random walk in rad/sqrt(s)."""
        return self.arw_deg_rt_h * _DEG / 60.0

    @property
    def bias_bound_rad_s(self) -> float:
        """Turn-on bias plus bias instability, rad/s (what a bias not removed can be)."""
        return (self.turn_on_bias_deg_h + self.bias_instability_deg_h) * _DEG / 3600.0

    @property
    def gain_error(self) -> float:
        """Scale factor plus two misalignment terms per axis: the largest relative error
        of one axis's delta for a rotation of unit size (dimensionless)."""
        return self.scale_factor_ppm * 1e-6 + 2.0 * self.misalignment_mrad * 1e-3


GYRO_FIGURES = MappingProxyType({
    "tactical_fog": GyroFigures(0.012, 0.1, 0.0, 500.0, 0.1, 375.0, None),
    "adis16495": GyroFigures(0.09, 0.8, 0.0, 500.0, 0.05 * _DEG * 1e3, 125.0,
                             360.0 / 2**31 * _DEG),
    "industrial_mems": GyroFigures(0.15, 2.0, 0.0, 500.0, 0.05 * _DEG * 1e3, 125.0,
                                   360.0 / 2**31 * _DEG),
    "ideal": GyroFigures(0.0, 0.0, 0.0, 0.0, 0.0, None, None),
})
assert tuple(GYRO_FIGURES) == tuple(GYRO_GROUP_DELAY_SAMPLES), "gyro_figures lists other presets"
