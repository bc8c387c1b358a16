"""The drives' stop functions (STO, SS1, SBC) and the reaction table, black box on the bus
where it can be: lockstep, the paper's bench preset with the S210 / BFK458-16 drive safety
of configs/drive-safety-s210-bfk458-16.toml, UDE armed, the fault at steady state (k0 =
600). One test per reaction row: the drive's stop engaged (its DRIVE_SAFETY on the bus),
the brake applied t1 after its command, the travel within the row's derived bound.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_safety_found import K_FAULT, Bench, faults, frozen_psi, on_axis

from controller.enums import Axis, BrakeState, SafeState, StopSource
from controller.errors import ConfigError
from controller.laws.model import mass_matrix
from controller.node.reactions import ROWS, Figures, Reaction, bounds, render, row, step_bound
from controller.node.stop_requests import fault_rows, strongest
from controller.node.supervision_config import SupervisionConfig
from controller.resources import package_dir
from controller.spec.drive_safety import DriveSafetySpec, drive_safety_from_dict
from controller.spec.scenario import load_scenario, scenario_from_dict
from controller.tables import read_toml
from controller.wire.codec import Decoder, Rejection
from controller.wire.samples import (
    FAULT2_COMMS,
    ControllerFault,
    DriveFault2,
    DriveSafety,
    FaultBits2,
)
from controller.wire.specs import DRIVE_SAFETY, frame_id
from plant_emulator.plant.emulator_config import EmulatorConfig
from plant_emulator.plant.stop_function import running, select, step

T = 0.001
CONFIG = package_dir("controller.configs") / "drive-safety-s210-bfk458-16.toml"
SPEC = drive_safety_from_dict(tomllib.loads(CONFIG.read_text())["drive_safety"])
STOP = round(0.5 / T)
WATCHDOG_S = EmulatorConfig(period_s=T).command_timeout_s  # the drives' command watchdog


@pytest.fixture(scope="module")
def braked(paper):
    return replace(paper, drive_safety=SPEC)


def safety_frames(b: Bench, axis: Axis) -> list[tuple[float, DriveSafety]]:
    """(time, DRIVE_SAFETY of `axis`) as the controller received them."""
    dec, fid, out = Decoder(), frame_id(DRIVE_SAFETY[axis]), []
    for m in b.rec.frames:
        if m.arbitration_id == fid and m.is_rx:
            r = dec.decode(m)
            if not isinstance(r, Rejection):
                out.append((m.timestamp, r.sample))
    return out


def figures(b: Bench, axis: Axis = Axis.PSI) -> Figures:
    sup = b.supervision
    return Figures(T, sup.controlled_stop_s, sup.max_accel_rad_s2[axis],
                   max(b.scenario.disturbance.acceleration_amplitude_rad_s2()),
                   abs(b.row(K_FAULT).truth_rad[axis] - b.row(K_FAULT - 1).truth_rad[axis]) / T,
                   SPEC, WATCHDOG_S)


def travel_deg(b: Bench, axis: Axis, k1: int | None = None) -> float:
    q0 = b.row(K_FAULT).truth_rad[axis]
    return math.degrees(max(abs(r.truth_rad[axis] - q0) for r in b.rows[K_FAULT:k1]))


# --------------------------------------------------------------------------- the pure core


def test_ss1_brakes_on_the_drives_encoder_then_brake_then_sto():
    """A drive at 0.3 rad/s selects SS1 holding 1 kN.m: the torque holds for the braking
    start (22 ms), the speed PI ramps the rate down, the brake is commanded at standstill
    and applied t1 (57 ms) later, STO at p9652 (0.2 s) with the brake applied."""
    st = select(running(SPEC), SafeState.SS1, StopSource.REQUEST, 0.0, 1000.0)
    inertia, rate, angle = 3700.0, 0.3, 0.0
    torques, cmd = [], None
    for j in range(260):
        t = j * T
        st, motor, brake = step(st, SPEC, t, T, angle, rate, inertia, 60000.0)
        torques.append(motor)
        if cmd is None and st.brake_cmd_s is not None:
            cmd = st.brake_cmd_s
        acc = ((motor or 0.0) + brake) / inertia
        angle += rate * T + acc * T * T / 2
        rate += acc * T
    assert torques[:22] == [1000.0] * 22  # the braking start: the torque at the selection
    assert min(torques[22:80]) < -1000.0  # braking against the motion
    assert cmd is not None and cmd < SPEC.ss1_delay_s - SPEC.brake_engage_s
    assert st.safe is SafeState.STO_BRAKED and st.brake is BrakeState.APPLIED
    assert st.faults2 == DriveFault2(0)
    assert abs(rate) < SPEC.standstill_rate_rad_s
    assert torques[200:] == [0.0] * 60  # STO from p9652 on


def test_a_stop_is_never_de_escalated():
    sto = select(running(SPEC), SafeState.STO, StopSource.REQUEST, 0.0, 0.0)
    assert select(sto, SafeState.SS1, StopSource.COMMAND_LOSS, 0.1, 5.0) is sto


def test_ss1_without_torque_times_out_to_sto_and_the_brake():
    """No torque (a failed power stage): never at standstill; at p9652 SS1_TIMEOUT, STO,
    the brake commanded then and applied t1 later."""
    st = select(running(SPEC), SafeState.SS1, StopSource.REQUEST, 0.0, 0.0)
    rate = 0.05
    for j in range(round((SPEC.ss1_delay_s + SPEC.brake_engage_s) / T) + 2):
        st, _, _ = step(st, SPEC, j * T, T, 0.0, rate, 3700.0, 6e4, power_ok=False)
    assert st.faults2 == DriveFault2.SS1_TIMEOUT
    assert st.safe is SafeState.STO_BRAKED
    assert st.brake_cmd_s == pytest.approx(SPEC.ss1_delay_s)


def test_holding_torque_at_the_load_and_what_it_cannot_hold(paper):
    """88 kN.m at the load (80 N.m x 1100) holds the bench's disturbance (12.25 kN.m) and
    the rocking case's inertial torque plus disturbance (33.3 kN.m on roll, datasheets)."""
    assert SPEC.holding_torque_nm == pytest.approx(88000.0)
    rocking = 6124.1 * math.radians(5.0) * (2 * math.pi) ** 2 + 12250.0
    assert SPEC.holding_torque_nm > rocking > 33000.0


