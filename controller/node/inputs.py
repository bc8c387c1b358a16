"""The node's reading side: SYNC(k) out, then the frames of cycle k in, each to its handler.

The read of cycle k sends SYNC(k mod 256) (and IDENTITY_CTRL at start and every 1000 ms),
then takes frames until the three AXIS_FB answering SYNC(k) are in, or until the input
deadline t_k + input_deadline_s (in lockstep against a peer in another process, a
wall-clock bound instead).  On the way: IMU rates, operator setpoint and authenticated
command frames, drive status, identities; a frame with one of the controller's own IDs
that it did not send is an INTRUSION; a frame the codec rejects is counted (a rejected
AXIS_FB marks the cycle).

Duplicate frames (wire plan, section 6): a frame whose E2E alive counter repeats that of the
frame of its ID accepted in the same cycle is an identical copy (counted: duplicate_frames)
or, with other content, a second sender: DUPLICATE_FRAME (FaultBits2), as the drives treat
two TORQUE_CMD of one cycle (DOUBLE_COMMAND).  Whichever of the two came first, the cycle's
content of that ID is not to be trusted; for a feedback frame FEEDBACK_IMPLAUSIBLE too
(torque off: there is no feedback to hold a controlled stop with).  On the fd profile only an
authenticated frame is judged so: a MAC'd frame's MAC and freshness are verified first, and
one that fails is a MAC failure that never reaches the decoder's CRC and counter checks.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from functools import partial

import can

from controller.enums import Axis, DriveState
from controller.node.drive_watch import DriveWatch
from controller.node.fd_link import FdLink, classical_feedback
from controller.node.feedback import Feedback
from controller.node.intrusion import Verdict
from controller.node.lifecycle import ACTIVE, Lifecycle
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorEvent, OperatorGate
from controller.node.outputs import OWN_IDS, Outputs
from controller.node.stats import CycleStats
from controller.wire.codec import Decoded, Decoder, Rejection
from controller.wire.samples import (
    AxisFeedback,
    AxisFeedbackFd,
    CaseRates,
    CaseRatesFd,
    ControllerFault,
    ControllerWarning,
    DriveFault,
    DriveSafety,
    DriveStatus,
    FaultBits2,
    Identity,
    OperatorAuth,
    OperatorSetpoint,
    PlatformRates,
    PlatformRatesFd,
    PointingSetpoint,
    Sample,
    Sync,
    VehicleRates,
    WarningBits2,
)
from controller.wire.schedule import cycle_schedule
from controller.wire.secoc import AuthReject
from controller.wire.specs import (
    IDENTITY,
    IDENTITY_CTRL,
    TORQUE_CMD,
    every_cycles,
    frame_id,
    message_specs_by_id,
)
from controller.wire.verdicts import REFUSED, VERIFIED
from controller.wire.wire_hash import identity_key, key_of, own_identity

_TORQUE_ID = frame_id(TORQUE_CMD)
LOCKSTEP_GIVE_UP = 15
"""Lockstep waits that ran out before any peer's frame (30 s at the default
lockstep_wait_s: a peer process still starting is waited for, one wait a cycle), after
which the peer is taken as absent, never started or gone after its idle timeout, and the
run ends there, in INIT (ControllerNode.run; `run` exits 4), instead of waiting
lockstep_wait_s per cycle for as many cycles as --duration asks."""
_SYNCS = tuple(Sync(counter=c) for c in range(256))  # SYNC(k mod 256): immutable, built once
# the IDs with an E2E alive counter: their accepted frame of the cycle is kept (duplicates)
_PROTECTED_IDS = frozenset(fid for fid, spec in message_specs_by_id().items() if spec.protected)
_FEEDBACK_IDS = frozenset(fid for fid, spec in message_specs_by_id().items()
                          if spec.name.startswith(("AXIS_FB", "AXIS_FD")))
# what a MAC'd frame's authenticating decoder answers that is not taken as it is
# (Inputs.handle, _authenticated): REFUSED / VERIFIED, None, a Rejection, a stand-in's
# AxisFeedbackFd
_NOT_TAKEN_AS_IS = frozenset({REFUSED.__class__, type(None), Rejection, AxisFeedbackFd})


class CycleInputs:
    """What one cycle's frames brought: feedback of this cycle per axis (a rejected
    AXIS_FB's axis has none: it is held), verified operator events."""

    __slots__ = ("feedback", "events")

    def __init__(self) -> None:
        self.feedback: dict[Axis, AxisFeedback] = {}
        self.events: list[OperatorEvent] = []


