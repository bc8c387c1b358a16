"""The inertial sensors' faults over the bus (black box: the real controller node and emulator
in lockstep on the inertial wire profile, scenarios/rocking.toml's motion, Design-4 direct,
the tactical gyro): each fault injected at the emulator at 1 s is detected at its cycle, the
row's reaction follows (CTRL_STATUS2: source, latched bit, FALLBACK), the loop stays ACTIVE
and the platform's inertial error stays bounded through the fallback; and the cross-check
catches an encoder frozen reading rate 0 that no check of the encoders alone sees.

The bound through a fallback: five times the indirect mode's sketch figure with the HIL
margin (tests/test_inertial_hil.py: 5 x 1.5 x 0.0034 deg), the bound the lost-gyro test of
the inertial mode uses; it covers the hand-over from direct to indirect."""

from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np
import pytest
from bus_checks import status2_samples

from controller.enums import (
    Axis,
    Design,
    LifecycleState,
    OperatorCommandKind,
    StabSource,
    WireProfile,
)
from controller.laws import kinematics as kin
from controller.laws.common import Measurement
from controller.laws.gyro_bias import drift_budget_rad
from controller.laws.gyro_figures import GYRO_FIGURES
from controller.node.cross_check import (
    CONFIRM_WINDOWS,
    NOISE_WINDOW_CYCLES,
    NOISE_WINDOWS,
    WINDOW_CYCLES,
    CheckFigures,
    CrossCheck,
    Finding,
)
from controller.node.sensor_health import SensorHealth
from controller.spec.scenario import load_scenario
from controller.wire.samples import ControllerFault, FaultBits2, WarningBits2
from plant_emulator.bench.harness import run_hil
from plant_emulator.faults.spec import plan_from_table

pytestmark = pytest.mark.slow

K_FAULT = 1000  # the faults start at 1 s (cycle 1000)
FALLBACK_BOUND_DEG = 5 * 1.5 * 0.0034
T = 0.001


@pytest.fixture(scope="module")
def rocking():
    return load_scenario("scenarios/rocking.toml")


def _run(scenario, fault: dict, seconds: float = 2.5, source: str | None = None, **kw):
    control = scenario.control
    if source is not None:
        control = dataclasses.replace(
            control, inertial=dataclasses.replace(control.inertial, source=source))
    sc = dataclasses.replace(scenario, duration_s=seconds, control=control)
    plan = plan_from_table({"fault": [dict(fault, duration_s=10.0)]})
    return run_hil(sc, Design.UDE2, faults=plan, inertial_from_s=0.5, **kw)


def _first(status2, bit: FaultBits2) -> int | None:
    return next((k for k, s in status2 if s.fault_bits2 & bit), None)


def _fell_back(run, bit: FaultBits2, first_k: int, last_k: int) -> int:
    """Checks the fallback's picture on the bus; returns the detection cycle."""
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    k = _first(status2, bit)
    assert k is not None and first_k <= k <= last_k, k
    after = [s for kk, s in status2 if kk >= k]
    assert all(s.source is StabSource.INDIRECT and s.fault_bits2 & bit for s in after)
    warned = WarningBits2(0)
    for s in after[:2]:
        warned |= s.warning_bits2
    assert warned & WarningBits2.FALLBACK
    assert all(s.source is StabSource.DIRECT for kk, s in status2 if 100 < kk < K_FAULT)
    assert run.inertial.peak_deg < FALLBACK_BOUND_DEG
    return k


def test_gyro_lost(rocking):
    """PLATFORM_RATES gone: held max_hold_cycles (3), GYRO_LOST latched on the 4th."""
    run = _run(rocking, {"kind": "sensor_lost", "target": "platform_gyro", "start_s": 1.0})
    assert _fell_back(run, FaultBits2.GYRO_LOST, K_FAULT + 3, K_FAULT + 3) == K_FAULT + 3


def test_gyro_saturated_without_its_flag(rocking):
    """One axis pinned at the frame's range (the FOG's 375 deg/s is beyond the frame's
    1.638 rad/s): caught on the first such frame, its flag never set."""
    run = _run(rocking, {"kind": "sensor_saturated", "target": "platform_gyro",
                         "start_s": 1.0, "component": 1})
    assert _fell_back(run, FaultBits2.GYRO_SATURATED, K_FAULT, K_FAULT) == K_FAULT


def test_gyro_stuck(rocking):
    """The gyro's output frozen at its last value: bit-identical deltas. The platform held
    still shows nothing at first; the loop drives the platform against the stuck rate until
    the encoders and the case IMU say it turned beyond the gate (2 windows in a row)."""
    run = _run(rocking, {"kind": "sensor_stuck", "target": "platform_gyro", "start_s": 1.0})
    k = _fell_back(run, FaultBits2.GYRO_STUCK, K_FAULT + WINDOW_CYCLES, K_FAULT + 60)
    assert k == K_FAULT + 38  # as measured