def test_bad_drive_safety_is_one_config_error_line(paper):
    data = read_toml(package_dir("controller.scenarios") / "paper.toml", "scenario")
    data["drive_safety"] = dict(tomllib.loads(CONFIG.read_text())["drive_safety"])
    assert scenario_from_dict(data).drive_safety == SPEC
    data["drive_safety"]["ss1_delay_s"] = 0.05
    with pytest.raises(ConfigError, match=r"^drive_safety\.ss1_delay_s must be at least"):
        scenario_from_dict(data)
    data["drive_safety"]["ss1_delay_s"] = 0.2
    data["drive_safety"]["brake_engage_ms"] = 57
    with pytest.raises(ConfigError, match="brake_engage_ms"):
        scenario_from_dict(data)
    with pytest.raises(ValueError, match="gear_ratio"):
        replace(SPEC, gear_ratio=0.5)


# --------------------------------------------------------------------------- the table


def test_the_docs_render_the_reaction_table():
    """docs/safety.md shows the table as controller.node.reactions renders it for the
    bench preset with the S210 / BFK458-16 drive safety (psi, from rest; the torque step
    of the heaviest axis at q = 0)."""
    sc = load_scenario("paper")
    sup = SupervisionConfig.bench(sc.control.torque_limit_nm, sc.nominal)
    d = max(sc.disturbance.acceleration_amplitude_rad_s2())
    hold = (1 + sup.model_error_fraction) * max(np.diag(mass_matrix(sc.nominal, (0.0,) * 3))) * d
    fig = Figures(T, sup.controlled_stop_s, sup.max_accel_rad_s2[Axis.PSI], d, 0.0, SPEC,
                  WATCHDOG_S, float(hold), max(sup.torque_limit_nm))
    page = Path(__file__).resolve().parents[1] / "docs" / "safety.md"
    assert render(fig) in page.read_text()


