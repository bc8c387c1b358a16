"""Issue 17, "Found" 1-5 and 9: the faults that ran away, each caught, black box on a
lockstep virtual bus (UDE armed by the authenticated bench operator, the fault injected at
steady state through the proxy of tests/test_safety_found.py); and the model-based checks
never trip on the paper's bench scenario nor on the moving-vehicle scenario (Table 1 does
not move: tools/regen_golden.py --check)."""

from __future__ import annotations

from dataclasses import replace

import pytest
from test_safety_found import (
    DEG,
    HOLD,
    K_FAULT,
    Bench,
    Cmd,
    State,
    T,
    faults,
    feedback_frame,
    feedback_of,
    frozen_psi,
    on_axis,
)

from controller.enums import Axis, Design
from controller.laws.model import ZERO3, mass_matrix
from controller.node.innovation import InnovationGate, gate_limits
from controller.node.supervision_config import SupervisionConfig
from controller.spec.scenario import load_scenario
from controller.wire.samples import ControllerFault, FaultBits2
from plant_emulator.bench.harness import run_hil

F = ControllerFault
PSI = Axis.PSI


def bench_cfg(paper, **changes) -> SupervisionConfig:
    return replace(SupervisionConfig.bench(paper.control.torque_limit_nm, paper.nominal), **changes)


# --------------------------------------------------------------------------- Found 1: duplicates


def forged_first(offset_rad: float):
    """A forged AXIS_FB_PSI with the genuine frame's alive counter, a valid CRC and psi
    offset by `offset_rad`, sent just before the genuine one (a second sender on the bus)."""

    def fn(bench, k, msg):
        f = feedback_of(msg, k)
        return [feedback_frame(msg, k, angle_rad=f.angle_rad + offset_rad), msg]

    return fn


def test_a_second_frame_with_one_counter_and_other_content_latches_duplicate_frame(paper):
    """The issue: a forged AXIS_FB_PSI with a valid CRC and a smooth offset steered psi to
    -113 deg, two frames of one ID and counter were only a warning. Now the genuine frame,
    second with the same counter and other content, latches DUPLICATE_FRAME (FaultBits2) in
    the cycle of the first forged frame, and FEEDBACK_IMPLAUSIBLE (which frame is the
    encoder's is unknown: no feedback to hold a controlled stop with): FAULT, torque off,
    COMMS on CTRL_STATUS."""
    b = Bench(paper, rx=on_axis(PSI, K_FAULT, K_FAULT + 50, forged_first(1e-5)))
    b.run(K_FAULT + 60)
    assert b.first_fault(K_FAULT) == K_FAULT
    r = b.row(K_FAULT)
    bits = F.COMMS | F.FEEDBACK_IMPLAUSIBLE
    assert r.state is State.FAULT and r.faults == bits and r.torque_nm == ZERO3
    assert b.node.lifecycle.faults2 == FaultBits2.DUPLICATE_FRAME
    status = b.first_status_with(F.COMMS, K_FAULT)
    assert status.cycle_count == K_FAULT and status.fault_bits == int(bits)
    assert b.node.counts["duplicate_frames"] == 50
    # the forged content never acted: detected before its cycle's law ran
    moved = b.row(K_FAULT).truth_rad[PSI] - b.row(K_FAULT - 1).truth_rad[PSI]
    assert abs(moved) < 0.01 * DEG


def test_an_identical_copy_is_counted_not_latched(paper):
    """The same frame twice in its cycle (a bus that delivers a copy): counted in
    duplicate_frames, no fault."""
    b = Bench(paper, rx=on_axis(PSI, K_FAULT, K_FAULT + 20, lambda bench, k, msg: [msg, msg]))
    b.run(K_FAULT + 30)
    assert b.first_fault(0) is None and b.rows[-1].state is State.ACTIVE
    assert b.node.counts["duplicate_frames"] == 20
    assert b.node.stats.rejected["AXIS_FB_PSI:COUNTER_REPEATED"] == 20


