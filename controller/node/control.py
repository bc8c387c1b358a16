"""The node's update: the selected law on this cycle's measurement, inside its envelope.

In ACTIVE the law gets the measurement with the vehicle's rates, the setpoint as the
supervisor lets it through (envelope, ramp; the measured angles held during a controlled
stop) and the torque slew bounds; its output must be finite, its estimate and tracking
error within their bounds (:mod:`controller.node.supervisor`). Outside ACTIVE the command
is zero and the law's state is reset, so that the next ARM starts from rest.  A law error
becomes INTERNAL_ERROR, never an escaped exception.

In the inertial mode (controller.node.stabilization) the inertial law takes the law's place:
the same measurement, bounds and envelope, the platform's attitude held instead of the
gimbal angles (so the gimbal-angle tracking check does not apply; the estimator's does).
When neither inertial sensor answers, the loop falls back to the relative hold: the
relative law holds the gimbal angles of that instant.

A mode switch in ACTIVE is bumpless.  To inertial: the inertial law's first demand is the
torque applied last (it solves for the offset, which decays over 2/k2 = 0.1 s) and the
UDE's estimate is carried from joint to platform axes.  To relative (the operator's, the
relative hold, or a controlled stop, which runs the relative law): the relative law has no
such offset, and its outer loop sees the case's
motion as gimbal rates to stop, so under rocking it would step the torque by tens of kN m
in one cycle; for the transfer time 2/k2, and then until the relative law's demand comes
inside it, the torque moves from the last one by at most transfer_slew_nm_s (the torque
limit over that time) a second, through the law's own torque bounds, so the UDE integrates
what is applied (no windup).
"""

from __future__ import annotations

from math import isfinite

from controller.enums import Axis, Design, StabilizationMode, StabSource
from controller.laws.common import Measurement
from controller.laws.design import Law, handover_state
from controller.laws.model import ZERO3, Vec3
from controller.node.feedback import Feedback
from controller.node.lifecycle import ACTIVE, Lifecycle
from controller.node.outputs import Outputs
from controller.node.stabilization import Stabilization
from controller.node.supervisor import Supervisor
from controller.node.travel import braking_bounds
from controller.wire.samples import ControllerFault, ControllerWarning, FaultBits2, WarningBits2


