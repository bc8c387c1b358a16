"""The fault and attack campaign of the safe stop: each fault injected at steady state into a
lockstep run of the real controller node and the emulated drives (the paper's bench preset,
UDE armed by the authenticated bench operator, the drives' stop functions of a
[drive_safety] table), scored on the fly (no trace kept):

* detection: cycles from the injection to the first fault the controller latches (marked
  "d": the drives detected it, the controller did not, e.g. it is dead);
* engaged: cycles from that detection to the first drive whose stop function leaves RUN
  (negative: a drive stopped first, on its own);
* travel: the largest gimbal-angle change on any axis after the injection, deg;
* torque step: the largest change of a drive's motor torque from one cycle to the next
  after the injection, N.m (what the platform feels; the brakes' torques not included).

* error: for the forged-feedback and frozen-encoder faults, the largest difference between
  the angle the controller accepted (its last good sample) and the platform's true angle
  on the fault's axis, from the injection to the detection, deg (target: < 0.5 deg).

Each fault names the row of the reaction table (controller.node.reactions) whose derived
bound its travel is checked against (at least the campaign's 1 deg target); a row whose
stop only the drives' command watchdog can engage (bus-off) is judged against its derived
engaged time instead of the 3 cycles.

Presets (SupervisionConfig): "bench", the paper's (transitions off, Table 1), torque step
target 20 kN.m; "vehicle", with its soft start, setpoint ramp and torque slew limit, whose
step per cycle (torque_slew_nm_s T) is the target.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace

import can
import numpy as np

from controller.enums import Axis, Design, SafeState
from controller.laws.design import make_law
from controller.laws.model import mass_matrix
from controller.node.clock import LockstepClock
from controller.node.loop_config import LoopConfig
from controller.node.operator import OperatorGate
from controller.node.reactions import COMMS_ROW, Figures, bounds, row, step_bound
from controller.node.runtime import ControllerNode
from controller.node.supervision_config import SupervisionConfig
from controller.node.supervisor import wrap_rad
from controller.spec.scenario import Scenario
from controller.wire.codec import Decoder, Rejection, make_frame
from controller.wire.specs import AXIS_FB, frame_id
from plant_emulator.bench import fault_run
from plant_emulator.bench.operator import BenchOperator, bench_key
from plant_emulator.faults import FaultPlan, parse_fault_arg
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

K_INJECT = 600
"""Steady state: 1.5 settling times after the paper's 3 deg initial error (0.4 s)."""
TRAVEL_TARGET_DEG = 1.0
ENGAGED_TARGET_CYCLES = 3
TORQUE_STEP_TARGET_NM = 20000.0
"""The bench preset's torque step target (its slew limit is off: Table 1)."""
ERROR_TARGET_DEG = 0.5
PRESETS = {"bench": SupervisionConfig.bench, "vehicle": SupervisionConfig.vehicle}
CAN_ERR_BUSOFF, CAN_ERR_RESTARTED = 0x040, 0x100
_channels = itertools.count()


@dataclass(frozen=True, slots=True)
class CampaignFault:
    """name; plan: fault-plan arguments (``gimbal-hil run --fault`` syntax, times in s from
    the injection); rx: makes a frame rewrite on the controller's receive side (an attack
    through a proxy), (k, msg) -> frames, a new one with its own state for each run (a
    fault may run on several presets); bus_off_cycles: the controller's CAN controller off the
    bus for that many cycles; row: the reaction table's row the bound comes from."""

    name: str
    row: str
    plan: tuple[str, ...] = ()
    rx: Callable[[], Callable[[int, can.Message], list[can.Message]]] | None = None
    bus_off_cycles: int = 0
    axis: Axis = Axis.PSI  # the axis the fault is on (its a_u in the bound)
    error: bool = False  # forged feedback or a frozen encoder: the error at detection