def test_the_same_counter_in_a_later_cycle_is_stale_not_a_duplicate(paper):
    """The last frame again in the next cycles (fault plan 'stale'): a repeated counter of
    another cycle, rejected and held (FEEDBACK_TIMEOUT after the hold), not DUPLICATE_FRAME."""
    plan = faults(f"stale,target=AXIS_FB_PSI,start_s={K_FAULT * T},duration_s=0.02")
    b = Bench(paper, faults=plan)
    b.run(K_FAULT + 30)
    assert b.row(K_FAULT + HOLD).faults == F.FEEDBACK_TIMEOUT
    assert b.node.lifecycle.faults2 == FaultBits2(0) and b.node.counts["duplicate_frames"] == 0


# --------------------------------------------------------------------------- Found 2, 4: frozen


def test_frozen_at_rest_then_a_genuine_setpoint_is_caught_in_the_next_cycle(paper):
    """The issue: psi's encoder frozen at rest (angle stuck, rate 0), then a genuine 0.2 rad
    setpoint: 111 cycles at 60 kN.m (40.7 deg). The full torque's model acceleration on psi
    (60 kN.m / M_psi = 17.9 rad/s^2) is beyond what the disturbance allowance and the model
    error can cancel ((1 - 0.2) 17.9 - 10 = 4.3 rad/s^2): the frozen reading cannot be true
    once that has moved the axis 2 LSB, FEEDBACK_FROZEN one cycle after the torque."""
    b = Bench(paper, rx=on_axis(PSI, K_FAULT, None, frozen_psi(rate_rad_s=0.0)))
    b.schedule(K_FAULT + 19, lambda b: b.send(Cmd.HEARTBEAT, setpoint=(0.0, 0.2, 0.0)))
    b.recover(K_FAULT + 40)  # CLEAR_FAULTS, ARM 10 cycles later: the encoder still frozen
    b.run(K_FAULT + 100)
    k_torque = K_FAULT + 20  # the setpoint acts in the cycle after the frame
    assert b.row(k_torque).torque_nm[PSI] == max(b.supervision.torque_limit_nm)
    assert b.first_fault(K_FAULT) == k_torque + 1
    assert b.row(k_torque + 1).faults == F.FEEDBACK_FROZEN
    moved = b.row(k_torque + 1).truth_rad[PSI] - b.row(K_FAULT).truth_rad[PSI]
    assert abs(moved) < 0.05 * DEG
    # re-arming is refused while psi's encoder is still frozen: READY at zero torque
    assert b.node.arm_blocker() == "an encoder is frozen"
    assert all(b.row(k).state is State.READY for k in range(K_FAULT + 41, K_FAULT + 100))
    assert all(b.row(k).torque_nm == ZERO3 for k in range(k_torque + 1, K_FAULT + 100))


def test_rearm_is_allowed_once_the_encoder_reads_again(paper):
    """The encoder frozen for 40 cycles with the setpoint step (tripped), then live again:
    the first changed sample clears the suspicion; CLEAR_FAULTS and ARM are accepted."""
    b = Bench(paper, rx=on_axis(PSI, K_FAULT, K_FAULT + 40, frozen_psi(rate_rad_s=0.0)))
    b.schedule(K_FAULT + 19, lambda b: b.send(Cmd.HEARTBEAT, setpoint=(0.0, 0.2, 0.0)))
    b.recover(K_FAULT + 60)
    b.run(K_FAULT + 100)
    assert b.row(K_FAULT + 21).faults == F.FEEDBACK_FROZEN
    assert b.node.feedback.frozen_axes == set()
    assert b.row(K_FAULT + 71).state is State.ACTIVE and b.rows[-1].faults == F(0)


