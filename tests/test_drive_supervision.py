"""Drive-side supervision of the emulated drives (plant_emulator.plant.drive): every
DRIVE_STATUS fault bit from the condition it names, the command watchdog on the node's
clock (it removes torque when SYNC stops), encoder wrap, validated timeouts.

A hand-driven controller stub on a virtual bus sends SYNC and TORQUE_CMD frame by frame
(lockstep: the emulator's clock is the SYNC time, moved on by advance_time())."""

from __future__ import annotations

import itertools
import math

import can
import pytest

from controller.enums import Axis, Design, DriveState, LifecycleState
from controller.errors import ConfigError
from controller.wire.codec import Decoder, Encoder, Rejection, make_frame
from controller.wire.samples import (
    AxisFeedback,
    ControllerStatus,
    DriveFault,
    DriveStatus,
    Sync,
    TorqueCommand,
)
from plant_emulator.faults import FaultPlan, parse_fault_arg
from plant_emulator.plant.drive import DOUBLE_COMMAND, wrap_angle_rad
from plant_emulator.plant.dynamics import PlantState
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

_channels = itertools.count()
T = 0.001
TORQUE = (1000.0, -2000.0, 3000.0)


class Stub:
    """A controller that sends by hand, and everything the emulator sent, decoded."""

    def __init__(self, paper, cfg=None, faults=None, clock=None):
        ch = f"test-drive-supervision-{next(_channels)}"
        self.bus = can.Bus(interface="virtual", channel=ch)
        self.emu = EmulatorNode(
            can.Bus(interface="virtual", channel=ch),
            paper,
            cfg or EmulatorConfig(torque_limit_nm=paper.control.torque_limit_nm),
            clock=clock,
            faults=faults,
        )
        self.encoder = Encoder()
        self.decoder = Decoder(follow_bus=False)
        self.samples: list = []

    def send(self, sample):
        if isinstance(sample, Sync):  # the stub is the time master: its own k, unwrapped
            self.decoder.cycle += (sample.counter - self.decoder.cycle) % 256
        self.bus.send(self.encoder.encode(sample).message)
        self.emu.poll()
        self.drain()

    def send_raw(self, msg):
        self.bus.send(msg)
        self.emu.poll()
        self.drain()

    def drain(self):
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            result = self.decoder.decode(msg)
            assert not isinstance(result, Rejection), result
            self.samples.append(result.sample)

    def cycle(self, k, torque=TORQUE):
        self.send(Sync(counter=k % 256))
        if torque is not None:
            self.send(TorqueCommand(cycle=k, torque_nm=torque))

    def statuses(self, axis=None):
        return [s for s in self.samples if isinstance(s, DriveStatus) and axis in (None, s.axis)]

    def feedback(self, axis):
        return [s for s in self.samples if isinstance(s, AxisFeedback) and s.axis is axis]

    def close(self):
        self.bus.shutdown()
        self.emu.bus.shutdown()


@pytest.fixture
def stub(paper):
    s = Stub(paper)
    yield s
    s.close()


def _faults(*args):
    return FaultPlan(1, tuple(parse_fault_arg(a) for a in args))


# --------------------------------------------------------------------------- watchdog


def test_watchdog_removes_torque_on_time_when_sync_stops(stub):
    """The controller dies after cycle 9 (its last command came at t = 9 ms): no SYNC, no
    command. The bench's virtual time runs on in 0.1 ms steps: torque stays until
    9 ms + command_timeout_s (5 ms), then goes off and DRIVE_STATUS says so at once."""
    for k in range(10):
        stub.cycle(k)
    assert stub.emu.applied_nm == TORQUE
    timeout = stub.emu.config.command_timeout_s
    assert timeout == pytest.approx(5 * T)
    before = len(stub.statuses())
    tripped_at = None
    for i in range(1, 200):
        t = 9 * T + i * 1e-4
        stub.emu.advance_time(t)
        stub.drain()
        if tripped_at is None and stub.emu.drives[Axis.PHI].state is DriveState.FAULT:
            tripped_at = t
    assert tripped_at == pytest.approx(9 * T + timeout)
    new = stub.statuses()[before:]
    assert len(new) == 3 and {s.axis for s in new} == set(Axis)
    assert all(s.state is DriveState.FAULT and s.fault_bits == DriveFault.WATCHDOG for s in new)
    assert all(s.applied_torque_nm == 0.0 for s in new)
    assert stub.emu.stats.watchdog_trips == 3 and stub.emu.stats.syncs == 10


