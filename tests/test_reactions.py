"""Issue 8, the reaction table (/work/wt/notes/reactions.md, for the README): one test per
row, on a lockstep virtual bus (tests/test_safety_found.Bench: controller, emulator and an
authenticated bench operator), asserting what the controller does (state, bits, torque),
what the drives do, what is on the bus, that the operator recovers (authenticated
CLEAR_FAULTS and ARM over the bus), and the time to the safe state in cycles, derived from
the configuration as the code computes it.

Time to the safe state: counted from the first cycle k0 in which the fault acts (k0 is
cycle 1) to the first cycle whose TORQUE_CMD is zero (or, for the drives' own reactions,
the first cycle from which no drive applies torque). Defaults: T = 1 ms,
max_hold_cycles 3, controlled_stop_s 0.5 s, operator_timeout_s 0.5 s, imu_timeout_s
0.05 s, the drives' command_timeout_s 5 periods.
"""

from __future__ import annotations

import math
from dataclasses import replace

import can
import pytest
from test_safety_found import (
    DEG,
    HOLD,
    K_FAULT,
    TORQUE_ID,
    Bench,
    Cmd,
    LateClock,
    State,
    add_offset,
    drop_feedback,
    drop_ids,
    faults,
    feedback_rate,
    frozen_psi,
    moving_vehicle,
    on_axis,
    refuse_sends,
)

from controller.enums import Axis, Design, DriveState, WireProfile
from controller.laws.design import make_law
from controller.laws.model import ZERO3
from controller.node.intrusion import Verdict
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorSender
from controller.node.supervision_config import SupervisionConfig
from controller.wire.codec import Decoded, Rejection, make_frame
from controller.wire.samples import (
    AxisFeedback,
    ControllerFault,
    ControllerStatus2,
    ControllerWarning,
    DriveFault,
    Identity,
    Sync,
    TorqueCommand,
    UdeTelemetry,
    WarningBits2,
)
from controller.wire.secoc import FreshnessCounter, OperatorKey
from controller.wire.specs import CTRL_STATUS2, IDENTITY_DRV_PSI, every_cycles, frame_id
from controller.wire.wire_hash import own_identity, protocol_version, wire_hash
from plant_emulator.bench.operator import bench_key

T = 0.001
F = ControllerFault
W = ControllerWarning
WRONG_KEY = OperatorKey.from_bytes(bytes(range(16)), source="test: not the bench key")


def cycles(seconds: float) -> int:
    return round(seconds / T)


def safe_time(b: Bench, k0: int) -> int:
    """Cycles from k0 (cycle 1) to the first zero TORQUE_CMD at or after k0."""
    k = b.first(lambda r: r.torque_nm == ZERO3, k0)
    assert k is not None, "torque never went to zero"
    return k - k0 + 1


def drives_off_time(b: Bench, k0: int) -> int:
    """Cycles from k0 (cycle 1) to the first cycle no drive applies torque from."""
    k = b.first(
        lambda r: r.applied_nm == ZERO3 or all(d is not DriveState.ENABLED for d in r.drives), k0
    )
    assert k is not None
    return k - k0 + 1


def assert_fault_reaction(b: Bench, k0: int, bits: ControllerFault, time_cycles: int) -> int:
    """FAULT with exactly `bits` latched at k0 + time - 1, torque 0 from there, CTRL_STATUS
    saying so in that cycle, and in every TORQUE_CMD of FAULT from then on SS1 asked of
    every axis (StopReq on all three: zero torque alone would leave a drive with stop
    functions in RUN, its brake released and the platform unheld); returns that cycle."""
    k = k0 + time_cycles - 1
    assert b.first_fault(k0) == k, (b.first_fault(k0), k)
    assert all(b.row(j).state is State.ACTIVE for j in range(k0, k))
    r = b.row(k)
    assert r.state is State.FAULT and r.faults == bits and r.torque_nm == ZERO3
    frames = {t.cycle: t for t in b.torque_frames()}
    assert frames[k - 1].stop_request == (False, False, False)
    held = [j for j in sorted(frames) if j >= k and b.row(j).state is State.FAULT]
    assert held and all(frames[j].stop_request == (True, True, True) for j in held)
    assert safe_time(b, k0) == time_cycles
    status = b.first_status_with(bits, k0)
    assert status is not None and status.cycle_count == k and status.state is State.FAULT
    assert status.fault_bits == int(bits)
    return k


STOP = round(0.5 / T)  # controlled_stop_s of the presets, in cycles


def assert_axis_reaction(b: Bench, k0: int, bits: ControllerFault, time_cycles: int,
                         axis: Axis = Axis.PSI) -> int:
    """The reaction table's one-axis row: `bits` latched at k = k0 + time - 1 (CTRL_STATUS
    says so in that cycle, ACTIVE); from k TORQUE_CMD asks SS1 of `axis` (StopReq) and no
    torque of it, while the other axes hold for the controlled stop; FAULT at k + STOP with
    every axis stopped and zero torque. Returns k."""
    k = k0 + time_cycles - 1
    assert b.first_fault(k0) == k, (b.first_fault(k0), k)
    assert all(b.row(j).state is State.ACTIVE for j in range(k0, k + STOP))
    assert all(b.row(j).torque_nm[axis] == 0.0 for j in range(k, k + STOP))
    others = [a for a in Axis if a is not axis]
    assert all(b.row(j).torque_nm[a] != 0.0 for j in range(k, k + STOP) for a in others)
    asked = tuple(a is axis for a in Axis)
    frames = {t.cycle: t for t in b.torque_frames()}
    assert all(frames[j].stop_request == asked for j in range(k, k + STOP))
    assert frames[k - 1].stop_request == (False, False, False)
    r = b.row(k + STOP)
    assert r.state is State.FAULT and r.faults == bits and r.torque_nm == ZERO3
    assert frames[k + STOP].stop_request == (True, True, True)
    status = b.first_status_with(bits, k0)
    assert status is not None and status.cycle_count == k and status.state is State.ACTIVE
    assert status.fault_bits == int(bits)
    # CTRL_STATUS2: the stop requests in force, and STOP_REQUESTED (WarningBits2 bit6) in
    # exactly the frames whose requests gained an axis since the frame before
    status2 = b._decoded(frame_id(CTRL_STATUS2), ControllerStatus2, rx=False)
    assert any(s.stop_request == 1 << axis for s in status2)
    before = 0
    for s in status2:
        gained = s.stop_request & ~before
        assert bool(s.warning_bits2 & WarningBits2.STOP_REQUESTED) == bool(gained), s
        before = s.stop_request
    return k


