"""tools/inertial_budget.py's floor: the gyro's own walk |s| with no loop error at all, the
least any controller whose attitude is the gyro's integral scores (docs/vehicle-motion.md
quotes it against issue 16's tactical RMS and ADIS16495 peak targets)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from plant_emulator.plant.sensors import preset

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("inertial_budget",
                                               ROOT / "tools" / "inertial_budget.py")
budget = importlib.util.module_from_spec(_spec)
sys.modules["inertial_budget"] = budget
_spec.loader.exec_module(budget)

PERIOD_S = 1.0e-3
CYCLES = 10_000  # scenarios/rocking.toml: 10 s at 1 kHz
SEEDS = range(1, budget.SET_SIZE + 1)


def _walk(gyro: str) -> np.ndarray:
    spec = preset(gyro, PERIOD_S)
    return np.array([budget.scored(budget.sensor_integral_rad(spec, seed, CYCLES), PERIOD_S)
                     for seed in SEEDS])


def test_a_perfect_loop_misses_the_tactical_rms_target_on_seeds_1_to_5():
    peak_target, rms_target = budget.TARGETS_DEG["tactical_fog"]
    walk = _walk("tactical_fog")
    assert walk[:, 1].max() > rms_target  # seed 3: 0.00167
    assert walk[:, 0].max() < peak_target  # the peak target leaves the loop 0.0003 deg
    assert int(np.argmax(walk[:, 1])) + 1 == 3


def test_a_perfect_loop_misses_the_adis16495_peak_target_on_seeds_1_to_5():
    peak_target, _ = budget.TARGETS_DEG["adis16495"]
    walk = _walk("adis16495")
    assert walk[:, 0].max() > peak_target  # seed 3: 0.02077


@pytest.mark.parametrize("gyro", ["tactical_fog", "adis16495"])
def test_the_walk_is_the_data_sheets_random_walk_and_bias_instability(gyro):
    """Over 40 seeds, the walk's per-axis spread at 10 s is the model's (the bank's value at
    the start of the hold is drawn at its stationary spread, an unlearned bias: about as
    much of the variance as the random walk's), within the 120 draws' scatter (6.5 %)."""
    spec = preset(gyro, PERIOD_S)
    t_s = (CYCLES - 1) * PERIOD_S
    ends = np.array([budget.sensor_integral_rad(spec, seed, CYCLES)[-1]
                     for seed in range(1, 41)]).ravel()
    ratio = float(np.sqrt(np.mean(ends * ends) / budget.walk_variance_rad2(spec, t_s)))
    assert 0.85 < ratio < 1.15, ratio
    arw_only = (math.radians(spec.arw_deg_rt_h) / 60.0) ** 2 * t_s
    bank_share = 1.0 - arw_only / budget.walk_variance_rad2(spec, t_s)
    assert 0.5 < bank_share < 0.65, bank_share  # tactical 55 %, ADIS16495 58 %
    spread = math.sqrt(sum(s * s for _, s in spec.bias_bank))
    assert 2.8 < spread / math.radians(spec.bias_instability_deg_h / 3600.0) < 3.2  # 3x the floor


def test_a_rest_of_n_over_b_squared_learns_the_bias_to_the_allan_floor():
    """docs/vehicle-motion.md's rest before the hold: the rate averaged at rest over T has a
    white-noise error N / sqrt(T), the floor B at T = (N/B)^2 (52 s on the tactical preset),
    where the model's Allan deviation is that part and its floor in quadrature."""
    spec = preset("tactical_fog", PERIOD_S)
    n = math.radians(spec.arw_deg_rt_h) / 60.0
    b = math.radians(spec.bias_instability_deg_h / 3600.0)
    rest_s = (n / b) ** 2
    assert round(rest_s) == 52
    assert spec.allan_deviation_rad_s(rest_s) / b == pytest.approx(math.sqrt(2.0), rel=0.03)
