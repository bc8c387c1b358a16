"""Inertial stabilization over the bus (black box: the real controller node and emulator in
lockstep on the inertial wire profile, the platform's true attitude from the emulator).

Bounds: the pure sketch's figures (tools/inertial_sketch.py: 1 kHz, one sample of gyro
latency, quantized, no bus) with a stated margin of 50 %, for what the bus adds and the sketch
has not: the drives' 0.2 ms actuation delay, the encoders at 500 Hz staggered (the absent
axis carried forward by its rate), the case IMU as 2 ms delta angles, and a 2 s window
instead of 8 s.  Runs are 4 s, scored over [2, 4] s (scenarios/rocking.toml's motion)."""

from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np
import pytest

from controller.enums import (
    Axis,
    Design,
    LifecycleState,
    OperatorCommandKind,
    RefFrame,
    StabilizationMode,
    StabSource,
    WireProfile,
)
from controller.laws import case_estimate
from controller.laws import kinematics as kin
from controller.node.supervision_config import SupervisionConfig
from controller.spec.scenario import load_scenario
from controller.wire.codec import Decoder
from controller.wire.samples import (
    ControllerFault,
    ControllerStatus,
    ControllerStatus2,
    ControllerWarning,
    FaultBits2,
    PointingSetpoint,
    TorqueCommand,
    WarningBits2,
)
from plant_emulator.bench.harness import run_hil
from plant_emulator.bench.inertial_metrics import InertialScore
from plant_emulator.bench.truth_file import read_truth
from plant_emulator.faults.spec import plan_from_table
from plant_emulator.plant import motion
from plant_emulator.plant.vehicle import case_motion

pytestmark = pytest.mark.slow

MARGIN = 1.5  # the sketch's figure times this (see the module docstring)
WINDOW_S = 2.0
# the sketch's figures, deg (tools/inertial_sketch.py; the "Reference")
SKETCH_DIRECT_IDEAL_DEG = 0.0014
# the sketch (0.0019-0.0026 with the tactical gyro) closes on the delayed rate;
# Design-4 at the tactical gyro's one sample closes on its rate predicted, which costs the
# loop's own error 0.00142 -> 0.00217 deg: its closed loop over seeds 1-5 reaches 0.0045
# (tools/inertial_budget.py)
SKETCH_DIRECT_TACTICAL_PREDICTED_DEG = 0.0045
SKETCH_DESIGN3_TACTICAL_DEG = 0.075  # the upper end of 0.040-0.075
SKETCH_INDIRECT_200HZ_DEG = 0.0034  # with prediction, at 200 Hz (the bus gives 500 Hz)
SKETCH_FL_DIRECT_IDEAL_DEG = 1.340  # tools/inertial_sketch.py --duration-s 4 (FL direct)
SKETCH_PD_DIRECT_IDEAL_DEG = 1.392  # (PD direct)


@pytest.fixture(scope="module")
def rocking():
    return load_scenario("scenarios/rocking.toml")


def _variant(base, *, seconds=4.0, gyro=None, source=None, mode=None):
    control = base.control
    if source is not None:
        control = dataclasses.replace(
            control, inertial=dataclasses.replace(control.inertial, source=source))
    if mode is not None:
        control = dataclasses.replace(control, stabilization=mode)
    sensors = base.sensors if gyro is None else dataclasses.replace(base.sensors,
                                                                     platform_gyro=gyro)
    return dataclasses.replace(base, duration_s=seconds, control=control, sensors=sensors)


def _decoded(run):
    """(TORQUE_CMD torques per cycle, CTRL_STATUS2 samples with their cycle)."""
    dec = Decoder(profile=WireProfile.INERTIAL)
    torques, status2 = [], []
    for msg in run.frames:
        s = dec.decode_sample(msg)
        if type(s) is TorqueCommand and not msg.is_rx:
            torques.append(s.torque_nm)
        elif type(s) is ControllerStatus2:
            status2.append((dec.cycle, s))
    return np.array(torques), status2


def test_shipped_rocking_scenario_is_the_headline_run(rocking):
    """+-5 deg, 1 Hz, three axes, phases 0/120/240, the paper's disturbance, the tactical
    gyro, Design-4 direct inertial, 10 s, zero initial gimbal error with the platform at rest
    in space (the initial gimbal rates cancel the case's rate: eq. 4 at zero angles)."""
    sc = rocking
    assert sc.duration_s == 10.0 and sc.design == "ude2"
    assert sc.wire_profile is WireProfile.INERTIAL
    assert sc.control.stabilization == "inertial" and sc.control.inertial.source == "direct"
    assert sc.sensors.platform_gyro == "tactical_fog"
    (rock,) = sc.vehicle.rocking
    assert rock.amplitude_deg == (5.0, 5.0, 5.0) and rock.phase_deg == (0.0, 120.0, 240.0)
    assert rock.frequency_hz == (1.0, 1.0, 1.0)
    assert sc.initial_angle_rad == (0.0, 0.0, 0.0)
    paper = load_scenario("paper")
    assert sc.disturbance == paper.disturbance and sc.nominal == paper.nominal
    # the platform at rest in space at t = 0, recomputed with numpy's own matrices
    _, w0, _ = motion.rocking((5.0,) * 3, (1.0,) * 3, (0.0, 120.0, 240.0)).state(0.0)
    qd = np.array(sc.initial_rate_rad_s)
    # at zero angles the rotations are identities: w_p = w_case + phid e_x + psid e_z +
    # thetad e_y (outer about x, middle about z, inner about y: the paper's Fig. 1)
    w_p = np.array(w0) + qd[[0, 2, 1]]
    assert np.allclose(w_p, 0.0, atol=1e-12)


def test_relative_mode_on_the_inertial_profile_follows_the_case(rocking):
    """The relative law on the inertial profile: the platform turns with the case, and
    CTRL_STATUS2 says so while ACTIVE (StabSource ENCODERS, not NONE: NONE is "not
    ACTIVE"), without a FALLBACK warning: nothing fell back."""
    run = run_hil(_variant(rocking, mode="relative"), Design.UDE2, inertial_from_s=WINDOW_S)
    assert run.final_state is LifecycleState.ACTIVE
    assert run.inertial.peak_deg > 5.0  # the platform turns with the case
    _, status2 = _decoded(run)
    active = [s for k, s in status2 if k >= 1]
    assert active and all(s.mode is StabilizationMode.RELATIVE
                          and s.source is StabSource.ENCODERS for s in active)
    assert not any(s.warning_bits2 & WarningBits2.FALLBACK for _, s in status2)