def test_gyro_noisy(rocking):
    """The ARW ten times the tactical FOG's: the noise check's batch of 5 windows of 0.1 s
    that holds the noise trips (not before the first whole noisy window)."""
    run = _run(rocking, {"kind": "sensor_noisy", "target": "platform_gyro",
                         "start_s": 1.0, "factor": 10.0})
    batch = NOISE_WINDOW_CYCLES * NOISE_WINDOWS
    k = _fell_back(run, FaultBits2.GYRO_NOISY, K_FAULT + NOISE_WINDOW_CYCLES,
                   K_FAULT + 2 * batch + NOISE_WINDOW_CYCLES)
    assert k == K_FAULT + 504  # as measured


def test_case_imu_lost_in_the_indirect_mode_is_the_relative_hold(rocking):
    """Indirect source (the gyro unused), CASE_RATES gone: after the case IMU's timeout
    (10 cycles) CASE_IMU_LOST, the relative law holds the gimbal angles (ENCODERS)."""
    run = _run(rocking, {"kind": "sensor_lost", "target": "case_imu", "start_s": 1.0},
               seconds=1.5, source="indirect")
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    k = _first(status2, FaultBits2.CASE_IMU_LOST)
    # the last sample before the fault answered cycle 998 (CASE_RATES: even cycles); the
    # timeout: a sample more than 10 cycles old
    assert k == K_FAULT - 2 + 11
    assert all(s.source is StabSource.ENCODERS for kk, s in status2 if kk >= k)


@pytest.mark.parametrize(("message", "bit", "other"), [
    ("PLATFORM_RATES", WarningBits2.GYRO_REJECTED, WarningBits2.CASE_IMU_REJECTED),
    ("CASE_RATES", WarningBits2.CASE_IMU_REJECTED, WarningBits2.GYRO_REJECTED),
])
def test_a_rejected_gyro_or_case_imu_frame_is_warned_in_ctrl_status2(rocking, message, bit,
                                                                      other):
    """Corrupted frames of the platform gyro / the case IMU (a payload byte flipped: the
    E2E CRC fails) over [1.0, 1.05) s: GYRO_REJECTED / CASE_IMU_REJECTED, the DBC's
    WarningBits2 bits 0 / 2, in the CTRL_STATUS2 frames of that spell (within one status
    period after it) and in none before it; the other sensor's bit never."""
    fault = {"kind": "corrupt", "target": message, "start_s": 1.0, "byte": 3, "xor": 0x10}
    sc = dataclasses.replace(rocking, duration_s=1.4)
    plan = plan_from_table({"fault": [dict(fault, duration_s=0.05)]})
    run = run_hil(sc, Design.UDE2, faults=plan, inertial_from_s=0.5)
    assert run.final_state is LifecycleState.ACTIVE
    assert run.controller.rejected.get(f"{message}:CRC", 0) > 10, run.controller.rejected
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    warned = [kk for kk, s in status2 if s.warning_bits2 & bit]
    assert warned and all(K_FAULT <= kk <= K_FAULT + 50 + 100 for kk in warned), warned
    assert not any(s.warning_bits2 & other for _, s in status2)


def test_the_relative_hold_keeps_its_angles_against_the_consoles_pointing(rocking):
    """The relative hold (indirect source, CASE_RATES gone at 1.25 s, the gimbal angles
    several degrees off zero on the rocking case) holds the angles it took, although the
    console goes on sending its POINTING_SETPOINT with every heartbeat (every 100 ms): a
    pointing carries no gimbal angles, and a setpoint of the wrong kind for the mode is
    ignored and warned SETPOINT_KIND_REJECTED, not taken as zero angles (which slewed the
    platform to zero gimbal angles during the hold)."""
    run = _run(rocking, {"kind": "sensor_lost", "target": "case_imu", "start_s": 1.25},
               seconds=2.5, source="indirect")
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    k = _first(status2, FaultBits2.CASE_IMU_LOST)
    assert k is not None and all(s.source is StabSource.ENCODERS for kk, s in status2 if kk > k)
    t = np.asarray(run.trace.t_s)
    angles = np.degrees(np.asarray(run.trace.angle_rad))
    held = angles[int(np.argmin(abs(t - k * 1e-3)))]
    assert max(abs(held)) > 4.0  # a retarget at zero would move the platform that far
    late = angles[t >= 2.2]
    assert np.max(abs(late - held)) < 0.1, (held, late[-1])
    kind = [kk for kk, s in status2 if s.warning_bits2 & WarningBits2.SETPOINT_KIND_REJECTED]
    assert not [kk for kk in kind if 600 <= kk <= k]  # inertial: the pointing is its kind
    assert len([kk for kk in kind if kk > k]) >= 10  # every heartbeat's, in its status frame