def assert_recovered(b: Bench, k_clear: int, gap: int = 10) -> None:
    """The operator's CLEAR_FAULTS at the end of k_clear and ARM gap cycles later (both
    authenticated frames on the bus): READY, then ACTIVE with no fault."""
    assert b.row(k_clear + 1).state is State.READY and b.row(k_clear + 1).faults == F(0)
    assert b.row(k_clear + gap + 1).state is State.ACTIVE
    assert all(r.faults == F(0) for r in b.rows[k_clear + 1 :])
    assert b.rows[-1].state is State.ACTIVE


# --------------------------------------------------------------------------- feedback


def test_reaction_feedback_lost(paper):
    """All AXIS_FB lost from k0: held max_hold_cycles, then FEEDBACK_TIMEOUT, torque off
    (no stop: nothing to stop with). Time max_hold_cycles + 1."""
    b = Bench(paper, rx=drop_feedback(K_FAULT, K_FAULT + 20))
    b.recover(K_FAULT + 30)
    b.run(K_FAULT + 60)
    k = assert_fault_reaction(b, K_FAULT, F.FEEDBACK_TIMEOUT, HOLD + 1)
    assert b.node.stats.held_cycles == HOLD
    assert dict(b.status_warnings())[K_FAULT] & W.SAMPLE_HELD
    assert all(d is DriveState.ENABLED for d in b.row(k).drives)  # drives: zero commands
    assert b.row(k + 1).applied_nm == ZERO3
    assert_recovered(b, K_FAULT + 30)


def test_reaction_feedback_corrupted(paper):
    """AXIS_FB_PSI fails its CRC from k0 (a byte flipped on the wire): each frame rejected
    (FEEDBACK_REJECTED) and held, then FEEDBACK_TIMEOUT at the crc_failure_limit-th CRC
    failure within crc_window_s. Time min(max_hold_cycles + 1, crc_failure_limit)."""
    b = Bench(
        paper,
        faults=faults(
            f"corrupt,target=AXIS_FB_PSI,start_s={K_FAULT * T},duration_s=0.02,byte=3,xor=16"
        ),
    )
    b.recover(K_FAULT + STOP + 30)
    b.run(K_FAULT + STOP + 60)
    crc_time = min(HOLD + 1, b.supervision.crc_failure_limit)
    assert_axis_reaction(b, K_FAULT, F.FEEDBACK_TIMEOUT, crc_time)
    assert b.node.stats.rejected["AXIS_FB_PSI:CRC"] == 20
    assert dict(b.status_warnings())[K_FAULT] & W.FEEDBACK_REJECTED
    assert_recovered(b, K_FAULT + STOP + 30)


def test_reaction_feedback_implausible(paper):
    """psi reads +0.5 rad from k0 on, CRC valid (a jumped encoder): every sample fails
    the angle-step check against the last accepted one, held, then FEEDBACK_IMPLAUSIBLE.
    Time max_hold_cycles + 1."""
    b = Bench(paper, rx=on_axis(Axis.PSI, K_FAULT, K_FAULT + 20, add_offset(0.5)))
    b.recover(K_FAULT + STOP + 30)
    b.run(K_FAULT + STOP + 60)
    assert_axis_reaction(b, K_FAULT, F.FEEDBACK_IMPLAUSIBLE, HOLD + 1)
    # the samples up to the latch; psi is not read while its drive stops it
    assert b.node.counts["implausible_samples"] == HOLD + 1


def test_reaction_feedback_frozen(paper):
    """psi's angle and rate repeat bit for bit from k0 (fresh counters, CRC valid): the
    frozen sample's rate r says the angle must have moved 4 LSB after n cycles,
    n = max(3, first n with |r| n T > 4 LSB); FEEDBACK_FROZEN, torque off. Time n from
    the first repeated sample (frozen_cycles if |r| is 0 and every torque of the run
    exceeded frozen_torque_nm, or the model-based check: see test_safety_found)."""
    b = Bench(paper, rx=on_axis(Axis.PSI, K_FAULT, K_FAULT + 40, frozen_psi()))
    b.recover(K_FAULT + STOP + 50)
    b.run(K_FAULT + STOP + 80)
    rate = feedback_rate(b, K_FAULT)
    n = 3
    while not abs(rate) * n * T > 4 * b.supervision.angle_lsb_rad:
        n += 1
    # sample K_FAULT is the encoder's last true reading, K_FAULT + 1 the first repeat
    assert_axis_reaction(b, K_FAULT + 1, F.FEEDBACK_FROZEN, n)
    assert_recovered(b, K_FAULT + STOP + 50)