class Inputs:
    """The read of each cycle (see the module docstring); peer_poll and should_stop as
    for :class:`controller.node.runtime.ControllerNode`.

    sample_sink: a callable handed every sample the decoder accepts, in decode order.
    free_running: the latest AXIS_FB of each axis with its arrival time (the
    free_running input policy: drives that send without SYNC).
    """

    def __init__(
        self,
        bus: can.BusABC,
        clock,
        life: Lifecycle,
        feedback: Feedback,
        outputs: Outputs,
        operator: OperatorGate,
        config: LoopConfig,
        stats: CycleStats,
        counts: dict[str, int],
        *,
        peer_poll: Callable[[], bool] | None,
        should_stop: Callable[[], bool] | None,
        fd: FdLink | None = None,
    ) -> None:
        self.bus = bus
        self.fd = fd
        # the IDs of the MAC'd frames (none on a classical profile): dispatched by ID
        self._macd_ids = frozenset() if fd is None else fd.received_ids
        self.profile = profile = config.wire_profile  # the node checked it against fd
        self._own_identity = own_identity("CTRL", self.profile)
        self._identity_key = identity_key(self.profile)
        self.clock = clock
        self.peer_poll = peer_poll
        self.should_stop = should_stop
        self.sample_sink: Callable[[Sample], None] | None = None
        # we are the time master: k is ours; the frames of our wire profile only
        self.decoder = Decoder(follow_bus=False, profile=profile, views=True)
        self.schedule = schedule = cycle_schedule(profile)
        # how many AXIS_FB answer SYNC(k), by k mod the longest feedback period
        n = max(schedule.feedback_every(a) for a in Axis)
        self._feedback_due = tuple(len(schedule.feedback_axes(k)) for k in range(n))
        self.free_running: dict[Axis, tuple[float, AxisFeedback]] = {}
        self.identities = life.identities
        self._config = config
        self._period_s = config.period_s
        self._free_running = config.input_policy == "free_running"
        self._identity_every = every_cycles(IDENTITY_CTRL, config.period_s)
        self._life = life
        self.silent_waits = 0  # lockstep waits run out before any peer's frame (INIT)
        self._feedback = feedback
        self._operator = operator
        self._stats = stats
        self._counts = counts
        self._fault = life.fault
        self._drive_bad = life.drive_bad
        self._ledger = outputs.ledger
        self.watch = feedback.watch = DriveWatch(life, bus)
        self._recorder = outputs.recorder
        self._send = outputs.send
        self._record_rx = outputs.record_rx
        self._accepted: dict[int, tuple[int, bytes]] = {}  # ID -> (cycle, data) accepted
        # the handler of each sample type a received frame decodes to (decoded samples are
        # never subclasses); AXIS_FB is handled in handle() itself
        self._handlers: dict[type, Callable[[can.Message, object, CycleInputs], None]] = {
            VehicleRates: feedback.on_vehicle_rates,
            OperatorSetpoint: self._on_setpoint,
            PointingSetpoint: self._on_setpoint,
            OperatorAuth: self._on_auth,
            DriveStatus: self._on_drive_status,
            DriveSafety: partial(_on_drive_safety, self.watch),
            Identity: self._on_identity,
            PlatformRates: self._on_platform_rates,
            CaseRates: self._on_case_rates,
        }
        if fd is not None:  # verified first (handle), then handled as the classical ones
            self._handlers[PlatformRatesFd] = self._on_platform_rates
            self._handlers[CaseRatesFd] = self._on_case_rates
        self.stabilization = None  # set by the node (controller.node.stabilization)

    @property
    def decoder(self) -> Decoder:
        """The node's decoder; a stand-in may be set (a test's fault injector): it is used
        through its ``decode``."""
        return self._decoder

    @decoder.setter
    def decoder(self, decoder: Decoder) -> None:
        self._decoder = decoder
        # the cycle k' a MAC'd frame carries, judged before its decoding (handle)
        self._frame_cycle = decoder.frame_cycle
        if type(decoder) is Decoder:  # its sample entry: no Decoded built per frame
            self._decode_sample = decoder.decode_sample
            compiled = {fid: decoder.auth_function(fid) for fid in self._macd_ids}
        else:  # a stand-in wraps decode(): it must see every frame
            self._decode_sample = partial(_sample_of, decoder.decode)
            compiled = {}
        # the MAC'd frames (fd profile) by ID: the decoder's authenticating function of
        # each (_uncompiled where it has none: verified and decoded the generic way) and
        # the link's verify of its ID
        fd = self.fd
        self._macd = {fid: (compiled.get(fid) or _uncompiled, fd.verifier(fid))
                      for fid in self._macd_ids}

    # ----------------------------------------------------------------- the read
    def read(self, k: int) -> CycleInputs:
        """SYNC(k) out, then the frames of cycle k until its feedback is in or the input
        deadline t_k + input_deadline_s has passed."""
        t_k = k * self._period_s
        self._decoder.cycle = k  # not through the property: a call less per cycle
        fd = self.fd
        if fd is not None and not fd.announced and fd.can_sign:
            fd.announced = True  # the full freshness before the first SYNC
            self._send(fd.freshness_sync(k))
        self._send(_SYNCS[k % 256])
        if k % self._identity_every == 0:
            self._send(self._own_identity)
        inputs = CycleInputs()
        deadline = t_k + self._config.input_deadline_s
        # lockstep against another process: one wall-clock bound for the whole wait, so
        # that other nodes' frames do not keep a dead peer's cycle waiting; once the
        # feedback has been lost for good (FAULT latched on it), cycles no longer wait
        peer_lost = self._feedback.missed_in_row > self._config.max_hold_cycles and (
            self._life.faults & ControllerFault.FEEDBACK_TIMEOUT
        )
        wall_deadline = time.monotonic() + (0.0 if peer_lost else self._config.lockstep_wait_s)
        free_running = self._free_running
        feedback = inputs.feedback
        due = self._feedback_due
        expected = due[k % len(due)]  # 3 in every cycle of the relative profile
        while free_running or len(feedback) < expected:
            msg = self._recv(deadline, wall_deadline)
            if msg is None:
                if not (self.clock.realtime or peer_lost or self.peer_poll is not None):
                    self._stats.lockstep_timeouts += 1
                    self.silent_waits += not self._stats.frames_received  # (so: INIT)
                break
            self.handle(msg, k, inputs)
        if free_running:
            now = self.clock.now_s() if self.clock.realtime else t_k
            for axis, (t_rx, sample) in self.free_running.items():
                if now - t_rx <= self._config.max_sample_age_s:
                    inputs.feedback[axis] = sample
        return inputs

    def _recv(self, deadline_s: float, wall_deadline_s: float) -> can.Message | None:
        """Next frame before the deadline (clock time; in lockstep with a peer in another
        process, wall_deadline_s of time.monotonic()), or None. A bus error is not a frame:
        it is counted (recv_errors) and the wait goes on until the deadline."""
        while True:
            try:
                if self.clock.realtime:
                    return self._recv_realtime(deadline_s)
                # lockstep: a frame already queued, else the in-process peer's answer (it
                # runs in peer_poll), else a peer in another process: wait for its frame
                while True:
                    msg = self.bus.recv(timeout=0.0)
                    if msg is not None:
                        return msg
                    if self.peer_poll is None:
                        return _wait_for_peer(self.bus, self.should_stop, wall_deadline_s)
                    if not self.peer_poll():
                        return None
            except can.CanError:
                self._stats.recv_errors += 1
                self._counts["recv_errors"] += 1
                if _wait_over(self.clock, deadline_s, wall_deadline_s):
                    return None
                time.sleep(0.0005)

    def _recv_realtime(self, deadline_s: float) -> can.Message | None:
        """Real time: the in-process peer's frames while it has any, then the bus until
        the deadline (busy-polled if so configured)."""
        while self.peer_poll is not None and self.clock.now_s() < deadline_s:
            msg = self.bus.recv(timeout=0.0)
            if msg is not None:
                return msg
            if not self.peer_poll():
                break
        if self._config.busy_poll:
            return _poll_until(self.bus, self.clock, deadline_s)
        return self.bus.recv(timeout=max(0.0, deadline_s - self.clock.now_s()))

    # ----------------------------------------------------------------- frame dispatch
    def handle(self, msg: can.Message, k: int, inputs: CycleInputs) -> None:
        """One received frame of cycle k: an echo of ours (or an intruder's), a rejection,
        or a sample for its handler (AXIS_FB written out: three of them every cycle)."""
        fid = msg.arbitration_id
        # an error frame's "ID" is its error classes (SocketCAN): CAN_ERR_BUSERROR 0x080 and
        # CAN_ERR_RESTARTED 0x100 alone are SYNC's and TORQUE_CMD's numbers, not our frames
        if fid in OWN_IDS and not msg.is_extended_id and not msg.is_error_frame:
            if self._ledger.observe(fid, bytes(msg.data)) is Verdict.FOREIGN:
                self._record_rx(msg)
                self._counts["intrusions"] += 1
                self._fault(ControllerFault.INTRUSION, variant="TORQUE_CMD"
                            if fid == _TORQUE_ID else None)
            return  # our own frame echoed back by the bus, or a foreign one (counted)
        if msg.is_error_frame:
            self.watch.on_error_frame(msg)
        macd = self._macd.get(fid)
        if macd is not None:
            # the fd profile's MAC'd frames: freshness and MAC verified over the raw bytes
            # under the k' the frame carries first (SecOC before E2E), so that a frame
            # that does not verify never reaches the CRC and alive-counter judgement or
            # any state it updates; then decoded (AXIS_FD straight into its view,
            # AxisFeedback) and E2E-checked as every frame is: in one call of the
            # decoder's authenticating function
            decode, verify = macd
            sample = decode(self._decoder, msg, verify)
            kind = sample.__class__
            if kind in _NOT_TAKEN_AS_IS:  # one test for the rare answers (a decoded view or
                # sample of a verified frame is taken as it is)
                sample = _authenticated(self, msg, fid, sample, verify, inputs, k)
                if sample is None:
                    return  # rejected, and counted
                kind = sample.__class__
        else:
            sample = self._decode_sample(msg)
            kind = sample.__class__
            if kind is Rejection:
                _rejected(self, msg, sample, inputs, k)
                return
        if fid in _PROTECTED_IDS:
            self._accepted[fid] = (k, bytes(msg.data))
        if self.sample_sink is not None:
            self.sample_sink(sample)
        self._stats.frames_received += 1
        if self._recorder is not None:
            self._record_rx(msg)
        if kind is AxisFeedback:
            if self._free_running:
                self.free_running[sample.axis] = (self.clock.now_s(), sample)
            elif sample.cycle == k:
                inputs.feedback[sample.axis] = sample
            else:
                self._stats.stale_feedback += 1
                self._counts["stale_feedback"] += 1
            return
        handler = self._handlers.get(kind)
        if handler is not None:  # (the samples of other nodes' frames need nothing here)
            handler(msg, sample, inputs)

    def _on_setpoint(self, msg: can.Message, sample: OperatorSetpoint | PointingSetpoint,
                     inputs: CycleInputs) -> None:
        self._operator.on_setpoint(bytes(msg.data), sample)

    def _on_auth(self, msg: can.Message, sample: OperatorAuth, inputs: CycleInputs) -> None:
        """An authenticated operator command: an event of this cycle, or a rejection. A
        verified command whose POINTING_SETPOINT asks for another reference frame than the
        one the node holds (stabilization.ref_frame, the configuration's) still acts -- a
        DISARM is never refused for its pointing -- but that pointing is never taken
        (``pointing_held`` False: controller.node.lifecycle warns SETPOINT_KIND_REJECTED
        and keeps the previous pointing); counted here (POINTING_SETPOINT:WRONG_FRAME)."""
        verdict = self._operator.on_auth(bytes(msg.data), sample, self.clock.now_s())
        if (not isinstance(verdict, AuthReject) and verdict.pointing is not None
                and verdict.pointing.ref_frame is not self.stabilization.ref_frame):
            key = "POINTING_SETPOINT:WRONG_FRAME"
            self._stats.rejected[key] = self._stats.rejected.get(key, 0) + 1
            verdict = replace(verdict, pointing_held=False)
        if isinstance(verdict, AuthReject):
            self._counts["auth_rejected"] += 1
            self._life.warnings |= ControllerWarning.AUTH_REJECTED
            key = f"OPERATOR_AUTH:{verdict.name}"
            self._stats.rejected[key] = self._stats.rejected.get(key, 0) + 1
        else:
            inputs.events.append(verdict)

    def _on_drive_status(self, msg: can.Message, sample: DriveStatus, inputs: CycleInputs) -> None:
        if sample.state is not DriveState.ENABLED:
            self._drive_bad(sample.axis, faulted=sample.state is DriveState.FAULT)
            return
        if sample.fault_bits & DriveFault.OVER_TORQUE and self._life.state is ACTIVE:
            # the drive clamps what we command: the torque the UDE integrates is not
            # the torque applied (AppliedTorque); stop before the estimate winds up
            self._counts["drive_fault_events"] += 1
            self._fault(ControllerFault.DRIVE_FAULT)
            return
        self._feedback.on_applied_torque(self._life.k, sample.axis, sample.applied_torque_nm)

    def _on_platform_rates(self, msg: can.Message, sample: PlatformRates | PlatformRatesFd,
                           inputs: CycleInputs) -> None:
        """The platform gyro's delta angles (PLATFORM_RATES, or PLATFORM_RATES_FD once
        verified: the same fields)."""
        self.stabilization.on_platform_rates(sample, self._decoder.cycle)

    def _on_case_rates(self, msg: can.Message, sample: CaseRates | CaseRatesFd,
                       inputs: CycleInputs) -> None:
        """The case IMU's delta angles (CASE_RATES, or CASE_RATES_FD once verified: the same
        fields): the inertial mode's case rate, and the relative laws' vehicle rate
        (VEHICLE_RATES' place on these profiles; none while the case IMU is distrusted)."""
        stab = self.stabilization
        stab.on_case_rates(sample, self._decoder.cycle)
        rate = stab.case_rate_rad_s
        if rate is not None:
            self._feedback.on_case_rate(rate)

    def _on_identity(self, msg: can.Message, sample: Identity, inputs: CycleInputs) -> None:
        self.identities[IDENTITY[sample.node]] = key_of(sample)
        if key_of(sample) != self._identity_key:
            self._fault(ControllerFault.PROTOCOL_MISMATCH)