@pytest.mark.parametrize(("design", "source", "gyro", "bound_deg"), [
    (Design.UDE2, "direct", "ideal", MARGIN * SKETCH_DIRECT_IDEAL_DEG),
    (Design.UDE2, "direct", "tactical_fog", MARGIN * SKETCH_DIRECT_TACTICAL_PREDICTED_DEG),
    (Design.UDE, "direct", "tactical_fog", MARGIN * SKETCH_DESIGN3_TACTICAL_DEG),
    (Design.UDE2, "indirect", "ideal", MARGIN * SKETCH_INDIRECT_200HZ_DEG),
], ids=["design4-direct-ideal", "design4-direct-tactical", "design3-direct-tactical",
        "design4-indirect-ideal"])
def test_inertial_error_per_design_and_source(rocking, design, source, gyro, bound_deg):
    run = run_hil(_variant(rocking, gyro=gyro, source=source), design,
                  inertial_from_s=WINDOW_S)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    assert run.controller.held_cycles == 0
    assert run.inertial.peak_deg < bound_deg
    _, status2 = _decoded(run)
    sources = {s.source for _, s in status2[2:]}
    assert sources == {StabSource.DIRECT if source == "direct" else StabSource.INDIRECT}
    assert all(s.mode is StabilizationMode.INERTIAL for _, s in status2)


@pytest.mark.parametrize(("design", "sketch_deg"), [
    (Design.PD, SKETCH_PD_DIRECT_IDEAL_DEG), (Design.FL, SKETCH_FL_DIRECT_IDEAL_DEG)])
def test_pd_and_fl_inertial_hold_far_better_than_relative(rocking, design, sketch_deg):
    """PD and FL in the inertial mode (no disturbance estimate): the platform no longer turns
    with the case (8.7 to 11.4 deg in the relative mode, inertial-notes.md); what remains is
    the paper's disturbance against their stiffness (PD still: 1.30 deg, relative)."""
    run = run_hil(_variant(rocking, gyro="ideal"), design, inertial_from_s=WINDOW_S)
    assert run.final_state is LifecycleState.ACTIVE
    assert 0.5 * sketch_deg < run.inertial.peak_deg < MARGIN * sketch_deg


def _torque_steps(torques):
    return np.abs(np.diff(torques, axis=0)).max(axis=1)


def test_mode_switches_are_bumpless(rocking, tmp_path):
    """relative -> inertial at 1 s and back at 2.5 s by the authenticated operator's
    SELECT_MODE, under rocking.  To inertial: the inertial law's first torque is the last
    one (its transfer offset), then the UDE re-converges in platform axes (tau 5 ms) at no
    more than 5 % of the limit a cycle; the platform, moving with the case at the switch
    (up to 0.55 rad/s), comes to rest in space within the transfer time 2/k2 = 0.1 s times
    that rate (3.2 deg) and then holds.  To relative: the torque moves by at most the
    transfer slew (the limit over 0.1 s: 600 N m a cycle)."""
    sc = _variant(rocking, mode="relative")
    on, off = 1000, 2500
    truth = tmp_path / "t.csv"
    run = run_hil(sc, Design.UDE2, truth_path=truth, operator_commands={
        on: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.INERTIAL)),
        off: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.RELATIVE))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    torques, status2 = _decoded(run)
    steps = _torque_steps(torques)  # steps[k]: from cycle k's torque to cycle k + 1's
    limit = max(sc.control.torque_limit_nm)
    slew_step_nm = limit * 20.0 / 2.0 * sc.sample_period_s
    assert slew_step_nm == pytest.approx(600.0)
    # the command is sent after cycle `on` and acts in cycle on + 1
    assert steps[on] < 1.0  # the inertial law's first demand: the torque applied last
    assert steps[on:on + 100].max() < 0.05 * limit
    assert steps[off:off + 100].max() <= slew_step_nm + 1e-6
    modes = [(k, s.mode, s.source) for k, s in status2]
    assert (on + 1, StabilizationMode.INERTIAL, StabSource.DIRECT) in modes
    assert (off + 1, StabilizationMode.RELATIVE, StabSource.ENCODERS) in modes
    rows = np.array(list(csv.reader(truth.open()))[1:], dtype=float)

    def angle_deg(a, b):
        return math.degrees(kin.angle_rad(kin.multiply(kin.conjugate(tuple(a)), tuple(b))))

    at_switch = rows[on + 1, 8:12]
    excursion = max(angle_deg(at_switch, r) for r in rows[on:on + 800, 8:12])
    assert excursion < math.degrees(0.55 * 0.1)
    settled = rows[on + 800, 8:12]
    assert max(angle_deg(settled, r) for r in rows[on + 800:off, 8:12]) < \
        MARGIN * SKETCH_DIRECT_TACTICAL_PREDICTED_DEG
    # back in relative mode the platform follows the case again, the gimbal angles held
    # where the switch took them (the console's pointing frames, of the inertial mode's
    # kind, are not taken as zero angles)
    assert max(angle_deg(settled, r) for r in rows[off + 500:, 8:12]) > 1.0
    held = rows[off + 1, 1:4]
    assert np.degrees(np.abs(held)).max() > 1.0
    assert np.degrees(np.abs(rows[off + 500:, 1:4] - held)).max() < 0.5