@pytest.mark.parametrize("kind", ["replay", "stale"])
def test_reaction_feedback_stale_or_replayed(paper, kind):
    """AXIS_FB_PSI replaced by its frame of 256 cycles before (replay: the 8-bit
    SyncCounter and 4-bit alive counter match, the cycle freshness does not: CRC) or by
    the last frame before the fault (stale: a repeated alive counter, of another cycle: not
    a duplicate): rejected, held, FEEDBACK_TIMEOUT. Time max_hold_cycles + 1, or for CRC
    failures the crc_failure_limit-th of them if sooner."""
    b = Bench(
        paper, faults=faults(f"{kind},target=AXIS_FB_PSI,start_s={K_FAULT * T},duration_s=0.02")
    )
    b.recover(K_FAULT + STOP + 30)
    b.run(K_FAULT + STOP + 60)
    crc_time = min(HOLD + 1, b.supervision.crc_failure_limit)
    time = crc_time if kind == "replay" else HOLD + 1
    assert_axis_reaction(b, K_FAULT, F.FEEDBACK_TIMEOUT, time)
    check = "CRC" if kind == "replay" else "COUNTER_REPEATED"
    assert b.node.stats.rejected[f"AXIS_FB_PSI:{check}"] == 20
    assert_recovered(b, K_FAULT + STOP + 30)


def test_reaction_travel_limit(paper):
    """psi at 80 deg moving at 3 rad/s toward its 85 deg travel limit (armed, braking):
    TRAVEL_LIMIT in the cycle of the first sample beyond it, torque off (a plausibility
    check: no controlled stop). Time 1 (from that sample). Recovery once the axis is back
    inside its travel (here: put back by hand) and the operator clears and arms."""
    sc = replace(paper, initial_angle_rad=(0.0, 80 * DEG, 0.0), initial_rate_rad_s=(0.0, 3.0, 0.0))
    b = Bench(sc, setpoint_rad=(0.0, 1.2, 0.0))
    from plant_emulator.plant.dynamics import PlantState

    b.schedule(200, lambda b: b.emu.set_plant_state(PlantState((0.0, 1.2, 0.0), ZERO3)))
    b.recover(250)
    b.run(300)
    limit = b.supervision.travel_limit_rad[Axis.PSI]
    k0 = b.first(lambda r: abs(r.measured_rad[Axis.PSI]) > limit)
    assert abs(b.row(k0 - 1).measured_rad[Axis.PSI]) <= limit
    assert b.first_fault(0) == k0 and b.row(k0).faults == F.TRAVEL_LIMIT
    assert safe_time(b, k0) == 1
    assert b.first_status_with(F.TRAVEL_LIMIT).cycle_count == k0
    assert_recovered(b, 250)


def test_reaction_following_error(paper):
    """FL, vehicle preset, a plant 11x heavier than the model (the controller's torque
    saturates: the axis cannot follow; a drive that clamps the torque itself reports
    OVER_TORQUE, a DRIVE_FAULT, see test_safety_found) and the setpoint ramps to 30 deg:
    FOLLOWING_ERROR in the first cycle with |effective setpoint - angle| >
    following_error_rad, torque off. Time 1 (from that cycle). Recovery: clear and arm.
    The model-based checks are off here (supervision without a model): with them, a plant
    11x heavier than the model fails the innovation gate first (FEEDBACK_IMPLAUSIBLE,
    tests/test_detect.py)."""
    heavy = replace(paper, inertia_fraction=10.0)
    vehicle = SupervisionConfig.vehicle(paper.control.torque_limit_nm, paper.nominal)
    b = Bench(heavy, design=Design.FL, supervision=replace(vehicle, model=None))
    b.schedule(K_FAULT - 1, lambda b: b.send(Cmd.HEARTBEAT, setpoint=(0.0, 30 * DEG, 0.0)))

    def repair(b):
        b.send(Cmd.HEARTBEAT, setpoint=ZERO3)

    b.schedule(K_FAULT + 900, repair)
    b.recover(K_FAULT + 910)
    b.run(K_FAULT + 1000)
    limit = b.supervision.following_error_rad
    k0 = b.first(
        lambda r: (
            r.setpoint_eff_rad is not None
            and r.state is not State.READY
            and abs(r.setpoint_eff_rad[1] - r.measured_rad[1]) > limit
        ),
        K_FAULT,
    )
    assert b.first_fault(K_FAULT) == k0 and b.row(k0).faults == F.FOLLOWING_ERROR
    assert safe_time(b, k0) == 1
    assert not any(s.fault_bits & DriveFault.OVER_TORQUE for s in b.drive_statuses(Axis.PSI))
    assert_recovered(b, K_FAULT + 910)


def test_reaction_estimator_unhealthy(paper):
    """The UDE is configured with inertias 1/20 of the real ones (a model or
    configuration error): during the armed response its estimate exceeds
    estimator_limit_rad_s2 (what actuator and disturbance together explain):
    ESTIMATOR_UNHEALTHY, torque off. Time 1 (the estimate of that cycle). (No bus fault
    reaches this bit first: an acceleration that large is FEEDBACK_IMPLAUSIBLE, and a
    stuck encoder saturates the anti-windup estimate at -b T_lim, below the limit.)"""
    b = Bench(paper)
    b.node.laws = dict(b.node.laws)
    wrong = make_law(Design.UDE, paper.nominal.scaled(0.05, 1.0), paper.control)
    b.node.laws[Design.UDE] = wrong
    b.node.law_state = wrong.initial_state()
    b.schedule(
        100,
        lambda b: b.node.laws.__setitem__(
            Design.UDE, make_law(Design.UDE, paper.nominal, paper.control)
        ),
    )
    b.recover(110)
    b.run(150)
    k = b.first_fault(0)
    assert k is not None and b.row(k).faults == F.ESTIMATOR_UNHEALTHY
    limit = b.supervision.estimator_limit_rad_s2
    assert all(abs(d) <= lim for d, lim in zip(b.row(k - 1).d_hat, limit, strict=True))
    assert b.node.supervisor.margins["estimator"] > 1.0
    assert b.row(k).torque_nm == ZERO3 and b.row(k).state is State.FAULT
    assert b.first_status_with(F.ESTIMATOR_UNHEALTHY).cycle_count == k
    assert_recovered(b, 110)