def test_the_model_based_frozen_check_trips_where_the_model_says(paper):
    """The module's rule on its own: a repeated sample at rest with torque T on psi trips
    when the acceleration no admissible disturbance cancels, e = (1 - f) |T| / M_psi - d,
    integrated twice, reaches 2 angle LSB: n cycles with e (n T)^2 / 2 > 2 LSB (or e n T >
    2 rate LSB), n >= 1. Below the allowance it never trips: the check's stated limit."""
    cfg = bench_cfg(paper)
    m_psi = mass_matrix(paper.nominal, ZERO3)[1, 1]
    gate = InnovationGate(gate_limits(cfg), paper.nominal, T)
    angle, rate = ZERO3, ZERO3
    torque = 50_000.0
    excess = (1 - cfg.model_error_fraction) * torque / m_psi - cfg.disturbance_rad_s2[1]
    assert excess > 0
    n = 1
    v = x = 0.0
    while True:
        v += excess * T
        x += v * T
        if x > 2 * cfg.angle_lsb_rad or v > 2 * cfg.rate_lsb_rad_s:
            break
        n += 1
    assert not gate.judge(0, angle, rate, (0.0, torque, 0.0)).frozen  # the first sample
    trips = [gate.judge(k, angle, rate, (0.0, torque, 0.0)).frozen for k in range(1, 40)]
    assert trips.index(True) + 1 == n
    # a torque the allowance can balance: (1 - f) |T| / M <= d never trips
    quiet = InnovationGate(gate_limits(cfg), paper.nominal, T)
    balanced = cfg.disturbance_rad_s2[1] * m_psi / (1 - cfg.model_error_fraction) * 0.99
    assert not any(quiet.judge(k, angle, rate, (0.0, balanced, 0.0)).frozen for k in range(2000))


def test_a_negative_torque_trips_the_frozen_check_as_a_positive_one(paper):
    cfg = bench_cfg(paper)
    trips = {}
    for sign in (1.0, -1.0):
        gate = InnovationGate(gate_limits(cfg), paper.nominal, T)
        cycles = [gate.judge(k, ZERO3, ZERO3, (0.0, sign * 50_000.0, 0.0)).frozen
                  for k in range(30)]
        trips[sign] = cycles.index(True)
    assert trips[1.0] == trips[-1.0] < 10


# --------------------------------------------------------------------------- Found 3: no torque


def silent_psi_drive(bench):
    """psi's drive stops applying torque (it says so in AppliedTorque: 0) but stays
    ENABLED without a fault bit: what the issue's black-box campaign injected."""
    bank = bench.emu.drive_bank
    limited = bank.limited

    def without_psi(target):
        t = limited(target)
        return (t[0], 0.0, t[2])

    bank.limited = without_psi


def test_a_drive_that_silently_applies_no_torque_is_a_drive_fault(paper):
    """The issue: never detected, 36.7 deg in 2 s. DRIVE_STATUS (every 100 ms) says
    AppliedTorque 0 while the command is larger than the following-torque window (M_psi x
    the disturbance allowance: 33.6 kN.m) or the per-cycle innovation gate sees the missing
    acceleration first. Here the gate: the loop raises the torque against the drift, and
    once its model acceleration is beyond the allowance the samples fail the gate, each
    inside the gate of the prediction without psi's torque, held max_hold_cycles: DRIVE_FAULT
    (its torque row, not FEEDBACK_IMPLAUSIBLE: the samples are good, the drive is not) in 32
    cycles, 0.04 deg; psi alone is asked STO (its drive cannot brake it), the others hold."""
    b = Bench(paper)
    b.schedule(K_FAULT - 1, silent_psi_drive)
    b.run(K_FAULT + 400)
    k = b.first_fault(K_FAULT)
    assert k is not None and k - K_FAULT <= 50
    assert b.row(k).faults == F.DRIVE_FAULT
    assert b.node.counts["implausible_samples"] >= HOLD + 1  # the held run, and a first one
    stops = b.node.lifecycle.stops
    assert stops.axes == [False, True, False] and stops.sto == [False, True, False]
    moved = abs(b.row(k).truth_rad[PSI] - b.row(K_FAULT).truth_rad[PSI])
    assert moved < 0.1 * DEG, moved / DEG


