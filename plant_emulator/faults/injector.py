"""The fault injector: applies a FaultPlan to the frames passing one point of a bus.

Deterministic by construction: time is the injecting node's clock (in lockstep, the
cycle time of the last SYNC seen, t = k T, so a node and a proxy agree on it), and every
random draw is a pure hash of (seed, fault, frame ID, frame number), so the same plan,
seed and traffic give the same frames, bit for bit. State is only what the faults need:
frame history (replay, stale, stuck encoder), a delay queue, the frame held by a reorder.

Frames go through the active faults in plan order (a frame dropped by one is not seen by
the next; a duplicate made by one is). Each frame carries a `route` (an opaque tag of the
caller: the bus wrapper uses "tx"/"rx", the proxy its two sides) that comes back with the
frames released later by due().
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field

import can

from controller.enums import Axis
from controller.errors import ConfigError
from controller.wire.specs import AXIS_FB, frame_id
from plant_emulator.faults import frames as fr
from plant_emulator.faults.node_frames import drive_disabled, encoder_failed, node_ids
from plant_emulator.faults.spec import FRAME, NODE, FaultPlan, FaultSpec, signal_range

DEFAULT_AGE_FRAMES = 256
DEFAULT_BABBLE_HZ = 5000.0
BABBLE_BURST_MAX = 100  # frames one call may emit (a bus carries ~8 per ms at 1 Mbit/s)
_ANGLE_LO, _ANGLE_HI, _ANGLE_LSB, *_ = signal_range(AXIS_FB[Axis.PHI], "Angle")
_RATE_LO, _RATE_HI, _RATE_LSB, *_ = signal_range(AXIS_FB[Axis.PHI], "Rate")


def _rate_raw(rate_rad_s: float) -> int:
    """The raw Rate of a stuck encoder's given rate (clamped to the DBC range)."""
    return round(min(max(rate_rad_s, _RATE_LO), _RATE_HI) / _RATE_LSB)
ENOBUFS = 105


@dataclass
class _State:
    seq: int = 0  # matching frames seen while active: the index of its random draws
    hits: int = 0  # frames it dropped, changed, delayed, added or failed
    held: dict[Hashable, can.Message] = field(default_factory=dict)  # reorder, per route
    frozen: dict[int, can.Message] = field(default_factory=dict)  # stale / stuck, per ID
    babbled: int = 0


def _history_lengths(faults: list[tuple[int, FaultSpec]]) -> tuple[dict[int, int], int]:
    """Per ID (and for every ID: the second value) how many original frames to keep."""
    per_id: dict[int, int] = {}
    every = 0
    for _, f in faults:
        n = {
            "replay": (f.age_frames or DEFAULT_AGE_FRAMES) + 1,
            "stale": 2,
            "stuck_encoder": 2,
        }.get(f.kind, 0)
        if n == 0:
            continue
        if f.target_ids is None:
            every = max(every, n)
        else:
            for i in f.target_ids:
                per_id[i] = max(per_id.get(i, 0), n)
    return per_id, every