@pytest.mark.parametrize(("fault", "bit"), [
    ({"kind": "sensor_lost", "target": "platform_gyro"}, FaultBits2.GYRO_LOST),
    ({"kind": "sensor_saturated", "target": "platform_gyro", "component": 1},
     FaultBits2.GYRO_SATURATED),
], ids=["lost", "saturated"])
def test_a_gyro_failed_from_the_engagement_on_is_a_fallback_warned(rocking, fault, bit):
    """The gyro lost (never answering: the engagement's wait for its first frame runs out
    after max_hold_cycles) or distrusted (saturated from its first frame) from the arm at
    t = 0 on: the direct loop runs indirect, the bit latched, and, as the reaction table
    says of each gyro row, FALLBACK warned: once, in a CTRL_STATUS2 within its period of the
    bit (the loss latches during the engagement's wait for the case filter, and the law runs
    indirect from the wait's end)."""
    run = _run(rocking, dict(fault, start_s=0.0), seconds=0.3)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    k = _first(status2, bit)
    assert k is not None and k <= 1 + 3  # the arm's cycle and max_hold_cycles (3)
    assert all(s.source is StabSource.INDIRECT and s.fault_bits2 & bit
               for kk, s in status2 if kk >= k)
    warned = [kk for kk, s in status2 if s.warning_bits2 & WarningBits2.FALLBACK]
    assert len(warned) == 1 and k <= warned[0] < k + 100, (k, warned)


def test_no_sensor_check_trips_on_a_healthy_run_of_each_gyro(rocking):
    """The tactical FOG and the ADIS16495-class MEMS, 2.5 s of rocking: no sensor bit."""
    for gyro in ("tactical_fog", "adis16495"):
        sc = dataclasses.replace(rocking, duration_s=2.5,
                                 sensors=dataclasses.replace(rocking.sensors, platform_gyro=gyro))
        run = run_hil(sc, Design.UDE2)
        assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
        assert all(s.fault_bits2 == 0 and s.source is StabSource.DIRECT
                   for k, s in status2_samples(run.frames, WireProfile.INERTIAL) if k > 100)


# a turning point of psi's rate in rocking.toml under Design-4 direct (its truth: |psi_dot|
# 7.7e-4 rad/s at 1.584 s): frozen there the encoder's angle and its zero rate agree with
# each other and step by less than the acceleration bound, so no check of the encoders alone
# sees it (on the relative profile the model-based check needs 608 cycles, 38 deg)
K_TURN = 1584


def test_cross_check_catches_an_encoder_frozen_at_rate_zero(rocking, tmp_path):
    """psi's AXIS_FB frozen with rate 0 at a turning point of the rocking: CROSS_CHECK (no
    encoder check), psi blamed and stopped (SS1, the others held), within 10 cycles and
    before 0.5 deg of error (the issue's target)."""
    truth = tmp_path / "t.csv"
    run = _run(rocking, {"kind": "stuck_encoder", "target": "psi", "start_s": K_TURN * T,
                         "rate_rad_s": 0.0}, seconds=1.7, truth_path=truth)
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    k = _first(status2, FaultBits2.CROSS_CHECK)
    assert k is not None and K_TURN < k <= K_TURN + 10
    assert k == K_TURN + 8  # as measured
    first = next(s for kk, s in status2 if kk == k)
    assert first.fault_bits2 == FaultBits2.CROSS_CHECK
    assert first.stop_request == 1 << Axis.PSI  # the blamed axis only; the others hold
    assert ControllerFault(run.fault_bits) & ControllerFault.SENSOR
    assert not ControllerFault(run.fault_bits) & (ControllerFault.FEEDBACK_FROZEN
                                                  | ControllerFault.FEEDBACK_IMPLAUSIBLE)
    rows = np.array(list(csv.reader(truth.open()))[1:], dtype=float)
    psi = dict(zip(np.round(rows[:, 0] / T).astype(int), rows[:, 2], strict=True))
    # the frozen reading is the last before the fault's first frame: psi at K_TURN - 1
    error_deg = math.degrees(abs(psi[k] - psi[K_TURN - 1]))
    assert error_deg < 0.5
    assert error_deg == pytest.approx(0.00582, abs=1e-5)  # as measured