def test_a_design3_spell_in_the_inertial_mode_hands_design4_its_prediction(rocking):
    """The operator's SELECT_DESIGN Design-3 at 1.5 s and Design-4 again a quarter period
    of the rocking later, on the direct source with the tactical gyro (Design-4 predicts
    the gyro's rate, Design-3 does not): Design-4's torque takes over without a step
    larger than its own steady ones (the prediction's memory left from before the spell
    gave a 3.0 kN m step here against 0.79 kN m a cycle while running)."""
    on3, on4 = 1500, 1750
    sc = dataclasses.replace(rocking, duration_s=2.0)
    run = run_hil(sc, Design.UDE2, operator_commands={
        on3: (OperatorCommandKind.SELECT_DESIGN, int(Design.UDE)),
        on4: (OperatorCommandKind.SELECT_DESIGN, int(Design.UDE2))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    dec = Decoder(profile=WireProfile.INERTIAL)
    designs = []  # CTRL_STATUS's design, with its cycle
    for msg in run.frames:
        sample = dec.decode_sample(msg)
        if type(sample) is ControllerStatus and not msg.is_rx:
            designs.append((dec.cycle, sample.design))
    assert {d for k, d in designs if on3 + 5 < k <= on4} == {Design.UDE}
    assert {d for k, d in designs if k > on4 + 5} == {Design.UDE2}
    torques, status2 = _decoded(run)
    assert all(s.source is StabSource.DIRECT for k, s in status2 if k > 100)
    steps = _torque_steps(torques)
    running = steps[1000:on3].max()
    assert steps[on4:on4 + 50].max() < 1.5 * running, (steps[on4:on4 + 50].max(), running)


def test_lost_platform_gyro_falls_back_to_indirect_visibly(rocking):
    """PLATFORM_RATES dropped from 1 s on: the held sample, then the indirect source
    (CTRL_STATUS2: source INDIRECT, GYRO_LOST latched, FALLBACK and GYRO_HELD warned), the
    loop stays ACTIVE and the platform keeps its attitude to within the indirect mode's
    bound plus the hand-over; the fallback cycle moves the torque by no more than normal
    running does."""
    plan = plan_from_table({"fault": [{"kind": "drop", "target": "PLATFORM_RATES",
                                       "start_s": 1.0, "duration_s": 10.0}]})
    run = run_hil(_variant(rocking, gyro="ideal"), Design.UDE2, faults=plan,
                  inertial_from_s=WINDOW_S)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    torques, status2 = _decoded(run)
    after = [(k, s) for k, s in status2 if k > 1000]
    assert after and all(s.source is StabSource.INDIRECT for _, s in after)
    assert all(s.fault_bits2 & FaultBits2.GYRO_LOST for _, s in after)
    warned = WarningBits2(0)
    for _, s in after:
        warned |= s.warning_bits2
    assert warned & WarningBits2.FALLBACK and warned & WarningBits2.GYRO_HELD
    steps = _torque_steps(torques)
    assert steps[1000:1006].max() <= steps[1100:].max()
    assert run.inertial.peak_deg < 5 * MARGIN * SKETCH_INDIRECT_200HZ_DEG


def test_follow_mode_settles_at_hold_plus_rate_times_tau(tmp_path):
    """A constant 10 deg/s turn with follow_hold_deg = 20, follow_time_constant_s = 1: the
    platform holds its heading until |psi| = 20 deg, then the reference follows the case by
    the washout, so |psi| settles at hold + r tau = 30 deg (controller.laws.inertial)."""
    from controller.spec.scenario import scenario_from_dict
    from controller.tables import read_toml

    data = read_toml("scenarios/rocking.toml")
    data["vehicle"] = {"heading_rate_deg_s": 10.0}
    data["plant"]["initial"]["rate_deg_s"] = [0.0, -10.0, 0.0]  # at rest in space
    data["control"]["inertial"] = {"source": "direct", "follow_hold_deg": 20.0,
                                   "follow_time_constant_s": 1.0}
    data["scenario"]["duration_s"] = 8.0
    truth = tmp_path / "t.csv"
    run = run_hil(scenario_from_dict(data), Design.UDE2, truth_path=truth)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    rows = np.array(list(csv.reader(truth.open()))[1:], dtype=float)
    psi_deg = np.degrees(rows[:, 2])
    assert psi_deg[1000] == pytest.approx(-10.0, abs=0.01)  # held: psi = -r t
    assert psi_deg[2000] == pytest.approx(-20.0, abs=0.05)
    assert psi_deg[-1] == pytest.approx(-30.0, abs=0.1)  # hold + r tau (e^-6 left)
    assert np.abs(np.degrees(rows[:, 1])).max() < 0.01  # roll and pitch still held


def test_case_imu_lost_in_indirect_mode_is_the_relative_hold(rocking):
    """Indirect source, CASE_RATES dropped from 1 s on: after the case IMU's timeout (10
    cycles) neither inertial sensor answers, so the loop holds the gimbal angles of that
    instant with the relative law (StabSource ENCODERS, CASE_IMU_LOST latched, FALLBACK),
    still ACTIVE, the torque moving by at most the transfer slew during the hand-over."""
    plan = plan_from_table({"fault": [{"kind": "drop", "target": "CASE_RATES",
                                       "start_s": 1.0, "duration_s": 10.0}]})
    run = run_hil(_variant(rocking, gyro="ideal", source="indirect", seconds=2.0),
                  Design.UDE2, faults=plan)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    torques, status2 = _decoded(run)
    late = [s for k, s in status2 if k > 1020]
    assert late and all(s.source is StabSource.ENCODERS for s in late)
    assert all(s.mode is StabilizationMode.RELATIVE for s in late)
    assert all(s.fault_bits2 & FaultBits2.CASE_IMU_LOST for s in late)
    warned = WarningBits2(0)
    for k, s in status2:
        if k > 1000:
            warned |= s.warning_bits2
    assert warned & WarningBits2.FALLBACK
    slew_step_nm = max(rocking.control.torque_limit_nm) * 20.0 / 2.0 * rocking.sample_period_s
    # the hold begins ~1011 (the timeout); its transfer lasts >= 2/k2 = 100 cycles
    assert _torque_steps(torques)[1005:1110].max() <= slew_step_nm + 1e-6


@pytest.mark.parametrize(("case_imu", "cycles", "bound_nm"),
                         [(None, 10, 1000.0), ("adis16495", 50, 9000.0)])
def test_indirect_start_on_a_rocking_case_has_no_torque_spike(rocking, case_imu, cycles,
                                                              bound_nm):
    """An arm at t = 0 on the rocking case, indirect source: the node's case rate filter
    has one sample then, no acceleration of the case (3.4 rad/s^2 on the rocking), and the
    law waits for it to settle (holding the torque applied, zero from rest) instead of
    closing on a prediction off by the sample's age times that acceleration, which the
    UDE's estimate turned into 8 kN.m (ideal) and 19 kN.m (ADIS16495, seed 4) within the
    first 4 ms. Now the ideal case IMU's first 10 ms stay below 1 kN.m, the ADIS16495's first
    50 ms below 9 kN.m (its noise alone: 10.6 kN.m peaks over t >= 2 s)."""
    sc = _variant(rocking, seconds=0.05, source="indirect")
    sc = dataclasses.replace(sc, sensors=dataclasses.replace(
        sc.sensors, case_imu=case_imu, case_imu_seed=4))
    run = run_hil(sc, Design.UDE2)
    torque = np.abs(run.trace.torque_nm)
    assert run.final_state is LifecycleState.ACTIVE
    assert torque[:cycles].max() < bound_nm


@pytest.mark.parametrize(("case_imu", "bound_nm"), [(None, 2000.0), ("adis16495", 4000.0)])
def test_switch_to_indirect_inertial_under_rocking_takes_the_running_case_filter(
        rocking, case_imu, bound_nm):
    """relative -> inertial at 0.5 s on the indirect source, under rocking: the law's case
    estimate is the node's filter of the half second before (not a restart from one
    sample), and the UDE's estimate is mapped with the filter's case rate and acceleration
    at the switch's cycle, so the torque moves by less than 2 kN.m a cycle over the 100
    cycles after it with the ideal case IMU, 4 kN.m with the ADIS16495 (whose noise alone
    moves it by up to 3.2 kN.m a cycle in steady state). A restart from one sample and the
    mapping with the newest sample and the difference quotient moved it by 7.2 and
    19.6 kN.m."""
    sc = _variant(rocking, seconds=0.7, source="indirect", mode="relative")
    sc = dataclasses.replace(sc, sensors=dataclasses.replace(
        sc.sensors, case_imu=case_imu, case_imu_seed=2))
    on = 500
    run = run_hil(sc, Design.UDE2, operator_commands={
        on: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.INERTIAL))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    torques, status2 = _decoded(run)
    steps = _torque_steps(torques)
    assert steps[on] < 1.0  # bumpless: the first demand is the torque applied last
    assert steps[on:on + 100].max() < bound_nm
    assert (on + 1, StabilizationMode.INERTIAL, StabSource.INDIRECT) in \
        [(k, s.mode, s.source) for k, s in status2]
    assert all(s.source is StabSource.ENCODERS for k, s in status2 if 1 <= k <= on)
    # the operator chose the indirect source: ENCODERS -> INDIRECT is no fallback
    assert not any(s.warning_bits2 & WarningBits2.FALLBACK for _, s in status2)


def _waits(status2, since=0):
    """The cycles [first, end) over which CTRL_STATUS2 said EngageWait, from cycle `since`
    on: from the first frame with the bit to the first one after it without (each change is
    sent at once)."""
    first = next((k for k, s in status2 if k >= since and s.engage_wait), None)
    assert first is not None, f"no CTRL_STATUS2 from cycle {since} on set EngageWait"
    end = next((k for k, s in status2 if k > first and not s.engage_wait), None)
    assert end is not None, f"EngageWait never cleared after cycle {first}"
    return first, end


def test_engage_wait_is_on_ctrl_status2_while_an_indirect_arm_holds_the_torque(rocking):
    """An arm at t = 0 on the rocking case, indirect source (the set-up of
    test_indirect_start_on_a_rocking_case_has_no_torque_spike): while the law waits for the
    case rate filter to settle it holds zero torque, and every CTRL_STATUS2 of those cycles
    says so (EngageWait 1, StabSource INDIRECT, the source it waits on, not NONE); the first
    one after says EngageWait 0 and the law's torque moves from there, and no later frame
    sets the bit."""
    run = run_hil(_variant(rocking, seconds=0.3, source="indirect"), Design.UDE2)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    torques, status2 = _decoded(run)
    first, end = _waits(status2)
    # the wait lasts until SETTLED_SAMPLES case-IMU samples (2 ms apart) have come
    assert 1 <= first < end <= first + 2 * case_estimate.SETTLED_SAMPLES
    during = [s for k, s in status2 if first <= k < end]
    assert during and all(s.engage_wait and s.source is StabSource.INDIRECT
                          and s.mode is StabilizationMode.INERTIAL for s in during)
    assert np.all(torques[first:end] == 0.0)  # from rest: zero held
    assert np.abs(torques[end:end + 20]).max() > 0.0  # the law runs
    after = [s for k, s in status2 if k >= end]
    assert len(after) >= 3 and not any(s.engage_wait for s in after)
    assert all(s.source is StabSource.INDIRECT for s in after)


@pytest.mark.parametrize("variant", [{"source": "direct"}, {"mode": "relative"}],
                         ids=["arm-with-the-gyro", "relative-mode"])
def test_engage_wait_stays_clear_when_no_engagement_waits(rocking, variant):
    """The arm with the platform gyro answering engages at once on it (DIRECT from its first
    ACTIVE cycle); the relative mode never engages the inertial law: no CTRL_STATUS2 sets
    EngageWait."""
    run = run_hil(_variant(rocking, seconds=0.3, **variant), Design.UDE2)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    _, status2 = _decoded(run)
    assert len(status2) >= 4 and not any(s.engage_wait for _, s in status2)
    if "source" in variant:
        assert all(s.source is StabSource.DIRECT for _, s in status2[1:])
    else:
        assert all(s.mode is StabilizationMode.RELATIVE for _, s in status2)


def test_engage_wait_on_the_return_from_the_relative_hold_holds_the_last_torque(rocking):
    """Indirect source, CASE_RATES dropped over [0.5, 0.6) s: the relative hold (ENCODERS,
    CASE_IMU_LOST); the operator's SELECT_MODE inertial at cycle 600 as the case IMU comes
    back finds the node's filter restarted (the gap is past its timeout), so the engagement
    waits, holding the torque the relative hold applied last (kilo-newton-metres on the
    rocking case): CTRL_STATUS2 says EngageWait with StabSource INDIRECT (not the relative
    hold's ENCODERS), then clears as the law engages bumplessly from that torque."""
    plan = plan_from_table({"fault": [{"kind": "drop", "target": "CASE_RATES",
                                       "start_s": 0.5, "duration_s": 0.1}]})
    on = 600
    run = run_hil(_variant(rocking, gyro="ideal", source="indirect", seconds=0.8),
                  Design.UDE2, faults=plan, operator_commands={
                      on: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.INERTIAL))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    torques, status2 = _decoded(run)
    assert any(s.source is StabSource.ENCODERS for k, s in status2 if 500 < k <= on)
    first, end = _waits(status2, since=on)
    assert first == on + 1  # the command acts in the cycle after it is sent
    assert end <= first + 2 * case_estimate.SETTLED_SAMPLES
    during = [s for k, s in status2 if first <= k < end]
    assert all(s.engage_wait and s.source is StabSource.INDIRECT
               and s.mode is StabilizationMode.INERTIAL for s in during)
    held = torques[on]
    assert np.abs(held).max() > 1000.0
    assert np.all(torques[first:end] == held)
    assert _torque_steps(torques)[end - 1] < 1.0  # bumpless: the first demand is the held one
    assert not any(s.engage_wait for k, s in status2 if k >= end)


def test_a_controlled_stop_in_the_inertial_mode_hands_over_to_the_relative_law_bumplessly(
        rocking):
    """A DISARM at 0.5 s in the inertial mode (direct, ideal gyro) on the rocking case: the
    controlled stop runs the relative law (holding the gimbal angles of that instant) and
    reports it (StabSource ENCODERS). The hand-over is the operator's switch to relative
    (test_mode_switches_are_bumpless): the relative law takes over the inertial one's
    estimate, and the torque moves by at most the transfer slew (the limit over 0.1 s:
    600 N m a cycle) while the stop's ramp takes it down to zero, then READY. The
    relative law's state from the arm, the case's motion unmapped, stepped it by 40 kN.m
    in the stop's first cycle."""
    sc = _variant(rocking, seconds=1.2, gyro="ideal")
    on = 500
    run = run_hil(sc, Design.UDE2,
                  operator_commands={on: (OperatorCommandKind.DISARM, 0)})
    assert run.final_state is LifecycleState.READY and run.fault_bits == 0
    torques, status2 = _decoded(run)
    steps = _torque_steps(torques)
    limit = max(sc.control.torque_limit_nm)
    slew_step_nm = limit * 20.0 / 2.0 * sc.sample_period_s
    assert np.abs(torques[on]).max() > slew_step_nm  # a torque to hand over
    assert steps[on:on + 100].max() <= slew_step_nm + 1e-6
    assert np.all(torques[-50:] == 0.0)  # the stop ends at zero torque: READY
    stop = [s for k, s in status2 if on < k and s.mode is StabilizationMode.INERTIAL]
    assert stop and stop[0].source is StabSource.ENCODERS


def test_a_switch_back_to_inertial_never_holds_a_gyro_sample_from_before(rocking):
    """Direct, then relative at 0.3 s; the platform gyro falls silent at 0.4 s, in the
    relative mode; inertial again at 0.7 s. The last gyro sample the direct loop took is
    0.3 s old and the platform has turned with the case since: it is no sample to hold
    (the hold is for at most max_hold_cycles, 3, of a sample that old), so the engagement
    runs on the case IMU at once (GYRO_LOST, FALLBACK), never DIRECT on a stale delta with
    GYRO_HELD."""
    plan = plan_from_table({"fault": [{"kind": "drop", "target": "PLATFORM_RATES",
                                       "start_s": 0.4, "duration_s": 10.0}]})
    off, on = 300, 700
    run = run_hil(_variant(rocking, seconds=0.8, gyro="ideal"), Design.UDE2, faults=plan,
                  operator_commands={
                      off: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.RELATIVE)),
                      on: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.INERTIAL))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    _, status2 = _decoded(run)
    before = [s for k, s in status2 if k <= off]
    assert before and all(s.source is StabSource.DIRECT for s in before[1:])
    after = [s for k, s in status2 if k > on]
    assert after and after[0].mode is StabilizationMode.INERTIAL
    assert all(s.source is StabSource.INDIRECT for s in after), after[:3]
    assert not any(s.warning_bits2 & WarningBits2.GYRO_HELD for s in after)
    assert all(s.fault_bits2 & FaultBits2.GYRO_LOST for s in after)
    assert any(s.warning_bits2 & WarningBits2.FALLBACK for s in after)


