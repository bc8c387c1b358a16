"""The emulated nodes on the fd profile: the drives verify what they act on and MAC what
they send, the platform gyro and the case IMU MAC their rate frames.

Both frames the drives verify are judged by their MAC before the drives' decoder judges
their E2E CRC and alive counter (:meth:`FdNodes.authenticate`): a frame that does not verify
is refused, counted and never decoded, so an unauthenticated copy of a genuine frame (its
counter, a valid CRC) takes no counter and latches no DOUBLE_COMMAND.

* FRESHNESS_SYNC: verified with K_CTRL; taken only at or above the highest reset counter
  accepted before (:class:`controller.wire.fd_freshness.FreshnessReceiver`), so the
  controller's frames of an earlier run never verify again; SYNC counters move its cycle on,
  one cycle at a time (MAX_SYNC_STEP): a larger step leaves the nodes without freshness,
  signing nothing, until the next one; no sender signs one (ID, FV) twice.
  One whose fresh FV fails its MAC counts toward the failure window below.
* TORQUE_CMD_FD: verified with K_CTRL under FV = R << 40 | k; a frame that fails (MAC,
  replay, no freshness) is refused before it acts: never applied, counted.
  :data:`~controller.wire.frame_mac.MAC_FAILURE_LIMIT` MAC failures within
  :data:`~controller.wire.frame_mac.MAC_FAILURE_WINDOW_S` are a compromised command: the
  drives' compromised-command stop (:meth:`plant_emulator.plant.drive_bank.DriveBank.
  compromised_command_stop`).
* AXIS_FD_* (K_DRV_*), PLATFORM_RATES_FD (K_PGYRO), CASE_RATES_FD (K_IMU): MAC'd under the
  controller's FV of the cycle they answer; the delta angles are the difference of the
  quantized accumulated angle (the remainder carried: the frames sum to the sensor's
  integral within half an LSB).
"""

from __future__ import annotations

from controller.enums import Axis, DriveState
from controller.wire.fd_freshness import FreshnessReceiver
from controller.wire.fd_keys import FdKeys
from controller.wire.frame_mac import CYCLE_NUMBER_BITS, FailureWindow, FrameMac
from controller.wire.samples import (
    AxisFeedbackFd,
    CaseRatesFd,
    DriveFault2,
    FreshnessSync,
    PlatformRatesFd,
    Sync,
    TorqueCommand,
    TorqueCommandFd,
)
from controller.wire.specs import (
    AXIS_FD,
    CASE_RATES_FD,
    FRESHNESS_SYNC,
    PLATFORM_RATES_FD,
    TORQUE_CMD_FD,
    message_specs,
)
from plant_emulator.plant.drive_bank import DriveBank

_VERIFIED_KINDS = (TorqueCommandFd, FreshnessSync)  # the samples of what authenticate verifies

FD_EMULATOR_COUNTERS = ("mac_failures", "replay_rejected", "freshness_rejected",
                        "commands_verified", "freshness_syncs", "freshness_syncs_refused",
                        "compromised_stops", "not_signed")


class DeltaQuantizer:
    """Delta angles on a wire LSB with the remainder carried (three axes)."""

    __slots__ = ("lsb_rad", "limit_rad", "_carry")

    def __init__(self, lsb_rad: float, limit_rad: float) -> None:
        self.lsb_rad, self.limit_rad = lsb_rad, limit_rad
        self._carry = [0.0, 0.0, 0.0]

    def step(self, delta_rad) -> tuple[tuple[float, float, float], bool]:
        """The wire's delta angles for the true ``delta_rad`` and whether one saturated."""
        lsb, limit, carry = self.lsb_rad, self.limit_rad, self._carry
        x, y, z = carry[0] + delta_rad[0], carry[1] + delta_rad[1], carry[2] + delta_rad[2]
        qx, qy, qz = round(x / lsb) * lsb, round(y / lsb) * lsb, round(z / lsb) * lsb
        saturated = abs(qx) > limit or abs(qy) > limit or abs(qz) > limit
        if saturated:  # clamp to the signal's range, the remainder carried on
            qx, qy, qz = (max(-limit, min(limit, q)) for q in (qx, qy, qz))
        carry[0], carry[1], carry[2] = x - qx, y - qy, z - qz
        return (qx, qy, qz), saturated