def _wait_over(clock, deadline_s: float, wall_deadline_s: float) -> bool:
    """The wait's deadline has passed: clock time in real time, else the wall-clock bound."""
    if clock.realtime:
        return clock.now_s() >= deadline_s
    return time.monotonic() >= wall_deadline_s


def _wait_for_peer(bus: can.BusABC, should_stop: Callable[[], bool] | None,
                   wall_deadline_s: float) -> can.Message | None:
    """Lockstep against another process: block until a frame or the wall deadline,
    looking at should_stop at least every 0.1 s."""
    while True:
        remaining = wall_deadline_s - time.monotonic()
        if remaining <= 0.0 or (should_stop is not None and should_stop()):
            return None
        msg = bus.recv(timeout=min(remaining, 0.1))
        if msg is not None:
            return msg


def _poll_until(bus: can.BusABC, clock, deadline_s: float) -> can.Message | None:
    """Busy-poll the bus (non-blocking reads) until a frame or the deadline."""
    while True:
        msg = bus.recv(timeout=0.0)
        if msg is not None or clock.now_s() >= deadline_s:
            return msg


def _uncompiled(decoder: Decoder, msg: can.Message, verify) -> None:
    """A MAC'd frame's authenticated decoding where the decoder has no compiled function
    for it (a stand-in decoder): none here (``verify`` not called), the generic way."""
    return None