def test_a_ctrl_status2_the_bus_refused_is_sent_again_with_its_warnings(rocking):
    """The gyro falls silent at 0.2 s and every CTRL_STATUS2 send raises (ENOBUFS) over
    [0.2, 0.22) s: the fallback's frame (GYRO_LOST, INDIRECT, FALLBACK and GYRO_HELD warned)
    goes out in the first cycle the bus takes it, not at the next 100 ms slot, and its
    warnings are not lost with the refused frames."""
    plan = plan_from_table({"fault": [
        {"kind": "drop", "target": "PLATFORM_RATES", "start_s": 0.2, "duration_s": 10.0},
        {"kind": "send_error", "target": "CTRL_STATUS2", "start_s": 0.2, "duration_s": 0.02}]})
    run = run_hil(_variant(rocking, seconds=0.4, gyro="ideal"), Design.UDE2, faults=plan)
    assert run.final_state is LifecycleState.ACTIVE and run.controller.send_errors >= 2
    _, status2 = _decoded(run)
    k, first = next((k, s) for k, s in status2 if k > 200)
    assert k == 220, k  # the first cycle past the refused sends
    assert first.source is StabSource.INDIRECT and first.fault_bits2 & FaultBits2.GYRO_LOST
    assert first.warning_bits2 & WarningBits2.FALLBACK
    assert first.warning_bits2 & WarningBits2.GYRO_HELD