def test_every_fault_bit_has_a_row():
    names = {r.fault.split(" (")[0] for r in ROWS}
    assert {f.name for f in ControllerFault if f.name not in ("SENSOR", "COMMS", "SAFE_STOP")} \
        <= names
    assert {f.name for f in FaultBits2 if not f & FAULT2_COMMS} <= names
    assert all(r.reaction is not None for r in ROWS)
    # the gyro's faults fall back without a stop; an encoder the cross-check blames stops
    gyro = ("GYRO_LOST", "GYRO_STUCK", "GYRO_SATURATED", "GYRO_NOISY", "GYRO_BIT")
    assert all(row(n).reaction is Reaction.INDIRECT for n in gyro)
    assert row("CASE_IMU_LOST").reaction is Reaction.RELATIVE_HOLD
    assert row("CROSS_CHECK").reaction is Reaction.AXIS_SS1_HOLD
    assert strongest(["GYRO_STUCK", "CROSS_CHECK"]) is Reaction.AXIS_SS1_HOLD


def test_commands_or_feedback_compromised_is_one_row():
    """COMMS and each of its FaultBits2 (DUPLICATE_FRAME, MAC_FAILURE, FRESHNESS) select the
    one row: a controlled stop by the controller, then SS1 on every axis."""
    assert row("COMMS").reaction is Reaction.HOLD_ALL_SS1
    assert fault_rows(ControllerFault.COMMS, FaultBits2(0), None, None) == ["COMMS"]
    for bit in (FaultBits2.DUPLICATE_FRAME, FaultBits2.MAC_FAILURE, FaultBits2.FRESHNESS):
        assert fault_rows(ControllerFault.COMMS, bit, None, None) == ["COMMS"]
    both = fault_rows(ControllerFault.COMMS | ControllerFault.FEEDBACK_IMPLAUSIBLE,
                      FaultBits2.DUPLICATE_FRAME, None, None)
    # the duplicated AXIS_FB: its one-axis row without an axis, every axis stops at once
    assert strongest(both) is Reaction.AXIS_SS1_HOLD


def test_a_stop_s_torque_step_is_the_holding_torque_or_the_limit():
    """step_bound: a stop takes off at once the torque that holds its axis (hold_torque_nm);
    where the drive that stops cannot brake (SS1 failed) or does not apply what it is told,
    up to the torque limit; a row that stops nothing has none. Bound carries it."""
    fig = replace(Figures(T, 0.5, 45.7, 2.0, 0.0, SPEC, WATCHDOG_S), hold_torque_nm=8000.0,
                  torque_limit_nm=60000.0)
    assert step_bound(row("FEEDBACK_TIMEOUT (one axis)"), fig) == 8000.0
    assert step_bound(row("INTRUSION (TORQUE_CMD)"), fig) == 8000.0
    assert step_bound(row("SAFE_STOP_FAILED"), fig) == 60000.0
    assert step_bound(row("DRIVE_FAULT (torque)"), fig) == 60000.0
    assert step_bound(row("IMU_TIMEOUT"), fig) is None
    assert step_bound(row("GYRO_LOST"), fig) is None
    assert bounds(row("FEEDBACK_FROZEN"), fig).torque_step_nm == 8000.0
    assert bounds(row("SAFE_STOP_FAILED"), fig).torque_step_nm == 60000.0


def test_a_torque_fault_of_a_drive_is_its_sto_row_on_its_axis():
    """DRIVE_FAULT of the torque variant: its own row (STO + SBC on that axis), ranked above
    the one-axis SS1 rows and below the every-axis ones; without the variant the plain
    DRIVE_FAULT row (SS1)."""
    assert fault_rows(ControllerFault.DRIVE_FAULT, FaultBits2(0), Axis.PSI, "torque") == \
        ["DRIVE_FAULT (torque)"]
    assert fault_rows(ControllerFault.DRIVE_FAULT, FaultBits2(0), Axis.PSI, None) == \
        ["DRIVE_FAULT"]
    assert strongest(["FEEDBACK_FROZEN", "DRIVE_FAULT (torque)"]) is Reaction.AXIS_STO_HOLD
    assert strongest(["DRIVE_FAULT (torque)", "TRAVEL_LIMIT"]) is Reaction.SS1_ALL