class FdNodes:
    """The fd profile at the emulator: keys of every emulated sender and K_CTRL.

    store: the drives' persisted freshness (a
    :class:`~controller.wire.fd_freshness.ResetCounterFile`: the highest reset counter they
    accepted, written before a FRESHNESS_SYNC of a new run is taken), so that after an
    emulator restart the controller's frames of an earlier run (a lower R), and of the run
    it restarted in (that R: its FVs since were not kept), stay refused: restarted drives
    take commands again from a restarted controller; None: kept in memory only (a bench
    that never restarts its emulator)."""

    def __init__(self, keys: FdKeys, store=None) -> None:
        self.keys = keys
        self.store = store
        specs = message_specs()
        self.receiver = FreshnessReceiver(  # after a restart: a new run's freshness only
            highest_reset_counter=store.read() if store is not None else 0,
            restarted=store is not None)
        self.window = FailureWindow()
        self.counts: dict[str, int] = dict.fromkeys(FD_EMULATOR_COUNTERS, 0)
        self.compromised = False  # the failure window tripped: the compromised-command stop
        ctrl, cmd, sync = keys.of("CTRL"), specs[TORQUE_CMD_FD], specs[FRESHNESS_SYNC]
        # what the emulated nodes verify and sign: one FrameMac per frame ID, built once
        self.command_id = cmd.frame_id
        self._cmd_mac = FrameMac(ctrl, cmd.frame_id, cmd.crc_length)
        self._cmd_counter_bits = cmd.freshness[1]
        self.sync_id = sync.frame_id
        self._sync_mac = FrameMac(ctrl, sync.frame_id, sync.crc_length)
        self._signers = {specs[n].frame_id: FrameMac(keys.of_message(n), specs[n].frame_id,
                                                     specs[n].crc_length)
                         for n in (*AXIS_FD.values(), PLATFORM_RATES_FD, CASE_RATES_FD)}
        self._signed: dict[int, int] = {}  # per ID: the last FV signed (never signed again)
        pr, cr = specs[PLATFORM_RATES_FD].signals, specs[CASE_RATES_FD].signals
        self.gyro_quantizer = DeltaQuantizer(pr["DeltaAngleX"].scale, pr["DeltaAngleX"].maximum)
        self.imu_quantizer = DeltaQuantizer(cr["DeltaAngleP"].scale, cr["DeltaAngleP"].maximum)

    # ----------------------------------------------------------------- receiving
    def authenticate(self, msg, decoder, now_s: float, bank: DriveBank) -> bool | None:
        """A received frame judged by its MAC before the drives' decoder judges anything
        else of it (SecOC before E2E: a frame that does not verify takes no alive counter
        and latches no DOUBLE_COMMAND or COMMAND_REJECTED): True, a TORQUE_CMD_FD or
        FRESHNESS_SYNC that verifies (the decoder's checks come next); False, one refused
        (counted; never decoded), a frame of either ID that fails a check before its MAC
        (frame kind, DLC) included: it cannot be authenticated, so it is an
        unauthenticated frame (a TORQUE_CMD_FD one counts as a MAC failure, toward the
        failure window), never a COMMAND_REJECTED stop; None, any other frame, or any
        before the first SYNC (no freshness to verify under; the drives take no command
        then).

        TORQUE_CMD_FD: verified under FV = R << 40 | k (k from the low bits it carries,
        :meth:`controller.wire.codec.Decoder.frame_cycle`); the failure window's trip is
        the drives' compromised-command stop.  FRESHNESS_SYNC: the freshness it carries,
        verified with K_CTRL and taken (:meth:`on_freshness_sync`)."""
        fid = msg.arbitration_id
        if fid == self.command_id:
            cycle = decoder.frame_cycle(msg)
            if cycle is None:
                return self.refuse_command(now_s, bank) if decoder.synced else None
            return self.verify_command(msg.data, cycle, now_s, bank)
        if fid == self.sync_id:
            raw = decoder.frame_raw(msg)
            if raw is None:
                self.counts["freshness_syncs_refused"] += 1
                return False
            return self.on_freshness_sync(bytes(msg.data), raw["ResetCounter"],
                                          raw["CycleNumber"], now_s, bank)
        return None

    def verify_command(self, data, cycle: int, now_s: float, bank: DriveBank) -> bool:
        """A TORQUE_CMD_FD frame of cycle ``cycle`` (its low bits are what counts): True if
        its MAC and freshness verify (its FV recorded); else refused and counted."""
        why = self.receiver.verify(self._cmd_mac, data, cycle, self._cmd_counter_bits)
        if why is None:
            self.counts["commands_verified"] += 1
            return True
        if why == "mac":
            return self.refuse_command(now_s, bank)
        self.counts["replay_rejected" if why == "replay" else "freshness_rejected"] += 1
        bank.stats.rejected += 1
        self._stop_if_compromised(bank)
        return False

    def refuse_command(self, now_s: float, bank: DriveBank) -> bool:
        """A TORQUE_CMD_FD that did not authenticate (its MAC failed, or it could not be
        checked: a frame check before the MAC failed): a MAC failure, counted toward the
        failure window whose trip is the compromised-command stop; False."""
        self.counts["mac_failures"] += 1
        self.compromised = self.window.record(now_s) or self.compromised
        bank.stats.rejected += 1
        self._stop_if_compromised(bank)
        return False

    def _stop_if_compromised(self, bank: DriveBank) -> None:
        if self.compromised and not bank.fault_bits2 & DriveFault2.MAC_FAILURE:
            self.counts["compromised_stops"] += 1
            bank.compromised_command_stop()

    def screen(self, sample, verdict: bool | None):
        """A decoded sample before the emulator acts on it (``verdict``: what
        :meth:`authenticate` said of its frame): a TORQUE_CMD_FD as its TorqueCommand; a
        SYNC moves the freshness on; None for a TORQUE_CMD_FD or FRESHNESS_SYNC that was not
        verified (never: a frame check that kept it from its MAC fails its decoding)."""
        kind = type(sample)
        if verdict is not True and kind in _VERIFIED_KINDS:
            return None
        if kind is TorqueCommandFd:
            return TorqueCommand(sample.cycle, sample.torque_nm, sample.stop_request,
                                 sample.stop_immediate)
        if kind is Sync:
            self.on_sync(sample.counter)
        return sample

    def on_freshness_sync(self, data: bytes, reset_counter: int, cycle_number: int,
                          now_s: float, bank: DriveBank) -> bool:
        """A FRESHNESS_SYNC judged (:meth:`FreshnessReceiver.judge_freshness_sync`): True if
        taken.  One whose fresh FV fails its MAC is a MAC failure toward the failure window,
        as a TORQUE_CMD_FD's is: else a forger could guess FRESHNESS_SYNC MACs without end
        (a success would move the drives' freshness, or persist a reset counter that keeps
        every genuine FRESHNESS_SYNC out).  The first of a new run (a restarted controller,
        authenticated by K_CTRL) lifts MAC_FAILURE, which no CTRL_STATUS lifts."""
        store, run = self.store, self.receiver.reset_counter
        why = self.receiver.judge_freshness_sync(
            self._sync_mac, data, reset_counter, cycle_number,
            store.persist if store is not None else None)
        if why is None:
            self.counts["freshness_syncs"] += 1
            if run is not None and reset_counter != run:  # a new run of the controller:
                self.compromised = False  # the compromised-command latch lifted (its other
                self.window = FailureWindow()  # bits: by its CTRL_STATUS, as ever)
                bank.fault_bits2 &= ~DriveFault2.MAC_FAILURE
            return True
        self.counts["freshness_syncs_refused"] += 1
        if why == "mac":
            self.counts["mac_failures"] += 1
            self.compromised = self.window.record(now_s) or self.compromised
            self._stop_if_compromised(bank)
        return False

    def on_sync(self, counter: int) -> None:
        self.receiver.on_sync(counter)

    # ----------------------------------------------------------------- sending
    def sign(self, msg) -> bool:
        """MAC an encoded AXIS_FD_* / PLATFORM_RATES_FD / CASE_RATES_FD in place (other
        frames unchanged): True; False, it must not be sent: its freshness is lost (a SYNC
        stepped k beyond MAX_SYNC_STEP, until the next FRESHNESS_SYNC) or its FV is not
        above the last one this sender signed for the ID, so no (key, ID, FV) is ever
        signed twice (counted: not_signed). Before a verified FRESHNESS_SYNC the MAC is of
        R = 0: the controller refuses such frames (it never persisted R = 0)."""
        fid = msg.arbitration_id
        signer = self._signers.get(fid)
        if signer is None:
            return True
        receiver = self.receiver  # its R (24 bits) and k (>= 0, 40 bits) were checked
        fv = ((receiver.reset_counter or 0) << CYCLE_NUMBER_BITS) | max(0, receiver.cycle)
        if receiver.lost or fv <= self._signed.get(fid, -1):
            self.counts["not_signed"] += 1
            return False
        self._signed[fid] = fv
        msg.data = signer.sign(msg.data, fv)
        return True

    @staticmethod
    def axis_feedback(axis: Axis, angle_rad: float, rate_rad_s: float, cycle: int, ok: bool,
                      drive, safety, applied_nm: float) -> AxisFeedbackFd:
        return AxisFeedbackFd(
            axis, angle_rad, rate_rad_s, cycle, ok, drive.state is DriveState.ENABLED,
            drive.state is DriveState.FAULT, safety.safe_state, safety.brake_state,
            safety.stop_source, applied_nm, int(drive.faults), 0)

    def case_rates(self, cycle: int, rates_rad_s, period_s: float) -> CaseRatesFd:
        delta, saturated = self.imu_quantizer.step(tuple(r * period_s for r in rates_rad_s))
        return CaseRatesFd(cycle, delta, True, saturated, False, False, 0)

    def platform_rates(self, cycle: int, gyro_sample) -> PlatformRatesFd:
        if gyro_sample is None:  # the gyro's first sample opens its interval
            return PlatformRatesFd(cycle, (0.0, 0.0, 0.0), False, False, False, True, 0)
        delta, saturated = self.gyro_quantizer.step(gyro_sample.delta_angle_rad)
        return PlatformRatesFd(cycle, delta, True, saturated or bool(gyro_sample.saturated),
                               False, False, 0)