def test_watchdog_counts_time_not_syncs(stub):
    """SYNC goes on, the commands stop after cycle 9: the torque acting in the periods
    from t_9 + 5 ms (+ the actuation delay) on is zero; the torque before is held."""
    for k in range(10):
        stub.cycle(k)
    for k in range(10, 14):  # periods 9..12 (actuation 9.2 .. 12.2 ms): within 5 ms
        stub.cycle(k, torque=None)
        assert stub.emu.applied_nm == TORQUE, k
    stub.cycle(14, torque=None)  # actuation of period 13 at 13.2 ms: 4.2 ms, still held
    assert stub.emu.applied_nm == TORQUE
    stub.cycle(15, torque=None)  # period 14 acts from 14.2 ms: 5.2 ms after: off
    assert stub.emu.applied_nm == (0.0, 0.0, 0.0)
    assert all(d.faults == DriveFault.WATCHDOG for d in stub.emu.drives.values())
    fb = stub.feedback(Axis.PSI)
    assert fb[-1].drive_fault and not fb[-1].drive_enabled


def test_watchdog_with_a_longer_timeout_is_on_time_too(paper):
    s = Stub(paper, EmulatorConfig(command_timeout_s=0.0123))
    try:
        for k in range(3):
            s.cycle(k)
        for i in range(1, 300):
            s.emu.advance_time(2 * T + i * 1e-4)
            if s.emu.drives[Axis.THETA].state is DriveState.FAULT:
                break
        assert 2 * T + i * 1e-4 == pytest.approx(2 * T + 0.0123)
    finally:
        s.close()


class FakeClock:
    """A wall clock that moves 0.2 ms per reading (no sleeping, no timed assert)."""

    def __init__(self):
        self.t = 0.0

    def now_s(self):
        self.t += 0.0002
        return self.t


@pytest.mark.wallclock
def test_serve_in_real_time_removes_torque_on_the_watchdog_not_the_idle_timeout(paper):
    """Own-process loop with a node clock (real time): the controller stops after cycle
    4; serve() wakes up for the command watchdog and removes torque command_timeout_s
    (5 ms) after the last command, before the idle timeout (20 ms after the last SYNC)."""
    clock = FakeClock()
    s = Stub(paper, clock=clock)
    trip_times = []

    class Watch(can.Listener):
        def on_message_received(self, msg):
            if msg.arbitration_id == 0x250 and s.emu.drives[Axis.PHI].faults:
                trip_times.append(clock.t)

    s.emu.recorder = Watch()
    try:
        for k in range(5):
            s.cycle(k)
        last_command_s = s.emu.drive_bank.last_command_s
        s.emu.serve(idle_timeout_s=0.02, now_s=clock.now_s)
    finally:
        s.close()
    assert s.emu.stats.watchdog_trips == 3
    assert trip_times, "no DRIVE_STATUS after the trip"
    assert last_command_s + 0.005 <= trip_times[0] <= last_command_s + 0.0055
    assert trip_times[0] < last_command_s + 0.02 <= clock.t  # then the idle timeout


# --------------------------------------------------------------------------- fault bits


def test_late_command_is_recorded_and_not_applied(stub):
    for k in range(3):
        stub.cycle(k)
    stub.cycle(3, torque=None)
    stub.send(Sync(counter=4))
    stub.send(TorqueCommand(cycle=3, torque_nm=(5.0, 5.0, 5.0)))  # cycle 3's, after SYNC(4)
    stub.send(Sync(counter=5))
    assert stub.emu.applied_nm == TORQUE  # held, not the late one
    assert all(d.faults == DriveFault.LATE_COMMAND for d in stub.emu.drives.values())
    assert all(d.state is DriveState.ENABLED for d in stub.emu.drives.values())
    assert stub.emu.stats.late_commands == 1
    assert stub.statuses(Axis.PHI)[-1].fault_bits == DriveFault.LATE_COMMAND