def _verified_generic(node: Inputs, msg: can.Message, verify):
    """A MAC'd frame the authenticating function did not take to its MAC (a frame check
    failed, or a stand-in decoder): verified under :meth:`Decoder.frame_cycle`'s k' first,
    then the generic decoding; REFUSED if it does not verify (or could not be verified yet
    decodes: never, the frame checks are the decoder's)."""
    cycle = node._frame_cycle(msg)
    if cycle is not None and not verify(msg.data, cycle):
        return REFUSED
    sample = node._decode_sample(msg)
    return sample if cycle is not None or sample.__class__ is Rejection else REFUSED


def _authenticated(node: Inputs, msg: can.Message, fid: int, answer, verify,
                   inputs: CycleInputs, k: int):
    """The sample of a MAC'd frame whose authenticating decoder did not answer with it:
    REFUSED (its MAC or freshness failed), VERIFIED (then its E2E or a range check failed:
    the decoder says why), None (``verify`` not called: the generic way), a Rejection, or a
    stand-in decoder's AxisFeedbackFd (the node's has the view).  None once the frame has
    been rejected and counted."""
    if answer is VERIFIED:
        answer = node._decode_sample(msg)
    elif answer is None:
        answer = _verified_generic(node, msg, verify)
    if answer is REFUSED:
        _mac_rejected(node, msg, fid, inputs)
        return None
    kind = answer.__class__
    if kind is Rejection:  # an authenticated frame's E2E, or a frame check
        _rejected(node, msg, answer, inputs, k)
        return None
    if kind is AxisFeedbackFd:
        return classical_feedback(answer)
    return answer