class Control:
    """The laws of the selectable designs and the running law's state (`law_state`)."""

    def __init__(
        self,
        laws: dict[Design, Law],
        life: Lifecycle,
        feedback: Feedback,
        outputs: Outputs,
        supervisor: Supervisor,
        period_s: float,
        counts: dict[str, int],
        stabilization: Stabilization,
    ) -> None:
        self.laws = laws
        self.stabilization = stabilization
        self._transfer = False  # a mode switch's torque window is open
        self._transfer_left = 0  # cycles of its minimum length left
        # the torque limit over the outer loop's transfer time 2 / k2 (the inertial law's)
        limit = max(max(law.params.torque_limit_nm) for law in laws.values())
        k2 = min(getattr(getattr(law.params, "gains", None), "k2_per_s", 20.0)
                 for law in laws.values())
        self.transfer_slew_nm_s = limit * k2 / 2.0
        self.transfer_cycles = max(1, round(2.0 / k2 / period_s))
        self.law_state = laws[life.design].initial_state()
        self._life = life
        self._feedback = feedback
        self._outputs = outputs
        self._supervisor = supervisor
        self._period_s = period_s
        self._counts = counts
        self._fault = life.fault

    def step(self, meas: Measurement | None, k: int) -> tuple[Vec3, Vec3]:
        """The torque and d_hat of cycle k (zero outside ACTIVE); a controlled stop whose
        last cycle this was ends here."""
        torque, d_hat = self._law(meas, k)
        life = self._life
        if life.stop_until_k is not None:
            life.end_stop(k)
        if life.state is not ACTIVE:
            return ZERO3, ZERO3
        if life.stops.any:  # an axis its drive stops: no torque asked of it
            stopped = life.stops.axes
            torque = tuple(0.0 if stopped[i] else torque[i] for i in range(3))  # type: ignore[assignment]
        return torque, d_hat

    def _law(self, meas: Measurement | None, k: int) -> tuple[Vec3, Vec3]:
        life = self._life
        law = self.laws[life.design]
        stab = self.stabilization
        if life.state is not ACTIVE or meas is None:
            self.law_state = law.initial_state()
            if stab.law_state is not None or stab.source is not StabSource.NONE:
                stab.disengage()
                stab.source = StabSource.NONE
            if meas is not None:
                stab.at_rest(meas, k)
            return ZERO3, ZERO3
        supervisor = self._supervisor
        stopping = life.stop_until_k is not None
        if stopping and stab.law_state is not None:  # a stop in the inertial mode: the
            self._to_relative_law(meas)  # relative law takes over, as on a switch to it
        setpoint, limited = supervisor.setpoint(life.setpoint_rad, stopping)
        if limited:
            life.warnings |= ControllerWarning.SETPOINT_LIMITED
        # a fault's hold keeps the full torque (its drives' SS1 takes over from it)
        bounds = supervisor.torque_bounds(
            self._outputs.last_torque_nm, stopping and not life.fault_hold)
        if life.stops.any:
            bounds = self._stopped_bounds(bounds, life.stops.axes)
        if self._transfer:
            bounds = self._transfer_bounds(bounds)
        cfg = supervisor.cfg
        bounds, braking = braking_bounds(meas.angle_rad, meas.rate_rad_s, cfg.travel_limit_rad,
                                         cfg.travel_decel_rad_s2, cfg.torque_limit_nm, bounds)
        if braking:
            self._counts["travel_braking_cycles"] += 1
        meas = self._law_input(meas, setpoint, bounds)
        inertial = stab.inertial and not stopping
        try:
            if inertial:
                # a held or repeated measurement is an earlier cycle's: not the encoders
                # of cycle k
                out = stab.step(life.design, meas, k, bounds, life.pointing,
                                held=self._feedback.hold_count > 0
                                or self._feedback.repeated)
                health = stab.health
                if health.feedback_suspect is not None:  # the cross-check blames an encoder
                    axis, health.feedback_suspect = Axis(health.feedback_suspect), None
                    life.fault(ControllerFault.SENSOR, axis, bits2=FaultBits2.CROSS_CHECK)
                if out is None:  # both inertial sensors lost: the relative hold
                    self._relative_hold(meas)
                    return self._law(meas, k)
                torque, d_hat, saturated = out
            else:
                if stab.source is not StabSource.ENCODERS:  # the relative law (or a stop's)
                    stab.source = StabSource.ENCODERS  # runs on the encoders: say so
                self.law_state, out = law.step(self.law_state, meas, self._period_s)
                torque, d_hat, saturated = out.torque_nm, out.d_hat_rad_s2, out.saturated
        except Exception:  # noqa: BLE001 - a law error must become a fault, not a crash
            self._fault(ControllerFault.INTERNAL_ERROR)
            return ZERO3, ZERO3
        if not (
            isfinite(torque[0]) and isfinite(torque[1]) and isfinite(torque[2])
            and isfinite(d_hat[0]) and isfinite(d_hat[1]) and isfinite(d_hat[2])
        ):
            self._fault(ControllerFault.NONFINITE_INPUT)
            return ZERO3, ZERO3
        if self._transfer and self._transfer_left > 0:
            self._transfer_left -= 1
        elif self._transfer and not (saturated[0] or saturated[1] or saturated[2]):
            self._transfer = False  # the new law's demand is inside the window: done
        elif saturated[0] or saturated[1] or saturated[2]:
            life.warnings |= ControllerWarning.TORQUE_SATURATED
            self._counts["torque_saturated_cycles"] += 1
            if bounds is not None and supervisor.slew_limited(torque, bounds):
                self._counts["slew_limited_cycles"] += 1
        # an axis its drive stops is not estimated (its reading stands in at rest)
        estimator = supervisor.check_estimator(
            tuple(0.0 if life.stops.axes[i] else d_hat[i] for i in range(3))  # type: ignore[arg-type]
            if life.stops.any else d_hat)
        # the inertial mode moves the gimbal angles on purpose: no gimbal-angle tracking
        tracking = 0 if inertial else supervisor.check_tracking(meas.angle_rad, setpoint)
        if estimator or tracking:
            self._fault(estimator | tracking)
            if life.state is not ACTIVE:
                return ZERO3, ZERO3
        return torque, d_hat

    def _stopped_bounds(
        self, bounds: tuple[Vec3, Vec3] | None, stopped: list[bool]
    ) -> tuple[Vec3, Vec3]:
        """`bounds` (None: the law's limits) with zero on the axes their drives stop, so
        that the estimator integrates the torque really commanded there (none)."""
        if bounds is None:
            limit = self._supervisor.cfg.torque_limit_nm
            bounds = (tuple(-v for v in limit), tuple(limit))  # type: ignore[assignment]
        lo, hi = bounds
        lo = tuple(0.0 if stopped[i] else lo[i] for i in range(3))
        hi = tuple(0.0 if stopped[i] else hi[i] for i in range(3))
        return lo, hi  # type: ignore[return-value]

    def _law_input(
        self, meas: Measurement, setpoint: Vec3, bounds: tuple[Vec3, Vec3] | None
    ) -> Measurement:
        """The law's input: the measurement with this cycle's vehicle rates, effective
        setpoint and torque bounds; `meas` itself when it already carries exactly these
        (the same objects: the common cycle, no copy)."""
        vehicle_rate = self._feedback.vehicle_rate_rad_s
        if (
            bounds is None
            and meas.torque_bounds_nm is None
            and setpoint is meas.setpoint_rad
            and vehicle_rate is meas.vehicle_rate_rad_s
        ):
            return meas
        angle, rate = meas.angle_rad, meas.rate_rad_s
        return Measurement(angle, rate, vehicle_rate, setpoint, bounds)

    def on_arm(self, design: Design, meas: Measurement | None) -> None:
        """ARM: the law from rest, the supervisor's soft start from the measured angles
        (the inertial law from rest too, its reference the case's attitude now)."""
        self.law_state = self.laws[design].initial_state()
        # from rest: no transfer window of a hand-over before (a stop's may outlast it)
        self._transfer, self._transfer_left = False, 0
        self._supervisor.on_arm(meas.angle_rad if meas else ZERO3, self._outputs.last_torque_nm)
        stab = self.stabilization
        if stab.inertial and meas is not None:
            stab.engage(design, meas, None, pointing=self._life.pointing)

    def switch_mode(self, mode: StabilizationMode, meas: Measurement | None) -> bool:
        """An operator's SELECT_MODE: bumpless in ACTIVE (the last applied torque is the new
        law's first demand; the UDE estimate carried between joint and platform axes; to
        relative, the gimbal angles of the instant are held). False if the node has no
        inertial mode (no inertial laws, or a wire profile without the platform gyro)."""
        stab = self.stabilization
        if stab.laws is None or not stab.capable or mode is stab.mode:
            return mode is stab.mode
        life = self._life
        active = life.state is ACTIVE and meas is not None
        if mode is StabilizationMode.INERTIAL:
            if active:  # bumpless in the law itself: its first demand is the last torque
                stab.engage(life.design, meas, self._outputs.last_torque_nm, self.law_state,
                            life.pointing)
            stab.mode = mode
            return True
        if active and stab.law_state is not None:  # the inertial law runs: it hands over
            self.law_state = stab.relative_state(life.design, self.laws[life.design], meas)
            self._begin_transfer()
        if active:  # (a controlled stop already runs the relative law: it goes on as it is)
            life.setpoint_rad = meas.angle_rad
        stab.mode = mode
        stab.disengage()
        stab.source = StabSource.ENCODERS if active else StabSource.NONE
        return True

    def _begin_transfer(self) -> None:
        self._transfer = True
        self._transfer_left = self.transfer_cycles

    def _transfer_bounds(self, bounds: tuple[Vec3, Vec3] | None) -> tuple[Vec3, Vec3]:
        """The mode switch's window around the last torque, within `bounds` if any."""
        last = self._outputs.last_torque_nm
        step = self.transfer_slew_nm_s * self._period_s
        lo = [last[i] - step for i in range(3)]
        hi = [last[i] + step for i in range(3)]
        if bounds is not None:
            for i in range(3):
                lo[i] = min(max(lo[i], bounds[0][i]), bounds[1][i])
                hi[i] = max(min(hi[i], bounds[1][i]), bounds[0][i])
        return (lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2])

    def _to_relative_law(self, meas: Measurement) -> None:
        """The inertial law hands over to the relative one in ACTIVE (the relative hold, a
        controlled stop): its state from the inertial one's, the torque's transfer window."""
        stab = self.stabilization
        self.law_state = stab.relative_state(self._life.design, self.laws[self._life.design],
                                             meas)
        self._begin_transfer()
        stab.disengage()
        stab.source = StabSource.ENCODERS

    def _relative_hold(self, meas: Measurement) -> None:
        """Both inertial sensors lost in ACTIVE: the relative law holds the angles now."""
        stab = self.stabilization
        self._to_relative_law(meas)
        self._life.setpoint_rad = meas.angle_rad
        stab.mode = StabilizationMode.RELATIVE
        stab.warning_bits2 |= WarningBits2.FALLBACK

    def on_clear(self) -> None:
        """CLEAR_FAULTS: the inertial fault word too."""
        self.stabilization.clear()

    def handover(self, old: Design, new: Design, *, meas: Measurement | None,
                 bumpless: bool) -> None:
        """The law's state for a design switch: the new law's state from the old one where
        it means the same thing (bumpless: ACTIVE with this cycle's measurement `meas`),
        else a fresh one."""
        if self.stabilization.inertial and bumpless:
            self.stabilization.switch_design(old, new, meas.angle_rad)
        if bumpless:
            self.law_state = handover_state(
                self.laws[old], self.law_state, self.laws[new], self._period_s
            )
        else:
            self.law_state = self.laws[new].initial_state()