def test_over_torque_is_clamped_and_recorded(paper):
    s = Stub(paper, EmulatorConfig(torque_limit_nm=(5000.0, 5000.0, 5000.0)))
    try:
        s.cycle(0, torque=(4000.0, -6000.0, 5000.0))
        s.cycle(1)
        assert s.emu.applied_nm == (4000.0, -5000.0, 5000.0)
        assert [s.emu.drives[a].faults for a in Axis] == [0, DriveFault.OVER_TORQUE, 0]
        assert s.emu.drives[Axis.PSI].state is DriveState.ENABLED
        psi = s.statuses(Axis.PSI)[-1]
        assert psi.fault_bits == DriveFault.OVER_TORQUE and psi.applied_torque_nm == -5000.0
    finally:
        s.close()


def test_encoder_failure_faults_the_drive(paper):
    s = Stub(paper, faults=_faults("encoder_fail,target=psi,start_s=0.003,duration_s=0.002"))
    try:
        for k in range(8):
            s.cycle(k)
        fb = s.feedback(Axis.PSI)
        assert [f.encoder_valid for f in fb] == [True] * 3 + [False] * 2 + [True] * 3
        assert all(f.drive_fault and not f.drive_enabled for f in fb[3:])  # latched
        d = s.emu.drives[Axis.PSI]
        assert d.state is DriveState.FAULT and d.faults == DriveFault.ENCODER
        assert s.emu.applied_nm == (TORQUE[0], 0.0, TORQUE[2])
        assert s.emu.drives[Axis.PHI].faults == 0
    finally:
        s.close()


def test_non_finite_encoder_reading_is_an_encoder_fault_not_a_crash(stub):
    stub.cycle(0)
    stub.emu.set_plant_state(PlantState((0.0, math.nan, 0.0), (0.0, 0.0, 0.0)))
    stub.cycle(1)
    psi = stub.feedback(Axis.PSI)[-1]
    assert not psi.encoder_valid and psi.angle_rad == 0.0
    assert stub.emu.drives[Axis.PSI].faults == DriveFault.ENCODER
    for k in range(2, 12):  # the emulator answers on (the plant stays NaN, not integrated)
        stub.cycle(k)
    assert len(stub.feedback(Axis.PSI)) == 12 and stub.emu.stats.syncs == 12
    assert stub.emu.stats.encode_errors == 1  # the truth frame of cycle 10 (NaN angle)


def test_over_speed_faults_the_drive(stub):
    stub.cycle(0)
    limit = stub.emu.config.max_rate_rad_s
    assert limit == pytest.approx(26.2143)  # the AXIS_FB Rate range
    stub.emu.set_plant_state(PlantState((0.0, 0.0, 0.0), (0.0, 0.0, -1.01 * limit)))
    stub.cycle(1)
    assert [stub.emu.drives[a].faults for a in Axis] == [0, 0, DriveFault.OVER_SPEED]
    assert stub.emu.drives[Axis.THETA].state is DriveState.FAULT
    stub.cycle(2)
    assert stub.emu.applied_nm == (TORQUE[0], TORQUE[1], 0.0)


def test_rejected_command_is_recorded_and_not_applied(stub):
    stub.cycle(0)
    stub.send(Sync(counter=1))
    good = make_frame(TorqueCommand(cycle=1, torque_nm=(7.0, 7.0, 7.0)), 0).message
    data = bytearray(good.data)
    data[3] ^= 0x10  # a bit error the CRC catches
    stub.send_raw(can.Message(arbitration_id=good.arbitration_id, data=data, is_extended_id=False))
    stub.send(Sync(counter=2))
    assert stub.emu.applied_nm == TORQUE  # held
    assert all(d.faults == DriveFault.COMMAND_REJECTED for d in stub.emu.drives.values())
    assert all(d.state is DriveState.ENABLED for d in stub.emu.drives.values())
    assert stub.emu.stats.rejected_commands == 1