def _sample_of(decode: Callable[[can.Message], Decoded | Rejection], msg: can.Message):
    """``Decoder.decode_sample`` through a decoder's ``decode``: the sample, or the
    rejection."""
    result = decode(msg)
    return result if isinstance(result, Rejection) else result.sample


def _rejected(node: Inputs, msg: can.Message, rejection: Rejection, inputs: CycleInputs,
              k: int) -> None:
    """A frame the codec rejected: counted, and a rejected AXIS_FB marks the cycle; a
    repeated counter may be a duplicate (module docstring), CRC failures of AXIS_FB
    escalate (controller.node.feedback.Feedback.on_feedback_crc)."""
    node._record_rx(msg)  # the log holds what the controller saw, rejected or not
    stats, counts = node._stats, node._counts
    check = rejection.check.name
    if check == "UNKNOWN_ID":
        stats.unknown_frames += 1
        counts["unknown_frames"] += 1
        return
    key = f"{rejection.message_name}:{check}"
    stats.rejected[key] = stats.rejected.get(key, 0) + 1
    if check == "COUNTER_REPEATED":
        duplicate_fault(node._accepted, msg, k, counts, node._life)
    is_feedback = bool(rejection.message_name) and rejection.message_name.startswith(
        ("AXIS_FB", "AXIS_FD"))
    if is_feedback:
        counts["feedback_rejected"] += 1
        node._life.warnings |= ControllerWarning.FEEDBACK_REJECTED
        if check == "CRC":
            node._feedback.on_feedback_crc(k, _axis_of(rejection.message_name))
    else:
        _sensor_rejected(node, rejection.message_name)