def _case_imu(scenario, case_imu: str, seed: int | None = None, gyro: str | None = None):
    sensors = dataclasses.replace(scenario.sensors, case_imu=case_imu)
    if seed is not None:
        sensors = dataclasses.replace(sensors, case_imu_seed=seed, platform_gyro_seed=seed)
    if gyro is not None:
        sensors = dataclasses.replace(sensors, platform_gyro=gyro)
    return dataclasses.replace(scenario, sensors=sensors)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_indirect_source_on_the_adis16495_case_imu_stays_active(rocking, seed):
    """The indirect source on the ADIS16495 case IMU (tools/inertial_targets.py's indirect
    row with that case IMU: the platform gyro ideal), the whole 10 s of rocking: ACTIVE, no
    fault, no sensor bit, no sample held. Its noise, through the latency prediction, moves
    the gimbals' acceleration from cycle to cycle more than an ideal case IMU's does, and an
    axis' measured sample judged against its carried-forward value of the cycle before was
    rejected (held) and the held one taken for its cycle's encoders: CROSS_CHECK, FAULT
    within 1.8 s on each seed."""
    control = dataclasses.replace(rocking.control, inertial=dataclasses.replace(
        rocking.control.inertial, source="indirect"))
    sc = dataclasses.replace(_case_imu(rocking, "adis16495", seed, gyro="ideal"),
                             control=control)
    run = run_hil(sc, Design.UDE2, inertial_from_s=2.0)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    assert run.controller.held_cycles == 0
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    assert all(s.fault_bits2 == 0 and s.source is StabSource.INDIRECT
               for k, s in status2 if k > 100)


@pytest.mark.parametrize(("source", "gyro", "finding", "after"), [
    ("direct", None, "cross_check", 10), ("indirect", "ideal", "frozen", 9)])
def test_a_frozen_encoder_is_caught_with_the_adis16495_case_imu(rocking, tmp_path, source,
                                                                gyro, finding, after):
    """The frozen psi encoder of the test above with the ADIS16495 case IMU: in the direct
    mode the cross-check catches it (its gate wider by that IMU's random walk: 10 cycles),
    psi blamed and stopped; in the indirect mode the loop closes on that encoder, so its
    torque against the frozen reading trips the model-based frozen check first
    (FEEDBACK_FROZEN, 9 cycles: at psi's reading, its carried value between readings is
    no reading). Either way before 0.5 deg of error (the issue's target)."""
    control = dataclasses.replace(rocking.control, inertial=dataclasses.replace(
        rocking.control.inertial, source=source))
    sc = dataclasses.replace(_case_imu(rocking, "adis16495", gyro=gyro), control=control)
    truth = tmp_path / "t.csv"
    run = _run(sc, {"kind": "stuck_encoder", "target": "psi", "start_s": K_TURN * T,
                    "rate_rad_s": 0.0}, seconds=1.7, truth_path=truth)
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    faults = ControllerFault(run.fault_bits)
    rows = np.array(list(csv.reader(truth.open()))[1:], dtype=float)
    psi = dict(zip(np.round(rows[:, 0] / T).astype(int), rows[:, 2], strict=True))
    error_deg = math.degrees(abs(psi[K_TURN + after] - psi[K_TURN - 1]))
    assert error_deg < 0.5
    if finding == "cross_check":
        k = _first(status2, FaultBits2.CROSS_CHECK)
        assert k == K_TURN + after  # as measured
        first = next(s for kk, s in status2 if kk == k)
        assert first.fault_bits2 == FaultBits2.CROSS_CHECK
        assert first.stop_request == 1 << Axis.PSI
        assert faults & ControllerFault.SENSOR and not faults & ControllerFault.FEEDBACK_FROZEN
    else:
        assert run.controller.fault_cycles[0] == K_TURN + after  # as measured
        assert faults & ControllerFault.FEEDBACK_FROZEN
        assert not faults & ControllerFault.SENSOR


def test_a_cross_check_stop_on_the_moving_vehicle_ends_braked_to_the_case(rocking, tmp_path):
    """The frozen psi encoder of the test above, run on until the stop is complete: psi's
    SS1, the others' hold, then SS1, end with every drive's holding brake applied
    (DRIVE_SAFETY) and the gimbals locked (the truth's angles still within the lock's
    compliance) while the vehicle rocks on: the platform turns with the case instead of
    swinging freely under the disturbance (rocking.toml's [drive_safety]: without it a stop
    is torque off, and the gimbals run off by tens of degrees in the second after)."""
    from controller.enums import BrakeState, SafeState
    from controller.wire.codec import Decoder
    from controller.wire.samples import DriveSafety

    assert rocking.drive_safety is not None  # the vehicle's drives have their brakes
    truth = tmp_path / "t.csv"
    run = _run(rocking, {"kind": "stuck_encoder", "target": "psi", "start_s": K_TURN * T,
                         "rate_rad_s": 0.0}, seconds=3.6, truth_path=truth)
    assert run.final_state is LifecycleState.FAULT
    dec = Decoder(profile=WireProfile.INERTIAL)
    safety = {}
    for msg in run.frames:
        sample = dec.decode_sample(msg)
        if type(sample) is DriveSafety:
            safety[sample.axis] = sample  # each drive's last
    assert set(safety) == set(Axis)
    assert all(s.brake_state is BrakeState.APPLIED and s.safe_state is SafeState.STO_BRAKED
               for s in safety.values()), safety
    rows = np.array(list(csv.reader(truth.open()))[1:], dtype=float)
    locked = rows[rows[:, 0] >= 2.6]  # the stop began at ~1.59 s and ends within 0.71 s
    travel_deg = np.degrees(locked[:, 1:4].max(axis=0) - locked[:, 1:4].min(axis=0))
    assert travel_deg.max() < 0.01, travel_deg  # braked: the gimbals do not move
    case_turn_deg = np.degrees(np.abs(locked[:, 5:8]).max())  # the case still rocks
    assert case_turn_deg > 1.0