def test_a_frame_asks_sto_of_the_sto_axes_first_then_every_axis():
    """StopRequests.frame: SS1 only, the stopped axes without StopImmediate; STO on psi
    alone, psi with StopImmediate; SS1 asked of the others too, psi's STO frames go on until
    IMMEDIATE_FRAMES of them have gone out since its request, then every axis without
    StopImmediate (psi's drive keeps the STO it latched); `sent` names the axes a frame
    asked, mask() and last the frame CTRL_STATUS2 mirrors."""
    from controller.node.stop_requests import IMMEDIATE_FRAMES, StopRequests

    ss1 = StopRequests()
    ss1.stop(Axis.PHI)
    assert ss1.frame() == ((True, False, False), False) and ss1.sent == [True, False, False]
    stops = StopRequests()
    stops.stop(Axis.PSI, immediate=True)
    assert stops.mask() == 0 and stops.last == ((False, False, False), False)  # none sent
    assert stops.frame() == ((False, True, False), True)
    assert stops.mask() == 2 and stops.last[1]  # CTRL_STATUS2 mirrors the frame sent
    stops.stop_all()
    frames = [stops.frame() for _ in range(IMMEDIATE_FRAMES + 2)]
    assert frames[:IMMEDIATE_FRAMES - 1] == [((False, True, False), True)] * (IMMEDIATE_FRAMES - 1)
    assert frames[IMMEDIATE_FRAMES - 1:] == [((True, True, True), False)] * 3
    assert stops.sent == [True, True, True] and stops.mask() == 7 and not stops.last[1]
    assert stops.immediate  # psi's STO stays asked
    late = StopRequests()
    late.stop_all()
    assert late.frame() == ((True, True, True), False)
    late.stop(Axis.THETA, immediate=True)  # STO asked after SS1: its frames first again
    assert [late.frame() for _ in range(IMMEDIATE_FRAMES)] == \
        [((False, False, True), True)] * IMMEDIATE_FRAMES
    assert late.frame() == ((True, True, True), False)
    # CTRL_STATUS2's STOP_REQUESTED counts the axes a frame asked first: three here, once
    # (the mirror mask went 7 -> 4 -> 7 and gained no stop request the second time)
    assert late.sent_count == 3 and late.mask() == 7
    every = StopRequests()
    every.stop_all(immediate=True)
    assert [every.frame() for _ in range(IMMEDIATE_FRAMES + 1)] == \
        [((True, True, True), True)] * (IMMEDIATE_FRAMES + 1)
    every.clear()
    assert every.frame() == ((False, False, False), False) and every.sent == [False] * 3
    assert every.sent_count == 3  # never cleared: a cleared request is still warned
    assert every.mask() == 0 and not every.immediate


# --------------------------------------------------------------------------- on the bus


def _assert_braked(b: Bench, axis: Axis, source: StopSource) -> None:
    """`axis`'s DRIVE_SAFETY on the bus: SS1 from `source`, then STO_BRAKED with the
    brake APPLIED; the brake applied t1 or more after the SS1 began."""
    frames = safety_frames(b, axis)
    ss1 = next(t for t, s in frames if s.safe_state is SafeState.SS1)
    braked_t = next(t for t, s in frames if s.brake_state is BrakeState.APPLIED)
    assert any(s.stop_source is source for _, s in frames if s.safe_state is SafeState.SS1)
    assert braked_t - ss1 >= SPEC.ss1_braking_start_s + SPEC.brake_engage_s - 1e-9
    assert frames[-1][1].safe_state is SafeState.STO_BRAKED
    assert frames[-1][1].brake_state is BrakeState.APPLIED


