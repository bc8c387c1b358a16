"""The exogenous inputs of a closed-loop replay from a run's truth file: the scenario's own
when the recording shows them exactly, else the recorded truth interpolated.

A run's exogenous inputs are the case's motion and the disturbance.  Its --truth file holds
the case's attitude at every cycle as the emulator's floats (shortest round-trip repr) and
its log the disturbance as TRUTH_DISTURBANCE frames (0.01 rad/s^2 LSB).  When the scenario
handed to the replay gives, at every recorded instant, the truth file's case attitude
(relative to NED) bit for bit and each recorded disturbance to within half its LSB, the
recording is that scenario's motion and disturbance: the replay runs on them (closed-form,
defined at every RK4 substep), and with the same controller, sensors and seeds it
reproduces the run's frames and inertial figures bit for bit.  Otherwise (another motion, a
field recording) the replay runs on the recorded truth interpolated
(plant.motion_recorded), whose figures agree with the run's only to the interpolation's
error.
"""

from __future__ import annotations

from pathlib import Path

from controller.wire.contract import signal_range
from controller.wire.specs import TRUTH_DISTURBANCE
from plant_emulator.bench.truth_file import read_truth
from plant_emulator.plant.dynamics import Exogenous
from plant_emulator.plant.exogenous import ReplayedExogenous

_DIST_LSB_RAD_S2 = signal_range(TRUTH_DISTURBANCE, "TrueDistPhi")[2]


def scenario_inputs(scenario, recorded: ReplayedExogenous, truth: Path) -> str | None:
    """None if `scenario`'s exogenous inputs are the recording's (see the module
    docstring), else the first difference found (one line)."""
    exo = Exogenous(scenario.disturbance, scenario.vehicle)
    n = 0
    for s in read_truth(truth):
        if exo.case_attitude(s.t_s) != s.case:
            return f"the case's attitude at t = {s.t_s:g} s is not the scenario's"
        n += 1
    if not n:
        return "the truth file has no sample"
    for t, d in zip(*recorded.disturbance_samples, strict=True):
        want = exo.disturbance_rad_s2(t)
        if any(abs(d[j] - want[j]) > 0.5 * _DIST_LSB_RAD_S2 * (1 + 1e-9) for j in range(3)):
            return f"the disturbance at t = {t:g} s is not the scenario's"
    return None


def replay_exogenous(scenario, recorded: ReplayedExogenous, truth: Path):
    """(the exogenous inputs, what they are: one line) for a replay from `truth`."""
    differs = scenario_inputs(scenario, recorded, truth)
    if differs is None:
        return (Exogenous(scenario.disturbance, scenario.vehicle),
                "the scenario's motion and disturbance (the truth file's and the log's, "
                "exactly)")
    return None, f"the truth file ({differs})"