@pytest.mark.parametrize("start_ms", [1500, 1550, 1650, 1850, 2000])
def test_a_stop_on_the_moving_vehicle_reaches_standstill_at_any_phase_of_the_rocking(
        rocking, start_ms):
    """psi's feedback lost at five instants over the 1 Hz rocking (those at which the
    0.0015 rad/s window of a still case failed: with the case rocking, the SS1 speed PI
    leaves the axes some 0.01 rad/s, so its brake was commanded only when the phase let
    the rate through the window, and otherwise SS1_TIMEOUT, STO with the brakes closing
    on axes still turning, SAFE_STOP_FAILED). Every drive's SS1 reaches its standstill and
    its brake before p9652: no SS1_TIMEOUT on any DRIVE_SAFETY, no SAFE_STOP_FAILED, the
    stop ends with every drive STO_BRAKED."""
    from controller.enums import BrakeState, SafeState
    from controller.wire.codec import Decoder
    from controller.wire.samples import DriveFault2, DriveSafety

    run = _run(rocking, {"kind": "drop", "target": "AXIS_FB_PSI", "start_s": start_ms * T},
               seconds=(start_ms + 1000) * T)
    assert run.final_state is LifecycleState.FAULT
    assert ControllerFault(run.fault_bits) & ControllerFault.FEEDBACK_TIMEOUT
    dec = Decoder(profile=WireProfile.INERTIAL)
    timeouts, last = [], {}
    for msg in run.frames:
        sample = dec.decode_sample(msg)
        if type(sample) is DriveSafety:
            last[sample.axis] = sample
            if sample.fault_bits2 & DriveFault2.SS1_TIMEOUT:
                timeouts.append((dec.cycle, sample.axis))
    assert timeouts == []
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    assert _first(status2, FaultBits2.SAFE_STOP_FAILED) is None
    assert set(last) == set(Axis)
    assert all(s.safe_state is SafeState.STO_BRAKED and s.brake_state is BrakeState.APPLIED
               for s in last.values()), last


def test_a_standstill_window_within_the_speed_loops_error_on_the_rocking_case_is_refused(
        tmp_path):
    """The window of a still case (0.0015 rad/s) on rocking.toml's vehicle: one line,
    naming the key and the floor (0.0256 rad/s)."""
    from controller.errors import ConfigError
    from controller.spec.scenario import SCENARIO_DIR

    text = (SCENARIO_DIR / "rocking.toml").read_text()
    old = "standstill_rate_rad_s = 0.03 "
    assert old in text
    path = tmp_path / "still-window.toml"
    path.write_text(text.replace(old, "standstill_rate_rad_s = 0.0015 "))
    with pytest.raises(ConfigError, match=r"standstill_rate_rad_s must exceed .*0\.0256"):
        load_scenario(path)


# --------------------------------------------------------------------------- the pure check


def _figures(gyro="tactical_fog"):
    return CheckFigures.of(gyro, None, T, 2, 0.0)


def _exact(cycles, rate_case=(0.3, -0.2, 0.1)):
    """Exact sensors (the ideal presets): the case turning and rocking, the gimbal angles a
    slow sinusoid (up to 1.3 rad/s). Per cycle k: (k, the encoders' angles, the gyro's
    true increment of the platform (P = C G(q)), the case IMU's delta every 2 cycles or
    None)."""
    def case_at(t):  # a turn plus a rocking: an ideal case IMU never repeats itself
        return kin.from_rotation_vector(tuple(w * t + 0.05 * math.sin(5 * t + j)
                                              for j, w in enumerate(rate_case)))

    def at(k):
        t = k * T
        q = (0.2 * math.sin(2 * math.pi * t), 0.1 * math.sin(3 * t), -0.15 * math.sin(2 * t))
        return q, kin.platform_attitude(case_at(t), q)

    for k in range(1, cycles):
        (_, p0), (q1, p1) = at(k - 1), at(k)
        delta = kin.to_rotation_vector(kin.multiply(kin.conjugate(p0), p1))
        case = None
        if k % 2 == 0:
            c0, c1 = case_at((k - 2) * T), case_at(k * T)
            case = kin.to_rotation_vector(kin.multiply(kin.conjugate(c0), c1))
        yield k, q1, delta, case


