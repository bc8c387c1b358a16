"""The frames the emulated nodes answer a cycle with: IDENTITY of the drives, DRIVE_STATUS
and DRIVE_SAFETY, the vehicle IMU's VEHICLE_RATES and the truth frames at their rates
(status also at once on a change, like a CANopen EMCY), the three AXIS_FB last, so that a
reader that has all three feedback frames has everything of the cycle."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from controller.enums import Axis, DriveState
from controller.laws.model import Vec3
from controller.records import builder
from controller.wire.profiles import profile_view
from controller.wire.samples import (
    AxisFeedback,
    TruthAngles,
    TruthDisturbance,
    VehicleRates,
)
from controller.wire.schedule import cycle_schedule
from controller.wire.specs import (
    CASE_RATES_FD,
    DRIVE_NODES,
    IDENTITY_DRV_PHI,
    IDENTITY_IMU,
    IDENTITY_PGYRO,
    VEHICLE_RATES,
    every_cycles,
)
from controller.wire.wire_hash import own_identity
from plant_emulator.plant.drive import wrap_angle_rad
from plant_emulator.plant.drive_bank import AXES, DriveBank
from plant_emulator.plant.dynamics import Exogenous, PlantState
from plant_emulator.plant.emulator_config import EmulatorConfig
from plant_emulator.plant.fd_nodes import FdNodes
from plant_emulator.plant.inertial import PlatformGyro, TruthSample, platform_gyro_sample, truth_at
from plant_emulator.plant.rate_frames import InertialFrames

_SENSOR_IDENTITIES = (("PGYRO", IDENTITY_PGYRO), ("IMU", IDENTITY_IMU))
_ENABLED = DriveState.ENABLED
_FAULT = DriveState.FAULT
NOISE_BLOCK_CYCLES = 256
"""How many answers' rate noise CycleFrames draws at once."""
_NO_NOISE = (0.0, 0.0, 0.0)  # rad/s: rate noise off (still added: -0.0 reads as 0.0)


axis_feedback = builder(AxisFeedback)
"""AxisFeedback(...) in half the time (controller.records): the three of every answer."""


