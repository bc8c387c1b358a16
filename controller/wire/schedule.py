"""Which cycle-frames a wire profile sends in which cycle (pure, from the profile view).

In the relative profile every AXIS_FB answers every SYNC; in the inertial profile the
encoders run at 500 Hz, staggered (AXIS_FB_PHI in even cycles, PSI and THETA in odd ones:
``ProfileSlot``), PLATFORM_RATES answers every SYNC and CASE_RATES every second one, so that
each cycle carries three or four inputs and the worst-case load stays <= 70 %
(``gimbal-hil busload --profile inertial``).  The controller's read waits for what its cycle
is due; the emulator sends exactly that.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.enums import Axis, WireProfile
from controller.wire.profiles import profile_view
from controller.wire.specs import (
    AXIS_FB,
    AXIS_FD,
    CASE_RATES,
    CASE_RATES_FD,
    PLATFORM_RATES,
    PLATFORM_RATES_FD,
)


@dataclass(frozen=True, slots=True)
class Every:
    """A frame sent in the cycles k with ``k % every == slot`` (never if every is 0)."""

    every: int
    slot: int

    def due(self, k: int) -> bool:
        return self.every > 0 and k % self.every == self.slot


_NEVER = Every(0, 0)


@dataclass(frozen=True, slots=True)
class CycleSchedule:
    """The per-cycle frames of one profile at one control period.

    feedback: per axis, when its AXIS_FB (fd profile: AXIS_FD) answers SYNC; gyro:
    PLATFORM_RATES; case_imu: CASE_RATES (never in a profile without them: the fd profile's
    MAC'd rate frames are the fd link's: gyro_fd, PLATFORM_RATES_FD; case_imu_fd,
    CASE_RATES_FD). `staggered`: some AXIS_FB skips cycles.
    """

    profile: WireProfile
    feedback: tuple[Every, Every, Every]
    gyro: Every
    case_imu: Every
    gyro_fd: Every = _NEVER
    case_imu_fd: Every = _NEVER

    @property
    def rate_periods(self) -> tuple[int, int]:
        """(the platform gyro's, the case IMU's) frame period in cycles, classical or MAC'd
        (the same fields); 0 where the profile has none."""
        return (self.gyro.every or self.gyro_fd.every,
                self.case_imu.every or self.case_imu_fd.every)

    @property
    def staggered(self) -> bool:
        return any(e.every != 1 for e in self.feedback)

    def feedback_axes(self, k: int) -> tuple[Axis, ...]:
        """The axes whose AXIS_FB answers SYNC(k)."""
        return tuple(a for a in Axis if self.feedback[a].due(k))

    def feedback_every(self, axis: Axis) -> int:
        return self.feedback[axis].every


def cycle_schedule(profile: WireProfile) -> CycleSchedule:
    """The schedule of `profile`'s cycle frames, in control cycles (their periods are
    GimbalControlCycle: they scale with the control period, the ratios stay)."""
    view = profile_view(profile)

    def every(name: str) -> Every:
        m = view.by_name.get(name)
        if m is None:
            return _NEVER
        return Every(m.every_cycles(view.cycle_ms), m.slot)

    def feedback(axis: Axis) -> Every:  # AXIS_FB, or on the fd profile its AXIS_FD
        return every(AXIS_FB[axis] if AXIS_FB[axis] in view.by_name else AXIS_FD[axis])

    return CycleSchedule(
        profile,
        (feedback(Axis.PHI), feedback(Axis.PSI), feedback(Axis.THETA)),
        every(PLATFORM_RATES),
        every(CASE_RATES),
        every(PLATFORM_RATES_FD),
        every(CASE_RATES_FD),
    )