def _mac_rejected(node: Inputs, msg: can.Message, fid: int, inputs: CycleInputs) -> None:
    """An fd frame whose MAC or freshness failed (counted by the FdLink); a rejected
    AXIS_FD is counted as a rejected AXIS_FB is (feedback_rejected), its axis held."""
    node._record_rx(msg)
    key = f"{node.fd.specs_by_id[fid].name}:MAC_OR_FRESHNESS"
    node._stats.rejected[key] = node._stats.rejected.get(key, 0) + 1
    if fid in _FEEDBACK_IDS:
        node._counts["feedback_rejected"] += 1
    else:
        _sensor_rejected(node, node.fd.specs_by_id[fid].name)


def _sensor_rejected(node: Inputs, message_name: str | None) -> None:
    """A platform gyro or case IMU frame the codec or its MAC rejected: CTRL_STATUS2's
    GYRO_REJECTED / CASE_IMU_REJECTED (the frame's sample is not used; what a missing
    sample does is the stabilization's: held, then GYRO_LOST or CASE_IMU_LOST)."""
    stab = node.stabilization
    if stab is None or not message_name:
        return
    if message_name.startswith("PLATFORM_RATES"):
        stab.warning_bits2 |= WarningBits2.GYRO_REJECTED
    elif message_name.startswith("CASE_RATES"):
        stab.warning_bits2 |= WarningBits2.CASE_IMU_REJECTED


def _on_drive_safety(watch: DriveWatch, msg: can.Message, sample: DriveSafety,
                     inputs: CycleInputs) -> None:
    watch.on_drive_safety(sample)


def _axis_of(message_name: str) -> Axis | None:
    """The axis a per-axis frame's name ends with (AXIS_FB_PSI: PSI), or None."""
    return Axis.__members__.get(message_name.rsplit("_", 1)[-1])


def duplicate_fault(accepted: dict[int, tuple[int, bytes]], msg: can.Message, k: int,
                    counts: dict[str, int], life: Lifecycle) -> None:
    """A frame that repeats the alive counter of the last accepted one of its ID (accepted:
    ID -> (cycle, data)): in the same cycle an identical copy is counted, another content
    latches DUPLICATE_FRAME, and for a feedback frame FEEDBACK_IMPLAUSIBLE (which of the two
    is the encoder's is unknown: its axis has no feedback to hold a controlled stop with)."""
    seen = accepted.get(msg.arbitration_id)
    if seen is None or seen[0] != k:
        return  # not this cycle's: a stale repeat, rejected and counted as such
    counts["duplicate_frames"] += 1
    if seen[1] != bytes(msg.data):
        life.fault2(FaultBits2.DUPLICATE_FRAME)
        if msg.arbitration_id in _FEEDBACK_IDS:
            life.fault(ControllerFault.FEEDBACK_IMPLAUSIBLE)
