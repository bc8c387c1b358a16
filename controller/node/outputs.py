"""The node's writing side: every frame it sends, TORQUE_CMD and the status frames.

Each frame is encoded (alive counter, E2E), sent, recorded in the ledger of what this node
sent once the bus took it (foreign-sender detection: :mod:`controller.node.intrusion`), and
handed to the recorder (a frame the bus refused gives its alive counter back).  CTRL_STATUS
goes out every `status_every` cycles and at once on a change of state, faults or design (a
refused one again the next cycle); CTRL_COUNTERS cycles through the counter groups at the
same rate; UDE_TELEMETRY at its own rate while a UDE design runs.  On the profiles with an
inertial mode (not the relative one, whose bench bytes stay v2's), CTRL_STATUS2 says the
stabilization's mode, source, second fault word and warnings, and whether an engagement
waits (EngageWait): every 100 ms in its slot and at once on a change of mode, source, faults
or the wait.
"""

from __future__ import annotations

import can

from controller.enums import Design, StabSource, WireProfile
from controller.laws.model import ZERO3, Vec3
from controller.node.fd_link import FdLink
from controller.node.intrusion import SentLedger
from controller.node.lifecycle import Lifecycle
from controller.node.loop_config import LoopConfig
from controller.node.stats import CycleStats
from controller.records import builder
from controller.wire.bus_log import received_copy
from controller.wire.codec import Encoder
from controller.wire.profiles import profile_view
from controller.wire.samples import (
    ControllerCounters,
    ControllerFault,
    ControllerStatus,
    ControllerStatus2,
    ControllerWarning,
    TorqueCommand,
    UdeTelemetry,
    WarningBits2,
    fault_summary,
)
from controller.wire.specs import COUNTER_GROUPS, CTRL_STATUS2, every_cycles, frame_ids_sent_by

_torque_command = builder(TorqueCommand)  # TorqueCommand(...) in half the time, every cycle

# Frames this node transmits (DBC sender CTRL).  A frame received with one of these IDs is
# an echo of ours (udp_multicast, SocketCAN with receive_own_messages) when the ledger of
# what we sent has it, and a foreign sender's otherwise.
OWN_IDS = frame_ids_sent_by("CTRL")
_NO_WARNINGS = ControllerWarning(0)  # prebuilt: an IntFlag built per cycle costs ~0.4 us
_UDE_DESIGNS = (Design.UDE, Design.UDE2)  # designs that send UDE_TELEMETRY
_NO_WARNINGS2 = WarningBits2(0)
_REFUSED = ("refused",)  # CTRL_STATUS2 reported: no key equals it (a frame the bus refused)