def test_row_feedback_frozen_on_one_axis(braked):
    """Stuck psi encoder: FEEDBACK_FROZEN, psi's drive SS1 (REQUEST) within 3 cycles, its
    brake applied; phi and theta hold, then SS1; travel within 1 deg and the row's bound."""
    b = Bench(braked, rx=on_axis(Axis.PSI, K_FAULT, None, frozen_psi()))
    b.run(K_FAULT + STOP + 400)
    k = b.first_fault(K_FAULT)
    assert b.row(k).faults == ControllerFault.FEEDBACK_FROZEN and k - K_FAULT <= 10
    psi = [t for t, s in safety_frames(b, Axis.PSI) if s.safe_state is SafeState.SS1]
    assert psi and psi[0] <= (k + 3) * T
    phi = [t for t, s in safety_frames(b, Axis.PHI) if s.safe_state is SafeState.SS1]
    assert phi[0] == pytest.approx((k + STOP + 1) * T)
    for axis in Axis:
        _assert_braked(b, axis, StopSource.REQUEST)
    bound = bounds(row("FEEDBACK_FROZEN"), figures(b))
    worst = max(travel_deg(b, a) for a in Axis)
    assert worst < min(1.0, math.degrees(bound.travel_rad))


def test_row_feedback_lost_on_one_axis_and_its_brake_fails(braked):
    """psi's feedback lost and its brake does not engage: BRAKE on psi's DRIVE_SAFETY after
    brake_monitor_s, the drive keeps psi at standstill on its speed loop (no STO), the
    controller latches BRAKE_FAULT (SS1 on every axis)."""
    at = f"start_s={K_FAULT * T},duration_s=10"
    b = Bench(braked, faults=faults(f"drop,target=AXIS_FB_PSI,{at}", f"brake_fail,target=psi,{at}"))
    b.run(K_FAULT + 400)
    psi = safety_frames(b, Axis.PSI)
    fault = [s for _, s in psi if s.brake_state is BrakeState.FAULT]
    assert fault and fault[0].fault_bits2 & DriveFault2.BRAKE
    assert psi[-1][1].safe_state is SafeState.SS1  # no STO: it would drop the axis
    assert b.node.lifecycle.faults2 & FaultBits2.BRAKE_FAULT
    assert b.node.lifecycle.stops.all_stopped
    assert travel_deg(b, Axis.PSI) < 1.0


def test_row_ss1_past_its_time_limit(braked):
    """psi's feedback lost and its power stage applies no torque: the drive's SS1 never
    reaches standstill, SS1_TIMEOUT at p9652, STO and the brake; the controller latches
    SAFE_STOP_FAILED and asks STO + brakes of every axis (StopImmediate). The travel is
    the row's: a coast of p9652 + t1 under the disturbance, within its derived bound."""
    at = f"start_s={K_FAULT * T},duration_s=10"
    b = Bench(braked, faults=faults(f"drop,target=AXIS_FB_PSI,{at}", f"power_loss,target=psi,{at}"))
    b.run(K_FAULT + 600)
    psi = safety_frames(b, Axis.PSI)
    assert any(s.fault_bits2 & DriveFault2.SS1_TIMEOUT for _, s in psi)
    assert psi[-1][1].safe_state is SafeState.STO_BRAKED
    assert b.node.lifecycle.faults2 & FaultBits2.SAFE_STOP_FAILED
    assert b.node.lifecycle.stops.immediate
    # every axis at once: the first frame asking STO asks it of all three, long before the
    # others' hold would end, and phi's and theta's drives go to STO on it
    frames = [t for t in b.torque_frames() if t.cycle >= K_FAULT]
    first = next(t for t in frames if t.stop_immediate)
    assert first.stop_request == (True, True, True), first
    assert first.cycle < K_FAULT + STOP // 2, first.cycle  # the hold: STOP cycles
    for axis in (Axis.PHI, Axis.THETA):
        sto = [t for t, d in safety_frames(b, axis)
               if d.safe_state in (SafeState.STO, SafeState.STO_BRAKED)]
        assert sto and min(sto) < (first.cycle + 10) * T, (axis, sto[:1], first.cycle)
    fig = figures(b)
    coast = SPEC.ss1_delay_s + SPEC.brake_engage_s + 0.01
    bound = fig.disturbance_rad_s2 * 1.5 * coast ** 2 / 2  # the true plant's psi: +10 %
    assert travel_deg(b, Axis.PSI) < math.degrees(bound)