def test_a_rearm_after_a_stop_in_the_inertial_mode_has_no_transfer_window_left_open(rocking):
    """The stop's hand-over opens the transfer window (0.1 s); a stop that ends inside it (a
    controlled stop of 50 ms here, or one whose demand the window still held at its end)
    must not leave it open for the next ARM. The re-arm at 0.6 s, in READY at rest after
    the stop, is an arm from rest: with the bench preset (no soft start, no slew limit) its
    first demand is the inertial law's, not held to 600 N m a cycle around zero by the
    window of the stop before it (which also kept TORQUE_SATURATED from being reported)."""
    sc = _variant(rocking, seconds=0.7, gyro="ideal")
    supervision = dataclasses.replace(
        SupervisionConfig.bench(sc.control.torque_limit_nm, sc.nominal), controlled_stop_s=0.05)
    off, on = 500, 600
    run = run_hil(sc, Design.UDE2, supervision=supervision, operator_commands={
        off: (OperatorCommandKind.DISARM, 0), on: (OperatorCommandKind.ARM, int(Design.UDE2))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    torques, status2 = _decoded(run)
    slew_step_nm = max(sc.control.torque_limit_nm) * 20.0 / 2.0 * sc.sample_period_s
    assert np.all(torques[off + 51:on + 1] == 0.0)  # the stop ended: READY, no torque
    assert [s.mode for k, s in status2 if k > on] == [StabilizationMode.INERTIAL] * len(
        [k for k, _ in status2 if k > on])
    # the first demand of the re-arm (acting in cycle on + 1) is the law's own
    assert np.abs(torques[on + 1]).max() > 2 * slew_step_nm, torques[on + 1:on + 4]

def test_a_select_mode_relative_during_an_inertial_stop_keeps_the_stop_as_it_runs(rocking):
    """A DISARM at 0.5 s in the inertial mode, then the operator's SELECT_MODE relative at
    0.52 s, while the stop runs the relative law it handed over to: the relative law is
    already running, so the switch changes nothing of the stop (same torques, cycle for
    cycle, as the stop without it; the UDE's estimate carried on). Mapped again from the
    inertial law (disengaged since the stop began), the relative law restarted from rest:
    its estimate reset to zero mid-stop and a second transfer window."""
    sc = _variant(rocking, seconds=1.1, gyro="ideal")
    off, switch = 500, 520
    plain = run_hil(sc, Design.UDE2, operator_commands={off: (OperatorCommandKind.DISARM, 0)})
    run = run_hil(sc, Design.UDE2, operator_commands={
        off: (OperatorCommandKind.DISARM, 0),
        switch: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.RELATIVE))})
    for r in (plain, run):
        assert r.final_state is LifecycleState.READY and r.fault_bits == 0
    torques_plain, _ = _decoded(plain)
    torques, status2 = _decoded(run)
    assert np.abs(torques[switch]).max() > 1000.0  # a stop under way, kN.m applied
    diff = np.abs(torques - torques_plain).max(axis=1)
    assert diff.max() == 0.0, (int(np.argmax(diff)), diff.max())
    assert any(s.mode is StabilizationMode.RELATIVE for k, s in status2 if k > switch)


def _early_and_late_arms(sc, more_faults):
    """phi's feedback lost at 0.5 s (more_faults beside it), CLEAR_FAULTS at 1.3 s: an ARM
    at 1.4 s alone is refused (READY, no fault), with another at 1.6 s the loop arms.
    (clear, late, the run with both arms)."""
    plan = plan_from_table({"fault": [{"kind": "drop", "target": "AXIS_FB_PHI",
                                       "start_s": 0.5, "duration_s": 0.05}, *more_faults]})
    clear, early, late = 1300, 1400, 1600
    arm = (OperatorCommandKind.ARM, int(Design.UDE2))
    early_only = run_hil(sc, Design.UDE2, faults=plan, cycles=late, operator_commands={
        clear: (OperatorCommandKind.CLEAR_FAULTS, 0), early: arm})
    assert early_only.final_state is LifecycleState.READY and early_only.fault_bits == 0
    run = run_hil(sc, Design.UDE2, faults=plan, operator_commands={
        clear: (OperatorCommandKind.CLEAR_FAULTS, 0), early: arm, late: arm})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    return clear, late, run