@dataclass(frozen=True, slots=True)
class FaultResult:
    name: str
    detect_cycles: int | None
    detected_by_drives: bool
    engaged_cycles: int | None
    travel_deg: float
    travel_axis: Axis
    torque_step_nm: float
    bound_deg: float
    safe_states: tuple[str, ...]
    step_target_nm: float = TORQUE_STEP_TARGET_NM
    engaged_bound_cycles: int | None = None  # a watchdog row: engaged by then from injection
    error_deg: float | None = None
    step_bound_nm: float = 0.0  # the row's derived torque step (Bound.torque_step_nm)

    def verdicts(self) -> tuple[bool, ...]:
        """(travel within max(1 deg, the row's bound), engaged within 3 cycles of the
        detection (a watchdog row: within its derived engaged time from the injection),
        torque step within max(the preset's target, the row's derived step)), and for the
        faults with an error figure (error < 0.5 deg)."""
        bound = 0.0 if math.isnan(self.bound_deg) else self.bound_deg  # no bound: 1 deg
        travel = self.travel_deg <= max(TRAVEL_TARGET_DEG, bound)
        engaged = self.engaged_cycles is not None and (
            self.engaged_cycles <= ENGAGED_TARGET_CYCLES
            or (self.engaged_bound_cycles is not None and self.detect_cycles is not None
                and self.detect_cycles + self.engaged_cycles <= self.engaged_bound_cycles))
        step = self.torque_step_nm <= max(self.step_target_nm, self.step_bound_nm)
        out = (travel, engaged, step)
        if self.error_deg is None:
            return out
        return (*out, self.error_deg < ERROR_TARGET_DEG)


def _rewrite_feedback(axis: Axis, k0: int, fn):
    """An rx rewrite of `axis`'s AXIS_FB from cycle k0 on: fn(k, sample, msg) -> frames,
    sample the genuine frame's decoded AXIS_FB (fn builds its frames with :func:`_make`:
    the genuine alive counter and a valid CRC)."""
    fid = frame_id(AXIS_FB[axis])

    def rx(k: int, msg: can.Message) -> list[can.Message]:
        if msg.arbitration_id != fid or k < k0:
            return [msg]
        dec = Decoder(follow_bus=False)
        dec.cycle = k
        result = dec.decode(msg)
        if isinstance(result, Rejection):
            return [msg]
        return fn(k, result.sample, msg)

    return rx


def _make(sample, msg: can.Message) -> can.Message:
    return make_frame(sample, msg.data[1] & 0x0F, msg.timestamp).message


def _frozen_rate_zero(axis: Axis, k0: int):
    """AXIS_FB of `axis` from cycle k0 on: its k0 angle, rate 0, counters fresh, CRC valid
    (an encoder frozen at rest, as a node between the drive and the controller rewrites
    it: the drive's own readings are good, so its crosswise comparison sees nothing; the
    drive-internal freeze is the node fault encoder_frozen)."""
    held: dict[str, float] = {}

    def fn(k: int, sample, msg: can.Message) -> list[can.Message]:
        angle = held.setdefault("angle", sample.angle_rad)
        return [_make(replace(sample, angle_rad=angle, rate_rad_s=0.0), msg)]

    return _rewrite_feedback(axis, k0, fn)


def _forged_smooth(axis: Axis, k0: int, offset_rate_rad_s: float, period_s: float):
    """A second sender's AXIS_FB of `axis` from cycle k0 on, just before each genuine one:
    the genuine frame's alive counter, a valid CRC, the angle offset by a ramp of
    offset_rate_rad_s (a smooth forgery: every step inside the plausibility bounds)."""

    def fn(k: int, sample, msg: can.Message) -> list[can.Message]:
        offset = offset_rate_rad_s * (k - k0 + 1) * period_s
        forged = replace(sample, angle_rad=sample.angle_rad + offset,
                         rate_rad_s=sample.rate_rad_s + offset_rate_rad_s)
        return [_make(forged, msg), msg]

    return _rewrite_feedback(axis, k0, fn)