class _NanFeedback:
    """The controller's decoder, except that AXIS_FB_PSI of cycle k0 decodes with a NaN
    rate (the wire cannot carry one: this is a corrupted value inside the node)."""

    def __init__(self, inner, bench: Bench, k0: int) -> None:
        object.__setattr__(self, "inner", inner)
        object.__setattr__(self, "bench", bench)
        object.__setattr__(self, "k0", k0)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __setattr__(self, name, value):
        setattr(self.inner, name, value)

    def decode(self, msg):
        r = self.inner.decode(msg)
        if (
            not isinstance(r, Rejection)
            and isinstance(r.sample, AxisFeedback)
            and r.sample.axis is Axis.PSI
            and self.bench.k == self.k0
        ):
            return Decoded(replace(r.sample, rate_rad_s=math.nan), r.timestamp_s, r.counter_gap)
        return r


def test_reaction_nonfinite_input(paper):
    """A NaN in a measurement (or in a law's output): NONFINITE_INPUT in that cycle,
    torque off. Time 1."""
    b = Bench(paper)
    b.node.decoder = _NanFeedback(b.node.decoder, b, K_FAULT)
    b.recover(K_FAULT + 10)
    b.run(K_FAULT + 40)
    assert_fault_reaction(b, K_FAULT, F.NONFINITE_INPUT, 1)
    assert_recovered(b, K_FAULT + 10)


# --------------------------------------------------------------------------- actuation


@pytest.mark.parametrize(
    "kind, drive_state, drive_bits",
    [
        ("drive_disable", DriveState.DISABLED, DriveFault(0)),
        ("encoder_fail", DriveState.FAULT, DriveFault.ENCODER),
    ],
)
def test_reaction_drive_disabled_or_faulted(paper, kind, drive_state, drive_bits):
    """psi's drive loses its enable input, or faults (its encoder fails): the drive takes
    its torque off at once; its AXIS_FB (DriveEnabled 0 / DriveFault 1) answering that
    SYNC makes the controller latch DRIVE_FAULT, torque off, estimator reset. Time 1.
    The drive's latched bits clear when the controller leaves FAULT."""
    b = Bench(paper, faults=faults(f"{kind},target=psi,start_s={K_FAULT * T},duration_s=0.02"))
    b.recover(K_FAULT + STOP + 30)
    b.run(K_FAULT + STOP + 60)
    assert_axis_reaction(b, K_FAULT, F.DRIVE_FAULT, 1)
    assert b.row(K_FAULT).drives[Axis.PSI] is drive_state
    st = [s for s in b.drive_statuses(Axis.PSI) if s.state is drive_state]
    assert st and st[0].fault_bits == drive_bits and st[0].applied_torque_nm == 0.0
    assert_recovered(b, K_FAULT + STOP + 30)


def test_reaction_drive_watchdog_commands_lost(paper):
    """TORQUE_CMD no longer reaches the drives from k0 (the controller alive): the
    drives remove torque command_timeout_s after the last command they had (k0 - 1):
    time command_timeout_s / T from k0; the controller sees DriveFault and latches
    DRIVE_FAULT one cycle later."""
    b = Bench(paper, tx=drop_ids({TORQUE_ID}, K_FAULT, K_FAULT + 20))
    b.recover(K_FAULT + 30)
    b.run(K_FAULT + 60)
    timeout = cycles(b.emu.config.command_timeout_s)
    k_trip = K_FAULT - 1 + timeout
    assert b.first(lambda r: all(d is DriveState.FAULT for d in r.drives), K_FAULT) == k_trip
    assert b.row(k_trip + 1).applied_nm == ZERO3
    assert b.first_fault(K_FAULT) == k_trip + 1 and b.row(k_trip + 1).faults == F.DRIVE_FAULT
    assert all(b.drive_statuses(a)[-2].fault_bits == DriveFault.WATCHDOG for a in Axis)
    assert_recovered(b, K_FAULT + 30)


def test_reaction_drive_watchdog_controller_lost(paper):
    """The controller process dies after cycle k0 - 1 (test_safety_found has the 0.1 ms
    timing): in lockstep the bench clock runs on; the drives take the torque off
    command_timeout_s after the last command, WATCHDOG, DRIVE_STATUS at once. Recovery:
    a restarted controller (INIT, a new authenticated ARM: decisions.md)."""
    b = Bench(paper)
    try:
        b.node.run(K_FAULT)
        b.emu.poll()
        timeout = cycles(b.emu.config.command_timeout_s)
        for k in range(K_FAULT, K_FAULT + timeout + 1):
            b.emu.advance_time(k * T)
            on = any(d.applies_torque for d in b.emu.drives.values())
            assert on is (k < K_FAULT - 1 + timeout), k
        assert all(d.faults == DriveFault.WATCHDOG for d in b.emu.drives.values())
    finally:
        b.close()


# --------------------------------------------------------------------------- timing


def test_reaction_overrun(paper):
    """The controller stalls 4.5 periods (more than max_hold_cycles): OVERRUN latched in
    the first cycle that runs after it, torque off. The drives held the torque meanwhile
    until their watchdog (5 ms here, so they trip too). Time: stall + 1 cycle."""
    b = Bench(paper, clock=LateClock({K_FAULT: HOLD + 1.5}))
    b.recover(K_FAULT + 30)
    b.run(K_FAULT + 60)
    k = K_FAULT + HOLD + 1
    assert b.first_fault(K_FAULT) == k
    assert b.row(k).faults & F.OVERRUN and b.row(k).torque_nm == ZERO3
    s = b.first_status_with(F.OVERRUN)
    assert s.cycle_count == k and s.warning_bits & W.DEADLINE_MISSED
    assert_recovered(b, K_FAULT + 30)


