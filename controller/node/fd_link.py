"""The controller's side of the fd profile: its MAC'd frames and the MACs it verifies.

At start (:meth:`FdLink.start`, before the first frame of the run) the reset counter is
incremented and persisted (:mod:`controller.wire.fd_freshness`); if that fails the node
latches FRESHNESS and sends no MAC'd frame at all (no TORQUE_CMD_FD: the drives' command
watchdog stops them), and it cannot arm.  Then:

* FRESHNESS_SYNC (R, k, MAC with K_CTRL) before the first SYNC and in its slot every 100 ms;
* TORQUE_CMD_FD(k) MAC'd with K_CTRL over FV = R << 40 | k;
* every received AXIS_FD_*, PLATFORM_RATES_FD and CASE_RATES_FD verified with its sender's
  key under FV = R << 40 | k' (k' rebuilt by the codec from the low bits the frame carries)
  and accepted only above the last FV of its ID.  A failure is a rejected frame (counted:
  ``mac_failures``, ``replay_rejected``; an AXIS_FD also ``feedback_rejected``, its axis
  held);
  :data:`~controller.wire.frame_mac.MAC_FAILURE_LIMIT` MAC failures within
  :data:`~controller.wire.frame_mac.MAC_FAILURE_WINDOW_S` latch MAC_FAILURE (FaultBits2,
  summarized as ControllerFault.COMMS: a controlled stop on the feedback that still
  verifies, then FAULT).

The verified fd samples are handled as the classical ones (AXIS_FD decoded into
AxisFeedback; the rate frames have CASE_RATES' and PLATFORM_RATES' fields): the rest of the
node does not know the profile.
"""

from __future__ import annotations

from collections.abc import Callable

from controller.enums import WireProfile
from controller.node.lifecycle import Lifecycle
from controller.wire.fd_freshness import FreshnessError, FreshnessReceiver
from controller.wire.fd_keys import FdKeys
from controller.wire.frame_mac import (
    CYCLE_NUMBER_BITS,
    FailureWindow,
    FrameMac,
    freshness_value,
)
from controller.wire.profiles import profile_view
from controller.wire.samples import (
    AxisFeedback,
    AxisFeedbackFd,
    ControllerFault,
    ControllerWarning,
    FaultBits2,
    FreshnessSync,
    TorqueCommandFd,
    WarningBits2,
)
from controller.wire.specs import (
    AXIS_FD,
    CASE_RATES_FD,
    FRESHNESS_SYNC,
    PLATFORM_RATES_FD,
    TORQUE_CMD_FD,
    every_cycles,
    message_specs,
)

FD_COUNTERS = ("mac_failures", "replay_rejected", "freshness_rejected", "frames_verified")
"""What :attr:`FdLink.counts` counts (CTRL_COUNTERS2 group 7 carries the first two)."""

_NO_STOP = (False, False, False)

# AxisFeedback and TorqueCommandFd built through their slots, as the compiled codec builds
# its samples (controller.wire.codegen): a frozen dataclass's __init__ sets each field with
# object.__setattr__, three times the cost (a TORQUE_CMD_FD every cycle)
_new = object.__new__
_FB_SET = tuple(AxisFeedback.__dict__[f].__set__ for f in (
    "axis", "angle_rad", "rate_rad_s", "cycle", "encoder_valid", "drive_enabled", "drive_fault"))
_TC_SET = tuple(TorqueCommandFd.__dict__[f].__set__ for f in (
    "cycle", "torque_nm", "stop_request", "stop_immediate", "mac"))


def classical_feedback(s: AxisFeedbackFd) -> AxisFeedback:
    """The AxisFeedback fields of a verified AXIS_FD (the same values: its other fields, the
    drive's safe-stop state and applied torque, the controller does not read)."""
    out = _new(AxisFeedback)
    a, b, c, d, e, f, g = _FB_SET
    a(out, s.axis)
    b(out, s.angle_rad)
    c(out, s.rate_rad_s)
    d(out, s.cycle)
    e(out, s.encoder_valid)
    f(out, s.drive_enabled)
    g(out, s.drive_fault)
    return out