def test_an_arm_waits_for_the_holding_brakes_to_release_after_a_fault(rocking):
    """A fault's hold (phi's feedback lost at 0.5 s) ends in FAULT: the drives run SS1 and
    apply their holding brakes (DRIVE_SAFETY BrakeState APPLIED). CLEAR_FAULTS at 1.3 s
    enables them again and the brakes take brake_release_s (220 ms) to open: an ARM at 1.4 s
    would drive the axes against closed brakes (an encoder frozen under torque and a drive
    that does not apply it: FAULT again within 50 ms), so it is refused (READY, no fault:
    "a holding brake is applied"); an ARM at 1.6 s, the brakes released, arms."""
    sc = _variant(rocking, seconds=1.8, gyro="ideal")
    assert sc.drive_safety.brake_release_s == pytest.approx(0.22)
    clear, late, run = _early_and_late_arms(sc, [])
    torques, _ = _decoded(run)
    assert np.all(torques[clear:late + 1] == 0.0) and np.abs(torques[late + 1]).max() > 0.0


def test_an_arm_waits_for_the_holding_brakes_when_their_reports_are_lost(rocking):
    """As the test above, but every DRIVE_SAFETY from 0.5 s to 1.45 s is lost (the frames
    that say the brakes applied, then releasing): a brake state last heard before the drives
    stopped is no proof the brakes are open, so the ARM at 1.4 s is refused (READY, no
    fault; it armed on the tree before, and drove up to 60 kN.m against the brakes into
    FAULT 0x50), the one at 1.6 s (the brakes reported released) arms."""
    lost = [{"kind": "drop", "target": f"DRIVE_SAFETY_{a.name}", "start_s": 0.5,
             "duration_s": 0.95} for a in Axis]
    _early_and_late_arms(_variant(rocking, seconds=1.8, gyro="ideal"), lost)