def catalogue(k0: int = K_INJECT, period_s: float = 0.001) -> tuple[CampaignFault, ...]:
    """The issue's faults and attacks, injected at cycle k0."""
    t0 = k0 * period_s
    at = f"start_s={t0:g},duration_s=1000"  # to the end of the run
    return (
        CampaignFault("stuck encoder psi (angle and rate frozen)", "FEEDBACK_FROZEN",
                      (f"stuck_encoder,target=psi,{at}",), error=True),
        CampaignFault("encoder frozen at rest psi (rate 0), bus rewrite", "FEEDBACK_FROZEN",
                      rx=lambda: _frozen_rate_zero(Axis.PSI, k0), error=True),
        CampaignFault("encoder frozen at rest psi (rate 0), in the drive", "DRIVE_FAULT",
                      (f"encoder_frozen,target=psi,{at}",), error=True),
        CampaignFault("forged AXIS_FB psi, smooth offset 0.2 rad/s", COMMS_ROW,
                      rx=lambda: _forged_smooth(Axis.PSI, k0, 0.2, period_s), error=True),
        CampaignFault("feedback lost psi", "FEEDBACK_TIMEOUT (one axis)",
                      (f"drop,target=AXIS_FB_PSI,{at}",)),
        CampaignFault("feedback lost, every axis", "FEEDBACK_TIMEOUT (every axis)",
                      (f"drop,target=AXIS_FB,{at}",)),
        CampaignFault("feedback jump psi +0.5 rad", "FEEDBACK_IMPLAUSIBLE",
                      (f"jump_encoder,target=psi,{at},offset_rad=0.5",)),
        CampaignFault("drive encoder failed psi", "DRIVE_FAULT",
                      (f"encoder_fail,target=psi,{at}",)),
        CampaignFault("drive disabled psi (STO input)", "DRIVE_FAULT",
                      (f"drive_disable,target=psi,{at}",)),
        CampaignFault("forged TORQUE_CMD psi 60 kN.m", "INTRUSION (TORQUE_CMD)",
                      (f"forge,target=TORQUE_CMD,{at},signal=TorquePsi,value=60000",)),
        CampaignFault("TORQUE_CMD lost (send errors)", "FEEDBACK_TIMEOUT (every axis)",
                      (f"send_error,target=TORQUE_CMD,{at}",)),
        CampaignFault("controller killed", "FEEDBACK_TIMEOUT (every axis)",
                      (f"kill_controller,start_s={t0:g}",)),
        CampaignFault("brake not engaging psi, feedback lost psi", "BRAKE_FAULT",
                      (f"brake_fail,target=psi,{at}", f"drop,target=AXIS_FB_PSI,{at}")),
        CampaignFault("no torque psi, feedback lost psi (SS1 past its limit)",
                      "SAFE_STOP_FAILED",
                      (f"power_loss,target=psi,{at}", f"drop,target=AXIS_FB_PSI,{at}")),
        CampaignFault("drive applies no torque psi", "DRIVE_FAULT (torque)",
                      (f"power_loss,target=psi,{at}",)),
        CampaignFault("CAN bus-off of the controller, 20 ms", "BUS_OFF", bus_off_cycles=20),
    )


class _Proxy(can.BusABC):
    """The controller's bus with an rx rewrite and a bus-off window: from cycle a for n
    cycles its sends are refused (ENOBUFS) and nothing is received; the driver's error
    frames (bus-off, restart) are delivered as SocketCAN's driver does."""

    def __init__(self, inner: can.BusABC, fault: CampaignFault, k0: int) -> None:
        self.inner, self.fault, self.k0 = inner, fault, k0
        self.rx = fault.rx() if fault.rx is not None else None  # this run's rewrite
        self.k = 0
        self.flushed = 0
        self._queue: list[can.Message] = []
        self._reported: set[int] = set()
        super().__init__(channel=None)

    def _off(self) -> bool:
        n = self.fault.bus_off_cycles
        return n > 0 and self.k0 <= self.k < self.k0 + n

    def send(self, msg, timeout=None):
        if msg.arbitration_id == 0x080:  # SYNC: the controller's cycle
            self.k = (self.k + 1) if self.k or msg.data[0] else 0
        if self._off():
            raise can.CanOperationError("No buffer space available", 105)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        n = self.fault.bus_off_cycles
        if n and self.k in (self.k0, self.k0 + n) and self.k not in self._reported:
            self._reported.add(self.k)  # the driver reports each once
            classes = CAN_ERR_BUSOFF if self.k == self.k0 else CAN_ERR_RESTARTED
            self._queue.append(can.Message(arbitration_id=classes, is_error_frame=True,
                                           dlc=8, data=bytes(8)))
        if self._queue:
            return self._queue.pop(0), False
        while True:
            msg = self.inner.recv(timeout=0.0)
            if msg is None:
                return None, False
            if self._off():
                continue  # off the bus: lost
            rx = self.rx
            out = [msg] if rx is None else rx(self.k, msg)
            if out:
                self._queue.extend(out[1:])
                return out[0], False

    def flush_tx_buffer(self) -> None:
        self.flushed += 1

    def shutdown(self):
        self.inner.shutdown()
        super().shutdown()


