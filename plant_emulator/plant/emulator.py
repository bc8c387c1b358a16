"""The plant emulator on the bus: three axis drives with encoders, the vehicle IMU and the
emulation-only truth, answering like the real gimbal's drives.

Time semantics (SYNC policy): the emulated plant's time is the SYNC counter. On SYNC(k)
the emulator advances the plant from t_{k-1} to t_k = k T: the torque of the previous
command holds until t_{k-1} + actuation_delay_s, then TORQUE_CMD(k-1) applies if it
arrived before SYNC(k); a later one is counted late and not applied, the drive keeps the
last torque, and after watchdog_cycles cycles without a valid command it removes torque
and latches WATCHDOG (CiA 402 style communication supervision). Then it samples the
encoders at t_k and answers: drive status, IMU and truth frames at their rates first, the
three AXIS_FB(k) last (so a reader that has all three feedback frames has everything of
cycle k). A run whose deadlines are met thus gives the same frames in real time and in
lockstep.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from controller.codec import (
    AxisFeedback,
    Decoder,
    DriveFault,
    DriveStatus,
    Encoder,
    OperatorCommand,
    Rejection,
    Sync,
    TorqueCommand,
    TruthAngles,
    TruthDisturbance,
    VehicleRates,
    every_cycles,
    frame_ids_sent_by,
)
from controller.enums import Axis, DriveState
from controller.errors import ConfigError
from controller.model import ZERO3, Vec3
from controller.scenario import Scenario
from plant_emulator.plant.dynamics import (
    Exogenous,
    PlantState,
    dynamics_for,
    rk4_split_step,
    rk4_step,
)

# What the emulated nodes transmit (the drives, the vehicle IMU, the emulator's truth
# frames): dropped on receive before decoding, like a CAN controller's acceptance filter.
OWN_IDS = frame_ids_sent_by("DRV_PHI", "DRV_PSI", "DRV_THETA", "IMU", "EMU")


@dataclass(frozen=True, slots=True)
class EmulatorConfig:
    """period_s: SYNC period the plant time is derived from, s.
    actuation_delay_s: command k applies from t_k + delay, s (< period_s).
    watchdog_cycles: cycles without a valid command before torque is removed.
    substeps: RK4 steps per period.  rate_noise_rad_s: std of white encoder-rate noise
    (seeded, so runs stay deterministic).  torque_limit_nm: actuator limit per axis.
    status_every / imu_every / truth_every: frame rates in cycles; 0 (default) takes them
    from the DBC's GenMsgCycleTime.
    silence_after_cycle: testing aid: stop answering after this cycle (None = never).
    look_ahead: integrate a period as soon as its command arrives (see _look_ahead);
    False integrates at the next SYNC. The frames are the same either way.
    """

    period_s: float = 0.001
    actuation_delay_s: float = 0.0002
    watchdog_cycles: int = 5
    substeps: int = 1
    rate_noise_rad_s: float = 0.0
    noise_seed: int = 1
    torque_limit_nm: Vec3 = (60000.0, 60000.0, 60000.0)
    status_every: int = 0
    imu_every: int = 0
    truth_every: int = 0
    silence_after_cycle: int | None = None
    look_ahead: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ConfigError(f"period_s must be > 0, got {self.period_s!r}")
        if not (0.0 <= self.actuation_delay_s < self.period_s):
            raise ConfigError(
                f"actuation_delay_s must be in [0, period_s), got {self.actuation_delay_s!r}"
            )
        if self.watchdog_cycles < 1 or self.substeps < 1:
            raise ConfigError("watchdog_cycles and substeps must be >= 1")
        if not (math.isfinite(self.rate_noise_rad_s) and self.rate_noise_rad_s >= 0):
            raise ConfigError(f"rate_noise_rad_s must be >= 0, got {self.rate_noise_rad_s!r}")


@dataclass
class EmulatorStats:
    syncs: int = 0
    commands_applied: int = 0
    late_commands: int = 0
    missing_commands: int = 0
    rejected: int = 0
    frames_sent: int = 0
    watchdog_trips: int = 0
    bus_errors: int = 0  # receive errors in serve() / serve_free_running()
    look_ahead_used: int = 0  # periods integrated before their SYNC (see _look_ahead)


@dataclass
class _Drive:
    state: DriveState = DriveState.ENABLED
    faults: DriveFault = field(default_factory=lambda: DriveFault(0))
    missed: int = 0


class EmulatorNode:
    """The emulated gimbal on one bus. Call poll() (in-process) or serve() (own process)."""

    def __init__(
        self,
        bus: can.BusABC,
        scenario: Scenario,
        config: EmulatorConfig,
        *,
        recorder: can.Listener | None = None,
        exo: Exogenous | None = None,
    ) -> None:
        self.bus = bus
        self.scenario = scenario
        self.config = config
        self.recorder = recorder
        self.plant = scenario.plant
        # exogenous inputs: the scenario's sinusoids, or anything with the same interface
        # (e.g. vehicle motion and disturbances replayed from a field recording)
        self.exo = exo if exo is not None else Exogenous(scenario.disturbance, scenario.vehicle)
        dynamics_for(self.plant, self.exo)  # specialized now, not in a real-time first period
        self.state = PlantState(scenario.initial_angle_rad, scenario.initial_rate_rad_s)
        self.encoder = Encoder()
        self.decoder = Decoder()
        self.stats = EmulatorStats()
        self.drives = {a: _Drive() for a in Axis}
        self.applied_nm: Vec3 = ZERO3  # torque acting now
        self.pending: TorqueCommand | None = None  # valid command for the current cycle
        self.cycle: int | None = None  # k of the last SYNC
        # (k_prev, torque before, torque after, state at t_{k_prev+1}): see _look_ahead
        self._ahead: tuple[int, Vec3, Vec3, PlantState] | None = None
        self.rng = np.random.default_rng(config.noise_seed)
        self.silenced = False
        self._reported: dict[Axis, tuple[DriveState, DriveFault]] = {}
        p = config.period_s
        self.status_every = config.status_every or every_cycles("DRIVE_STATUS_PHI", p)
        self.imu_every = config.imu_every or every_cycles("VEHICLE_RATES", p)
        self.truth_every = config.truth_every or every_cycles("TRUTH_ANGLES", p)

    # ------------------------------------------------------------------ output
    def _send(self, sample, t_s: float) -> None:
        msg = self.encoder.encode(sample, timestamp_s=t_s).message
        try:
            self.bus.send(msg)
        except can.CanError:
            return
        self.stats.frames_sent += 1
        if self.recorder is not None:
            msg.is_rx = False
            self.recorder(msg)

    # ------------------------------------------------------------------ input
    def handle(self, msg: can.Message) -> bool:
        """Process one frame; True if frames were sent in answer."""
        if msg.arbitration_id in OWN_IDS and not msg.is_extended_id:
            return False  # an echo of our own frame
        result = self.decoder.decode(msg)
        if isinstance(result, Rejection):
            if result.check.name != "UNKNOWN_ID":
                self.stats.rejected += 1
            return False
        sample = result.sample
        if isinstance(sample, Sync):
            return self._on_sync(sample.counter)
        if isinstance(sample, TorqueCommand):
            self._on_command(sample)
        elif isinstance(sample, OperatorCommand) and sample.clear_faults:
            for drive in self.drives.values():
                drive.state, drive.faults, drive.missed = DriveState.ENABLED, DriveFault(0), 0
        return False

    def poll(self) -> bool:
        """Handle every frame waiting on the bus (no blocking); True if anything was sent."""
        sent = False
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                return sent
            sent = self.handle(msg) or sent

    def _on_command(self, cmd: TorqueCommand) -> None:
        if self.cycle is None:
            return
        if cmd.counter % 16 == self.cycle % 16 and self.pending is None:
            self.pending = cmd
            if self.config.look_ahead:
                self._look_ahead(self.cycle)
        else:
            self.stats.late_commands += 1

    def _next_k(self, counter: int) -> int:
        """Unwrap the 8-bit SYNC counter into the cycle index."""
        if self.cycle is None:
            return counter
        return self.cycle + ((counter - self.cycle) % 256)

    def _on_sync(self, counter: int) -> bool:
        k = self._next_k(counter)
        if self.silenced or (
            self.config.silence_after_cycle is not None and k > self.config.silence_after_cycle
        ):
            self.silenced = True
            return False
        if self.cycle is not None:
            self._advance(self.cycle, k)
        self.cycle = k
        self.pending = None
        self.stats.syncs += 1
        self._answer(k)
        return True

    # ------------------------------------------------------------------ physics
    def _command_torque(self) -> Vec3:
        """The torque that applies from t_{k-1} + delay, after the drive-side checks."""
        if self.pending is not None:
            self.stats.commands_applied += 1
            target = self.pending.torque_nm
            for drive in self.drives.values():
                drive.missed = 0
        else:
            self.stats.missing_commands += 1
            target = self.applied_nm
            for drive in self.drives.values():
                drive.missed += 1
                if (
                    drive.missed >= self.config.watchdog_cycles
                    and drive.state is not DriveState.FAULT
                ):
                    drive.state = DriveState.FAULT
                    drive.faults |= DriveFault.WATCHDOG
                    self.stats.watchdog_trips += 1
        return self._limited(target)

    def _limited(self, target: Vec3) -> Vec3:
        """`target` as the drives apply it: clamped to the torque limit, 0 unless ENABLED."""
        out = []
        for axis, value in zip(Axis, target, strict=True):
            limit = self.config.torque_limit_nm[axis]
            if self.drives[axis].state is not DriveState.ENABLED:
                out.append(0.0)
            else:
                out.append(min(max(value, -limit), limit))
        return (out[0], out[1], out[2])

    def _integrate_period(self, k_prev: int, new_torque: Vec3) -> PlantState:
        """The state at t_{k_prev+1}: the applied torque until t_{k_prev} + delay, then
        new_torque (pure: reads self.state, self.applied_nm, changes nothing)."""
        period, delay = self.config.period_s, self.config.actuation_delay_s
        return rk4_split_step(
            self.plant, self.exo, self.state, k_prev * period, self.applied_nm, delay,
            new_torque, period, self.config.substeps,
        )

    def _look_ahead(self, k_prev: int) -> None:
        """A valid command for cycle k_prev arrived: integrate to t_{k_prev+1} now, in the
        idle time before SYNC(k_prev+1), so that the answer to that SYNC is only frames.
        Speculative: _advance uses it only if the torque it then applies is the same."""
        torque = self._limited(self.pending.torque_nm)
        self._ahead = (k_prev, self.applied_nm, torque, self._integrate_period(k_prev, torque))

    def _advance(self, k_prev: int, k: int) -> None:
        new_torque = self._command_torque()
        ahead, self._ahead = self._ahead, None
        if ahead is not None and ahead[:3] == (k_prev, self.applied_nm, new_torque):
            self.state = ahead[3]
            self.stats.look_ahead_used += 1
        else:
            self.state = self._integrate_period(k_prev, new_torque)
        self.applied_nm = new_torque
        # cycles skipped by the controller (k > k_prev + 1): hold the torque
        period = self.config.period_s
        for j in range(k_prev + 1, k):
            self.state = rk4_step(
                self.plant,
                self.exo,
                self.state,
                j * period,
                self.applied_nm,
                period,
                self.config.substeps,
            )

    def _answer(self, k: int) -> None:
        t = k * self.config.period_s
        cfg = self.config
        for axis in Axis:
            d = self.drives[axis]
            # periodic, and at once on a change of state or faults (like a CANopen EMCY)
            if k % self.status_every == 0 or self._reported.get(axis) != (d.state, d.faults):
                self._reported[axis] = (d.state, d.faults)
                self._send(
                    DriveStatus(
                        axis=axis,
                        state=d.state,
                        fault_bits=int(d.faults),
                        applied_torque_nm=self.applied_nm[axis],
                    ),
                    t,
                )
        if k % self.imu_every == 0:
            p, q, r = self.exo.vehicle_rate_rad_s(t)
            self._send(VehicleRates(p_rad_s=p, q_rad_s=q, r_rad_s=r), t)
        if k % self.truth_every == 0:
            self._send(TruthAngles(angle_rad=self.state.angle_rad), t)
            self._send(TruthDisturbance(disturbance_rad_s2=self.exo.disturbance_rad_s2(t)), t)
        noise = (
            self.rng.normal(0.0, cfg.rate_noise_rad_s, 3)
            if cfg.rate_noise_rad_s > 0
            else (0.0, 0.0, 0.0)
        )
        for axis in Axis:
            d = self.drives[axis]
            self._send(
                AxisFeedback(
                    axis=axis,
                    angle_rad=self.state.angle_rad[axis],
                    rate_rad_s=self.state.rate_rad_s[axis] + float(noise[axis]),
                    sync_counter=k % 256,
                    encoder_valid=True,
                    drive_enabled=d.state is DriveState.ENABLED,
                    drive_fault=d.state is DriveState.FAULT,
                ),
                t,
            )

    # ------------------------------------------------------------------ own process
    def serve(
        self,
        idle_timeout_s: float,
        max_cycles: int | None = None,
        now_s: Callable[[], float] = time.monotonic,
        busy_poll: bool = False,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        """Blocking service loop for a separate process: returns when no SYNC came for
        idle_timeout_s of `now_s` time (the controller is gone: torque is removed), or after
        answering max_cycles SYNCs. Only SYNC resets the timeout: other nodes talking on the
        bus do not keep a lost controller's torque applied. busy_poll: read the bus without
        blocking in a loop (for a process on its own core: it answers sooner).
        should_stop: polled at least every 0.1 s; True removes torque and returns. A bus
        error is not a SYNC: it is counted (bus_errors) and the timeout runs on."""
        last_sync_s = now_s()
        while max_cycles is None or self.stats.syncs < max_cycles:
            msg = None
            while msg is None:
                remaining_s = last_sync_s + idle_timeout_s - now_s()
                if remaining_s <= 0.0 or (should_stop is not None and should_stop()):
                    self.remove_torque()
                    return
                msg = self._recv(0.0 if busy_poll else min(remaining_s, 0.1))
            syncs = self.stats.syncs
            self.handle(msg)
            if self.stats.syncs != syncs:
                last_sync_s = now_s()

    def remove_torque(self) -> None:
        """Lost controller: drives to FAULT (WATCHDOG), torque 0, status sent once."""
        self.applied_nm = ZERO3
        t = (self.cycle or 0) * self.config.period_s
        for axis in Axis:
            d = self.drives[axis]
            if d.state is not DriveState.FAULT:
                d.state, d.faults = DriveState.FAULT, d.faults | DriveFault.WATCHDOG
                self.stats.watchdog_trips += 1
            self._send(
                DriveStatus(
                    axis=axis, state=d.state, fault_bits=int(d.faults), applied_torque_nm=0.0
                ),
                t,
            )

    # ------------------------------------------------------------------ free running
    def serve_free_running(
        self,
        clock,
        send_period_s: float,
        duration_s: float,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        """Drives that do not answer SYNC: every send_period_s of `clock` time the plant
        advances with the latest valid command (any counter) and the three feedback frames
        go out with the drive's own counter. A command older than watchdog_cycles send
        periods removes torque (WATCHDOG)."""
        k = 0
        latest: TorqueCommand | None = None
        age = 0
        while k * send_period_s < duration_s:
            if not _sleep_until(clock, k * send_period_s, should_stop):
                self.remove_torque()
                return
            while (msg := self._recv(0.0)) is not None:
                result = self.decoder.decode(msg)
                if not isinstance(result, Rejection) and isinstance(result.sample, TorqueCommand):
                    latest, age = result.sample, 0
            self.pending = latest if age == 0 else None
            if k > 0:
                self.cycle = k - 1
                self._advance_free(send_period_s)
            self.cycle = k
            self.stats.syncs += 1
            self._answer(k)
            age += 1
            k += 1

    def _recv(self, timeout_s: float) -> can.Message | None:
        """The next frame within timeout_s, or None; a bus error is counted (bus_errors)
        and reads as no frame (after a pause of up to 1 ms, so a dead bus is no spin)."""
        try:
            return self.bus.recv(timeout=timeout_s)
        except can.CanError:
            self.stats.bus_errors += 1
            time.sleep(min(timeout_s, 0.001))
            return None

    def _advance_free(self, dt_s: float) -> None:
        new_torque = self._command_torque()
        self.state = rk4_step(
            self.plant,
            self.exo,
            self.state,
            self.cycle * dt_s,
            new_torque,
            dt_s,
            self.config.substeps,
        )
        self.applied_nm = new_torque


def _sleep_until(clock, deadline_s: float, should_stop: Callable[[], bool] | None) -> bool:
    """clock.sleep_until(deadline_s), looking at should_stop at least every 0.1 s on the
    way; False (and at once) if it asked to stop."""
    while should_stop is not None:
        if should_stop():
            return False
        now = clock.now_s()
        if now >= deadline_s - 0.1:
            break
        clock.sleep_until(now + 0.1)
    clock.sleep_until(deadline_s)
    return True