class CycleFrames:
    """What the node sends, through `send(sample, t_s) -> bool` (the node's transmit: bus,
    recorder, counters), about the drives of `bank`.

    status_every / imu_every / truth_every / identity_every: the frame rates in cycles
    (the configuration's, or the DBC's GenMsgCycleTime); rng: the encoders' rate noise,
    seeded; reported: per axis the (state, faults) its last DRIVE_STATUS said;
    identified / identity_cycle: the drives' IDENTITY frames went out, and in which cycle.
    vehicle_rates: what VEHICLE_RATES carries at t (the node's case IMU), or None: the
    exogenous inputs' true case rate.
    """

    def __init__(
        self, send: Callable[[object, float], bool], bank: DriveBank, config: EmulatorConfig,
        fd: FdNodes | None = None,
    ) -> None:
        self._send = send
        self.bank = bank
        self.config = config
        self.fd = fd
        profile = config.wire_profile  # the node checked it against fd
        # the platform gyro (fd: PLATFORM_RATES_FD every cycle, from the truth at t_k)
        self.platform_gyro: PlatformGyro | None = None
        self.applied_nm: Vec3 = (0.0, 0.0, 0.0)  # the torque acting at the last answer
        self.rng = np.random.default_rng(config.noise_seed)
        # the rate noise of the next cycles, drawn NOISE_BLOCK_CYCLES at a time (_noise)
        self._noise_block: list[list[float]] = []
        self._noise_next = 0
        p = config.period_s
        self.status_every = config.status_every or every_cycles("DRIVE_STATUS_PHI", p)
        self.imu_every = config.imu_every or every_cycles(
            "VEHICLE_RATES" if fd is None else CASE_RATES_FD, p)
        self.truth_every = config.truth_every or every_cycles("TRUTH_ANGLES", p)
        self.identity_every = every_cycles(IDENTITY_DRV_PHI, p)
        view = profile_view(profile)
        # the drives', and on the inertial profile the platform gyro's and the case IMU's
        self.identities = tuple(own_identity(DRIVE_NODES[axis], profile) for axis in AXES) + \
            tuple(own_identity(node, profile) for node, name in _SENSOR_IDENTITIES
                  if name in view.by_name)
        self.schedule = schedule = cycle_schedule(profile)
        # VEHICLE_RATES in the profiles that have it (the inertial profile: CASE_RATES)
        self.vehicle_rates_frame = VEHICLE_RATES in view.by_name
        # the inertial profile's PLATFORM_RATES and CASE_RATES (set by the node), or None
        self.inertial: InertialFrames | None = None
        # the drives answering SYNC(k), by k mod the longest feedback period (all three in
        # every cycle of the relative profile)
        n = max(schedule.feedback_every(a) for a in AXES)
        self._feedback_drives = tuple(
            tuple((a, d) for a, d in bank.drive_list if schedule.feedback[a].due(k))
            for k in range(n))
        self.identified = False
        self.identity_cycle: int | None = None
        self.reported: dict[Axis, tuple] = {}
        # what VEHICLE_RATES carries at t_s (the node sets its case IMU; default the truth)
        self.vehicle_rates: Callable[[float], Vec3] | None = None
        # a truth sink that scores a window and reads nothing before it but its first
        # sample (bench.inertial_metrics.InertialScore): handed the first answer's truth,
        # then those at t_k >= truth_from_s (the instants before are never computed)
        self.truth_from_s = -math.inf
        self._truth_started = False

    def answer(
        self, k: int, state: PlantState, applied_nm: Vec3, exo: Exogenous, fb_cycle: int,
        truth_sink: Callable[[TruthSample], None] | None = None,
    ) -> None:
        """The frames of cycle k at t_k: IDENTITY, DRIVE_STATUS, IMU and truth at their
        rates (status also on a change), on the inertial profile PLATFORM_RATES and
        CASE_RATES (from the truth at t_k), the AXIS_FB due (answering `fb_cycle`) last.
        truth_sink: handed the truth at t_k (the --truth file, the inertial score): at the
        first answer, then from truth_from_s on."""
        t = k * self.config.period_s
        self.applied_nm = applied_nm
        send = self._send
        truth = None
        if truth_sink is not None:
            if not self._truth_started:
                self._truth_started = True
            elif t < self.truth_from_s:
                truth_sink = None
        if truth_sink is not None or self.inertial is not None:
            truth = truth_at(exo, t, state.angle_rad)
            if truth_sink is not None:
                truth_sink(truth)
        if k % self.identity_every == 0 or not self.identified:
            # at its first answer (a drive may start after the controller), every 1 s, and
            # after a controller announced itself (its IDENTITY at start)
            self.identified = True
            self.identity_cycle = k
            for identity in self.identities:
                send(identity, t)
        periodic = k % self.status_every == 0
        reported, bank = self.reported, self.bank
        for axis, _ in bank.drive_list:
            # periodic, and at once on a change of state or faults (like a CANopen EMCY)
            key = bank.report_key(axis)
            if periodic or reported.get(axis) != key:
                self._report(axis, key, applied_nm, t)
        fd = self.fd
        if (self.vehicle_rates_frame or fd is not None) and k % self.imu_every == 0:
            rates = self.vehicle_rates
            p, q, r = rates(t) if rates is not None else exo.vehicle_rate_rad_s(t)
            if fd is None:
                send(VehicleRates(p_rad_s=p, q_rad_s=q, r_rad_s=r), t)
            else:  # the case IMU's delta angles over its period
                send(fd.case_rates(fb_cycle, (p, q, r), self.imu_every * self.config.period_s),
                     t)
        if fd is not None and self.platform_gyro is not None:
            if truth is None:  # the truth at t_k once a cycle (the sink may have it already)
                truth = truth_at(exo, t, state.angle_rad)
            send(fd.platform_rates(fb_cycle, platform_gyro_sample(self.platform_gyro, truth)), t)
        if k % self.truth_every == 0:
            send(TruthAngles(angle_rad=state.angle_rad), t)
            send(TruthDisturbance(disturbance_rad_s2=exo.disturbance_rad_s2(t)), t)
        inertial = self.inertial
        if inertial is not None:
            send(inertial.platform_rates(k, truth), t)
            case = inertial.case_rates(k, t)
            if case is not None:
                send(case, t)
        self.feedback(fb_cycle, t, state)

    def feedback(self, cycle: int, t_s: float, state: PlantState) -> None:
        """The three AXIS_FB answering `cycle`, in axis order, stamped t_s: the encoder angle
        wrapped to [-pi, pi), the rate (plus the encoder's rate noise, rad/s); zeros with
        EncoderValid 0 where the encoder has failed; a frozen load encoder's held angle
        and rate 0.  One loop over the drives, the plant
        state read once."""
        noise_s = self.config.rate_noise_rad_s
        noise = self._noise(noise_s) if noise_s > 0 else _NO_NOISE
        angles, rates, encoder_ok = state.angle_rad, state.rate_rad_s, self.bank.encoder_ok
        frozen = self.bank.encoders.frozen
        if frozen:  # a load encoder frozen inside its drive
            angles, rates, noise = _frozen_view(frozen, angles, rates, noise)
        send = self._send
        if self.fd is not None:
            self._feedback_fd(cycle, t_s, angles, rates, encoder_ok, noise)
            return
        drives = self._feedback_drives
        for axis, d in drives[cycle % len(drives)]:
            ok = encoder_ok[axis]
            drive_state = d.state
            sample = axis_feedback(  # AxisFeedback(...), by position
                axis,
                wrap_angle_rad(angles[axis]) if ok else 0.0,  # angle_rad
                rates[axis] + noise[axis] if ok else 0.0,  # rate_rad_s
                cycle,
                ok,  # encoder_valid
                drive_state is _ENABLED,  # drive_enabled (d.applies_torque)
                drive_state is _FAULT,  # drive_fault
            )
            send(sample, t_s)

    def _noise(self, noise_s: float) -> list[float]:
        """This answer's three rate noises, rad/s: the values rng.normal(0.0, noise_s, 3)
        would give now, taken from a block of NOISE_BLOCK_CYCLES answers' drawn at once
        (numpy's Generator gives the same sequence in one draw of n x 3 as in n draws of 3;
        one numpy call per answer was a few microseconds of each cycle)."""
        block, i = self._noise_block, self._noise_next
        if i >= len(block):
            block = self._noise_block = self.rng.normal(
                0.0, noise_s, (NOISE_BLOCK_CYCLES, 3)).tolist()
            i = 0
        self._noise_next = i + 1
        return block[i]

    def _feedback_fd(self, cycle, t_s, angles, rates, encoder_ok, noise) -> None:
        """The three AXIS_FD (fd profile): AXIS_FB's fields, the drive's safe-stop state,
        the torque it applies now and its fault bits (MAC'd on sending)."""
        bank, fd, send = self.bank, self.fd, self._send
        applied = self.applied_nm
        for axis, d in bank.drive_list:
            ok = encoder_ok[axis]
            send(fd.axis_feedback(
                axis, wrap_angle_rad(angles[axis]) if ok else 0.0,
                rates[axis] + noise[axis] if ok else 0.0, cycle, ok, d, bank.safety(axis),
                applied[axis] if d.applies_torque else 0.0), t_s)

    def report_changes(self, t_s: float, applied_nm: Vec3) -> bool:
        """DRIVE_STATUS at once for each drive whose state or faults changed since it last
        reported (like a CANopen EMCY); True if any was sent."""
        sent = False
        reported, bank = self.reported, self.bank
        for axis, _ in bank.drive_list:
            key = bank.report_key(axis)
            if reported.get(axis) != key:
                sent = self._report(axis, key, applied_nm, t_s) or sent
        return sent

    def report_all(self, t_s: float, applied_nm: Vec3) -> None:
        """DRIVE_STATUS of every drive now, changed or not."""
        for axis in AXES:
            self._report(axis, self.bank.report_key(axis), applied_nm, t_s)

    def _report(self, axis: Axis, key: tuple, applied_nm: Vec3, t_s: float) -> bool:
        """The drive's status frames, its report `key` remembered once the bus took them
        (a refused report, periodic or on a change, goes again at the next answer)."""
        if self._status(axis, applied_nm, t_s):
            self.reported[axis] = key
            return True
        self.reported.pop(axis, None)
        return False

    def _status(self, axis: Axis, applied_nm: Vec3, t_s: float) -> bool:
        """DRIVE_STATUS and DRIVE_SAFETY of one drive; True if the status was sent."""
        sent = self._send(self.bank.status(axis, applied_nm), t_s)
        self._send(self.bank.safety(axis, t_s), t_s)
        return sent


def _frozen_view(frozen: dict, angles, rates, noise):
    """(angles, rates, noise) with the frozen load encoders' readings: the held angle (a
    wrapped reading: wrapping it again keeps it), rate 0 and no rate noise."""
    a, r, n = list(angles), list(rates), list(noise)
    for axis, held in frozen.items():
        a[axis], r[axis], n[axis] = held, 0.0, 0.0
    return a, r, n