def test_row_a_drive_that_applies_no_torque_goes_to_sto_and_its_brake_at_once(braked):
    """psi's power stage applies no torque (it stays ENABLED, no bit): the innovation gate
    finds psi moving as without its torque, DRIVE_FAULT on its torque row; TORQUE_CMD asks
    psi alone STO (StopReqPsi + StopImmediate), its DRIVE_SAFETY says STO (REQUEST) the next
    cycle and STO_BRAKED once the brake is in (SBC reaction + t1), no SS1 and no
    SS1_TIMEOUT; phi and theta run on through the hold and then SS1 (every frame after the
    hold asks them, without StopImmediate). psi travels less than 1 deg (SS1 from the same
    detection: 4.4 deg, coasting to the SS1 timeout)."""
    at = f"start_s={K_FAULT * T},duration_s=10"
    b = Bench(braked, faults=faults(f"power_loss,target=psi,{at}"))
    b.run(K_FAULT + STOP + 200)
    k = b.first_fault(K_FAULT)
    assert b.row(k).faults == ControllerFault.DRIVE_FAULT and k - K_FAULT <= 50
    assert row("DRIVE_FAULT (torque)").reaction is Reaction.AXIS_STO_HOLD
    psi = safety_frames(b, Axis.PSI)
    sto = next(t for t, s in psi if s.safe_state is not SafeState.RUN)
    assert sto == pytest.approx((k + 1) * T)
    assert all(s.safe_state is not SafeState.SS1 for _, s in psi)
    assert not any(s.fault_bits2 & DriveFault2.SS1_TIMEOUT for _, s in psi)
    assert all(s.stop_source is StopSource.REQUEST for _, s in psi if s.safe_state is not
               SafeState.RUN)
    braked_t = next(t for t, s in psi if s.safe_state is SafeState.STO_BRAKED)
    assert braked_t <= sto + SPEC.sbc_reaction_s + SPEC.brake_engage_s + 2 * T
    for axis in (Axis.PHI, Axis.THETA):
        first = next(t for t, s in safety_frames(b, axis) if s.safe_state is SafeState.SS1)
        assert first == pytest.approx((k + STOP + 1) * T)
    frames = b.torque_frames()
    asked = [f for f in frames if any(f.stop_request)]
    assert asked[0].stop_request == (False, True, False) and asked[0].stop_immediate
    late = [f for f in asked if f.cycle > k + STOP]
    assert late and all(f.stop_request == (True, True, True) and not f.stop_immediate
                        for f in late)
    assert not b.node.lifecycle.faults2 & FaultBits2.SAFE_STOP_FAILED
    assert travel_deg(b, Axis.PSI) < 1.0


def test_row_compromised_commands_drives_ss1_on_their_own(braked):
    """A forged TORQUE_CMD (the drives see two commands for one cycle): every drive runs
    SS1 on its own encoder (COMPROMISED_COMMAND) and ignores torque commands until the
    controller clears the stop; the forged torque is never applied."""
    at = f"start_s={K_FAULT * T},duration_s=10"
    b = Bench(braked, faults=faults(f"forge,target=TORQUE_CMD,{at},signal=TorquePsi,value=60000"))
    b.run(K_FAULT + 400)
    for axis in Axis:
        _assert_braked(b, axis, StopSource.COMPROMISED_COMMAND)
    assert all(abs(r.applied_nm[Axis.PSI]) < 20000.0 for r in b.rows[K_FAULT:])
    assert max(travel_deg(b, a) for a in Axis) < 1.0
    assert row("INTRUSION (TORQUE_CMD)").reaction is Reaction.DRIVES_SS1


