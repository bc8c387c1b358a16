"""Attacks on the gimbal bus, as a node without the key would play them (issue 9).

Everything here is built from message and signal NAMES and a cantools database, never from
the codec's sample classes: an attack is pointed at the v2 frames (OPERATOR_SETPOINT /
OPERATOR_AUTH, IDENTITY_*) by giving other names, and a node "built from another DBC" is the
same code given another database.  E2E profile 2 is public (its data IDs are in the DBC), so
:class:`Forger` writes a correct CRC and alive counter into every frame it forges.

Pieces:

* :class:`BusView`: what a listening attacker learns (the cycle k from SYNC, the controller's
  state and design from CTRL_STATUS, the alive counter each message used last);
* :class:`Forger`: a frame of any DBC message from physical signal values, E2E-protected;
* attacks, each ``react(msg, view, forger) -> frames to send``: :class:`ForgeOnce` (one
  forged frame when a trigger fires), :class:`ForgeEverySync` (a forged per-cycle frame
  right after each SYNC), :class:`ReplayOnce` (capture a genuine frame, resend it later),
  :class:`SilenceProbe` (sends nothing: measures how long the controller stays ACTIVE after
  the last operator frame);
* :class:`Attacker`: a node on any python-can bus running attacks (``poll()`` inside a
  lockstep run, ``serve()`` in its own process, see ``tools/attacker.py``);
* :class:`DbcSkewProxy`: a bridge that makes a genuine node look built from another DBC
  version (its frames re-encoded with the other database's layout and scaling).

This module lives in ``plant_emulator/bench`` (not ``tests/``) so that the installed tool
and the tests play the very same attacks; nothing in ``controller/`` imports it.
Triggers and timing use only what is visible on the bus, as a real attacker would.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.database.can import Database

from controller import e2e
from controller.codec import DBC_PATH, load_database
from controller.enums import LifecycleState

# the v1 names these attacks use by default; every one is a parameter
OPERATOR_CMD = "OPERATOR_CMD"
TORQUE_CMD = "TORQUE_CMD"
SYNC = "SYNC"
CTRL_STATUS = "CTRL_STATUS"

Signals = Mapping[str, float]
SignalSource = Signals | Callable[["BusView"], Signals]
Trigger = Callable[["BusView", can.Message], bool]


# --------------------------------------------------------------------------- E2E of a DBC


def _attribute(db: Database, msg: Any, name: str) -> Any:
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    if name in attrs:
        value, definition = attrs[name].value, attrs[name].definition
    else:
        definition = db.dbc.attribute_definitions.get(name)
        if definition is None:
            return None
        value = definition.default_value
    if definition.type_name == "ENUM" and isinstance(value, int):
        return definition.choices[value]
    return value


def e2e_data_ids(db: Database, name: str) -> tuple[int, ...]:
    """The profile-2 data IDs of message ``name`` in ``db`` (empty if not protected)."""
    msg = db.get_message_by_name(name)
    if _attribute(db, msg, e2e.E2E_PROFILE_ATTRIBUTE) != "Profile2":
        return ()
    return e2e.parse_data_ids(str(_attribute(db, msg, e2e.E2E_DATA_IDS_ATTRIBUTE)))


Protect = Callable[[str, bytes, int, int | None], bytes]
"""(message name, payload, alive counter, cycle k or None) -> protected payload."""


# --------------------------------------------------------------------------- bus view


@dataclass
class BusView:
    """What a listener knows from the frames it has seen.

    ``cycle``: k, unwrapped from the 8-bit SYNC counter (None before the first SYNC);
    ``ctrl_state`` / ``ctrl_design``: the last CTRL_STATUS LifecycleState / ActiveDesign;
    ``counters``: the last alive counter seen per frame ID; ``feedback_cycles``: SYNCs seen
    since the last CTRL_STATUS that said FAULT (None if no FAULT was reported).
    """

    db: Database
    sync_message: str = SYNC
    status_message: str = CTRL_STATUS
    cycle: int | None = None
    ctrl_state: LifecycleState | None = None
    ctrl_design: int | None = None
    counters: dict[int, int] = field(default_factory=dict)
    last_frame: dict[int, can.Message] = field(default_factory=dict)
    _sync_id: int = field(init=False)
    _status_id: int = field(init=False)

    def __post_init__(self) -> None:
        self._sync_id = self.db.get_message_by_name(self.sync_message).frame_id
        self._status_id = self.db.get_message_by_name(self.status_message).frame_id

    def is_sync(self, msg: can.Message) -> bool:
        return msg.arbitration_id == self._sync_id and not msg.is_extended_id

    def update(self, msg: can.Message) -> None:
        """Learn from one frame (never raises on any frame)."""
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return
        fid = msg.arbitration_id
        data = bytes(msg.data)
        self.last_frame[fid] = msg
        if len(data) >= 2:
            self.counters[fid] = data[1] & 0x0F
        if fid == self._sync_id and data:
            counter = data[0]
            self.cycle = counter if self.cycle is None else (
                self.cycle + ((counter - self.cycle) % 256))
        elif fid == self._status_id:
            try:
                sig = self.db.get_message_by_name(self.status_message).decode(
                    data, decode_choices=False)
                self.ctrl_state = LifecycleState(int(sig["LifecycleState"]))
                self.ctrl_design = int(sig["ActiveDesign"])
            except Exception:  # noqa: BLE001 - a listener never stops on a bad frame
                pass

    def note_sent(self, msg: can.Message) -> None:
        """Our own frame (a bus does not hand a node its own frames): its counter only."""
        if len(msg.data) >= 2 and not msg.is_extended_id:
            self.counters[msg.arbitration_id] = msg.data[1] & 0x0F

    def next_counter(self, frame_id: int) -> int:
        """The alive counter a receiver expects next for ``frame_id`` (last seen + 1)."""
        return (self.counters.get(frame_id, 15) + 1) % e2e.COUNTER_MODULUS


# --------------------------------------------------------------------------- forger


class Forger:
    """Frames of any message of ``db`` from physical signal values, E2E-protected.

    ``protect``: how a payload gets its CRC (default: the v1 profile-2 rule with the DBC's
    data IDs; for the v2 implicit freshness pass the rule that also covers cycle k).
    Signals not given are 0 (physical); the CRC and AliveCounter signals are written here.
    """

    def __init__(self, db: Database | None = None, protect: Protect | None = None) -> None:
        self.db = db if db is not None else load_database()
        self._protect = protect or self._protect_v1

    def _protect_v1(self, name: str, payload: bytes, counter: int, cycle: int | None) -> bytes:
        ids = e2e_data_ids(self.db, name)
        return e2e.protect(payload, counter, ids) if ids else payload

    def forge(self, name: str, signals: Signals, counter: int = 0,
              cycle: int | None = None, timestamp_s: float = 0.0) -> can.Message:
        msg = self.db.get_message_by_name(name)
        values: dict[str, float] = {s.name: 0 for s in msg.signals}
        unknown = set(signals) - set(values)
        if unknown:
            raise KeyError(f"{name} has no signal {sorted(unknown)}")
        values.update(signals)
        protected = bool(e2e_data_ids(self.db, name))
        if protected:
            values["CRC"] = 0
            values["AliveCounter"] = counter % e2e.COUNTER_MODULUS
        data = msg.encode(values, strict=True, padding=False)
        if protected:
            data = self._protect(name, bytes(data), counter % e2e.COUNTER_MODULUS, cycle)
        return can.Message(timestamp=timestamp_s, arbitration_id=msg.frame_id,
                           is_extended_id=False, dlc=msg.length, data=data)

    def frame_id(self, name: str) -> int:
        return int(self.db.get_message_by_name(name).frame_id)

    def signal_maximum(self, name: str, signal: str) -> float:
        sig = self.db.get_message_by_name(name).get_signal_by_name(signal)
        return float(sig.maximum)


# --------------------------------------------------------------------------- triggers


def at_cycle(k: int) -> Trigger:
    """Fires on SYNC(k) (or the first SYNC after it)."""
    return lambda view, msg: view.is_sync(msg) and view.cycle is not None and view.cycle >= k


def in_state(state: LifecycleState, from_cycle: int = 0) -> Trigger:
    """Fires on the first SYNC at or after ``from_cycle`` once CTRL_STATUS says ``state``."""
    return lambda view, msg: (view.is_sync(msg) and view.ctrl_state is state
                              and view.cycle is not None and view.cycle >= from_cycle)


def after_recovery(feedback_message: str, from_cycle: int = 0) -> Trigger:
    """Fires once the controller reports FAULT and the drives answer again: the first
    ``feedback_message`` frame seen while the last CTRL_STATUS says FAULT."""

    def trigger(view: BusView, msg: can.Message) -> bool:
        fid = view.db.get_message_by_name(feedback_message).frame_id
        return (msg.arbitration_id == fid and view.ctrl_state is LifecycleState.FAULT
                and view.cycle is not None and view.cycle >= from_cycle)

    return trigger


# --------------------------------------------------------------------------- attacks


@dataclass(frozen=True, slots=True)
class SentRecord:
    """One frame an attack sent: the cycle it was sent in (from SYNC), the attack's label,
    the message name and the frame."""

    cycle: int | None
    label: str
    message: str
    frame: can.Message


class ForgeOnce:
    """One forged ``message`` frame with ``signals`` the first time ``trigger`` fires.
    The alive counter is the one the receivers expect next (seen on the bus)."""

    def __init__(self, label: str, message: str, signals: SignalSource,
                 trigger: Trigger) -> None:
        self.label, self.message, self.signals, self.trigger = label, message, signals, trigger
        self.done = False

    def react(self, msg: can.Message, view: BusView, forger: Forger) -> list[SentRecord]:
        if self.done or not self.trigger(view, msg):
            return []
        self.done = True
        values = self.signals(view) if callable(self.signals) else self.signals
        counter = view.next_counter(forger.frame_id(self.message))
        frame = forger.forge(self.message, values, counter, view.cycle,
                             timestamp_s=msg.timestamp)
        return [SentRecord(view.cycle, self.label, self.message, frame)]


class ForgeEverySync:
    """A forged per-cycle ``message`` right after SYNC(k), for k in [start, start + cycles),
    with the alive counter the genuine frame of cycle k carries (k mod 16)."""

    def __init__(self, label: str, message: str, signals: SignalSource, start_cycle: int,
                 cycles: int) -> None:
        self.label, self.message, self.signals = label, message, signals
        self.start_cycle, self.cycles = start_cycle, cycles

    def react(self, msg: can.Message, view: BusView, forger: Forger) -> list[SentRecord]:
        if not view.is_sync(msg) or view.cycle is None:
            return []
        k = view.cycle
        if not self.start_cycle <= k < self.start_cycle + self.cycles:
            return []
        values = self.signals(view) if callable(self.signals) else self.signals
        frame = forger.forge(self.message, values, k % e2e.COUNTER_MODULUS, k,
                             timestamp_s=msg.timestamp)
        return [SentRecord(k, self.label, self.message, frame)]


class ReplayOnce:
    """Capture the first genuine ``message`` frame seen once ``capture`` has fired, and
    send its bytes again, unchanged, when ``replay`` fires."""

    def __init__(self, label: str, message: str, capture: Trigger, replay: Trigger) -> None:
        self.label, self.message, self.capture, self.replay = label, message, capture, replay
        self.captured: can.Message | None = None
        self._armed = False
        self.done = False

    def react(self, msg: can.Message, view: BusView, forger: Forger) -> list[SentRecord]:
        fid = forger.frame_id(self.message)
        if self.captured is None:
            self._armed = self._armed or self.capture(view, msg)
            if self._armed and msg.arbitration_id == fid:
                self.captured = msg
            return []
        if self.done or not self.replay(view, msg):
            return []
        self.done = True
        frame = can.Message(timestamp=msg.timestamp, arbitration_id=fid, is_extended_id=False,
                            dlc=self.captured.dlc, data=bytes(self.captured.data))
        return [SentRecord(view.cycle, self.label, self.message, frame)]


class SilenceProbe:
    """Sends nothing: records the cycle of the last ``operator_message`` frame seen and the
    last cycle in which the controller still reported ACTIVE (CTRL_STATUS)."""

    def __init__(self, operator_message: str = OPERATOR_CMD) -> None:
        self.operator_message = operator_message
        self.last_operator_cycle: int | None = None
        self.last_active_cycle: int | None = None

    def react(self, msg: can.Message, view: BusView, forger: Forger) -> list[SentRecord]:
        if msg.arbitration_id == forger.frame_id(self.operator_message):
            self.last_operator_cycle = view.cycle
        if view.is_sync(msg) and view.ctrl_state is LifecycleState.ACTIVE:
            self.last_active_cycle = view.cycle
        return []

    def active_cycles_without_operator(self) -> int:
        """Cycles the controller stayed ACTIVE after the last operator frame (so far)."""
        if self.last_active_cycle is None:
            return 0
        return self.last_active_cycle - (self.last_operator_cycle or 0)


Attack = ForgeOnce | ForgeEverySync | ReplayOnce | SilenceProbe


class Attacker:
    """A node on ``bus`` running ``attacks`` on every frame it receives.

    ``poll()`` handles what is waiting (for a lockstep run: chain it before the emulator's
    poll so it reacts between SYNC and the drives); ``serve()`` runs in its own process.
    ``sent`` lists every frame sent, with its cycle.
    """

    def __init__(self, bus: can.BusABC, attacks: Sequence[Attack],
                 forger: Forger | None = None) -> None:
        self.bus = bus
        self.attacks = list(attacks)
        self.forger = forger or Forger()
        self.view = BusView(self.forger.db)
        self.sent: list[SentRecord] = []
        self.send_errors = 0

    def handle(self, msg: can.Message) -> bool:
        """Learn from one frame and send what the attacks answer; True if anything went."""
        self.view.update(msg)
        any_sent = False
        for attack in self.attacks:
            for record in attack.react(msg, self.view, self.forger):
                try:
                    self.bus.send(record.frame)
                except can.CanError:
                    self.send_errors += 1
                    continue
                self.view.note_sent(record.frame)
                self.sent.append(record)
                any_sent = True
        return any_sent

    def poll(self) -> bool:
        sent = False
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            sent = self.handle(msg) or sent
        return sent

    def serve(self, duration_s: float, now_s: Callable[[], float] = time.monotonic,
              should_stop: Callable[[], bool] | None = None) -> None:
        """Listen and attack for ``duration_s`` of ``now_s`` time (own process)."""
        end = now_s() + duration_s
        while (remaining := end - now_s()) > 0.0:
            if should_stop is not None and should_stop():
                return
            try:
                msg = self.bus.recv(timeout=min(remaining, 0.1))
            except can.CanError:
                continue
            if msg is not None:
                self.handle(msg)


def chain_polls(*polls: Callable[[], bool]) -> Callable[[], bool]:
    """One peer_poll calling every poll in order (all of them, every time)."""

    def poll() -> bool:
        results = [p() for p in polls]
        return any(results)

    return poll


# --------------------------------------------------------------------------- v1 catalogue


def _operator(**flags: float) -> Callable[[BusView], Signals]:
    """OPERATOR_CMD (v1) signals: the given flags; Design defaults to the active design as
    CTRL_STATUS shows it (so a forged frame changes nothing else)."""

    def signals(view: BusView) -> Signals:
        values: dict[str, float] = {"Design": view.ctrl_design or 0}
        values.update(flags)
        return values

    return signals


def forged_disarm(at: int, message: str = OPERATOR_CMD) -> ForgeOnce:
    return ForgeOnce("forged disarm", message, _operator(Disarm=1), at_cycle(at))


def forged_arm_from_ready(from_cycle: int, message: str = OPERATOR_CMD) -> ForgeOnce:
    return ForgeOnce("forged arm from READY", message, _operator(Arm=1),
                     in_state(LifecycleState.READY, from_cycle))


def forged_clear_and_rearm(feedback_message: str = "AXIS_FB_THETA",
                           message: str = OPERATOR_CMD) -> ForgeOnce:
    """ClearFaults and Arm in one frame, as soon as the drives answer again after a FAULT."""
    return ForgeOnce("forged clear faults + re-arm", message,
                     _operator(ClearFaults=1, Arm=1), after_recovery(feedback_message))


def forged_design_switch(at: int, design: int, message: str = OPERATOR_CMD) -> ForgeOnce:
    """Disarm + Design + Arm in one frame: the controller switches law within one cycle and
    never reports READY (v1 applies the flags in that order)."""
    return ForgeOnce("forged design switch while ACTIVE", message,
                     _operator(Disarm=1, Arm=1, Design=design), at_cycle(at))


def forged_setpoint(at: int, setpoint_rad: tuple[float, float, float],
                    message: str = OPERATOR_CMD) -> ForgeOnce:
    phi, psi, theta = setpoint_rad
    return ForgeOnce("forged setpoint", message,
                     _operator(SetpointPhi=phi, SetpointPsi=psi, SetpointTheta=theta),
                     at_cycle(at))


def torque_hijack(start_cycle: int, cycles: int, torque_nm: tuple[float, float, float],
                  message: str = TORQUE_CMD) -> ForgeEverySync:
    phi, psi, theta = torque_nm
    return ForgeEverySync("forged TORQUE_CMD after SYNC", message,
                          {"TorquePhi": phi, "TorquePsi": psi, "TorqueTheta": theta},
                          start_cycle, cycles)


# --------------------------------------------------------------------------- DBC skew


def skewed_database(replacements: Sequence[tuple[str, str]],
                    source: Path = DBC_PATH) -> Database:
    """``source`` (default: the project's DBC) with each ``(old, new)`` text replaced once
    (``ValueError`` if ``old`` is absent): another DBC version, as another team built it."""
    text = source.read_text()
    for old, new in replacements:
        if old not in text:
            raise ValueError(f"{old!r} is not in {source}")
        text = text.replace(old, new, 1)
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    assert isinstance(db, Database)
    return db


def _layout(msg: Any) -> tuple:
    return (msg.frame_id, msg.length, tuple(
        (s.name, s.start, s.length, s.byte_order, s.is_signed, s.scale, s.offset,
         s.minimum, s.maximum) for s in msg.signals))


def differing_messages(a: Database, b: Database) -> frozenset[str]:
    """Names of the messages whose ID, length or signal layout/scaling differ."""
    names = {m.name for m in a.messages} | {m.name for m in b.messages}
    out = set()
    for name in names:
        try:
            if _layout(a.get_message_by_name(name)) != _layout(b.get_message_by_name(name)):
                out.add(name)
        except KeyError:
            out.add(name)
    return frozenset(out)


def translate(msg: can.Message, from_db: Database, to_db: Database,
              overrides: Mapping[str, float] | None = None) -> can.Message:
    """The frame ``to_db`` would carry for the physical values ``from_db`` reads in ``msg``
    (clamped into ``to_db``'s ranges), with the same alive counter and a fresh CRC."""
    src = from_db.get_message_by_frame_id(msg.arbitration_id)
    dst = to_db.get_message_by_name(src.name)
    values = dict(src.decode(bytes(msg.data), decode_choices=False))
    values.update(overrides or {})
    for sig in dst.signals:
        v = values.get(sig.name, 0)
        if sig.minimum is not None:
            v = max(v, sig.minimum)
        if sig.maximum is not None:
            v = min(v, sig.maximum)
        values[sig.name] = v
    counter = int(values.get("AliveCounter", 0))
    data = dst.encode(values, strict=False, padding=False)
    ids = e2e_data_ids(to_db, dst.name)
    if ids:
        data = e2e.protect(bytes(data), counter, ids)
    return can.Message(timestamp=msg.timestamp, arbitration_id=dst.frame_id,
                       is_extended_id=False, dlc=dst.length, data=data)


class DbcSkewProxy:
    """Makes the node(s) on ``far_bus`` look built from ``skewed_db`` to ``near_bus``.

    Frames from far to near are re-encoded from ``true_db`` into ``skewed_db`` (the bytes the
    skewed node would send), frames from near to far from ``skewed_db`` into ``true_db`` (what
    the skewed node would understand); messages with the same layout in both pass unchanged.
    ``overrides``: per message name, signal values the skewed node sends instead (for v2:
    its IDENTITY frame's WireHash).  ``far_poll``: the far node's poll in a lockstep run.
    """

    def __init__(self, near_bus: can.BusABC, far_bus: can.BusABC, skewed_db: Database,
                 true_db: Database | None = None, *,
                 overrides: Mapping[str, Signals] | None = None,
                 far_poll: Callable[[], bool] | None = None) -> None:
        self.near_bus, self.far_bus = near_bus, far_bus
        self.true_db = true_db if true_db is not None else load_database()
        self.skewed_db = skewed_db
        self.overrides = dict(overrides or {})
        self.far_poll = far_poll
        names = differing_messages(self.true_db, skewed_db) | set(self.overrides)
        self._translated = frozenset(
            int(self.true_db.get_message_by_name(n).frame_id) for n in names)
        self.translated_frames = 0

    def _forward(self, msg: can.Message, to_near: bool) -> None:
        out = msg
        if msg.arbitration_id in self._translated and not msg.is_extended_id:
            name = self.true_db.get_message_by_frame_id(msg.arbitration_id).name
            if to_near:
                out = translate(msg, self.true_db, self.skewed_db, self.overrides.get(name))
            else:
                out = translate(msg, self.skewed_db, self.true_db)
            self.translated_frames += 1
        else:
            out = can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                              is_extended_id=msg.is_extended_id, dlc=msg.dlc,
                              data=bytes(msg.data))
        (self.near_bus if to_near else self.far_bus).send(out)

    def poll(self) -> bool:
        """Forward near -> far, let the far node run, forward far -> near."""
        sent = False
        while (msg := self.near_bus.recv(timeout=0.0)) is not None:
            self._forward(msg, to_near=False)
        if self.far_poll is not None:
            self.far_poll()
        while (msg := self.far_bus.recv(timeout=0.0)) is not None:
            self._forward(msg, to_near=True)
            sent = True
        return sent