def test_reaction_imu_lost(paper):
    """VEHICLE_RATES stop: imu_timeout_s after the last one the laws use zero vehicle
    rates (a still vehicle) and CTRL_STATUS says IMU_TIMEOUT while it lasts; a warning,
    the loop stays ACTIVE; back when the IMU is. Time to the fallback imu_timeout_s / T
    (+1 on the 1 ms grid) after the last frame."""
    b = Bench(
        moving_vehicle(paper), faults=faults(f"imu_stop,start_s={K_FAULT * T},duration_s=0.1")
    )
    b.run(K_FAULT + 250)
    k_last = K_FAULT - every_cycles("VEHICLE_RATES", T)
    k_lost = b.first(lambda r: r.vehicle_rate == ZERO3, K_FAULT)
    assert k_lost - k_last in (
        cycles(b.supervision.imu_timeout_s),
        cycles(b.supervision.imu_timeout_s) + 1,
    )
    assert dict(b.status_warnings())[K_FAULT + 100] & W.IMU_TIMEOUT
    assert not dict(b.status_warnings())[K_FAULT + 200] & W.IMU_TIMEOUT
    assert all(r.state is State.ACTIVE and r.faults == F(0) for r in b.rows)


# --------------------------------------------------------------------------- operator


def test_reaction_operator_lost(paper):
    """The operator's heartbeat stops: operator_timeout_s after the last verified frame
    the loop disarms through a controlled stop (the measured angles held with the good
    feedback, controlled_stop_s), then READY, torque off; OPERATOR_LOST (a warning).
    Time operator_timeout_s/T + controlled_stop_s/T (+1 on the 1 ms grid). Recovery: the
    operator's ARM (no fault to clear)."""
    b = Bench(paper)
    b.schedule(K_FAULT - 1, lambda b: setattr(b, "heartbeat", False))  # the last one at 599
    stop = cycles(b.supervision.controlled_stop_s)
    timeout = cycles(b.supervision.operator_timeout_s)
    k_ready_max = K_FAULT + timeout + 1 + stop
    b.schedule(k_ready_max + 10, lambda b: (setattr(b, "heartbeat", True), b.send(Cmd.ARM)))
    b.run(k_ready_max + 30)
    k_ready = b.first(lambda r: r.state is State.READY, K_FAULT)
    assert k_ready - K_FAULT in (timeout + stop, timeout + stop + 1)
    # the stop holds, its torque limit ramping down to zero at its last cycle
    assert all(b.row(k).torque_nm != ZERO3 for k in range(K_FAULT, k_ready - 1))
    assert safe_time(b, K_FAULT) == k_ready - K_FAULT  # ramped to zero
    assert b.node.counts["operator_lost"] == 1 and all(r.faults == F(0) for r in b.rows)
    k_stop = k_ready - stop
    seen = b.first_status_with(W.OPERATOR_LOST)  # in the next periodic CTRL_STATUS
    assert seen is not None and k_stop <= seen.cycle_count <= k_stop + b.node.status_every
    assert b.rows[-1].state is State.ACTIVE


@pytest.mark.parametrize("forgery", ["wrong_key", "replayed"])
def test_reaction_forged_operator_frame(paper, forgery):
    """A DISARM signed with another key (fresh freshness: BAD_MAC), or a genuine ARM
    frame pair replayed (STALE): rejected before it acts, AUTH_REJECTED warning, counted;
    nothing changes. Time: never acted on (0)."""
    b = Bench(paper)
    recorded = []
    if forgery == "wrong_key":
        forger = OperatorSender(WRONG_KEY, FreshnessCounter(start=10**6))

        def attack(b):
            for m in forger.frames(Cmd.DISARM, Design.UDE, ZERO3):
                b.op_bus.send(m)
    else:
        genuine = OperatorSender(bench_key(), FreshnessCounter(start=0))
        recorded.extend(genuine.frames(Cmd.DISARM, Design.UDE, ZERO3))
        b.sender = OperatorSender(bench_key(), FreshnessCounter(start=100))

        def attack(b):
            for m in recorded:
                b.op_bus.send(m)

    b.schedule(K_FAULT - 1, attack)
    b.run(K_FAULT + 101)
    assert all(r.state is State.ACTIVE and r.faults == F(0) for r in b.rows)
    assert b.node.counts["auth_rejected"] == 1
    assert dict(b.status_warnings())[K_FAULT] & W.AUTH_REJECTED
    if forgery == "wrong_key":
        assert b.node.stats.rejected == {"OPERATOR_AUTH:BAD_MAC": 1}
    else:  # the replayed setpoint frame fails its E2E counter as well
        assert b.node.stats.rejected == {
            "OPERATOR_AUTH:STALE": 1,
            "OPERATOR_SETPOINT:COUNTER_REPEATED": 1,
        }


# --------------------------------------------------------------------------- intrusion


def test_reaction_intrusion_foreign_torque_command(paper):
    """A second sender's TORQUE_CMD for the current cycle (valid CRC and freshness): the
    drives see two commands for one cycle (DOUBLE_COMMAND) and take their torque off at
    once; the controller sees a frame with its own ID it did not send (INTRUSION), the
    reaction table's compromised-commands row: FAULT, SS1 asked of every drive. Drives:
    time 1; controller: 2."""
    b = Bench(paper)
    b.schedule(
        K_FAULT,
        lambda b: b.op_bus.send(
            make_frame(TorqueCommand(cycle=b.k, torque_nm=(0.0, 30000.0, 0.0)), 0).message
        ),
    )
    b.recover(K_FAULT + 30)
    b.run(K_FAULT + 60)
    k = K_FAULT + 1
    assert all(d is DriveState.FAULT for d in b.row(k).drives) and b.row(k).applied_nm == ZERO3
    assert b.emu.stats.double_commands == 1
    assert b.first_fault(K_FAULT) == k
    assert b.row(k).faults == F.INTRUSION and b.row(k).torque_nm == ZERO3
    assert b.row(k).state is State.FAULT
    assert {t.cycle: t for t in b.torque_frames()}[k].stop_request == (True, True, True)
    assert any(
        s.state is DriveState.FAULT and s.fault_bits == DriveFault.DOUBLE_COMMAND
        for s in b.drive_statuses(Axis.PSI)
    )
    assert b.node.counts["intrusions"] == 1
    assert_recovered(b, K_FAULT + 30)