class FdLink:
    """The fd profile at the controller (see the module docstring).

    keys: the six senders' keys; reset_counter: the persisted reset counter (a
    :class:`~controller.wire.fd_freshness.ResetCounterFile`, or a MemoryResetCounter on a
    bench); period_s: the control period (FRESHNESS_SYNC's slot and rate in cycles).
    """

    def __init__(self, keys: FdKeys, reset_counter, period_s: float) -> None:
        self.keys = keys
        self.store = reset_counter
        self.specs = message_specs()
        self.receiver = FreshnessReceiver()
        self.window = FailureWindow()
        self.counts: dict[str, int] = dict.fromkeys(FD_COUNTERS, 0)
        self._faults2 = FaultBits2(0)  # FRESHNESS (MAC_FAILURE is the lifecycle's: faults2)
        self.warnings2 = WarningBits2(0)
        self.reset_counter: int | None = None
        self.announced = False  # FRESHNESS_SYNC sent at start
        self.sync_every = every_cycles(FRESHNESS_SYNC, period_s)
        # FRESHNESS_SYNC's slot (GenMsgSlot) in its period of cycles
        self.sync_slot = profile_view(WireProfile.FD).by_name[FRESHNESS_SYNC].slot
        ctrl = keys.of("CTRL")
        # what the controller signs and verifies: one FrameMac per frame ID, built once
        self._signers = {s.frame_id: FrameMac(ctrl, s.frame_id, s.crc_length)
                         for s in (self.specs[TORQUE_CMD_FD], self.specs[FRESHNESS_SYNC])}
        received = (*(self.specs[n] for n in AXIS_FD.values()), self.specs[CASE_RATES_FD],
                    self.specs[PLATFORM_RATES_FD])
        self.specs_by_id = {s.frame_id: s for s in received}
        # per received ID, its FrameMac (built once: the hot path looks up one)
        self._macs = {s.frame_id: FrameMac(keys.of_message(s.name), s.frame_id, s.crc_length)
                      for s in received}
        self._taken: dict[int, bytes] = {}  # per ID: the bytes of the last frame taken
        self._feedback_ids = frozenset(self.specs[n].frame_id for n in AXIS_FD.values())
        self._verifiers = {fid: self._verifier(mac) for fid, mac in self._macs.items()}
        self._period_s = period_s
        self._life: Lifecycle | None = None
        self._now_s = None

    # ----------------------------------------------------------------- start
    def start(self, life: Lifecycle, now_s) -> None:
        """Persist the next reset counter before any MAC'd frame (FRESHNESS on failure)."""
        self._life, self._now_s = life, now_s
        try:
            self.reset_counter = self.store.advance()
        except FreshnessError:
            self.reset_counter = None
            self._faults2 |= FaultBits2.FRESHNESS
            life.fault(ControllerFault.COMMS)
            return
        self.receiver.master(self.reset_counter)

    @property
    def faults2(self) -> FaultBits2:
        """The fd link's CTRL_STATUS2 fault bits: FRESHNESS, and MAC_FAILURE while the
        lifecycle holds it (latched there, so that the operator's CLEAR_FAULTS clears it
        and the next session's window trips it again)."""
        life, own = self._life, self._faults2
        if life is None or not life.faults2:  # every cycle of a run without a fault:
            return own  # no Flag arithmetic (two Python-level enum calls a cycle less)
        return own | (life.faults2 & FaultBits2.MAC_FAILURE)

    @property
    def can_sign(self) -> bool:
        return self.reset_counter is not None

    # ----------------------------------------------------------------- sending
    def torque_command(self, k: int, torque_nm, stop_request=_NO_STOP,
                       stop_immediate: bool = False) -> TorqueCommandFd:
        """TORQUE_CMD_FD(k) with the stop requests in force (its MAC: :meth:`sign`); built
        through its slots, as the AxisFeedback above (one every cycle)."""
        out = _new(TorqueCommandFd)
        a, b, c, d, e = _TC_SET
        a(out, k)
        b(out, torque_nm)
        c(out, stop_request)
        d(out, stop_immediate)
        e(out, 0)
        return out

    def freshness_sync(self, k: int) -> FreshnessSync:
        return FreshnessSync(reset_counter=self.reset_counter or 0, cycle_number=k, mac=0)

    def sync_due(self, k: int) -> bool:
        """FRESHNESS_SYNC in cycle k (after TORQUE_CMD_FD): its slot of every 100 ms."""
        return k % self.sync_every == self.sync_slot and self.reset_counter is not None

    def sign(self, msg, sample) -> bool:
        """Put the MAC into an encoded TORQUE_CMD_FD / FRESHNESS_SYNC (False: it must not
        be sent, no reset counter was persisted); other frames pass unchanged."""
        signer = self._signers.get(msg.arbitration_id)
        if signer is None:
            return True
        r = self.reset_counter
        if r is None:
            return False
        k = sample.cycle if type(sample) is TorqueCommandFd else sample.cycle_number
        msg.data = signer.sign(msg.data, (r << CYCLE_NUMBER_BITS) | k)
        return True

    # ----------------------------------------------------------------- receiving
    @property
    def received_ids(self) -> frozenset[int]:
        """The frame IDs whose MAC the controller verifies (AXIS_FD_*, the rate frames)."""
        return frozenset(self._macs)

    def accept(self, fid: int, data, cycle: int) -> bool:
        """True if the MAC'd frame ``fid`` of cycle ``cycle`` (rebuilt by the codec, the
        time master's: from the low bits the frame carries) is fresh and its MAC over the
        raw ``data`` verifies (its FV then recorded); else False, rejected and counted (the
        caller marks the cycle; the receiver's check,
        :meth:`~controller.wire.fd_freshness.FreshnessReceiver.verify_cycle`)."""
        return self._verifiers[fid](data, cycle)

    def verifier(self, fid: int) -> Callable[[bytes, int], bool]:
        """:meth:`accept` of the received ID ``fid``, bound once: ``verify(data, cycle)``
        (the node's hot path calls it for every MAC'd frame, through the codec's
        authenticating decoder: :meth:`controller.wire.codec.Decoder.auth_function`)."""
        return self._verifiers[fid]

    def _verifier(self, mac: FrameMac) -> Callable[[bytes, int], bool]:
        receiver = self.receiver
        verify_cycle, counts, reject = receiver.verify_cycle, self.counts, self._reject
        fid, taken = mac.frame_id, self._taken

        def verify(data, cycle: int) -> bool:
            why = verify_cycle(mac, data, cycle)
            if why is None:
                counts["frames_verified"] += 1
                taken[fid] = data
                return True
            # a replay under the very FV taken last (the guard's), with other bytes
            if why == "replay" and receiver.guard.last.get(fid) == freshness_value(
                    receiver.reset_counter, cycle) and bytes(taken.get(fid, data)) != bytes(data):
                why = "duplicate"
            reject(why, fid)
            return False

        return verify

    def _reject(self, why: str, fid: int | None = None) -> None:
        """``why``: verify_cycle's answer, or "duplicate": a second frame that verifies
        under the FV of the one taken, with other content.  A sender signs each FV once
        and follows SYNC only a cycle or two at a time (MAX_SYNC_STEP), so it is no replay
        but a sender made to sign early all the same (a fault of its own) or a second
        sender with one key: DUPLICATE_FRAME, and for
        AXIS_FD FEEDBACK_IMPLAUSIBLE (which of the two is current is unknown), as two
        frames of one counter are on the classical profile."""
        life = self._life
        if why == "duplicate":
            self.counts["replay_rejected"] += 1
            life.fault2(FaultBits2.DUPLICATE_FRAME)
            if fid in self._feedback_ids:
                life.fault(ControllerFault.FEEDBACK_IMPLAUSIBLE)
        elif why == "mac":
            self.counts["mac_failures"] += 1
            if self.window.record(self._now_s()) and not life.faults2 & FaultBits2.MAC_FAILURE:
                life.fault2(FaultBits2.MAC_FAILURE)  # COMMS; cleared by CLEAR_FAULTS
        elif why == "replay":
            self.counts["replay_rejected"] += 1
            self.warnings2 |= WarningBits2.REPLAY_REJECTED
        else:
            self.counts["freshness_rejected"] += 1
        life.warnings |= ControllerWarning.FEEDBACK_REJECTED