class FaultInjector:
    """Applies the frame faults of `plan` (and, with realize_node_faults, the node faults as
    the frames a proxy can rewrite) at one point of a bus.

    clock: an object with now_s() (the node's clock in real time); None: lockstep, the time
    is k * period_s of the last SYNC seen by observe(), or later if advance_to() moved it.
    kinds: apply only the faults of these kinds (their index stays that of the plan, so
    their draws and counts are the same wherever they are applied).
    """

    def __init__(
        self,
        plan: FaultPlan,
        period_s: float,
        clock=None,
        *,
        realize_node_faults: bool = False,
        kinds: frozenset[str] | None = None,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ConfigError(f"period_s must be finite and > 0 s, got {period_s!r}")
        self.plan = plan
        self.period_s = period_s
        self.clock = clock
        layers = (FRAME, NODE) if realize_node_faults else (FRAME,)
        self._faults = [
            (i, f)
            for i, f in enumerate(plan.faults)
            if f.layer in layers and (kinds is None or f.kind in kinds)
        ]
        self._state = {i: _State() for i, _ in self._faults}
        # the active windows on the 1 ns grid, rounded once (process() tests every frame);
        # the faults due() releases frames of without a frame passing
        self._windows = [(i, f, *f.window_ns()) for i, f in self._faults]
        self._releasing = [(i, f) for i, f in self._faults if f.kind in ("reorder", "babble")]
        self._history_len, self._history_every = _history_lengths(self._faults)
        self._keeps_history = bool(self._history_len) or self._history_every > 0
        self._history: dict[int, deque[can.Message]] = {}
        self._delayed: list[tuple[int, int, Hashable, can.Message]] = []
        self._order = itertools.count()
        self.cycle: int | None = None  # k of the last SYNC seen (8-bit counter unwrapped)
        self._time_s = 0.0
        self.release_errors = 0  # released frames whose send failed
        self._apply: dict[str, Callable] = {
            "drop": self._drop,
            "delay": self._delay,
            "duplicate": self._duplicate,
            "reorder": self._reorder,
            "corrupt": self._corrupt,
            "replay": self._replay,
            "stale": self._stale,
            "stuck_encoder": self._stuck,
            "jump_encoder": self._jump,
            "out_of_range": self._out_of_range,
            "forge": self._forge,
            "send_error": self._send_error,
            "imu_stop": self._drop_all,
            "sensor_lost": self._drop_all,
            "babble": self._none,
            "drive_disable": self._drive_disable,
            "encoder_fail": self._encoder_fail,
            "brake_fail": self._none,  # physical: the emulator's drive model only
            "power_loss": self._none,
            "encoder_frozen": self._frozen,  # the drive's picture, realized by a proxy
        }

    # ----------------------------------------------------------------- time
    def now_s(self) -> float:
        """The injector's time, s: the clock's, or the lockstep cycle time."""
        return self.clock.now_s() if self.clock is not None else self._time_s

    def advance_to(self, t_s: float) -> None:
        """Lockstep: move the time forward without a SYNC (a bench whose master is gone)."""
        self._time_s = max(self._time_s, t_s)

    def resume_at(self, cycle: int, t_s: float) -> None:
        """Go on from cycle k at time t_s (an injector that replaces another mid-run, or a
        node that re-learnt the cycle)."""
        self.cycle = cycle
        self._time_s = t_s

    def observe(self, msg: can.Message) -> None:
        """Track the cycle from the SYNCs passing (called for every frame, before process)."""
        if msg.arbitration_id != fr.SYNC_ID or msg.is_extended_id or len(msg.data) < 1:
            return
        counter = msg.data[0]
        k = counter if self.cycle is None else self.cycle + ((counter - self.cycle) % 256)
        self.cycle = k
        self._time_s = max(self._time_s, k * self.period_s)

    # ----------------------------------------------------------------- frames
    def process(self, msg: can.Message, route: Hashable, can_fail: bool) -> list[can.Message]:
        """The frames to pass on now in place of `msg` (0, 1 or more). can_fail: this is a
        send (a send_error fault raises can.CanOperationError from here)."""
        if self._keeps_history:
            self._record(msg)
        t = self.now_s()
        t_ns = round(t * 1e9)
        frames = [msg]
        for index, f, start_ns, end_ns in self._windows:
            # f.active(t), the bounds rounded once
            if not (start_ns <= t_ns and (end_ns is None or t_ns < end_ns)) or not frames:
                continue
            out: list[can.Message] = []
            for m in frames:
                if not self._matches(f, m):
                    out.append(m)
                    continue
                st = self._state[index]
                st.seq += 1
                out.extend(self._apply[f.kind](index, f, st, m, t, route, can_fail))
            frames = out
        return frames

    def due(self) -> list[tuple[Hashable | None, can.Message]]:
        """Frames released now: delayed ones whose time has come, a reorder's held frame
        once its fault is over, a babbling node's frames (route None: onto the bus)."""
        out: list[tuple[Hashable | None, can.Message]] = []
        if not self._delayed and not self._releasing:
            return out  # nothing delayed, no fault that releases frames of its own
        t = self.now_s()
        t_ns = round(t * 1e9)
        while self._delayed and self._delayed[0][0] <= t_ns:
            _, _, route, msg = heapq.heappop(self._delayed)
            out.append((route, msg))
        for index, f in self._releasing:
            st = self._state[index]
            if f.kind == "reorder" and st.held and not f.active(t):
                out.extend(st.held.items())
                st.held.clear()
            elif f.kind == "babble" and t_ns >= round(f.start_s * 1e9):
                out.extend((None, m) for m in _babble(self.plan.seed, index, f, st, t))
        return out

    def counts(self) -> dict[str, int]:
        """Frames affected per fault: "index:kind:target" -> count."""
        return {f"{i}:{f.kind}:{f.target or '-'}": self._state[i].hits for i, f in self._faults}

    # ----------------------------------------------------------------- helpers
    def _record(self, msg: can.Message) -> None:
        n = self._history_len.get(msg.arbitration_id, self._history_every)
        if n == 0:
            return
        h = self._history.get(msg.arbitration_id)
        if h is None:
            h = self._history[msg.arbitration_id] = deque(maxlen=n)
        h.append(msg)

    def _previous(self, msg: can.Message) -> can.Message:
        """The original frame of this ID before `msg` (or `msg` if there is none)."""
        h = self._history.get(msg.arbitration_id)
        return h[-2] if h is not None and len(h) >= 2 else msg

    def _matches(self, f: FaultSpec, msg: can.Message) -> bool:
        if msg.is_extended_id:
            return f.target_ids is None
        if f.layer == NODE:
            return msg.arbitration_id in node_ids(f.axis)
        return f.matches(msg.arbitration_id)

    def _draw(self, index: int, st: _State, msg: can.Message, salt: int = 0) -> float:
        return fr.uniform(self.plan.seed, index, msg.arbitration_id, st.seq, salt)

    def _chance(self, index: int, f: FaultSpec, st: _State, msg: can.Message) -> bool:
        return f.rate is None or self._draw(index, st, msg) < f.rate

    def _rewrite(self, msg: can.Message, updates: dict[str, int]) -> can.Message:
        out = fr.rewrite(msg, updates, self.cycle or 0)
        return msg if out is None else out

    # ----------------------------------------------------------------- kinds
    def _none(self, index, f, st, msg, t, route, can_fail):
        return [msg]

    def _drop(self, index, f, st, msg, t, route, can_fail):
        if f.count is not None:
            drop = st.hits < f.count
        else:
            drop = self._chance(index, f, st, msg)
        if drop:
            st.hits += 1
            return []
        return [msg]

    def _drop_all(self, index, f, st, msg, t, route, can_fail):
        st.hits += 1
        return []

    def _delay(self, index, f, st, msg, t, route, can_fail):
        st.hits += 1
        release_ns = round((t + f.delay_s) * 1e9)
        heapq.heappush(self._delayed, (release_ns, next(self._order), route, msg))
        return []

    def _duplicate(self, index, f, st, msg, t, route, can_fail):
        if not self._chance(index, f, st, msg):
            return [msg]
        st.hits += 1
        return [msg] + [fr.copy_frame(msg) for _ in range(f.copies or 1)]

    def _reorder(self, index, f, st, msg, t, route, can_fail):
        held = st.held.pop(route, None)
        if held is None:
            st.held[route] = msg
            return []
        st.hits += 2
        return [msg, held]

    def _corrupt(self, index, f, st, msg, t, route, can_fail):
        if not msg.data or not self._chance(index, f, st, msg):
            return [msg]
        byte = f.byte if f.byte is not None else int(self._draw(index, st, msg, 1) * 8)
        xor = f.xor if f.xor is not None else 1 + int(self._draw(index, st, msg, 2) * 255)
        st.hits += 1
        return [fr.with_data(msg, fr.corrupt_byte(bytes(msg.data), byte, xor))]

    def _replay(self, index, f, st, msg, t, route, can_fail):
        age = f.age_frames or DEFAULT_AGE_FRAMES
        h = self._history.get(msg.arbitration_id)
        if h is None or len(h) <= age:
            return [msg]  # not that old yet: nothing to replay
        st.hits += 1
        return [fr.copy_frame(h[-1 - age])]

    def _stale(self, index, f, st, msg, t, route, can_fail):
        frozen = st.frozen.setdefault(msg.arbitration_id, self._previous(msg))
        st.hits += 1
        return [fr.copy_frame(frozen)]

    def _stuck(self, index, f, st, msg, t, route, can_fail):
        frozen = fr.raw_signals(st.frozen.setdefault(msg.arbitration_id, self._previous(msg)))
        if frozen is None:
            return [msg]
        st.hits += 1
        rate = frozen["Rate"] if f.rate_rad_s is None else _rate_raw(f.rate_rad_s)
        return [self._rewrite(msg, {"Angle": frozen["Angle"], "Rate": rate})]

    def _jump(self, index, f, st, msg, t, route, can_fail):
        raw = fr.raw_signals(msg)
        if raw is None:
            return [msg]
        lo = math.ceil(_ANGLE_LO / _ANGLE_LSB - 1e-6)
        hi = math.floor(_ANGLE_HI / _ANGLE_LSB + 1e-6)
        angle = min(max(raw["Angle"] + round(f.offset_rad / _ANGLE_LSB), lo), hi)
        st.hits += 1
        return [self._rewrite(msg, {"Angle": angle})]

    def _signal_raw(self, msg: can.Message, f: FaultSpec) -> int:
        return fr.raw_of(fr.dbc_message(msg.arbitration_id).name, f.signal, f.value)

    def _out_of_range(self, index, f, st, msg, t, route, can_fail):
        st.hits += 1
        return [self._rewrite(msg, {f.signal: self._signal_raw(msg, f)})]

    def _forge(self, index, f, st, msg, t, route, can_fail):
        st.hits += 1
        return [msg, self._rewrite(msg, {f.signal: self._signal_raw(msg, f)})]

    def _send_error(self, index, f, st, msg, t, route, can_fail):
        if not can_fail or not self._chance(index, f, st, msg):
            return [msg]
        st.hits += 1
        raise can.CanOperationError(
            "Failed to transmit: [Errno 105] No buffer space available (injected)",
            error_code=ENOBUFS,
        )

    # node faults as a proxy can show them: the drive's frames rewritten, its torque cut
    def _frozen(self, index, f, st, msg, t, route, can_fail):
        """encoder_frozen as a proxy realizes it: the angle before the fault, rate 0, on the
        axis' AXIS_FB alone (its TORQUE_CMD and DRIVE_STATUS, which a node fault matches
        too, pass: the drive still applies its torque)."""
        if msg.arbitration_id != frame_id(AXIS_FB[f.axis]):
            return [msg]
        frozen = fr.raw_signals(st.frozen.setdefault(msg.arbitration_id, self._previous(msg)))
        if frozen is None:
            return [msg]
        st.hits += 1
        return [self._rewrite(msg, {"Angle": frozen["Angle"], "Rate": _rate_raw(0.0)})]

    def _drive_disable(self, index, f, st, msg, t, route, can_fail):
        st.hits += 1
        return [drive_disabled(msg, f.axis, self._rewrite)]

    def _encoder_fail(self, index, f, st, msg, t, route, can_fail):
        st.hits += 1
        return [encoder_failed(msg, f.axis, self._rewrite)]


def _babble(seed: int, index: int, f: FaultSpec, st: _State, t: float) -> list[can.Message]:
    """A babbling node's frames due by t (the fault `index` of a plan of `seed`)."""
    rate = f.rate_hz or DEFAULT_BABBLE_HZ
    # frames at start_s + j / rate for the j with that time in the window; those due
    # by t (a late call, e.g. in lockstep at the next cycle, sends what is due)
    total = math.ceil(f.duration_s * rate - 1e-9)
    due = min(total, int((t - f.start_s) * rate + 1e-9) + 1)
    if due <= st.babbled:
        return []
    ident = f.frame_id if f.frame_id is not None else 0
    dlc = f.dlc if f.dlc is not None else 8
    out = []
    for seq in range(st.babbled, min(due, st.babbled + BABBLE_BURST_MAX)):
        data = fr.random_bytes(seed, index, ident, seq, dlc)
        out.append(
            can.Message(
                timestamp=t, arbitration_id=ident, is_extended_id=False, dlc=dlc, data=data
            )
        )
    st.babbled = max(st.babbled, due)
    st.hits += len(out)
    return out