def test_applied_torque_off_the_commands_latches_drive_fault_at_the_status(paper):
    """The following-torque check alone: a DRIVE_STATUS_PSI whose AppliedTorque is the
    command plus 1.01 windows (forged on the bus, valid CRC): DRIVE_FAULT in the cycle it is
    read; 0.99 windows: nothing."""
    from controller.wire.codec import make_frame
    from controller.wire.samples import DriveStatus
    from controller.wire.specs import DRIVE_STATUS, frame_id

    fid = frame_id(DRIVE_STATUS[PSI])
    seen: list[int] = []

    def run(windows: float) -> Bench:
        def hook(bench, k, msg):
            if msg.arbitration_id != fid or k < K_FAULT:
                return [msg]
            f = feedback_of_status(msg)
            window = bench.supervision.following_torque_nm[PSI]
            applied = bench.node.last_torque_nm[PSI] + windows * window
            seen.append(k)
            return [make_frame(replace(f, applied_torque_nm=applied), msg.data[1] & 0x0F,
                               msg.timestamp).message]

        return Bench(paper, rx=hook).run(K_FAULT + 150)

    def feedback_of_status(msg) -> DriveStatus:
        from controller.wire.codec import Decoder

        return Decoder(follow_bus=False).decode(msg).sample

    bad = run(1.01)
    k_status = seen[0]
    assert bad.first_fault(K_FAULT) == k_status and bad.row(k_status).faults == F.DRIVE_FAULT
    seen.clear()
    good = run(0.99)
    assert seen and good.first_fault(0) is None


# --------------------------------------------------------------------------- Found 5: glitch


@pytest.mark.parametrize("glitch_rad_s", [0.03, 0.04, -0.03])
def test_one_rate_glitch_is_rejected_without_a_torque_step(paper, glitch_rad_s):
    """The issue: one CRC-valid rate glitch of 0.03-0.04 rad/s stepped the torque by 30-40
    kN.m (inside a_max T, so the plain rate-step bound let it through). Against the
    prediction from the applied torque its innovation is beyond the gate (the disturbance
    allowance and the model error over one period, ~0.01-0.02 rad/s): rejected, held, no
    fault, and the torque steps no more than in normal operation."""

    def glitch(bench, k, msg):
        f = feedback_of(msg, k)
        return [feedback_frame(msg, k, rate_rad_s=f.rate_rad_s + glitch_rad_s)]

    b = Bench(paper, rx=on_axis(PSI, K_FAULT, K_FAULT + 1, glitch))
    b.run(K_FAULT + 20)
    assert b.node.counts["implausible_samples"] == 1 and b.first_fault(0) is None
    normal = max(b.torque_steps(K_FAULT - 50, K_FAULT))
    assert max(b.torque_steps(K_FAULT, K_FAULT + 10)) <= normal


def test_a_glitch_just_inside_the_gate_steps_the_torque_by_less_than_the_slew_target(paper):
    """0.01 rad/s passes the gate (it is inside one period's disturbance allowance): the
    torque step it causes is the loop's answer to a rate error the gate cannot tell from a
    disturbance, and stays below the bench preset's 20 kN.m target."""

    def glitch(bench, k, msg):
        f = feedback_of(msg, k)
        return [feedback_frame(msg, k, rate_rad_s=f.rate_rad_s + 0.01)]

    b = Bench(paper, rx=on_axis(PSI, K_FAULT, K_FAULT + 1, glitch))
    b.run(K_FAULT + 20)
    assert b.first_fault(0) is None
    assert max(b.torque_steps(K_FAULT, K_FAULT + 10)) < 20_000.0


# --------------------------------------------------------------------------- Found 9: CRC


def test_intermittent_crc_failures_escalate(paper):
    """The issue: persistent CRC failures never latched (a good frame in between resets
    the hold). Every other AXIS_FB_PSI corrupted: the crc_failure_limit-th failure within
    crc_window_s latches FEEDBACK_TIMEOUT."""
    corrupt = {"k": 0}

    def every_other(bench, k, msg):
        if (k - K_FAULT) % 2:
            return [msg]
        corrupt["k"] += 1
        data = bytearray(msg.data)
        data[3] ^= 0x10
        return [msg.__class__(arbitration_id=msg.arbitration_id, data=bytes(data),
                              is_extended_id=False, timestamp=msg.timestamp)]

    b = Bench(paper, rx=on_axis(PSI, K_FAULT, K_FAULT + 100, every_other))
    b.run(K_FAULT + 110)
    limit = b.supervision.crc_failure_limit
    k = K_FAULT + 2 * (limit - 1)
    assert b.first_fault(K_FAULT) == k and b.row(k).faults == F.FEEDBACK_TIMEOUT