def test_row_commands_lost_drives_ss1_on_the_watchdog(braked):
    """The controller dies: the drives' watchdog (node clock, lockstep virtual time) runs
    SS1 (COMMAND_LOSS), the brakes hold the platform."""
    b = Bench(braked)
    try:
        b.node.run(K_FAULT)  # the controller's last cycle: no shutdown, SYNC stops
        for k in range(K_FAULT, K_FAULT + 400):  # the bench's time runs on
            b.emu.advance_time(k * T)
    finally:
        b.close()
    states = {a: s.safe for a, s in b.emu.drive_bank.stops.states.items()}
    assert all(s is SafeState.SS1 for s in states.values())
    assert all(s.source is StopSource.COMMAND_LOSS for s in b.emu.drive_bank.stops.states.values())


def test_the_stop_frames_are_absent_without_a_fault(braked):
    """A fault-free run with the drive safety: no stop bit, no CTRL_STATUS2, every drive
    RUN with its brake released."""
    b = Bench(braked).run(K_FAULT)
    assert all(t.stop_request == (False, False, False) and not t.stop_immediate
               for t in b.torque_frames())
    assert not any(m.arbitration_id == frame_id("CTRL_STATUS2") for m in b.rec.frames)
    last = {a: safety_frames(b, a)[-1][1] for a in Axis}
    assert all(s.safe_state is SafeState.RUN and s.brake_state is BrakeState.RELEASED
               for s in last.values())


def test_spec_is_validated():
    with pytest.raises(ValueError, match="brake_monitor_s"):
        replace(SPEC, brake_monitor_s=0.05)
    assert DriveSafetySpec.__dataclass_params__.frozen


def test_campaign_rows_score_what_happened(braked):
    """The campaign's scoring on three of its faults: a lost psi feedback (detected after
    the hold, psi's drive engaged the next cycle, the targets met); a 20 ms bus-off
    (detected in its cycle; the controller cannot send, the drives learn of it only from
    their command watchdog: engaged 5 cycles later, within the row's derived 6 cycles,
    command_timeout_s + T); a smooth forged psi feedback (DUPLICATE_FRAME in its first
    cycle, the controller's accepted angle off the truth by the forged first step, far
    below 0.5 deg)."""
    from plant_emulator.bench.safe_stop_campaign import catalogue, run_fault

    faults_by_name = {f.name: f for f in catalogue()}
    lost = run_fault(braked, faults_by_name["feedback lost psi"], after_cycles=800)
    assert (lost.detect_cycles, lost.engaged_cycles) == (3, 1)
    assert lost.verdicts() == (True, True, True) and lost.travel_deg < 0.2
    assert lost.error_deg is None and lost.engaged_bound_cycles is None
    off = run_fault(braked, faults_by_name["CAN bus-off of the controller, 20 ms"],
                    after_cycles=400)
    assert off.detect_cycles == 0 and off.engaged_cycles == 5
    assert off.engaged_bound_cycles == round(WATCHDOG_S / T) + 1
    assert off.verdicts() == (True, True, True)
    assert all(s == "STO_BRAKED/APPLIED" for s in off.safe_states)
    forged = run_fault(braked, faults_by_name["forged AXIS_FB psi, smooth offset 0.2 rad/s"],
                       after_cycles=400)
    assert forged.detect_cycles == 0 and forged.error_deg < 0.05
    assert forged.verdicts() == (True, True, True, True)


def test_the_campaign_judges_the_vehicle_preset_against_its_slew_limit(braked):
    """On the vehicle preset the torque step target is its slew limit's step per cycle
    (60 kN.m in 50 ms: 1.2 kN.m), not the bench's 20 kN.m; an unknown preset is refused."""
    from plant_emulator.bench.safe_stop_campaign import catalogue, run_fault

    fault = next(f for f in catalogue() if f.name == "feedback lost psi")
    vehicle = run_fault(braked, fault, after_cycles=300, preset="vehicle")
    assert vehicle.step_target_nm == pytest.approx(1200.0)
    # the row's derived step: the torque that holds the heaviest axis against the
    # disturbance, (1 + model error) M_ii d (the injection's angles are within 0.1 deg of 0)
    m_ii = max(np.diag(mass_matrix(braked.nominal, (0.0, 0.0, 0.0))))
    d = max(braked.disturbance.acceleration_amplitude_rad_s2())
    assert vehicle.step_bound_nm == pytest.approx(1.2 * m_ii * d, rel=1e-3)
    assert vehicle.verdicts()[2] is (vehicle.torque_step_nm <= vehicle.step_bound_nm)
    assert replace(vehicle, torque_step_nm=vehicle.step_bound_nm * 1.01).verdicts()[2] is False
    assert replace(vehicle, step_bound_nm=0.0).verdicts()[2] is (vehicle.torque_step_nm <= 1200.0)
    with pytest.raises(ValueError, match="preset"):
        run_fault(braked, fault, after_cycles=10, preset="car")