def test_an_exact_double_reception_is_no_fault(stub):
    stub.cycle(0)
    stub.cycle(1)
    stub.send_raw(make_frame(TorqueCommand(cycle=1, torque_nm=TORQUE), 0).message)
    stub.cycle(2)
    assert all(d.faults == 0 for d in stub.emu.drives.values())
    assert stub.emu.stats.duplicate_commands == 1


@pytest.mark.parametrize("forged_first", [False, True])
def test_two_different_commands_for_one_cycle_is_double_command(stub, forged_first):
    """Same cycle counter, valid CRC, other torque: a second sender. The drive cannot
    know which is genuine: FAULT, torque off from that period."""
    stub.cycle(0)
    stub.send(Sync(counter=1))
    genuine = make_frame(TorqueCommand(cycle=1, torque_nm=TORQUE), 0).message
    forged = make_frame(TorqueCommand(cycle=1, torque_nm=(60000.0, 0.0, 0.0)), 0).message
    for msg in (forged, genuine) if forged_first else (genuine, forged):
        stub.send_raw(msg)
    stub.send(Sync(counter=2))
    assert all(d.faults == DOUBLE_COMMAND for d in stub.emu.drives.values())
    assert all(d.state is DriveState.FAULT for d in stub.emu.drives.values())
    assert stub.emu.applied_nm == (0.0, 0.0, 0.0)
    assert stub.statuses(Axis.PHI)[-1].fault_bits == 0x40
    assert stub.emu.stats.double_commands == 1


def test_drive_disabling_itself_is_reported_and_applies_no_torque(paper):
    s = Stub(paper, faults=_faults("drive_disable,target=theta,start_s=0.003,duration_s=0.002"))
    try:
        applied = []
        for k in range(8):
            s.cycle(k)
            applied.append(s.emu.applied_nm[Axis.THETA])
        fb = s.feedback(Axis.THETA)
        assert [f.drive_enabled for f in fb] == [True] * 3 + [False] * 2 + [True] * 3
        assert not any(f.drive_fault for f in fb)
        states = [st.state for st in s.statuses(Axis.THETA)]
        assert states == [DriveState.ENABLED, DriveState.DISABLED, DriveState.ENABLED]
        # torque acts from the period after the sample: periods 3, 4 have none on theta
        assert applied == [0.0, TORQUE[2], TORQUE[2], TORQUE[2], 0.0, 0.0, TORQUE[2], TORQUE[2]]
        assert s.emu.drives[Axis.THETA].faults == 0
    finally:
        s.close()


def test_clear_faults_enables_the_drives_again(stub):
    for k in range(3):
        stub.cycle(k)
    for k in range(3, 12):
        stub.cycle(k, torque=None)
    assert all(d.state is DriveState.FAULT for d in stub.emu.drives.values())
    # v2: the drives clear when the controller leaves FAULT (after an authenticated
    # CLEAR_FAULTS, which a drive cannot verify), reporting no fault
    stub.send(ControllerStatus(LifecycleState.FAULT, Design.UDE, 1, 0, 11))
    stub.send(ControllerStatus(LifecycleState.READY, Design.UDE, 0, 0, 11))
    assert all(d.state is DriveState.ENABLED and d.faults == 0 for d in stub.emu.drives.values())
    stub.cycle(12)
    stub.cycle(13)
    assert stub.emu.applied_nm == TORQUE


# --------------------------------------------------------------------------- encoder wrap


@pytest.mark.parametrize(
    ("angle", "wrapped"),
    [
        (0.0, 0.0),
        (3.0, 3.0),
        (math.pi, -math.pi),
        (-math.pi, -math.pi),
        (3.5, 3.5 - 2 * math.pi),
        (-3.5, -3.5 + 2 * math.pi),
        (7 * math.pi + 0.25, -math.pi + 0.25),
        (-100.0, -100.0 + 32 * math.pi),
    ],
)
def test_wrap_angle_to_minus_pi_pi(angle, wrapped):
    got = wrap_angle_rad(angle)
    assert -math.pi <= got < math.pi
    assert got == pytest.approx(wrapped, abs=1e-12)