def test_a_gyro_that_fell_silent_in_the_relative_mode_is_lost_at_the_engagement(rocking):
    """Armed in the relative mode, the gyro answering, then silent from 0.1 s; inertial at
    0.4 s. The gyro has delivered its deltas since the node started, so this is no first-
    frame wait (that is for a gyro not yet answering at all): the engagement's first
    cycle runs on the case IMU with GYRO_LOST latched and FALLBACK warned."""
    plan = plan_from_table({"fault": [{"kind": "drop", "target": "PLATFORM_RATES",
                                       "start_s": 0.1, "duration_s": 10.0}]})
    on = 400
    run = run_hil(_variant(rocking, seconds=0.5, gyro="ideal", mode="relative"), Design.UDE2,
                  faults=plan, operator_commands={
                      on: (OperatorCommandKind.SELECT_MODE, int(StabilizationMode.INERTIAL))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    _, status2 = _decoded(run)
    k, first = next((k, s) for k, s in status2 if k > on)
    assert k == on + 1 and first.mode is StabilizationMode.INERTIAL
    assert first.source is StabSource.INDIRECT and first.fault_bits2 & FaultBits2.GYRO_LOST
    assert first.warning_bits2 & WarningBits2.FALLBACK


def test_a_ctrl_status2_refused_in_its_slot_is_sent_again_next_cycle(rocking):
    """A fault-free run whose CTRL_STATUS2 of cycle 311 (its slot: k mod 100 = 11, nothing
    changed) the bus refuses (ENOBUFS): it goes out at 312, not 100 cycles later."""
    plan = plan_from_table({"fault": [
        {"kind": "send_error", "target": "CTRL_STATUS2", "start_s": 0.3105, "duration_s": 0.001}]})
    run = run_hil(_variant(rocking, seconds=0.45, gyro="ideal"), Design.UDE2, faults=plan)
    assert run.final_state is LifecycleState.ACTIVE and run.controller.send_errors == 1
    _, status2 = _decoded(run)
    ks = [k for k, _ in status2 if 200 < k < 450]
    assert ks == [211, 312, 411], ks


def test_an_arm_in_relative_mode_under_a_pointing_holds_the_angles_it_arms_at(rocking):
    """The relative mode on the inertial profile, the gimbal at (4, -3, 5) deg and at rest,
    the case still: the bench console arms with its POINTING_SETPOINT (the inertial
    profile's setpoint frame), which carries no gimbal angles. The ARM holds the angles it
    arms at, warns SETPOINT_KIND_REJECTED, and never drives the gimbal towards zero."""
    angles = tuple(math.radians(a) for a in (4.0, -3.0, 5.0))
    sc = dataclasses.replace(_variant(rocking, seconds=1.0, mode="relative"),
                             initial_angle_rad=angles, initial_rate_rad_s=(0.0, 0.0, 0.0),
                             vehicle=dataclasses.replace(rocking.vehicle, rocking=()))
    run = run_hil(sc, Design.UDE2)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    moved = np.abs(np.asarray(run.trace.angle_rad) - np.asarray(angles)).max()
    assert math.degrees(moved) < 0.01, math.degrees(moved)
    _, status2 = _decoded(run)
    assert any(s.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED for _, s in status2)


def test_an_arm_at_power_up_is_refused_until_the_drives_brakes_are_released(rocking):
    """Drives that power up as real ones do (EmulatorConfig.brakes_applied_at_start: each
    holding brake applied on its axis' angle, released by the enable sequence at t = 0
    over brake_release_s, 220 ms): the bench console's ARM at t = 0 and another at 0.2 s
    are refused (READY at zero torque, no fault: DRIVE_SAFETY says APPLIED), the brakes
    hold the platform while applied; an ARM at 0.4 s, after every axis' DRIVE_SAFETY said
    RELEASED, arms. The default drives, released from the start, arm at t = 0."""
    from controller.enums import BrakeState
    from controller.wire.samples import DriveSafety
    from plant_emulator.plant.emulator_config import EmulatorConfig

    sc = dataclasses.replace(_variant(rocking, seconds=0.6, gyro="ideal"),
                             initial_rate_rad_s=(0.0, 0.0, 0.0),
                             vehicle=dataclasses.replace(rocking.vehicle, rocking=()))
    emu = EmulatorConfig(period_s=sc.sample_period_s,
                         torque_limit_nm=sc.control.torque_limit_nm,
                         wire_profile=sc.wire_profile, brakes_applied_at_start=True)
    arm = (OperatorCommandKind.ARM, int(Design.UDE2))
    refused = run_hil(sc, Design.UDE2, emulator=emu, operator_commands={200: arm})
    assert refused.final_state is LifecycleState.READY and refused.fault_bits == 0
    assert np.all(_decoded(refused)[0] == 0.0)
    run = run_hil(sc, Design.UDE2, emulator=emu, operator_commands={200: arm, 400: arm})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    dec = Decoder(profile=WireProfile.INERTIAL)
    released: dict = {}
    for msg in run.frames:
        s = dec.decode_sample(msg)
        if type(s) is DriveSafety and msg.is_rx:
            assert s.brake_state in (BrakeState.APPLIED, BrakeState.RELEASED)
            if s.brake_state is BrakeState.RELEASED:
                released.setdefault(s.axis, dec.cycle)
    assert len(released) == 3 and 220 <= max(released.values()) <= 400
    torques, _ = _decoded(run)
    assert np.all(torques[:401] == 0.0) and np.abs(torques[401:]).max() > 0.0
    # the brakes hold the platform against the paper's disturbance until they open (then,
    # READY at zero torque, it moves as the disturbance drives it)
    t = np.asarray(run.trace.t_s)
    held = t < 0.22
    still = np.degrees(np.abs(np.asarray(run.trace.angle_rad)[held])).max()
    # the train's compliance under the disturbance: 12250 N.m / 2.41e8 N.m/rad = 0.0029 deg
    lock = max(sc.disturbance.amplitude_nm) / sc.drive_safety.lock_stiffness_nm_rad
    assert still < 1.5 * math.degrees(lock), still
    default = run_hil(sc, Design.UDE2)
    assert np.abs(_decoded(default)[0][:10]).max() > 0.0  # ACTIVE from its first cycles


def test_an_arm_at_a_pointing_off_the_engagement_attitude_turns_there_without_a_fault(rocking):
    """The inertial mode, the gimbal and the case at rest: the console arms with a pointing
    5 deg off in yaw. The first command is a step of psi's torque from rest (over 40 kN m);
    the cycle after it carries psi forward from its reading at rest (the staggered AXIS_FB),
    which is that reading bit for bit and no frozen encoder: ACTIVE throughout, no fault,
    and the platform turns to the pointing within 1 s."""
    sc = dataclasses.replace(_variant(rocking, seconds=1.0), initial_rate_rad_s=(0.0, 0.0, 0.0),
                             vehicle=dataclasses.replace(rocking.vehicle, rocking=()))
    yaw = math.radians(5.0)
    run = run_hil(sc, Design.UDE2, pointing=PointingSetpoint(RefFrame.SPACE_AT_ENGAGE, yaw,
                                                             0.0, 0.0))
    assert run.final_state is LifecycleState.ACTIVE, ControllerFault(run.fault_bits)
    assert run.fault_bits == 0 and run.controller.fault_cycles == []
    first = np.asarray(run.trace.torque_nm)[0]  # the command of the arm's cycle
    assert abs(first[Axis.PSI]) > 40_000.0, first
    psi = np.asarray(run.trace.angle_rad)[:, Axis.PSI]
    assert abs(psi[-1] - yaw) < math.radians(0.01), math.degrees(psi[-1])


def _samples(run, kind, received: bool):
    """The decoded samples of `kind` the controller read (`received`) or sent, with the
    cycle of each."""
    dec = Decoder(profile=WireProfile.INERTIAL)
    out = []
    for msg in run.frames:
        s = dec.decode_sample(msg)
        if type(s) is kind and msg.is_rx is received:
            out.append((dec.cycle, s))
    return out


@pytest.mark.parametrize("asked", [RefFrame.EARTH_AT_ENGAGE, RefFrame.HEADING_FOLLOW])
def test_a_pointing_in_another_frame_than_the_held_one_is_not_taken(still_rocking, asked):
    """The controller holds SPACE_AT_ENGAGE (no latitude, no follow mode), a still case. The
    console arms holding the attitude at engagement in that frame, then at 0.3 s asks for
    5 deg of yaw in another frame: an attitude the controller would hold in the wrong
    frame. Not taken: the previous pointing is kept (psi stays at the engagement's), every
    command that covers it is counted (POINTING_SETPOINT:WRONG_FRAME) and warned in
    CTRL_STATUS2 (SETPOINT_KIND_REJECTED), the loop stays ACTIVE with no fault. The
    commands themselves act: a DISARM that covers the same pointing at 0.7 s stops the
    loop (READY at the end), for a stop must never wait on a setpoint's frame. The same
    5 deg asked in the held frame turns the platform there (the control)."""
    sc = dataclasses.replace(still_rocking(10.0, 3.0), duration_s=1.5)
    assert sc.control.inertial.ref_frame is RefFrame.SPACE_AT_ENGAGE
    yaw, k_ask, k_disarm = math.radians(5.0), 299, 699

    def run(frame, disarm: bool = False):
        pointing = PointingSetpoint(frame, yaw, 0.0, 0.0)
        commands = {k_ask: (OperatorCommandKind.HEARTBEAT, int(Design.UDE2), pointing)}
        if disarm:
            commands[k_disarm] = (OperatorCommandKind.DISARM, int(Design.UDE2))
        return run_hil(sc, Design.UDE2, operator_commands=commands)

    held = run(RefFrame.SPACE_AT_ENGAGE)
    assert held.final_state is LifecycleState.ACTIVE and held.fault_bits == 0
    assert "POINTING_SETPOINT:WRONG_FRAME" not in held.controller.rejected
    psi = np.asarray(held.trace.angle_rad)[:, Axis.PSI]
    assert abs(psi[-1] - yaw) < math.radians(0.01), math.degrees(psi[-1])

    refused = run(asked)
    assert refused.final_state is LifecycleState.ACTIVE and refused.fault_bits == 0
    status2 = _decoded(refused)[1]
    assert {s.ref_frame for _, s in status2} == {RefFrame.SPACE_AT_ENGAGE}
    psi = np.asarray(refused.trace.angle_rad)[:, Axis.PSI]
    assert np.abs(psi).max() < math.radians(0.01), math.degrees(np.abs(psi).max())
    wrong = [k for k, s in _samples(refused, PointingSetpoint, True) if s.ref_frame is asked]
    assert len(wrong) >= 10 and min(wrong) == k_ask + 1  # the ask and the heartbeats after
    assert refused.controller.rejected.get("POINTING_SETPOINT:WRONG_FRAME") == len(wrong)
    assert not [key for key in refused.controller.rejected if key.startswith("OPERATOR_AUTH")]
    warned = [k for k, s in status2 if s.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED]
    assert warned and min(warned) > k_ask

    stopped = run(asked, disarm=True)
    assert stopped.final_state is LifecycleState.READY and stopped.fault_bits == 0


def test_a_pointing_in_a_reserved_frame_loses_the_console_into_a_controlled_stop(
        still_rocking, monkeypatch):
    """A console (not the bench's: its encoder cannot write it) sends from 0.3 s on a
    POINTING_SETPOINT whose RefFrame is 5, a value the DBC reserves, with a valid CRC and
    its OPERATOR_AUTHs MAC'd over those bytes. The codec refuses the setpoint frame
    (POINTING_SETPOINT:RANGE), so each command covers bytes the controller never took and
    fails its MAC (OPERATOR_AUTH:BAD_MAC, AUTH_REJECTED warned): the console is lost after
    the operator timeout (0.5 s after its last good heartbeat, OPERATOR_LOST) and the loop
    ends in a controlled stop to READY, with no fault latched and the platform held
    meanwhile (psi within 0.01 deg of the engagement's on a still case)."""
    from controller.node import operator as console
    from controller.wire import e2e
    from controller.wire.specs import message_specs

    spec = message_specs()["POINTING_SETPOINT"]
    marked = math.radians(1.0)  # the pointing whose frame the console writes as 5
    plain = console.OperatorSender.frames

    def frames(self, command, design, setpoint_rad, timestamp_s=0.0, *, pointing=None):
        if pointing is None or pointing.yaw_rad != marked:
            return plain(self, command, design, setpoint_rad, timestamp_s, pointing=pointing)
        encoder = self.encoder

        class Reserved:
            def encode(self, sample, t_s):
                out = encoder.encode(sample, t_s)
                data = bytearray(out.message.data)
                data[1] = (data[1] & 0x0F) | (5 << 4)  # RefFrame: the high nibble of byte 1
                data[0] = e2e.compute_crc(data, spec.data_ids)
                out.message.data = data
                return out

        self.encoder = Reserved()
        try:
            return plain(self, command, design, setpoint_rad, timestamp_s, pointing=pointing)
        finally:
            self.encoder = encoder

    monkeypatch.setattr(console.OperatorSender, "frames", frames)
    sc = dataclasses.replace(still_rocking(10.0, 3.0), duration_s=1.5)
    k_ask = 299
    run = run_hil(sc, Design.UDE2, operator_commands={k_ask: (
        OperatorCommandKind.HEARTBEAT, int(Design.UDE2),
        PointingSetpoint(RefFrame.SPACE_AT_ENGAGE, marked, 0.0, 0.0))})
    sent = [m for m in run.frames if m.is_rx  # received by the controller
            and m.arbitration_id == spec.frame_id and m.data[1] >> 4 == 5]
    assert len(sent) >= 10  # the ask and the heartbeats after it, until the end
    assert run.controller.rejected.get("POINTING_SETPOINT:RANGE") == len(sent)
    assert run.controller.rejected.get("OPERATOR_AUTH:BAD_MAC") == len(sent)
    assert run.final_state is LifecycleState.READY and run.fault_bits == 0
    status = _samples(run, ControllerStatus, False)
    lost = [k for k, s in status if s.warning_bits & ControllerWarning.OPERATOR_LOST]
    rejected = [k for k, s in status if s.warning_bits & ControllerWarning.AUTH_REJECTED]
    assert lost and k_ask + 450 <= min(lost) <= k_ask + 650, lost
    assert rejected and min(rejected) > k_ask
    psi = np.asarray(run.trace.angle_rad)[:, Axis.PSI]
    assert np.abs(psi).max() < math.radians(0.01), math.degrees(np.abs(psi).max())


def test_a_rearm_under_a_pointing_in_another_frame_holds_the_attitude_of_the_instant(
        still_rocking):
    """The controller holds SPACE_AT_ENGAGE on a still case. The console's session turns the
    platform 5 deg in yaw (its pointing, in the held frame, at 0.2 s), DISARMs at 0.8 s
    (a 50 ms controlled stop: READY), then ARMs again at 1.2 s with pointing zeros in
    another frame. That pointing is not taken, but neither may the re-engagement take the
    earlier session's 5 deg: it would slew the platform another 5 deg that no one asked for
    on an ARM. The re-armed loop holds the attitude of the instant (psi stays within
    0.05 deg of where the ARM found it; the earlier session's pointing turned it to
    9.98 deg)."""
    sc = dataclasses.replace(still_rocking(10.0, 3.0), duration_s=2.0)
    supervision = dataclasses.replace(
        SupervisionConfig.bench(sc.control.torque_limit_nm, sc.nominal), controlled_stop_s=0.05)
    ask, off, on = 199, 799, 1199
    run = run_hil(sc, Design.UDE2, supervision=supervision, operator_commands={
        ask: (OperatorCommandKind.HEARTBEAT, int(Design.UDE2),
              PointingSetpoint(RefFrame.SPACE_AT_ENGAGE, math.radians(5.0), 0.0, 0.0)),
        off: (OperatorCommandKind.DISARM, int(Design.UDE2)),
        on: (OperatorCommandKind.ARM, int(Design.UDE2),
             PointingSetpoint(RefFrame.EARTH_AT_ENGAGE, 0.0, 0.0, 0.0))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    assert run.controller.rejected.get("POINTING_SETPOINT:WRONG_FRAME", 0) >= 1
    psi = np.degrees(np.asarray(run.trace.angle_rad)[:, Axis.PSI])
    assert abs(psi[off - 10] - 5.0) < 0.05, psi[off - 10]  # the session's pointing, taken
    drift = np.abs(psi[on + 1:] - psi[on]).max()
    assert drift < 0.05, (psi[on], drift)


@pytest.mark.parametrize("removed", [True, False])
def test_the_earths_rate_removed_holds_the_platform_fixed_to_the_ground(still_rocking,
                                                                        tmp_path, removed):
    """The Earth's rate modelled ([vehicle] latitude_deg 48.1: NED turns in inertial space
    by 15.04 deg/h, the gyro senses it) on a still case, the tactical gyro, 4 s. Removed by
    the controller ([control.inertial] latitude_deg 48.1) the hold is ground-fixed:
    CTRL_STATUS2 says EARTH_AT_ENGAGE and the bench scores the hold against NED (the gyro's
    own drift, about 0.001 deg), where in inertial space the platform turned with the Earth
    (0.0167 deg: 15.04 deg/h x 4 s). Not removed, the hold is inertial (SPACE_AT_ENGAGE),
    scored in inertial space, and it is the ground that turns under it."""
    sc = still_rocking(10.0, 4.0, vehicle_latitude_deg=48.1,
                       latitude_deg=48.1 if removed else None)
    truth = tmp_path / "truth.csv"
    run = run_hil(sc, Design.UDE2, inertial_from_s=0.0, truth_path=truth)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    frames = {s.ref_frame for _, s in _decoded(run)[1]}
    assert frames == {RefFrame.EARTH_AT_ENGAGE if removed else RefFrame.SPACE_AT_ENGAGE}
    assert run.inertial.earth_fixed is removed
    other = InertialScore(0.0, earth_fixed=not removed)
    for s in read_truth(truth, case_motion(sc.vehicle).reference_attitude):
        other(s)
    earth_turn_deg = 15.041 / 3600.0 * 4.0  # the Earth's rate, 7.2921e-5 rad/s, over 4 s
    assert run.inertial.peak_deg < 0.1 * earth_turn_deg, run.inertial
    assert other.metrics().peak_deg == pytest.approx(earth_turn_deg, rel=0.1)