def test_reaction_intrusion_foreign_frame_controlled_stop(paper):
    """A frame with one of the controller's IDs that the drives do not act on (here
    UDE_TELEMETRY): INTRUSION; the feedback is good, the commands may be compromised: a
    controlled stop (hold the measured angles with the full torque, controlled_stop_s), then
    FAULT, SS1 asked of every drive, torque off. Time controlled_stop_s / T + 1."""
    b = Bench(paper)
    b.schedule(
        K_FAULT - 1, lambda b: b.op_bus.send(make_frame(UdeTelemetry((1.0, 2.0, 3.0)), 0).message)
    )
    stop = cycles(b.supervision.controlled_stop_s)
    b.recover(K_FAULT + stop + 10)
    b.run(K_FAULT + stop + 40)
    assert b.first_fault(K_FAULT) == K_FAULT and b.row(K_FAULT).faults == F.INTRUSION
    assert b.row(K_FAULT).state is State.ACTIVE  # stopping
    k_off = b.first(lambda r: r.state is State.FAULT, K_FAULT)
    assert k_off == K_FAULT + stop and b.row(k_off).torque_nm == ZERO3
    assert all(b.row(k).torque_nm != ZERO3 for k in range(K_FAULT, k_off))
    assert safe_time(b, K_FAULT) == stop + 1  # the hold keeps its torque, then the drives' SS1
    assert {t.cycle: t for t in b.torque_frames()}[k_off].stop_request == (True, True, True)
    assert max(max(abs(a) for a in b.row(k).truth_rad) for k in range(K_FAULT, k_off)) < 0.2 * DEG
    assert_recovered(b, K_FAULT + stop + 10)


def test_reaction_intrusion_foreign_sync(paper):
    """A second sender's SYNC 7 cycles ahead: INTRUSION. The drives follow it: their
    (SYNC-driven, lockstep) clock jumps past their command timeout, WATCHDOG, torque off
    at once; the genuine commands then fail their freshness (COMMAND_REJECTED), so does
    the drives' feedback at the controller. The controller latches INTRUSION and
    DRIVE_FAULT in the same cycle, then FEEDBACK_TIMEOUT. Time 1 (both)."""
    b = Bench(paper)
    b.schedule(K_FAULT - 1, lambda b: b.op_bus.send(make_frame(Sync((b.k + 7) % 256), 0).message))
    b.recover(K_FAULT + 40)
    b.run(K_FAULT + 80)
    assert b.first_fault(K_FAULT) == K_FAULT
    assert b.row(K_FAULT).faults & F.INTRUSION and b.row(K_FAULT).torque_nm == ZERO3
    assert b.row(K_FAULT).state is State.FAULT
    assert safe_time(b, K_FAULT) == 1
    assert all(d is DriveState.FAULT for d in b.row(K_FAULT).drives)
    assert b.row(K_FAULT).applied_nm == ZERO3
    assert b.node.counts["intrusions"] >= 1
    assert_recovered(b, K_FAULT + 40)


@pytest.mark.parametrize(("node", "kind"), [("DRV_PSI", "hash"), ("CTRL", "hash"), ("CTRL", "v2"),
                                            ("CTRL", "inertial")])
def test_reaction_protocol_mismatch(paper, node, kind):
    """An IDENTITY with another wire hash while ACTIVE. From a drive's ID: the controller
    latches PROTOCOL_MISMATCH, controlled stop, FAULT (time controlled_stop_s/T + 1).
    With the controller's own ID: the drives latch PROTOCOL_MISMATCH and take the torque
    off at once; the controller sees INTRUSION and DRIVE_FAULT (time 1 at the drives)."""
    b = Bench(paper)
    ident = FOREIGN_IDENTITIES[kind](node)
    b.schedule(K_FAULT - 1, lambda b: b.op_bus.send(make_frame(ident, 7).message))
    stop = cycles(b.supervision.controlled_stop_s)
    k_clear = K_FAULT + stop + 10 if node == "DRV_PSI" else K_FAULT + 30
    b.recover(k_clear)
    b.run(k_clear + 30)
    if node == "DRV_PSI":
        assert b.row(K_FAULT).faults == F.PROTOCOL_MISMATCH
        assert b.first(lambda r: r.state is State.FAULT, K_FAULT) == K_FAULT + stop
        assert safe_time(b, K_FAULT) == stop + 1  # the hold's torque, then the drives' SS1
    else:
        assert all(d is DriveState.FAULT for d in b.row(K_FAULT).drives)
        assert b.row(K_FAULT + 1).applied_nm == ZERO3
        assert b.row(K_FAULT).faults == F.INTRUSION | F.DRIVE_FAULT
        assert any(
            s.state is DriveState.FAULT and s.fault_bits == DriveFault.PROTOCOL_MISMATCH
            for s in b.drive_statuses(Axis.PSI)
        )
    assert_recovered(b, k_clear)


# another node's IDENTITY that a v3 node on the relative profile refuses: another hash, a v2
# node (protocol version 2, the v2 DBC's hash), a node on another profile (its own hash)
FOREIGN_IDENTITIES = {
    "hash": lambda node: Identity(node, protocol_version(), 0, wire_hash() ^ 1),
    "v2": lambda node: Identity(node, 2, 0, V2_WIRE_HASH),
    "inertial": lambda node: own_identity(node, WireProfile.INERTIAL),
    "fd": lambda node: own_identity(node, WireProfile.FD),
    "profile_only": lambda node: Identity(node, protocol_version(), 1, wire_hash()),
}
V2_WIRE_HASH = 0x2C87A421  # the v2 DBC's IDENTITY WireHash, as the v2 golden logs carry it


