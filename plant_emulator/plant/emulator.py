"""The plant emulator on the bus: three axis drives with encoders, the vehicle IMU and the
emulation-only truth, answering like the real gimbal's drives.

Time semantics (SYNC policy): the emulated plant's time is the SYNC counter. On SYNC(k)
the emulator advances the plant from t_{k-1} to t_k = k T: the torque of the previous
command holds until t_{k-1} + actuation_delay_s, then TORQUE_CMD(k-1) applies if it
arrived before SYNC(k); a later one is LATE_COMMAND and not applied, and the drive keeps
the last torque. Then it samples the encoders at t_k and answers: drive status, IMU and
truth frames at their rates first, the three AXIS_FB(k) last (so a reader that has all
three feedback frames has everything of cycle k). A run whose deadlines are met thus
gives the same frames in real time and in lockstep.

Drive supervision (plant_emulator.plant.drive: every DRIVE_STATUS fault bit, its condition
and reaction) runs on the node's clock, not on SYNC counts: `clock` (a RealtimeClock:
the wall clock) in real time; without one, lockstep virtual time, t_k of the last SYNC,
which a bench can move on with advance_time() when the controller is gone. The command
watchdog trips command_timeout_s after the last valid TORQUE_CMD was received: checked
at every actuation instant t_j + delay (skipped cycles included) and between frames
(serve() wakes up for it), so torque goes off within the timeout even when SYNC stops;
the status goes out at once. In lockstep without a bench clock, time stops with SYNC,
and so does the plant: the torque that stays on then acts on nothing, and serve()'s
idle timeout (wall clock) removes it.

Faults (plant_emulator.faults): a FaultPlan's frame faults act on the frames the node
sends and receives (a FaultBus around its bus); its node faults (drive_disable,
encoder_fail) act on the drive model at each sample instant.

Where each part lives: the drives' command acceptance, watchdog and checks in
plant_emulator.plant.drive_bank; the plant over a period with the actuation delay in
.integration; the frames of a cycle in .answer; the fault hooks in .fault_hooks; the
own-process loops (lockstep and free running) in .serve; the configuration and counters
in .emulator_config. This module is the node: its clock and its cycle.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from controller.errors import CodecError
from controller.laws.model import ZERO3, Vec3
from controller.spec.scenario import Scenario
from controller.wire.bus_log import received_copy
from controller.wire.codec import Decoder, Encoder, Rejection, RejectReason
from controller.wire.fd_keys import check_fd_link
from controller.wire.samples import (
    ControllerStatus,
    DriveFault,
    Identity,
    Sample,
    Sync,
    TorqueCommand,
)
from controller.wire.specs import TORQUE_CMD, TORQUE_CMD_FD, frame_ids_sent_by
from controller.wire.wire_hash import identity_matches
from plant_emulator.faults.injector import FaultInjector
from plant_emulator.faults.spec import FaultPlan
from plant_emulator.plant.answer import CycleFrames
from plant_emulator.plant.drive_bank import DriveBank
from plant_emulator.plant.dynamics import Exogenous, PlantState
from plant_emulator.plant.emulator_config import (  # noqa: F401 (re-exported)
    DEFAULT_TIMEOUT_PERIODS,
    EmulatorConfig,
    EmulatorStats,
    check_timeout,
)
from plant_emulator.plant.fault_hooks import NO_NODE_FAULTS, NodeFaults, with_injector
from plant_emulator.plant.fd_nodes import FdNodes
from plant_emulator.plant.inertial import TruthSample, scenario_sensors
from plant_emulator.plant.integration import PeriodIntegrator
from plant_emulator.plant.rate_frames import InertialFrames
from plant_emulator.plant.serve import serve_free_running, serve_lockstep

# What the emulated nodes transmit (the drives, the vehicle IMU, the emulator's truth
# frames): dropped on receive before decoding, like a CAN controller's acceptance filter.
OWN_IDS = frame_ids_sent_by("DRV_PHI", "DRV_PSI", "DRV_THETA", "IMU", "PGYRO", "EMU")
_COMMANDS = (TORQUE_CMD, TORQUE_CMD_FD)  # the drives' commands (classical, fd)


class EmulatorNode:
    """The emulated gimbal on one bus. Call poll() (in-process) or serve() (own process).

    clock: the node's clock (an object with now_s(), e.g. controller.node.clock.RealtimeClock)
    for real time; None (default): lockstep virtual time (see the module docstring).
    faults: a FaultPlan injected at this node (frames it sends and receives, its drives).
    fd: the fd profile's nodes (plant_emulator.plant.fd_nodes.FdNodes: the emulated
    senders' keys and K_CTRL), given exactly when config.wire_profile is fd.
    sample_sink: set it to a callable to be handed every sample the node's decoder accepts
    in handle(), in the order received (a bench's trace: bus_trace.TraceBuilder.add).
    truth_sink: a callable handed the TruthSample of every SYNC's t_k (--truth, inertial
    scoring); None (default) costs nothing.
    drive_bank, integrator, frames: the drives, the plant's integration, the frames sent
    (see the module docstring); case_imu / platform_gyro: the scenario's [sensors]
    (VEHICLE_RATES; a platform-rate frame's inertial.platform_gyro_sample on SYNC).
    state / applied_nm: the plant state and the torque acting now; pending: the valid
    command for the current cycle.
    """

    def __init__(
        self,
        bus: can.BusABC,
        scenario: Scenario,
        config: EmulatorConfig,
        *,
        recorder: can.Listener | None = None,
        exo: Exogenous | None = None,
        clock=None,
        faults: FaultPlan | None = None,
        fd: FdNodes | None = None,
    ) -> None:
        self.scenario = scenario
        self.fd = fd
        check_fd_link(config.wire_profile, fd, "emulator")
        self.profile = config.wire_profile
        self.config = config
        self.recorder = recorder
        self.sample_sink: Callable[[Sample], None] | None = None
        self.clock = clock
        self.bus = bus
        self.cycle: int | None = None  # k of the last SYNC
        self.injector: FaultInjector | None = None
        self.set_faults(faults if faults is not None else FaultPlan())
        # exogenous inputs: the scenario's sinusoids, or the same interface (a field recording)
        exo = exo if exo is not None else Exogenous(scenario.disturbance, scenario.vehicle)
        self.stats = EmulatorStats()
        self.integrator = PeriodIntegrator(scenario.plant, exo, config, self.stats)
        bank = self.drive_bank = DriveBank(config, self.stats, scenario.drive_safety,
                                           scenario.nominal, self, scenario.initial_angle_rad)
        self.drives = bank.drives
        self.frames = CycleFrames(self._send, bank, config, fd)
        self.case_imu, self.platform_gyro = scenario_sensors(
            scenario.sensors, exo, config.period_s, self.frames.imu_every * config.period_s,
            delta_angles=fd is not None)
        self.frames.vehicle_rates = self.case_imu.rates_rad_s
        self.frames.platform_gyro = self.platform_gyro if fd is not None else None
        self.frames.inertial = InertialFrames.of(scenario.sensors, exo, self.frames.schedule,
                                                 config.period_s, lambda: self._node_faults)
        self.truth_sink: Callable[[TruthSample], None] | None = None
        self.state = PlantState(scenario.initial_angle_rad, scenario.initial_rate_rad_s)
        self.applied_nm: Vec3 = ZERO3  # torque acting now
        self.encoder = Encoder()
        self.decoder = Decoder(profile=self.profile)
        self.pending: TorqueCommand | None = None  # valid command for the current cycle
        self._virtual_s = 0.0  # lockstep: t_k of the last SYNC, or later (advance_time)
        self._sync_s = 0.0  # node time at which the last SYNC was handled
        self.silenced = False
        self._cycle_known = False  # the cycle number came from a CTRL_STATUS yet

    # ------------------------------------------------------------------ faults
    def set_faults(self, plan: FaultPlan) -> None:
        """Inject `plan` from now on (its counts start at zero; its times stay those of
        the node's clock). The bus is wrapped in a FaultBus the first time it is needed."""
        self.faults = plan
        self._node_faults = NodeFaults(plan)
        if not plan and self.injector is None:
            return
        self.injector = FaultInjector(plan, self.config.period_s, self.clock)
        if self.cycle is not None:
            self.injector.resume_at(self.cycle, self.now_s())
        self.bus = with_injector(self.bus, self.injector, OWN_IDS)

    def fault_counts(self) -> dict[str, int]:
        """Per fault of the plan ("index:kind:target"): frames affected (node faults: samples)."""
        frame_counts = self.injector.counts() if self.injector is not None else {}
        return self._node_faults.counts(frame_counts)

    # ------------------------------------------------------------------ clock
    def now_s(self) -> float:
        """The node's clock, s: the injected clock, or lockstep virtual time."""
        return self.clock.now_s() if self.clock is not None else self._virtual_s

    def advance_time(self, t_s: float) -> bool:
        """Lockstep bench: the virtual clock moves on to t_s without a SYNC (a controller
        that is gone); the drives run their checks (the command watchdog) and the faults
        their due frames. True if frames were sent."""
        if self.clock is not None:
            raise ValueError("advance_time() is for lockstep nodes (built without a clock)")
        self._virtual_s = max(self._virtual_s, t_s)
        if self.injector is not None:
            self.injector.advance_to(t_s)
        return self.poll()

    def set_plant_state(self, state: PlantState) -> None:
        """Bench aid: the plant is in `state` from now on (its look-ahead is dropped)."""
        self.state = state
        self.integrator.ahead = None

    # ------------------------------------------------------------------ input
    def handle(self, msg: can.Message) -> bool:
        """Process one frame; True if frames were sent in answer."""
        if msg.arbitration_id in OWN_IDS and not msg.is_extended_id:
            return False  # an echo of our own frame
        fd = self.fd  # fd: TORQUE_CMD_FD and FRESHNESS_SYNC judged by their MAC first
        verdict = None if fd is None else fd.authenticate(msg, self.decoder, self.now_s(),
                                                          self.drive_bank)
        result = None if verdict is False else self.decoder.decode(msg)
        if self.recorder is not None:
            # a drive's log holds the SYNCs and commands it saw, so that it can be checked
            # on its own (the implicit freshness needs the SYNCs), stamped with plant time
            t_s = self.decoder.cycle * self.config.period_s
            self.recorder(received_copy(msg, t_s, keep_channel=False))
        if result is None:  # refused by its MAC: never judged, never acted on
            return False
        if isinstance(result, Rejection):
            if result.check is not RejectReason.UNKNOWN_ID:
                self.stats.rejected += 1
            if result.message_name in _COMMANDS and self.cycle is not None:
                self.drive_bank.reject(bytes(msg.data), result.check)
            return False
        sample = result.sample
        if fd is not None and (sample := fd.screen(sample, verdict)) is None:
            return False  # (never: a MAC'd frame not verified above)
        if self.sample_sink is not None:
            self.sample_sink(sample)
        if isinstance(sample, Sync):
            return self._on_sync(self.decoder.cycle)  # the decoder unwrapped the counter
        if isinstance(sample, TorqueCommand):
            self._on_command(sample, bytes(msg.data))
        elif isinstance(sample, ControllerStatus):
            if self.drive_bank.cleared_by(sample):
                self.drive_bank.clear(self.now_s)
        elif isinstance(sample, Identity) and sample.node == "CTRL":
            if not identity_matches(sample, self.profile):
                self.drive_bank.latch_all(DriveFault.PROTOCOL_MISMATCH)
            if self.frames.identity_cycle != self.cycle:
                self.frames.identified = False  # a (new) controller announced itself
        return False

    def poll(self) -> bool:
        """Handle every frame waiting on the bus (no blocking), then run the drives' checks
        between SYNCs; True if anything was sent."""
        sent = False
        recv, handle = self.bus.recv, self.handle
        while (msg := recv(timeout=0.0)) is not None:
            sent = handle(msg) or sent
        return self.supervise() or sent

    def supervise(self) -> bool:
        """The drives' own periodic checks between frames (the command watchdog on the
        node's clock); status frames at once on a change. True if any was sent. Nothing
        before the first SYNC (supervision starts with it)."""
        if self.silenced or self.cycle is None:
            return False
        self.drive_bank.check_watchdog(self.now_s())
        t = (self.cycle or 0) * self.config.period_s
        return self.frames.report_changes(t, self.applied_nm)

    def _on_command(self, cmd: TorqueCommand, data: bytes) -> None:
        if self.cycle is None:
            return
        if not self.drive_bank.accept(cmd, data, self.cycle, self.pending):
            return
        self.pending = cmd
        self.drive_bank.last_command_s = self.now_s()
        if self.config.look_ahead:
            torque = self.drive_bank.limited(cmd.torque_nm)
            self.integrator.look_ahead(self.cycle, self.state, self.applied_nm, torque)

    # ------------------------------------------------------------------ the cycle
    def _on_sync(self, k: int) -> bool:
        """SYNC(k): the plant from t_{k-1} to t_k, then the frames of cycle k."""
        if k == self.cycle:
            self.stats.duplicate_syncs += 1  # a copy of this cycle's SYNC: answered once
            return False
        if self.silenced or (
            self.config.silence_after_cycle is not None and k > self.config.silence_after_cycle
        ):
            self.silenced = True
            return False
        if not self._cycle_known:
            self._relabel_on_first_resync(k)
        if self.cycle is not None:
            self._advance(self.cycle, k)
        self.cycle = k
        self._virtual_s = max(self._virtual_s, k * self.config.period_s)
        self._sync_s = self.now_s()
        if self.drive_bank.last_command_s is None:  # supervision starts with the first SYNC
            self.drive_bank.last_command_s = self._sync_s
        self.pending = None
        self.stats.syncs += 1
        self._answer(k)
        return True

    def _relabel_on_first_resync(self, k: int) -> None:
        """A drive started while the controller runs takes the cycle from the first SYNC's
        8-bit counter, a guess; the first CTRL_STATUS gives the real one. That jump is a
        new name for the same time, not time that passed: the plant is not integrated over
        it (node time and the watchdog move with it). A jump a SYNC can make (1..255
        cycles), or a later resync, is integrated as usual."""
        if self._cycle_known or not self.decoder.resynced:
            return
        self._cycle_known = True
        if self.cycle is None or 0 < k - self.cycle < 256:
            return
        shift_s = (k - 1 - self.cycle) * self.config.period_s
        self.cycle = k - 1
        self._virtual_s += shift_s
        if self.clock is None:
            self._sync_s += shift_s
            if self.drive_bank.last_command_s is not None:
                self.drive_bank.last_command_s += shift_s
        self.integrator.ahead = None
        if self.injector is not None:
            self.injector.resume_at(self.cycle, self.now_s())

    def _advance(self, k_prev: int, k: int) -> None:
        """The plant from t_{k_prev} to t_k (torque from the drives' command acceptance)."""
        bank, sync_s = self.drive_bank, self._sync_s
        torque = bank.command_torque(
            self.pending, self.applied_nm, sync_s + self.config.actuation_delay_s
        )
        self.state, self.applied_nm = self.integrator.advance(
            k_prev, k, self.state, self.applied_nm, torque, bank, sync_s
        )

    def _answer(self, k: int) -> None:
        """The drives' checks at t_k, then the frames of cycle k (see CycleFrames.answer),
        the feedback answering the SYNC seen last (free running: the last seen)."""
        self._sample_drives(self.now_s())
        self.frames.answer(k, self.state, self.applied_nm, self.integrator.exo,
                           self.decoder.cycle, self.truth_sink)

    def _sample_drives(self, t_s: float) -> None:
        """The drives' checks at the sample instant: enable inputs and encoders (the node
        faults of the plan at t_s), finite readings (ENCODER), over-speed."""
        node_faults = self._node_faults
        faults = node_faults.at(t_s) if node_faults.faults else NO_NODE_FAULTS
        self.drive_bank.sample(self.state, *faults)

    def _send(self, sample, t_s: float) -> bool:
        """Encode, send and record one sample stamped t_s; False if it was not (counted)."""
        try:
            msg = self.encoder.encode_frame(sample, t_s)  # the frame, no Encoded built
        except CodecError:
            self.stats.encode_errors += 1
            return False
        if self.fd is not None and not self.fd.sign(msg):
            self.encoder.take_back(msg)  # never on the wire, as a refused send below
            return False  # no freshness to sign under (counted by the fd nodes)
        try:
            self.bus.send(msg)
        except can.CanError:
            self.encoder.take_back(msg)  # never on the wire: its alive counter not spent
            self.stats.send_errors += 1
            return False
        self.stats.frames_sent += 1
        if self.recorder is not None:
            msg.is_rx = False
            self.recorder(msg)
        return True

    # ------------------------------------------------------------------ own process
    def serve(self, idle_timeout_s: float, max_cycles: int | None = None,
              now_s: Callable[[], float] = time.monotonic, busy_poll: bool = False,
              should_stop: Callable[[], bool] | None = None) -> None:
        """Blocking service loop for a separate process, answering SYNCs until none came
        for idle_timeout_s (see plant_emulator.plant.serve.serve_lockstep)."""
        serve_lockstep(self, idle_timeout_s, max_cycles, now_s, busy_poll, should_stop)

    def serve_free_running(
        self,
        clock,
        send_period_s: float,
        duration_s: float,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        """Drives that do not answer SYNC, sending every send_period_s of `clock` time
        (see plant_emulator.plant.serve.serve_free_running)."""
        serve_free_running(self, clock, send_period_s, duration_s, should_stop)

    def remove_torque(self) -> None:
        """Lost controller: drives to FAULT (WATCHDOG), torque 0, status sent once."""
        self.applied_nm = ZERO3
        self.drive_bank.trip_watchdog()
        self.frames.report_all((self.cycle or 0) * self.config.period_s, self.applied_nm)
