"""Issue 8, "Found": every row of the black-box fault campaign as a test on a lockstep
virtual bus (UDE armed by an authenticated bench operator, the fault injected at steady
state through a proxy on the controller's side of the bus).

The proxy (:class:`FaultyBus`) rewrites frames the way a real intruder or a broken sensor
would: a rewritten AXIS_FB gets a VALID E2E CRC, including the v2 implicit cycle
freshness of the cycle it is delivered in (so the controller's plausibility checks, not
its CRC, must catch it).  Times are cycles k (T = 1 ms); a frame the operator sends at the
end of cycle k acts in cycle k + 1.

A row where the controller or the emulator does not react as it must is a strict xfail
whose reason names what was seen and where the fix belongs (the lead fixes them).
:class:`Bench` is shared with tests/test_reactions.py (the reaction table).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import can

from controller import codec
from controller.clock import LockstepClock
from controller.codec import (
    AXIS_FB,
    AxisFeedback,
    ControllerCounters,
    ControllerFault,
    ControllerStatus,
    ControllerWarning,
    Decoder,
    DriveStatus,
    Rejection,
    TorqueCommand,
    frame_id,
    make_frame,
)
from controller.enums import Axis, Design, DriveState, LifecycleState, OperatorCommandKind
from controller.laws.design import make_law
from controller.loop_config import LoopConfig
from controller.model import ZERO3, Vec3
from controller.operator import OperatorGate, OperatorSender
from controller.runtime import ControllerNode
from controller.scenario import Scenario
from controller.supervision_config import SupervisionConfig
from plant_emulator.bench.harness import MemoryRecorder
from plant_emulator.bench.operator import bench_key
from plant_emulator.faults import FaultPlan, parse_fault_arg
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

T = 0.001
DEG = math.pi / 180.0
TORQUE_LSB_NM = 2.0  # TORQUE_CMD resolution (DBC)
ANGLE_LSB_RAD = 1.5e-6
K_FAULT = 600  # steady state: 1.5 settling times after the 3 deg initial error
FB_IDS = {frame_id(AXIS_FB[a]): a for a in Axis}
STATUS_ID = frame_id("CTRL_STATUS")
COUNTERS_ID = frame_id("CTRL_COUNTERS")
TORQUE_ID = frame_id("TORQUE_CMD")
SYNC_ID = frame_id("SYNC")
_channels = itertools.count()
Cmd = OperatorCommandKind
State = LifecycleState


# --------------------------------------------------------------------------- the bench


def feedback_frame(msg: can.Message, k: int, **changes) -> can.Message:
    """`msg` (an AXIS_FB) with its decoded fields changed and a valid CRC for cycle k (its
    alive counter kept): what a sender with that content would have sent in cycle k."""
    dec = Decoder(follow_bus=False)
    dec.cycle = k
    result = dec.decode(msg)
    assert not isinstance(result, Rejection), result
    sample = replace(result.sample, cycle=k, **changes)
    return make_frame(sample, msg.data[1] & 0x0F, msg.timestamp).message


def feedback_of(msg: can.Message, k: int) -> AxisFeedback:
    dec = Decoder(follow_bus=False)
    dec.cycle = k
    result = dec.decode(msg)
    assert not isinstance(result, Rejection), result
    return result.sample


class FaultyBus(can.BusABC):
    """The controller's bus with the bench's hooks on both directions: rx(k, msg) and
    tx(k, msg) return the frames to pass on (tx may raise can.CanError, a send error);
    k is the controller's cycle."""

    def __init__(self, inner: can.BusABC, bench: Bench) -> None:
        self.inner, self.bench = inner, bench
        self._queue: deque[can.Message] = deque()
        super().__init__(channel=None)

    def send(self, msg, timeout=None):
        for out in self.bench.on_tx(msg):
            self.inner.send(out, timeout)

    def _recv_internal(self, timeout):
        while not self._queue:
            msg = self.inner.recv(timeout=0.0)
            if msg is None:
                return None, False
            self._queue.extend(self.bench.on_rx(msg))
        return self._queue.popleft(), False

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


@dataclass
class Row:
    """What one cycle left behind (recorded at its end)."""

    k: int
    state: LifecycleState
    faults: ControllerFault
    design: Design
    torque_nm: Vec3  # TORQUE_CMD(k)
    d_hat: Vec3
    truth_rad: Vec3  # the plant's angles at t_k
    applied_nm: Vec3  # what the drives apply now
    drives: tuple[DriveState, DriveState, DriveState]
    vehicle_rate: Vec3
    measured_rad: Vec3 | None