def test_encoder_wraps_on_the_bus_instead_of_clamping(stub):
    stub.cycle(0)
    stub.emu.set_plant_state(PlantState((3.5, -4.0, math.pi), (0.0, 0.0, 0.0)))
    stub.cycle(1)
    got = [stub.feedback(a)[-1].angle_rad for a in Axis]
    want = [3.5 - 2 * math.pi, -4.0 + 2 * math.pi, -math.pi]
    # within the motion of one period (torque and disturbance act) and one angle LSB
    assert got == pytest.approx(want, abs=1e-5)
    assert all(-math.pi <= a < math.pi for a in got)


# --------------------------------------------------------------------------- timeouts


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0, -1.0, 0.001, "5"])
def test_command_timeout_must_be_finite_and_above_the_period(bad):
    with pytest.raises(ConfigError, match="command_timeout_s"):
        EmulatorConfig(command_timeout_s=bad)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0, -0.5])
def test_serve_rejects_a_bad_idle_timeout_at_once(stub, bad):
    with pytest.raises(ConfigError, match="idle_timeout_s"):
        stub.emu.serve(idle_timeout_s=bad)


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0])
def test_free_running_rejects_bad_periods(stub, bad):
    from controller.node.clock import LockstepClock

    with pytest.raises(ConfigError, match="send_period_s"):
        stub.emu.serve_free_running(LockstepClock(), bad, 1.0)
    with pytest.raises(ConfigError, match="duration_s"):
        stub.emu.serve_free_running(LockstepClock(), 0.001, bad)


@pytest.mark.parametrize("flag", ["--idle-timeout", "--command-timeout", "--duration"])
@pytest.mark.parametrize("value", ["nan", "inf", "0", "-1"])
def test_emulator_cli_rejects_non_finite_timeouts(flag, value, capsys):
    from plant_emulator.cli import emulator

    with pytest.raises(SystemExit) as exc:
        emulator.main(["-i", "virtual", "-c", "test-cli-nan", flag, value])
    assert exc.value.code == 2
    assert f"argument {flag}: must be in (0, 86400] s" in capsys.readouterr().err


def test_a_drive_started_mid_run_relabels_its_cycle_instead_of_integrating_the_gap(stub):
    """The emulator starts while the controller is at cycle 1000: its first SYNC's counter
    (1000 mod 256 = 232) is only a guess of k; the CTRL_STATUS of cycle 1000 gives the real
    one. The jump 232 -> 1000 is a new name for the same instant: the plant advances one
    period, not 768 (it would have drifted for 0.768 s under the disturbance)."""
    start = stub.emu.state
    stub.drain = lambda: None  # what the drive sends is not the point (and not decodable
    # by a reader that missed the cycle as the drive did)
    stub.send(Sync(counter=1000 % 256))
    assert stub.emu.cycle == 232  # the guess
    stub.send(ControllerStatus(LifecycleState.READY, Design.UDE, 0, 0, 1000))
    stub.send(Sync(counter=1001 % 256))
    assert stub.emu.cycle == 1001
    moved = max(abs(a - b) for a, b in zip(stub.emu.state.angle_rad, start.angle_rad, strict=True))
    assert moved < 1e-5  # one period of a plant at rest under 2 rad/s^2: ~1e-6 rad
    assert stub.emu.stats.syncs == 2
    # a later resync is integrated as usual: lost SYNCs are time that passed
    stub.send(ControllerStatus(LifecycleState.READY, Design.UDE, 0, 0, 1100))
    stub.send(Sync(counter=1101 % 256))
    assert stub.emu.cycle == 1101
    pairs = zip(stub.emu.state.angle_rad, start.angle_rad, strict=True)
    assert max(abs(a - b) for a, b in pairs) > 1e-5