@pytest.mark.parametrize("kind", sorted(FOREIGN_IDENTITIES))
def test_protocol_mismatch_refuses_to_arm_while_it_lasts(paper, kind):
    """decisions/brief: a node that sees another version, profile or hash refuses to arm."""
    wrong = make_frame(FOREIGN_IDENTITIES[kind]("DRV_PSI"), 7)

    def rewrite(bench, k, msg):
        if msg.arbitration_id == frame_id(IDENTITY_DRV_PSI):
            return [wrong.message]
        return [msg]

    b = Bench(paper, rx=rewrite)
    b.recover(200)
    b.run(300)
    assert b.row(0).faults == F.PROTOCOL_MISMATCH
    assert all(r.state is not State.ACTIVE for r in b.rows)


# --------------------------------------------------------------------------- bus errors


def test_reaction_send_error_transient(paper):
    """Every send of cycle k0 raises (ENOBUFS): counted (send_errors, CTRL_COUNTERS); the
    lost SYNC means no feedback that cycle (held), the lost TORQUE_CMD that the drives
    hold the last torque one period. No fault. Time: none needed."""

    def tx(bench, k, msg):
        if k == K_FAULT:
            raise can.CanOperationError("No buffer space available (test)", error_code=105)
        return [msg]

    b = Bench(paper, tx=tx)
    b.run(1001)  # CTRL_COUNTERS group 4 (send_errors) goes out at k = 1000
    assert b.node.counts["send_errors"] == b.node.stats.send_errors >= 2
    assert b.counters()["send_errors"] == b.node.counts["send_errors"]
    assert b.node.stats.held_cycles == 1
    assert all(r.state is State.ACTIVE and r.faults == F(0) for r in b.rows)


def test_a_ctrl_status_the_bus_refused_is_sent_again_next_cycle(paper):
    """All AXIS_FB lost from k0 (FEEDBACK_TIMEOUT at k0 + HOLD) while every CTRL_STATUS send
    raises (ENOBUFS) until k0 + HOLD + 3: the FAULT frame goes out at k0 + HOLD + 3, the
    first cycle the bus takes it (not at the next 100 ms frame), and the warnings of the
    refused frames (SAMPLE_HELD, from k0) go out with it."""
    status_id = frame_id("CTRL_STATUS")
    until = K_FAULT + HOLD + 3
    drop = drop_feedback(K_FAULT, K_FAULT + 20)
    tx = refuse_sends(status_id, K_FAULT, until)
    b = Bench(paper, rx=drop, tx=tx)
    b.run(K_FAULT + 50)
    assert b.first_fault(K_FAULT) == K_FAULT + HOLD
    first = next((s for s in b.statuses() if s.cycle_count >= K_FAULT), None)
    assert first is not None and first.cycle_count == until and first.state is State.FAULT
    assert first.fault_bits & F.FEEDBACK_TIMEOUT
    assert W(first.warning_bits) & W.SAMPLE_HELD


def test_a_periodic_ctrl_status_the_bus_refused_is_sent_again_next_cycle(paper):
    """Every AXIS_FB of k0 - 5 lost (held: SAMPLE_HELD, no fault) and the periodic
    CTRL_STATUS of k0 (k0 mod 100 = 0, no change of state) refused once (ENOBUFS): it goes
    out at k0 + 1 with its warning and cycle count, not 100 cycles later at the next
    periodic frame (the heartbeat the drives resync CycleCount from)."""
    status_id = frame_id("CTRL_STATUS")
    assert K_FAULT % every_cycles("CTRL_STATUS", T) == 0
    tx = refuse_sends(status_id, K_FAULT, K_FAULT + 1)
    b = Bench(paper, rx=drop_feedback(K_FAULT - 5, K_FAULT - 4), tx=tx)
    b.run(K_FAULT + 150)
    assert b.node.stats.send_errors == 1 and b.first_fault() is None
    first = next(s for s in b.statuses() if s.cycle_count > K_FAULT - 5)
    assert first.cycle_count == K_FAULT + 1, first.cycle_count
    assert first.state is State.ACTIVE and W(first.warning_bits) & W.SAMPLE_HELD


def test_a_stop_request_cleared_while_ctrl_status2_was_refused_is_still_warned(paper):
    """The relative profile (CTRL_STATUS2 only once it has something to say): all AXIS_FB
    lost from k0, so FEEDBACK_TIMEOUT stops every axis at k0 + HOLD (FAULT), while the bus
    refuses every CTRL_STATUS2 until after the operator's CLEAR_FAULTS (end of k0 + 30)
    has withdrawn the requests. The stop went out on TORQUE_CMD, so the next CTRL_STATUS2
    the bus takes says STOP_REQUESTED ("since the previous CTRL_STATUS2"), with no request
    left in force; it was lost with the requests (and the relative profile never spoke)."""
    status2_id = frame_id(CTRL_STATUS2)
    until = K_FAULT + 35
    tx = refuse_sends(status2_id, K_FAULT, until)
    b = Bench(paper, rx=drop_feedback(K_FAULT, K_FAULT + 20), tx=tx)
    b.recover(K_FAULT + 30)
    b.run(K_FAULT + 60)
    assert b.first_fault(K_FAULT) == K_FAULT + HOLD and b.node.stats.send_errors > 0
    frames = {t.cycle: t for t in b.torque_frames()}
    assert frames[K_FAULT + HOLD].stop_request == (True, True, True)
    assert_recovered(b, K_FAULT + 30)
    status2 = b._decoded(status2_id, ControllerStatus2, rx=False)
    assert status2, "no CTRL_STATUS2 after the refusals"
    first = status2[0]
    assert first.warning_bits2 & WarningBits2.STOP_REQUESTED and first.stop_request == 0
    assert not any(s.warning_bits2 & WarningBits2.STOP_REQUESTED for s in status2[1:])