@dataclass
class Bench:
    """Controller + emulator + authenticated bench operator on one virtual bus.

    supervision: "bench" (SupervisionConfig.bench: the paper's, transitions off),
    "vehicle" (SupervisionConfig.vehicle: soft start, slew limit, setpoint ramp) or a
    SupervisionConfig.  rx / tx: hooks (bench, k, msg) -> frames, for the controller's side.
    at: {k: [fn(bench)]} run at the end of cycle k (after its CTRL_STATUS).
    """

    scenario: Scenario
    design: Design = Design.UDE
    supervision: str | SupervisionConfig = "bench"
    loop: LoopConfig = field(default_factory=LoopConfig)
    emulator: EmulatorConfig | None = None
    faults: FaultPlan | None = None
    arm: bool = True
    heartbeat: bool = True
    setpoint_rad: Vec3 = ZERO3
    rx: Callable | None = None
    tx: Callable | None = None
    clock: object | None = None
    rows: list[Row] = field(default_factory=list)

    def __post_init__(self) -> None:
        sc = self.scenario
        ch = f"test-safety-{next(_channels)}"
        self.buses = [can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
                      for _ in range(3)]
        emu_cfg = self.emulator or EmulatorConfig(torque_limit_nm=sc.control.torque_limit_nm)
        self.emu = EmulatorNode(self.buses[1], sc, emu_cfg, faults=self.faults)
        self.op_bus = self.buses[2]
        self.sender = OperatorSender(bench_key())
        if isinstance(self.supervision, str):
            preset = getattr(SupervisionConfig, self.supervision)
            self.supervision = preset(sc.control.torque_limit_nm, sc.nominal)
        laws = {d: make_law(d, sc.nominal, sc.control) for d in Design}
        self.rec = MemoryRecorder()
        self.at: dict[int, list[Callable[[Bench], None]]] = {}
        self.sent_commands: list[tuple[int, Cmd]] = []
        self.node = ControllerNode(
            FaultyBus(self.buses[0], self),
            laws,
            self.design,
            self.loop,
            self.clock or LockstepClock(),
            supervision=self.supervision,
            operator=OperatorGate(bench_key()),
            recorder=self.rec,
            peer_poll=self.emu.poll,
            on_cycle=self._on_cycle,
        )
        if self.arm:
            self.send(Cmd.ARM)

    # ------------------------------------------------------------- operator
    def send(self, command: Cmd, design: Design | None = None, setpoint: Vec3 | None = None,
             key=None) -> None:
        """One authenticated operator update (OPERATOR_SETPOINT + OPERATOR_AUTH)."""
        if setpoint is not None:
            self.setpoint_rad = setpoint
        sender = self.sender if key is None else OperatorSender(key)
        k = self.node._cycle if self.rows else -1
        for msg in sender.frames(command, design or self.design, self.setpoint_rad,
                                 (k + 1) * T):
            self.op_bus.send(msg)
        self.sent_commands.append((k, command))

    def schedule(self, k: int, fn: Callable[[Bench], None]) -> None:
        self.at.setdefault(k, []).append(fn)

    def recover(self, k: int, design: Design | None = None) -> None:
        """The operator's recovery at the end of cycle k: CLEAR_FAULTS, then ARM."""
        self.schedule(k, lambda b: (b.send(Cmd.CLEAR_FAULTS), b.send(Cmd.ARM, design)))

    # ------------------------------------------------------------- hooks
    @property
    def k(self) -> int:
        return self.node._cycle

    def on_rx(self, msg: can.Message) -> list[can.Message]:
        return [msg] if self.rx is None else list(self.rx(self, self.k, msg))

    def on_tx(self, msg: can.Message) -> list[can.Message]:
        return [msg] if self.tx is None else list(self.tx(self, self.k, msg))

    def _on_cycle(self, k: int, node: ControllerNode) -> None:
        emu = self.emu
        self.rows.append(Row(
            k, node.state, node.faults, node.design, node.last_torque_nm, node.last_d_hat,
            emu.state.angle_rad, emu.applied_nm,
            tuple(emu.drives[a].state for a in Axis),  # type: ignore[arg-type]
            node.vehicle_rate_rad_s,
            node.last_good.angle_rad if node.last_good is not None else None,
        ))
        if self.heartbeat and k % 100 == 99:
            self.send(Cmd.HEARTBEAT)
        for fn in self.at.pop(k, ()):
            fn(self)

    # ------------------------------------------------------------- run
    def run(self, cycles: int) -> Bench:
        try:
            self.node.run(cycles)
        finally:
            self.close()
        return self

    def close(self) -> None:
        self.node.bus.shutdown()  # the FaultyBus and the controller's bus under it
        for b in self.buses[1:]:
            b.shutdown()

    # ------------------------------------------------------------- results
    def row(self, k: int) -> Row:
        return self.rows[k] if self.rows[k].k == k else next(r for r in self.rows if r.k == k)

    def first(self, pred: Callable[[Row], bool], k0: int = 0) -> int | None:
        """First cycle k >= k0 whose row satisfies pred (None: never)."""
        return next((r.k for r in self.rows if r.k >= k0 and pred(r)), None)

    def first_fault(self, k0: int = 0) -> int | None:
        return self.first(lambda r: bool(r.faults), k0)

    def torque_steps(self, k0: int, k1: int) -> list[float]:
        """max over axes |T(k) - T(k-1)| for k0 <= k < k1, N m."""
        out = []
        for k in range(k0, k1):
            a, b = self.row(k - 1).torque_nm, self.row(k).torque_nm
            out.append(max(abs(x - y) for x, y in zip(a, b, strict=True)))
        return out

    def _decoded(self, ident: int, cls, rx: bool | None = None) -> list:
        dec = Decoder()
        out = []
        for m in self.rec.frames:
            if m.arbitration_id != ident or (rx is not None and bool(m.is_rx) != rx):
                continue
            r = dec.decode(m)
            if not isinstance(r, Rejection) and isinstance(r.sample, cls):
                out.append(r.sample)
        return out

    def statuses(self) -> list[ControllerStatus]:
        """Every CTRL_STATUS the controller sent, decoded as a bus monitor does."""
        return self._decoded(STATUS_ID, ControllerStatus, rx=False)

    def status_warnings(self, k0: int = 0, k1: int = 10**9) -> list[tuple[int, ControllerWarning]]:
        return [(s.cycle_count, ControllerWarning(s.warning_bits)) for s in self.statuses()
                if k0 <= s.cycle_count < k1]

    def first_status_with(self, bit, k0: int = 0) -> ControllerStatus | None:
        for s in self.statuses():
            bits = s.fault_bits if isinstance(bit, ControllerFault) else s.warning_bits
            if s.cycle_count >= k0 and bits & bit:
                return s
        return None

    def counters(self) -> dict[str, int]:
        """The last value of each counter seen in CTRL_COUNTERS on the bus."""
        out: dict[str, int] = {}
        for c in self._decoded(COUNTERS_ID, ControllerCounters, rx=False):
            out.update(zip(codec.COUNTER_GROUPS[c.group], c.counts, strict=True))
        return out

    def drive_statuses(self, axis: Axis) -> list[DriveStatus]:
        return [s for s in self._decoded(frame_id(codec.DRIVE_STATUS[axis]), DriveStatus, rx=True)]

    def torque_frames(self) -> list[TorqueCommand]:
        dec = Decoder(follow_bus=False)
        out = []
        for m in self.rec.frames:
            if m.arbitration_id == SYNC_ID and not m.is_rx:
                dec.cycle += (m.data[0] - dec.cycle) % 256
            elif m.arbitration_id == TORQUE_ID and not m.is_rx:
                r = dec.decode(m)
                if not isinstance(r, Rejection):
                    out.append(r.sample)
        return out


def on_axis(axis: Axis, k0: int, k1: int | None, fn):
    """An rx hook applying fn(bench, k, msg) to AXIS_FB of `axis` in cycles [k0, k1)."""
    fid = frame_id(AXIS_FB[axis])

    def hook(bench, k, msg):
        if msg.arbitration_id == fid and k >= k0 and (k1 is None or k < k1):
            return fn(bench, k, msg)
        return [msg]

    return hook


def faults(*args: str, seed: int = 1) -> FaultPlan:
    return FaultPlan(seed, tuple(parse_fault_arg(a) for a in args))


def max_abs(values) -> float:
    return max(abs(v) for v in values)
