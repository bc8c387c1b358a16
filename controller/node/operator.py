"""The operator path on the bus: authenticated, edge-triggered commands and the heartbeat.

An operator update is two frames: OPERATOR_SETPOINT (E2E profile 2, never acted on alone)
and OPERATOR_AUTH (command, design, 24 freshness bits, a 32-bit truncated AES-CMAC over the
command, the setpoint frame's bytes 2..7 and the full 64-bit freshness: the pure rules are
in :mod:`controller.wire.secoc`).  :class:`OperatorGate` is the controller's end: it keeps the
latest setpoint frame and the authenticator's state; a verified OPERATOR_AUTH yields one
:class:`OperatorEvent` (its command acts once: a repeated or replayed frame has a stale
freshness and is rejected) and refreshes the heartbeat.  :class:`OperatorSender` is the
console's end (the bench's operator, the honest counterpart of tools/attacker.py).

In the inertial profile the setpoint frame is POINTING_SETPOINT (the platform's pointing
attitude, Z-Y-X Euler angles in a reference frame), under its own MAC domain; the verified
event then carries it (``pointing``) and leaves the gimbal-angle setpoint at zero.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import can

from controller.enums import Design, OperatorCommandKind
from controller.wire import secoc
from controller.wire.codec import Encoder, make_frame
from controller.wire.samples import OperatorAuth, OperatorSetpoint, PointingSetpoint
from controller.wire.secoc import AuthReject, OperatorKey
from controller.wire.specs import OPERATOR_AUTH, POINTING_SETPOINT, frame_id

_POINTING_ID = frame_id(POINTING_SETPOINT)


@dataclass(frozen=True, slots=True)
class OperatorEvent:
    """One verified operator frame: what it asks for, and the setpoints it covers (rad);
    `pointing`: the POINTING_SETPOINT it covers (inertial profile), else None.  For
    SELECT_MODE the Design field carries the StabilizationMode: `mode_number`.
    covers_setpoint False: an event of the node's own (the latency fallback's design
    switch, controller.node.fallback) that covers no setpoint frame: the setpoints stay.
    pointing_held False: `pointing` asks for another reference frame than the one the node
    holds (controller.node.inputs): never taken (controller.node.lifecycle)."""

    command: OperatorCommandKind
    design: Design | int
    setpoint_rad: tuple[float, float, float]
    freshness: int
    pointing: PointingSetpoint | None = None
    covers_setpoint: bool = True
    pointing_held: bool = True

    @property
    def mode_number(self) -> int:
        return int(self.design)


class OperatorGate:
    """Verifies OPERATOR_AUTH frames (the controller's side).

    key: the loaded operator key (None: no operator can be accepted; every OPERATOR_AUTH is
    rejected as BAD_MAC and only :meth:`ControllerNode.request` can arm: the bench's door).
    verifier: the freshness floor (secoc.FreshnessVerifier(); 0 in lockstep and golden logs,
    from the wall clock in real use so that frames recorded before a restart are stale).
    clock_ticks: the receiver's reading of the operator's time base (secoc.wall_clock_ticks
    of the wall clock) on the vehicle, None in lockstep (no shared clock).
    persist: called with the freshness of every verified command other than HEARTBEAT
    before it acts (controller.deploy.freshness_store.FreshnessStore.persist); False refuses
    the command (NOT_PERSISTED). None: nothing is persisted (a floor from the clock only).
    """

    def __init__(
        self,
        key: OperatorKey | None,
        *,
        verifier: secoc.FreshnessVerifier | None = None,
        clock_ticks: Callable[[], int] | None = None,
        persist: Callable[[int], bool] | None = None,
    ) -> None:
        self._clock_ticks = clock_ticks
        self._persist = persist
        self._auth = (
            secoc.OperatorAuthenticator(
                key, frame_id(OPERATOR_AUTH), verifier or secoc.FreshnessVerifier()
            )
            if key is not None
            else None
        )
        self._setpoint: tuple[bytes, OperatorSetpoint | PointingSetpoint] | None = None
        self.last_accept_s: float | None = None  # node clock time of the last verified frame

    def __repr__(self) -> str:  # the key's repr shows its KCV only
        return f"OperatorGate(key={self.key!r})"

    @property
    def key(self) -> OperatorKey | None:
        """The operator key (its repr shows the KCV, never the key)."""
        return self._auth.key if self._auth is not None else None

    def on_setpoint(self, data: bytes, sample: OperatorSetpoint | PointingSetpoint) -> None:
        """Remember the latest (E2E-valid) setpoint frame, of either kind; it acts only once
        authenticated."""
        self._setpoint = (bytes(data), sample)

    def on_auth(
        self, data: bytes, sample: OperatorAuth, now_s: float, clock_ticks: int | None = None
    ) -> OperatorEvent | AuthReject:
        """Verify one OPERATOR_AUTH; on success the event, else why not."""
        if self._auth is None:
            return AuthReject.BAD_MAC
        if clock_ticks is None:
            clock_ticks = self._clock_ticks() if self._clock_ticks is not None else 0
        mac = bytes(data[4:8])
        setpoint_data = self._setpoint[0] if self._setpoint else None
        pointing = self._setpoint is not None and type(self._setpoint[1]) is PointingSetpoint
        result = self._auth.authenticate(
            setpoint_data, sample.command, sample.design, sample.freshness_low, mac, clock_ticks,
            _POINTING_ID if pointing else None,
        )
        if not result.accepted:
            assert result.reason is not None
            return result.reason
        self._auth = result.authenticator
        self.last_accept_s = now_s
        assert self._setpoint is not None
        command = OperatorCommandKind(int(result.command))
        if (
            self._persist is not None
            and command is not OperatorCommandKind.HEARTBEAT
            and not self._persist(result.freshness)
        ):
            return AuthReject.NOT_PERSISTED
        covered = self._setpoint[1]
        design = sample.design
        if command is not OperatorCommandKind.SELECT_MODE:
            try:
                design = Design(sample.design)
            except ValueError:  # authentic, but no design of ours: a malformed command
                return AuthReject.MALFORMED
        if type(covered) is PointingSetpoint:
            return OperatorEvent(command, design, (0.0, 0.0, 0.0), result.freshness, covered)
        return OperatorEvent(command, design, covered.setpoint_rad, result.freshness)

    def silent_for_s(self, now_s: float, started_s: float) -> float:
        """Time since the last verified frame (or since ``started_s`` if none yet), s."""
        last = self.last_accept_s if self.last_accept_s is not None else started_s
        return now_s - last


class OperatorSender:
    """Builds authenticated operator frames (the operator console's side).

    counter: the freshness counter (secoc.FreshnessCounter(): starts at 1 and advances by
    one per frame, so a lockstep bench run is reproducible byte for byte; a real console
    passes one that follows the wall clock).
    """

    def __init__(self, key: OperatorKey, counter: secoc.FreshnessCounter | None = None) -> None:
        """counter: None counts from 1 (lockstep, golden logs); a console on the vehicle
        passes secoc.FreshnessCounter(clock_ticks=lambda: secoc.wall_clock_ticks(
        time.time_ns())), whose values follow the wall clock across restarts."""
        self._key = key
        self._auth_id = frame_id(OPERATOR_AUTH)
        self.counter = counter or secoc.FreshnessCounter()
        self.encoder = Encoder()

    def __repr__(self) -> str:
        return f"OperatorSender(key={self._key!r}, last={self.counter.last})"

    def frames(
        self,
        command: OperatorCommandKind,
        design: Design | int,
        setpoint_rad: tuple[float, float, float],
        timestamp_s: float = 0.0,
        *,
        pointing: PointingSetpoint | None = None,
    ) -> tuple[can.Message, can.Message]:
        """The setpoint and OPERATOR_AUTH frames of one update (in that order): an
        OPERATOR_SETPOINT of `setpoint_rad`, or with `pointing` a POINTING_SETPOINT (the
        inertial profile's). For SELECT_MODE `design` is the StabilizationMode's number."""
        if pointing is None:
            if not all(math.isfinite(v) for v in setpoint_rad):
                raise ValueError(f"setpoint must be finite, got {setpoint_rad!r}")
            sp = self.encoder.encode(OperatorSetpoint(setpoint_rad), timestamp_s).message
        else:
            angles = (pointing.yaw_rad, pointing.pitch_rad, pointing.roll_rad)
            if not all(math.isfinite(v) for v in angles):
                raise ValueError(f"pointing must be finite, got {pointing!r}")
            sp = self.encoder.encode(pointing, timestamp_s).message
        signed = secoc.sign_operator(
            self._key,
            self._auth_id,
            secoc.AuthCommand(int(command)),
            int(design),
            bytes(sp.data),
            self.counter.next(),
            None if pointing is None else _POINTING_ID,
        )
        auth = OperatorAuth(
            command, design, signed.freshness_low, int.from_bytes(signed.mac, "little")
        )
        return sp, make_frame(auth, 0, timestamp_s).message