def run_fault(scenario: Scenario, fault: CampaignFault, *, k0: int = K_INJECT,
              after_cycles: int = 1500, preset: str = "bench") -> FaultResult:
    """One fault of the campaign (see the module docstring); scenario: with its
    [drive_safety]; preset: a key of PRESETS."""
    if scenario.drive_safety is None:
        raise ValueError("the campaign needs a scenario with a [drive_safety] table")
    if preset not in PRESETS:
        raise ValueError(f"preset: one of {', '.join(PRESETS)}, got {preset!r}")
    period = scenario.sample_period_s
    plan = FaultPlan(1, tuple(parse_fault_arg(a) for a in fault.plan))
    ch = f"safe-stop-campaign-{next(_channels)}"
    buses = [can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
             for _ in range(3)]
    emu_config = EmulatorConfig(period_s=period,
                                torque_limit_nm=scenario.control.torque_limit_nm)
    emu = EmulatorNode(buses[1], scenario, emu_config, faults=plan)
    laws = {d: make_law(d, scenario.nominal, scenario.control) for d in Design}
    supervision = PRESETS[preset](scenario.control.torque_limit_nm, scenario.nominal)
    operator = BenchOperator(buses[2], Design.UDE, period)
    proxy = _Proxy(buses[0], fault, k0)
    score = _Score(emu, k0, fault.axis if fault.error else None)

    def on_cycle(k: int, node: ControllerNode) -> None:
        score.cycle(k, node)
        emu.advance_time(k * period)
        operator.on_cycle(k, node)

    clock = LockstepClock()
    bus = fault_run.controller_bus(proxy, plan, period, clock)  # send errors on its frames
    node = ControllerNode(bus, laws, Design.UDE, LoopConfig(period_s=period), clock,
                          supervision=supervision, operator=OperatorGate(bench_key()),
                          peer_poll=(peer := fault_run.guarded(emu.poll)), on_cycle=on_cycle)
    operator.arm()
    cycles = k0 + after_cycles
    kill_s = plan.kill_time_s("kill_controller")
    try:
        if kill_s is not None:
            k_kill = round(kill_s / period)
            node.run(k_kill)
            for k in range(k_kill, cycles):  # the bench's time runs on without a controller
                emu.advance_time(k * period)
                score.cycle(k, None)
        else:
            node.run(cycles)
        fault_run.raise_if_failed(peer)  # the emulator raised: the bench's failure
    finally:
        bus.shutdown()  # (the proxy under it too)
        emu.bus.shutdown()
        buses[2].shutdown()
    return score.result(fault, scenario, supervision, emu_config.command_timeout_s)