def _feed(cross, cycles, *, rate_case=(0.3, -0.2, 0.1), stuck_from=None, drop_case=()):
    """_exact's sensors into the check: the encoders q, the case IMU's deltas (none in the
    cycles `drop_case`: a lost frame); the gyro repeats its last delta from `stuck_from`.
    Returns the findings (cycle, finding)."""
    found, last = [], None
    for k, q, delta, case in _exact(cycles, rate_case):
        cross.encoders(k, q, (0.0, 0.0, 0.0))
        if stuck_from is not None and k >= stuck_from:
            delta = last
        last = delta
        cross.gyro(k, delta)
        if k in drop_case:
            cross.lost_case()
        elif case is not None:
            cross.case(k, case)
            f = cross.check()
            if f is not None:
                found.append((k, f))
    return found


def test_pure_cross_check_is_quiet_on_consistent_sensors():
    cross = CrossCheck(_figures("ideal"))
    assert _feed(cross, 1200) == []
    assert 0.0 < cross.last_ratio < 0.5  # the margin to the gate (exact sensors, quantized)


def test_pure_cross_check_is_quiet_across_a_lost_case_imu_frame():
    """A lost CASE_RATES restarts the case integral: no window may compare the old
    integral with the new one (that difference is the whole case attitude, not an encoder
    fault), and the check resumes once a window lies inside the new integral."""
    cross = CrossCheck(_figures("ideal"))
    assert _feed(cross, 1200, drop_case=(600,)) == []
    assert 0.0 < cross.last_ratio < 0.5


@pytest.mark.parametrize("axis", list(Axis))
def test_pure_cross_check_blames_the_frozen_encoder(axis):
    """One encoder frozen (the others exact): CROSS_CHECK within two windows and the
    confirmation, that axis blamed."""
    cross = CrossCheck(_figures("ideal"))
    found = []
    orig = cross.encoders

    def encoders(k, angle, rate):
        if k >= 500:
            angle = tuple(held[j] if j == axis else angle[j] for j in range(3))
        else:
            held[:] = angle
        orig(k, angle, rate)

    held = [0.0, 0.0, 0.0]
    cross.encoders = encoders
    found = _feed(cross, 700)
    assert found and found[0][1] is Finding.CROSS_CHECK
    assert 500 < found[0][0] <= 500 + WINDOW_CYCLES + 2 * CONFIRM_WINDOWS
    assert cross.blamed_axis == axis


def _feed_health(health, cycles, held, *, as_fresh):
    """_exact's sensors through the node's SensorHealth, the encoders held in the cycles
    `held` (the node's last good measurement stands in for a missing or rejected one):
    handed on as that cycle's encoders (`as_fresh`) or as none (the node's way). Returns
    the first cycle the cross-check blamed an encoder in, or None."""
    last = None
    for k, q, delta, case in _exact(cycles):
        meas = Measurement(q, (0.0, 0.0, 0.0))
        if k in held:
            meas = last if as_fresh else None
        else:
            last = meas
        health.cycle(k, meas, delta, None if case is None else (k, case))
        if health.feedback_suspect is not None:
            return k
    return None


def test_a_held_measurement_is_not_taken_for_the_encoders_of_its_cycle():
    """Two cycles two apart held (AXIS_FB lost or rejected: the node runs on its last good
    measurement), each at the end of a window: the held angles are a cycle old, off by the
    gimbal's rate times T, which the windows meeting there show as innovations of opposite
    signs beyond the gate; handed to the cross-check as those cycles' encoders they blame an
    encoder (CROSS_CHECK, the indirect source's fault with the ADIS16495 case IMU), held they
    are no encoder sample and no window spans them."""
    held = {600, 602}

    def health():
        return SensorHealth(_figures("ideal"), lambda bit: None, {})

    assert _feed_health(health(), 700, held, as_fresh=True) == 602
    assert _feed_health(health(), 1200, held, as_fresh=False) is None


def test_pure_cross_check_finds_the_stuck_gyro():
    found = _feed(CrossCheck(_figures("ideal")), 700, stuck_from=500)
    assert found and found[0][1] is Finding.STUCK
    assert 500 < found[0][0] <= 500 + WINDOW_CYCLES + 2 * CONFIRM_WINDOWS


def test_saturation_is_the_range_less_one_lsb():
    fig = _figures()
    assert fig.gyro_max_rad == pytest.approx(0.00163835)  # the frame's, below 375 deg/s
    assert fig.saturated((0.0, fig.gyro_max_rad, 0.0))
    assert not fig.saturated((0.0, fig.gyro_max_rad - 2 * fig.gyro_lsb_rad, 0.0))