def test_each_campaign_run_gets_its_own_frame_rewrite():
    """A campaign fault's rx makes a new rewrite per run: the frozen encoder of a second run
    (another preset) freezes at its own first angle, not at the one the first run froze at
    (shared, the vehicle run's encoder jumped to the bench run's angle and was caught at
    once)."""
    from controller.wire.codec import Decoder, make_frame
    from controller.wire.samples import AxisFeedback
    from plant_emulator.bench.safe_stop_campaign import K_INJECT, catalogue

    fault = next(f for f in catalogue()
                 if f.name == "encoder frozen at rest psi (rate 0), bus rewrite")

    def angle_out(rewrite, angle_rad: float) -> float:
        sample = AxisFeedback(Axis.PSI, angle_rad, 0.01, K_INJECT, True, True, False)
        msg = make_frame(sample, K_INJECT % 16, 0.0).message
        dec = Decoder(follow_bus=False)
        dec.cycle = K_INJECT
        return dec.decode(rewrite(K_INJECT, msg)[0]).sample.angle_rad

    first, second = fault.rx(), fault.rx()
    assert angle_out(first, 0.1) == pytest.approx(0.1, abs=1e-5)
    assert angle_out(second, -0.2) == pytest.approx(-0.2, abs=1e-5)
    assert angle_out(first, 0.3) == pytest.approx(0.1, abs=1e-5)  # frozen at its own


def test_a_drive_that_still_follows_commands_after_its_stop_request_is_safe_stop_failed():
    """The SAFE_STOP_FAILED row's first detection (controller.node.drive_watch): a drive
    asked to stop (its StopReq in a frame sent) whose AXIS_FB still says enabled and not
    faulted for more than STOP_ACK_CYCLES (3) cycles latches SAFE_STOP_FAILED on its axis,
    once; a drive that leaves RUN within them (or one never asked) latches nothing."""
    from controller.node.drive_watch import STOP_ACK_CYCLES, DriveWatch
    from controller.wire.samples import AxisFeedback

    class Life:  # the lifecycle's part the watch reads and calls
        def __init__(self) -> None:
            self.faults2 = FaultBits2(0)
            self.calls: list[tuple[Axis, FaultBits2]] = []
            self.stops = type("Stops", (), {"sent": [False, True, False]})()

        def fault(self, bits, axis=None, bits2=None) -> None:
            self.calls.append((axis, bits2 or FaultBits2(0)))
            self.faults2 |= bits2

    def feedback(enabled_psi: bool):
        return tuple(AxisFeedback(a, 0.0, 0.0, 0, True, a is not Axis.PSI or enabled_psi,
                                  False) for a in Axis)

    life = Life()
    watch = DriveWatch(life, bus=None)
    for _ in range(STOP_ACK_CYCLES):
        watch.on_feedback(feedback(True))
    assert life.calls == []  # three cycles: a drive follows a request within them
    watch.on_feedback(feedback(True))  # the fourth
    assert life.calls == [(Axis.PSI, FaultBits2.SAFE_STOP_FAILED)]
    for _ in range(5):
        watch.on_feedback(feedback(True))
    assert len(life.calls) == 1  # latched once

    life = Life()
    watch = DriveWatch(life, bus=None)
    for enabled in (True, True, True, False, True, True, True):  # left RUN in time, then
        watch.on_feedback(feedback(enabled))  # (a new count: three cycles again)
    assert life.calls == []