class _Score:
    """The campaign's figures, on the fly (see the module docstring)."""

    def __init__(self, emu: EmulatorNode, k0: int, error_axis: Axis | None) -> None:
        self.emu, self.k0, self.error_axis = emu, k0, error_axis
        self.error = 0.0
        self.q0: tuple[float, ...] | None = None
        self.rate0 = 0.0
        self.k_detect: int | None = None
        self.k_engaged: int | None = None
        self.travel = [0.0, 0.0, 0.0]
        self.step = 0.0
        self.last_motor: tuple[float, ...] | None = None
        self.brake_before: tuple[float, ...] = (0.0, 0.0, 0.0)  # the brakes over the last period

    def cycle(self, k: int, node: ControllerNode | None) -> None:
        emu = self.emu
        stops = emu.drive_bank.stops
        # the torque acting over the last period less the brakes' of that period (the
        # bank's brake_nm is already the next period's)
        motor = tuple(a - b for a, b in zip(emu.applied_nm, self.brake_before, strict=True))
        self.brake_before = tuple(stops.brake_nm)
        if k < self.k0:
            self.q0 = emu.state.angle_rad
            self.rate0 = max(abs(r) for r in emu.state.rate_rad_s)
            self.last_motor = motor
            return
        q = emu.state.angle_rad
        for i in range(3):
            self.travel[i] = max(self.travel[i], abs(q[i] - self.q0[i]))
        self.step = max(self.step, *(abs(m - p) for m, p in zip(motor, self.last_motor,
                                                                 strict=True)))
        self.last_motor = motor
        if self.k_detect is None and node is not None and self.error_axis is not None:
            good = node.feedback.last_good  # what the controller acts on
            if good is not None:
                i = self.error_axis
                self.error = max(self.error, abs(wrap_rad(good.angle_rad[i] - q[i])))
        if self.k_detect is None and node is not None and (node.faults or node.lifecycle.faults2):
            self.k_detect = k
        if self.k_engaged is None and any(s.safe is not SafeState.RUN
                                          for s in stops.states.values()):
            self.k_engaged = k

    def result(self, fault: CampaignFault, scenario: Scenario,
               supervision: SupervisionConfig, command_timeout_s: float) -> FaultResult:
        r = row(fault.row)
        period = scenario.sample_period_s
        disturbance = max(scenario.disturbance.acceleration_amplitude_rad_s2())
        m_ii = [abs(float(m)) for m in np.diag(mass_matrix(scenario.nominal, self.q0))]
        fig = Figures(
            period_s=period,
            stop_s=supervision.controlled_stop_s,
            accel_max_rad_s2=supervision.max_accel_rad_s2[fault.axis],
            disturbance_rad_s2=disturbance,
            rate0_rad_s=self.rate0, drive=scenario.drive_safety,
            command_timeout_s=command_timeout_s,
            hold_torque_nm=(1.0 + supervision.model_error_fraction) * max(m_ii) * disturbance,
            torque_limit_nm=max(supervision.torque_limit_nm))
        b = bounds(r, fig)
        by_drives = self.k_detect is None and self.k_engaged is not None
        k_detect = self.k_engaged if by_drives else self.k_detect
        detect = None if k_detect is None else k_detect - self.k0
        engaged = None
        if self.k_engaged is not None and k_detect is not None:
            engaged = self.k_engaged - k_detect
        axis = max(range(3), key=self.travel.__getitem__)
        states = tuple(f"{s.safe.name}/{s.brake.name}"
                       for s in self.emu.drive_bank.stops.states.values())
        slew = supervision.torque_slew_nm_s * period
        return FaultResult(fault.name, detect, by_drives, engaged,
                           math.degrees(self.travel[axis]),
                           Axis(axis), self.step,
                           math.degrees(b.travel_rad) if b is not None else math.nan, states,
                           step_target_nm=slew if slew > 0.0 else TORQUE_STEP_TARGET_NM,
                           engaged_bound_cycles=(round(b.engaged_s / period)
                                                 if b is not None and r.via_watchdog else None),
                           error_deg=(math.degrees(self.error)
                                      if self.error_axis is not None else None),
                           step_bound_nm=step_bound(r, fig) or 0.0)


def format_results(results: Iterable[FaultResult]) -> str:
    """The campaign's table, one line per fault, against the targets."""
    head = (f"{'fault':55s} {'detect':>6s} {'engaged':>7s} {'travel deg':>10s} {'bound':>6s} "
            f"{'step kN.m':>9s} {'/limit':>6s} {'/bound':>6s} {'error deg':>9s}  "
            f"targets (travel, engaged, step[, error])  drives at the end")
    lines = [head]
    for r in results:
        ok = ["ok" if v else "MISS" for v in r.verdicts()]
        detect = "-" if r.detect_cycles is None else \
            f"{r.detect_cycles}{'d' if r.detected_by_drives else ''}"
        engaged = "-" if r.engaged_cycles is None else str(r.engaged_cycles)
        if r.engaged_bound_cycles is not None:
            engaged += f"/{r.engaged_bound_cycles}"
        error = "-" if r.error_deg is None else f"{r.error_deg:.3f}"
        lines.append(
            f"{r.name:55s} {detect:>6s} {engaged:>7s} {r.travel_deg:7.3f} {r.travel_axis.name:3s}"
            f"{r.bound_deg:6.2f} {r.torque_step_nm / 1e3:9.1f} {r.step_target_nm / 1e3:6.1f} "
            f"{r.step_bound_nm / 1e3:6.1f} "
            f"{error:>9s}  {' '.join(ok):40s} {' '.join(r.safe_states)}")
    return "\n".join(lines)