@pytest.mark.parametrize("kind", ["sensor_stuck", "sensor_saturated"])
def test_case_imu_stuck_or_saturated_in_the_direct_mode_is_distrusted(rocking, kind):
    """The case IMU stuck at its last output, or one axis pinned at its frame's range with
    its flag failing: CASE_IMU_LOST latched (its samples unused), the direct loop goes on
    with the gyro (no stop, no fallback), the platform held as before."""
    run = _run(rocking, {"kind": kind, "target": "case_imu", "start_s": 1.0})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    status2 = status2_samples(run.frames, WireProfile.INERTIAL)
    k = _first(status2, FaultBits2.CASE_IMU_LOST)
    assert k is not None and K_FAULT <= k <= K_FAULT + 2 * WINDOW_CYCLES + 4, k
    assert all(s.source is StabSource.DIRECT and s.fault_bits2 == FaultBits2.CASE_IMU_LOST
               for kk, s in status2 if kk >= k)
    assert run.inertial.peak_deg < FALLBACK_BOUND_DEG


def _bias_plan(target: str, rate_rad_s: float):
    """A sensor_bias on `target` from t = 0 for the whole run (a turn-on bias)."""
    return plan_from_table({"fault": [{"kind": "sensor_bias", "target": target,
                                       "start_s": 0.0, "duration_s": 100.0,
                                       "rate_rad_s": rate_rad_s}]})


def _armed_after_rest(sc, plan, rest_s: float, source: StabSource):
    """The run READY at rest for rest_s, then armed: ACTIVE, no fault, and from the cycle
    after the arm on CTRL_STATUS2 (every 100 ms) shows `source` and no bit."""
    arm_k = int(round(rest_s / T))
    run = run_hil(sc, Design.UDE2, faults=plan, inertial_from_s=rest_s, arm=False,
                  operator_commands={arm_k: (OperatorCommandKind.ARM, int(Design.UDE2))})
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    held = [s for k, s in status2_samples(run.frames, WireProfile.INERTIAL) if k > arm_k + 1]
    assert len(held) > 15  # every 100 ms over the hold
    assert all(s.source is source and s.fault_bits2 == 0 for s in held), held
    return run


@pytest.mark.parametrize(("vehicle_latitude_deg", "latitude_deg", "heading_deg"), [
    (None, None, 0.0), (48.1, None, 0.0), (48.1, 48.1, 180.0)])
def test_a_turn_on_bias_learned_at_rest_is_no_gyro_fault(still_rocking, vehicle_latitude_deg,
                                                         latitude_deg, heading_deg):
    """A tactical gyro whose turn-on bias is 30 deg/h on every axis (sensor_bias from t = 0:
    beyond the preset's figures, whose turn-on bias is zero). READY at rest for 3.5 s, the
    controller averages the bias over 2.5 s (gyro_bias_window_s) and removes it from the
    arm on, and the cross-check takes off the gyro its bias relative to the case IMU,
    learned with it: the gyro stays the direct source through the 2 s hold, no bit latched.
    So with the Earth's rate modelled, whether the controller removes it or not, and on a
    case heading south: the law's average then holds the Earth's rate, or its part
    mis-resolved, that the case IMU sees too (judged less the law's average, the gyro was
    GYRO_NOISY there 0.5 s after the arm).  Scored in the frame it holds, the platform
    stays within the preset's drift budget for that window and hold (3 x sqrt(3) x the 1
    sigma per axis of controller.laws.gyro_bias.drift_budget_rad: 0.0020 deg), where the
    bias alone turns it by 0.029 deg in 2 s (without a latitude the Earth's rate learned as
    bias makes the hold ground-fixed, and the inertial score shows the Earth's turn; the
    raw gyro judged after the rest latched GYRO_NOISY too)."""
    window_s, rest_s, hold_s = 2.5, 3.5, 2.0
    bias_rad_s = math.radians(30.0 / 3600.0)
    sc = still_rocking(window_s, rest_s + hold_s, vehicle_latitude_deg=vehicle_latitude_deg,
                       latitude_deg=latitude_deg, heading_deg=heading_deg)
    run = _armed_after_rest(sc, _bias_plan("platform_gyro", bias_rad_s), rest_s,
                            StabSource.DIRECT)
    fig = GYRO_FIGURES["tactical_fog"]
    budget_rad = drift_budget_rad(hold_s, window_s, math.radians(fig.arw_deg_rt_h) / 60.0,
                                  math.radians(fig.bias_instability_deg_h / 3600.0))
    bound_deg = 3.0 * math.sqrt(3.0) * math.degrees(budget_rad)
    assert bound_deg < 0.1 * math.degrees(math.sqrt(3.0) * bias_rad_s * hold_s)
    if (vehicle_latitude_deg is None) == (latitude_deg is None):  # scored as it holds
        assert run.inertial.peak_deg < bound_deg, (run.inertial.peak_deg, bound_deg)