def test_a_ctrl_status_sent_after_16_refusals_is_not_a_repeat_to_its_receivers(paper):
    """All AXIS_FB lost from k0 (FEEDBACK_TIMEOUT at k0 + HOLD) while the bus refuses every
    CTRL_STATUS for 15 cycles from then: the FAULT frame, tried every cycle, goes out at
    k0 + HOLD + 15. A refused frame never reached a receiver, so it spends no alive counter:
    the frame that goes out is the next after the periodic one of k0 for a bus monitor (a
    counter 16 steps on is a repeat, and the frame the retries were for would be dropped)."""
    status_id = frame_id("CTRL_STATUS")
    start, until = K_FAULT + HOLD, K_FAULT + HOLD + 15
    tx = refuse_sends(status_id, start, until)
    b = Bench(paper, rx=drop_feedback(K_FAULT, K_FAULT + 20), tx=tx)
    b.run(K_FAULT + 50)
    assert b.node.stats.send_errors == until - start
    seen = [s.cycle_count for s in b.statuses() if s.cycle_count >= K_FAULT]
    assert seen[:2] == [K_FAULT, until], seen
    sent = [m for m in b.rec.frames if m.arbitration_id == status_id and not m.is_rx]
    counters = [m.data[1] & 0x0F for m in sent]
    steps = {(y - x) % 16 for x, y in zip(counters[:-1], counters[1:], strict=True)}
    assert steps == {1}, counters


def test_a_frame_the_bus_refused_is_no_echo_of_ours(paper):
    """The periodic CTRL_STATUS of k0 refused once (ENOBUFS): it never reached the wire, so
    the sent-frame ledger must not hold it. Were it kept, a copy of those bytes would be
    judged our echo (OWN_ECHO), not a foreign sender; and since a refused frame spends no
    alive counter, a frame with no cycle in it (CTRL_STATUS2, IDENTITY) sent again next
    cycle has the same bytes: one foreign copy of it would pass as our echo. The frame sent
    again at k0 + 1 is in the ledger (its echo is ours)."""
    status_id = frame_id("CTRL_STATUS")
    refused, verdicts = [], []

    def tx(bench, k, msg):
        if msg.arbitration_id == status_id and k == K_FAULT:
            refused.append(bytes(msg.data))
            raise can.CanOperationError("No buffer space available (test)", error_code=105)
        return [msg]

    def judge(bench):
        ledger = bench.node.outputs.ledger
        verdicts.append(ledger.observe(status_id, refused[0]))
        sent = [m for m in bench.rec.frames if m.arbitration_id == status_id and not m.is_rx]
        verdicts.append(ledger.observe(status_id, bytes(sent[-1].data)))

    b = Bench(paper, tx=tx)
    b.schedule(K_FAULT + 1, judge)
    b.run(K_FAULT + 3)
    assert b.node.stats.send_errors == 1 and len(refused) == 1
    assert verdicts == [Verdict.FOREIGN, Verdict.OWN_ECHO], verdicts


def test_reaction_send_error_persistent(paper):
    """TORQUE_CMD sends fail from k0 on: as commands lost (the drives' watchdog, time
    command_timeout_s / T; the controller's DRIVE_FAULT one cycle later)."""
    tx = refuse_sends(TORQUE_ID, K_FAULT, K_FAULT + 20)
    b = Bench(paper, tx=tx)
    b.recover(K_FAULT + 30)
    b.run(K_FAULT + 60)
    timeout = cycles(b.emu.config.command_timeout_s)
    assert b.first_fault(K_FAULT) == K_FAULT + timeout
    assert b.row(K_FAULT + timeout).faults == F.DRIVE_FAULT
    assert drives_off_time(b, K_FAULT) == timeout
    assert b.node.counts["send_errors"] == 20
    assert_recovered(b, K_FAULT + 30)


def test_reaction_receive_errors(paper):
    """The bus raises on every receive for 10 cycles (a driver error, an error-frame
    flood): counted (recv_errors); the cycle waits on to its deadline, the feedback is
    missing: held, FEEDBACK_TIMEOUT. Time max_hold_cycles + 1."""

    def rx(bench, k, msg):
        if K_FAULT <= k < K_FAULT + 10:
            raise can.CanOperationError("receive error (test)")
        return [msg]

    b = Bench(paper, rx=rx, loop=LoopConfig(lockstep_wait_s=0.005))
    b.recover(K_FAULT + 20)
    b.run(K_FAULT + 50)
    assert_fault_reaction(b, K_FAULT, F.FEEDBACK_TIMEOUT, HOLD + 1)
    assert b.node.counts["recv_errors"] > 0
    assert_recovered(b, K_FAULT + 20)


# --------------------------------------------------------------------------- internal


class _FailingLaw:
    """The UDE law, raising in cycle k0 (a bug in a law)."""

    def __init__(self, law, bench: Bench, k0: int) -> None:
        self.law, self.bench, self.k0 = law, bench, k0

    def __getattr__(self, name):
        return getattr(self.law, name)

    def step(self, state, meas, period_s):
        if self.bench.k == self.k0:
            raise RuntimeError("a bug in the law (test)")
        return self.law.step(state, meas, period_s)


def test_reaction_internal_error(paper):
    """An exception inside the cycle (here in the law): INTERNAL_ERROR, FAULT, and this
    cycle's TORQUE_CMD is zero. Time 1."""
    b = Bench(paper)
    b.node.laws = dict(b.node.laws)
    b.node.laws[Design.UDE] = _FailingLaw(b.node.laws[Design.UDE], b, K_FAULT)
    b.recover(K_FAULT + 10)
    b.run(K_FAULT + 40)
    assert_fault_reaction(b, K_FAULT, F.INTERNAL_ERROR, 1)
    assert b.torque_frames()[K_FAULT].torque_nm == ZERO3
    assert_recovered(b, K_FAULT + 10)