def test_crc_failures_spread_beyond_the_window_do_not_latch(paper):
    window = round(bench_cfg(paper).crc_window_s / T)
    spacing = window // 2 + 1  # at most 2 failures in any window

    def sparse(bench, k, msg):
        if (k - K_FAULT) % spacing:
            return [msg]
        data = bytearray(msg.data)
        data[3] ^= 0x10
        return [msg.__class__(arbitration_id=msg.arbitration_id, data=bytes(data),
                              is_extended_id=False, timestamp=msg.timestamp)]

    b = Bench(paper, rx=on_axis(PSI, K_FAULT, None, sparse))
    b.run(K_FAULT + 3 * spacing + 5)
    assert b.node.stats.rejected["AXIS_FB_PSI:CRC"] == 4
    assert b.first_fault(0) is None


# --------------------------------------------------------------------------- normal operation


@pytest.mark.parametrize("scenario", ["paper", "rocking-relative"])
@pytest.mark.parametrize("design", list(Design))
def test_the_model_based_checks_never_trip_in_normal_operation(scenario, design):
    """The whole 10 s of the paper's bench scenario (Table 1) and of the moving vehicle:
    no fault, and every model-based check keeps a margin (the largest ratio innovation /
    gate: paper ~0.31, rocking vehicle ~0.54, unmodelled coupling of the case's motion
    being most of it)."""
    run = run_hil(load_scenario(scenario), design)
    assert run.final_state is State.ACTIVE and run.fault_bits == 0
    m = run.margins
    bound = 0.4 if scenario == "paper" else 0.7
    assert 0.0 < m["rate_innovation"] < bound and 0.0 < m["angle_innovation"] < bound
    assert m["following_torque"] < 0.5


# --------------------------------------------------------------------------- Found 6: end stop


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_the_maximum_psi_setpoint_brakes_before_the_end_stop(paper, sign):
    """The issue: the genuine maximum psi setpoint (the 75 deg envelope) on the bench preset
    (no ramp, no slew limit) overshot 85 deg, tripped TRAVEL_LIMIT and coasted to 144 deg.
    The braking bound (controller.node.travel: full torque once the stopping point at the
    assured deceleration reaches the travel limit) slows the move: psi stays inside its
    travel, no fault, and settles on the setpoint."""
    b = Bench(paper)
    setpoint = sign * b.supervision.setpoint_envelope_rad[PSI]
    b.schedule(K_FAULT - 1, lambda b: b.send(Cmd.HEARTBEAT, setpoint=(0.0, setpoint, 0.0)))
    b.run(K_FAULT + 3000)
    limit = b.supervision.travel_limit_rad[PSI]
    assert max(abs(r.truth_rad[PSI]) for r in b.rows) < limit
    assert b.first_fault(0) is None and b.rows[-1].state is State.ACTIVE
    assert b.node.counts["travel_braking_cycles"] > 0
    assert abs(b.rows[-1].truth_rad[PSI] - setpoint) < 0.1 * DEG


def test_braking_bounds_hold_full_torque_only_past_the_braking_curve():
    from controller.node.travel import braking_bounds

    limit, a, t = (3.2, 1.4, 3.2), (0.0, 5.0, 0.0), (100.0, 100.0, 100.0)
    v = 3.0  # stopping distance 0.9 rad at 5 rad/s^2
    inside = braking_bounds((0.0, 1.4 - 0.91, 0.0), (0.0, v, 0.0), limit, a, t, None)
    assert inside == (None, False)
    past = braking_bounds((0.0, 1.4 - 0.89, 0.0), (0.0, v, 0.0), limit, a, t, None)
    assert past == (((-100.0, -100.0, -100.0), (100.0, -100.0, 100.0)), True)
    away = braking_bounds((0.0, 1.39, 0.0), (0.0, -v, 0.0), limit, a, t, None)
    assert away == (None, False)  # moving away from the near limit
    negative = braking_bounds((0.0, -0.51, 0.0), (0.0, -v, 0.0), limit, a, t,
                              ((-50.0, -50.0, -50.0), (50.0, 50.0, 50.0)))
    assert negative == (((-50.0, 100.0, -50.0), (50.0, 100.0, 50.0)), True)