def test_an_unlearned_turn_on_bias_beyond_the_figures_is_gyro_noisy(still_rocking):
    """The same 30 deg/h turn-on bias, armed at once: nothing learned, the bias is beyond
    what the cross-check allows the gyro (the preset's turn-on bias is zero): GYRO_NOISY
    within 0.6 s, and the loop runs indirect."""
    sc = dataclasses.replace(still_rocking(2.5, 3.0), duration_s=1.0)
    plan = _bias_plan("platform_gyro", math.radians(30.0 / 3600.0))
    at_once = run_hil(sc, Design.UDE2, faults=plan, inertial_from_s=0.5)
    assert at_once.final_state is LifecycleState.ACTIVE and at_once.fault_bits == 0
    status2 = status2_samples(at_once.frames, WireProfile.INERTIAL)
    k = _first(status2, FaultBits2.GYRO_NOISY)
    assert k is not None and k <= 600, k
    assert all(s.source is StabSource.INDIRECT for kk, s in status2 if kk >= k)


def test_a_case_imu_bias_learned_at_rest_holds_the_indirect_source(still_rocking):
    """The case IMU with 30 deg/h of bias on every axis (sensor_bias from t = 0), the
    indirect source (case IMU and encoders), a still case. READY at rest for 3.5 s, the
    controller averages the case IMU's bias too (controller.node.rest_bias) and the law
    removes it from its rates: over the 2 s hold the platform stays within a tenth of the
    bias's turn (0.0029 deg), no bit latched. Armed at once, nothing learned, the attitude
    estimate integrates the bias and the platform turns by it (0.029 deg in 2 s)."""
    window_s, rest_s, hold_s = 2.5, 3.5, 2.0
    bias_rad_s = math.radians(30.0 / 3600.0)
    turn_deg = math.degrees(math.sqrt(3.0) * bias_rad_s * hold_s)
    sc = still_rocking(window_s, rest_s + hold_s)
    sc = dataclasses.replace(sc, control=dataclasses.replace(
        sc.control, inertial=dataclasses.replace(sc.control.inertial, source="indirect")))
    plan = _bias_plan("case_imu", bias_rad_s)
    run = _armed_after_rest(sc, plan, rest_s, StabSource.INDIRECT)
    assert run.inertial.peak_deg < 0.1 * turn_deg, run.inertial
    at_once = run_hil(dataclasses.replace(sc, duration_s=hold_s), Design.UDE2, faults=plan,
                      inertial_from_s=0.0)
    assert at_once.final_state is LifecycleState.ACTIVE and at_once.fault_bits == 0
    assert at_once.inertial.peak_deg > 0.8 * turn_deg, at_once.inertial


def test_clear_faults_trusts_a_sensor_again_while_the_loop_runs(rocking):
    """The reaction table's "until CLEAR_FAULTS" while ACTIVE (a distrusted sensor stops
    nothing, so the loop never reaches FAULT, where CLEAR_FAULTS acted alone): the gyro
    saturated for 50 ms at 1 s latches GYRO_SATURATED and the loop runs indirect; the
    operator's CLEAR_FAULTS at 1.5 s clears the bit and the gyro closes the loop again
    (DIRECT within its return's 50 good frames), no fault, the hold within the fallback's
    bound throughout. Without it the bit stays and the loop stays indirect."""
    sc = dataclasses.replace(rocking, duration_s=2.5)
    plan = plan_from_table({"fault": [{"kind": "sensor_saturated", "target": "platform_gyro",
                                       "start_s": 1.0, "duration_s": 0.05, "component": 1}]})
    k_clear = 1499
    kept = run_hil(sc, Design.UDE2, faults=plan, inertial_from_s=0.5)
    cleared = run_hil(sc, Design.UDE2, faults=plan, inertial_from_s=0.5,
                      operator_commands={k_clear: (OperatorCommandKind.CLEAR_FAULTS, 0)})
    for run in (kept, cleared):
        assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
        assert run.inertial.peak_deg < FALLBACK_BOUND_DEG
        status2 = status2_samples(run.frames, WireProfile.INERTIAL)
        assert _first(status2, FaultBits2.GYRO_SATURATED) == K_FAULT
    late = [s for k, s in status2_samples(kept.frames, WireProfile.INERTIAL) if k > k_clear]
    assert all(s.source is StabSource.INDIRECT and s.fault_bits2 for s in late)
    late = [(k, s) for k, s in status2_samples(cleared.frames, WireProfile.INERTIAL)
            if k > k_clear + 1]
    assert all(s.fault_bits2 == 0 for _, s in late)
    back = next(k for k, s in late if s.source is StabSource.DIRECT)
    assert back <= k_clear + 200, back  # CTRL_STATUS2 every 100 ms: within two of them
    assert all(s.source is StabSource.DIRECT for k, s in late if k >= back)