class Outputs:
    """What the node writes on its bus (see the module docstring).

    last_torque_nm, last_d_hat: the command and the estimate of the last TORQUE_CMD (the
    supervisor's slew limit and frozen-feedback check start from the torque applied).
    """

    def __init__(
        self,
        bus: can.BusABC,
        clock,
        recorder: can.Listener | None,
        life: Lifecycle,
        config: LoopConfig,
        stats: CycleStats,
        counts: dict[str, int],
    ) -> None:
        self.bus = bus
        self.clock = clock
        self.recorder = recorder
        self.encoder = Encoder()
        self.ledger = SentLedger(OWN_IDS)
        self.last_torque_nm: Vec3 = ZERO3
        self.last_d_hat: Vec3 = ZERO3
        self.status_every = config.status_every or every_cycles("CTRL_STATUS", config.period_s)
        self.telemetry_every = config.telemetry_every or every_cycles(
            "UDE_TELEMETRY", config.period_s
        )
        self._life = life
        self._stats = stats
        self._counts = counts
        self._reported: tuple | None = None
        self.fd: FdLink | None = None  # the fd profile's MAC'd frames (the node sets it)
        self.stabilization = None  # set by the node (controller.node.stabilization)
        profile = config.wire_profile
        view = profile_view(profile)
        self._profile = profile
        self._status2 = profile is not WireProfile.RELATIVE and CTRL_STATUS2 in view.by_name
        self._status2_slot = view.by_name[CTRL_STATUS2].slot % self.status_every \
            if self._status2 else 0
        self._reported2: tuple | None = None
        self._stops_reported = 0  # stops.sent_count at the last CTRL_STATUS2 sent

    def send(self, sample) -> bool:
        """Encode, send, record in the ledger (once the bus took it) and log one sample,
        stamped now_s(); True if the bus took it.  On the fd profile the MAC'd frames get
        their MAC first (none without a persisted reset counter: then they are not sent)."""
        msg = self.encoder.encode_frame(sample, self.clock.now_s())
        if self.fd is not None and not self.fd.sign(msg, sample):
            # no persisted reset counter: FRESHNESS stays latched (a CLEAR_FAULTS cannot
            # arm a node that may not send its commands)
            self._life.fault(ControllerFault.COMMS)
            return False
        try:
            self.bus.send(msg)
        except can.CanError:
            # never on the wire: its alive counter not spent, and no echo of it can come
            # (a copy of it, or of the same bytes sent again next cycle, is foreign)
            self.encoder.take_back(msg)
            self._stats.send_errors += 1
            self._counts["send_errors"] += 1
            return False
        self.ledger.record(msg.arbitration_id, msg.data)
        self._stats.frames_sent += 1
        if self.recorder is not None:
            msg.is_rx = False  # the bus has its own copy; in a log this frame is ours (Tx)
            self.recorder(msg)
        return True

    def record_rx(self, msg: can.Message) -> None:
        """Record a received frame stamped with this node's clock (the cycle's virtual
        time in lockstep, now_s() in real time): own and received frames share one time
        base in every log (a bus's own rx stamps may be epoch time, or the sender's)."""
        if self.recorder is None:
            return
        self.recorder(received_copy(msg, self.clock.now_s(), keep_channel=True))

    def command(self, k: int, torque_nm: Vec3, d_hat: Vec3) -> None:
        """TORQUE_CMD(k): this cycle's torque (zero outside ACTIVE) and its estimate, with
        the stop requests in force."""
        self.last_torque_nm, self.last_d_hat = torque_nm, d_hat
        stops = self._life.stops
        fd = self.fd
        if fd is not None:
            self.send(fd.torque_command(k, torque_nm, *stops.frame()))
        elif stops.any:
            self.send(TorqueCommand(k, torque_nm, *stops.frame()))
        else:
            self.send(_torque_command(k, torque_nm))

    def zero_torque(self, k: int) -> None:
        """TORQUE_CMD(k) of zero torque, whatever the cycle computed (an escaped error, the
        shutdown cycle), the stop requests kept; last_torque_nm is left as it was."""
        bits, immediate = self._life.stops.frame()
        fd = self.fd
        self.send(TorqueCommand(k, ZERO3, bits, immediate) if fd is None
                  else fd.torque_command(k, ZERO3, bits, immediate))

    def status(self, k: int, d_hat: Vec3) -> None:
        """CTRL_STATUS, CTRL_COUNTERS and UDE_TELEMETRY of cycle k, each at its rate."""
        life = self._life
        periodic = k % self.status_every == 0
        # the flags as they are (an IntFlag compares as its int): no int() built a cycle
        reported = (life.state, life.faults, life.faults2, life.design)
        if periodic or reported != self._reported:
            # periodic, and at once on a change of state, faults or design; reported only
            # once the bus took it: a refused frame, periodic or not, is sent again next
            # cycle, its warnings kept for it
            if self.status_frame(k):
                self._reported = reported
                life.warnings = _NO_WARNINGS
            else:
                self._reported = None
        if periodic:
            group = (k // self.status_every) % len(COUNTER_GROUPS)
            names = COUNTER_GROUPS[group]
            self.send(ControllerCounters(group, tuple(self._counts[n] for n in names)))
        if k % self.telemetry_every == 0 and life.design in _UDE_DESIGNS:
            self.send(UdeTelemetry(d_hat_rad_s2=d_hat))
        if self.fd is not None and self.fd.sync_due(k):
            self.send(self.fd.freshness_sync(k))
        self._send_status2(k)

    def _send_status2(self, k: int) -> None:
        """CTRL_STATUS2: the stabilization's mode, source and pointing frame, the wire
        profile, FaultBits2 (the lifecycle's, the fd link's and the stabilization's) and the
        stop requests in force.  The inertial and fd profiles send it at its slot of the
        status rate; the relative profile from the first cycle it has something to say (a
        FaultBits2 bit, a stop request: absent in a fault-free relative run), then at the
        status rate; both at once on a change (an engagement's wait beginning or ending
        among them).  In a cycle whose torque an engagement's wait held (stab.wait_k:
        CaseTrack.hold, no gyro this cycle and the case rate filter short of its settled
        samples) it says EngageWait and StabSource INDIRECT: what the wait is for and what
        the law would run on if it engaged now, not NONE (not ACTIVE) or the relative
        hold's ENCODERS; stab.source itself keeps the law's last (its return hysteresis,
        the FALLBACK warning and the hand-over read it)."""
        life, stab, fd = self._life, self.stabilization, self.fd
        stops = life.stops
        stop_requested = stops.sent_count != self._stops_reported
        if (not self._status2 and self._reported2 is None and not stops.any
                and not stop_requested and not life.faults2 and not stab.fault_bits2
                and (fd is None or not fd.faults2)):
            return  # nothing to say yet (every cycle of a fault-free relative run)
        bits2 = int(life.faults2) | int(stab.fault_bits2)
        if fd is not None:
            bits2 |= int(fd.faults2)
        waiting = stab.wait_k == k
        source = StabSource.INDIRECT if waiting else stab.source
        key = (stab.mode, source, bits2, stops.mask(), stops.last[1], waiting)
        if (k % self.status_every != self._status2_slot and key == self._reported2
                and not stop_requested):
            return
        warnings2 = int(stab.warning_bits2) | (int(fd.warnings2) if fd is not None else 0)
        if stop_requested:  # a TORQUE_CMD carried an axis' first stop request since
            warnings2 |= WarningBits2.STOP_REQUESTED  # the last frame (cleared since or not)
        if self.send(ControllerStatus2(stab.mode, source, bits2, warnings2,
                                       stab.ref_frame, int(self._profile), key[3], key[4],
                                       waiting)):
            # reported only once the bus took it: a lost frame (a send error), in its
            # slot or not, is sent again next cycle, its warnings kept for it (the fd
            # link's REPLAY_REJECTED among them)
            self._reported2 = key
            self._stops_reported = stops.sent_count
            stab.warning_bits2 = _NO_WARNINGS2
            if fd is not None:
                fd.warnings2 = _NO_WARNINGS2
        elif self._reported2 is not None:
            self._reported2 = _REFUSED  # a refused slot frame too: sent again next cycle

    def status_frame(self, cycle_count: int) -> bool:
        """One CTRL_STATUS of the lifecycle as it stands; True if the bus took it."""
        life = self._life
        return self.send(
            ControllerStatus(
                state=life.state,
                design=life.design,
                fault_bits=int(life.faults | fault_summary(int(life.faults2)))
                if life.faults2 else int(life.faults),
                warning_bits=int(life.warnings),
                cycle_count=cycle_count,
            )
        )

    def status_now(self) -> None:
        """The next cycle sends CTRL_STATUS whatever its rate (followers resync the cycle
        after missed deadlines), and on the fd profile FRESHNESS_SYNC before its SYNC: the
        SYNC counter jumps by the cycles skipped, which the fd senders follow only by
        MAX_SYNC_STEP (controller.wire.fd_freshness)."""
        self._reported = None
        if self.fd is not None:
            self.fd.announced = False
