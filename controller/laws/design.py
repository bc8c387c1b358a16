"""Build any of the four designs from a scenario and step it through one interface.

The design specification itself (:class:`ControlSpec`) is defined here, with the designs
it selects; reading it from TOML (a scenario's [control], a configuration's
[design.control]) is controller.spec.scenario's ``control_from_table``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.enums import Design, RefFrame
from controller.errors import ConfigError
from controller.laws import fl, pd, ude
from controller.laws.common import LawOutput, Measurement
from controller.laws.gains import gains_from_spec, pd_gains_from_linearization
from controller.laws.model import ZERO3, GimbalParams, Vec3, mass_matrix

GO_SIGNS = ("positive", "paper")
GO_ENTRIES = ("mass_diagonal", "paper")
UDE2_FILTER_ORDERS = (1, 2)
STABILIZATION_MODES = ("relative", "inertial")
"""What the loops hold: the gimbal angles relative to the case (the paper's), or the
platform's attitude in space (controller.laws.inertial)."""


INERTIAL_SOURCES = ("direct", "indirect")
"""direct: the platform gyro closes the loop, the case IMU + encoders are the fallback;
indirect: the case IMU + encoders only (a platform without a gyro)."""


@dataclass(frozen=True, slots=True)
class InertialSpec:
    """[control.inertial]: the inertial mode's settings (every key optional).

    source: one of INERTIAL_SOURCES ("direct"). follow_hold_deg: |psi| up to which the
    pointing holds in space; beyond it the reference heading follows the case by a washout
    of follow_time_constant_s (s) (None, the default: hold only). gyro_bias_window_s: the
    platform gyro's bias is averaged over this long while READY at rest (s) and removed
    from engagement on. case_imu_latency_s: the case IMU's latency beyond its preset's
    group delay (transport, a filter the preset does not know), s: its sample's time of
    validity is the middle of its interval less the preset's group delay ([sensors]
    case_imu) and this (controller.laws.gyro_delays.case_imu_delay_s; 0: the preset's
    delay alone). latitude_deg: the latitude (deg) whose Earth rate the
    reference frame (local level) and the bias average remove; None: Earth rate excluded,
    the reference is inertial (and holds 15.04 deg/h against the ground).
    """

    source: str = "direct"
    follow_hold_deg: float | None = None
    follow_time_constant_s: float = 10.0
    gyro_bias_window_s: float = 10.0
    case_imu_latency_s: float = 0.0
    latitude_deg: float | None = None
    case_blend_hz: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.case_blend_hz) and self.case_blend_hz >= 0.0):
            raise ConfigError(f"control.inertial.case_blend_hz must be >= 0, "
                              f"got {self.case_blend_hz!r}")
        if self.source not in INERTIAL_SOURCES:
            raise ConfigError(f"control.inertial.source must be one of {INERTIAL_SOURCES}, "
                              f"got {self.source!r}")

    @property
    def ground_fixed(self) -> bool:
        """Whether the hold is ground-fixed (local level, the Earth's rate removed: a
        latitude configured) rather than inertial."""
        return self.latitude_deg is not None

    @property
    def ref_frame(self) -> RefFrame:
        """What the reference is defined against (CTRL_STATUS2.RefFrame, and the one frame
        a POINTING_SETPOINT is taken in): HEADING_FOLLOW with the follow mode configured
        (its heading follows the case beyond the hold band; pitch and roll held, in the
        local-level frame with a latitude, else in space), else EARTH_AT_ENGAGE with a
        latitude, SPACE_AT_ENGAGE without.  The configuration's, not whether the heading
        is following now: the frame a setpoint means stays the same while psi crosses the
        band, and a console cannot see the band."""
        if self.follow_hold_deg is not None:
            return RefFrame.HEADING_FOLLOW
        return RefFrame.EARTH_AT_ENGAGE if self.ground_fixed else RefFrame.SPACE_AT_ENGAGE


@dataclass(frozen=True, slots=True)
class ControlSpec:
    """Controller design data (Sec. V): spec, UDE filter, g_o choice, limits.

    ude2_filter_order: the UDE filter order of Design-4 (`Design.UDE2`), 1 or 2; optional
    key, default 2. Design-3 (`Design.UDE`) is the paper's and always of order 1.
    stabilization: one of STABILIZATION_MODES, the mode the loop starts in (optional key,
    default "relative"); it needs a wire profile that carries its sensors
    (controller.tables.check_mode_profile). inertial: [control.inertial] (InertialSpec).
    """

    settling_time_s: float
    damping_ratio: float
    ude_tau_s: float
    go_sign: str
    go_entries: str
    torque_limit_nm: Vec3
    ude2_filter_order: int = 2
    stabilization: str = "relative"
    inertial: InertialSpec = InertialSpec()

    def __post_init__(self) -> None:
        if self.stabilization not in STABILIZATION_MODES:
            raise ConfigError(f"control.stabilization must be one of {STABILIZATION_MODES}, "
                              f"got {self.stabilization!r}")
        order = self.ude2_filter_order
        if isinstance(order, bool) or order not in UDE2_FILTER_ORDERS:
            raise ConfigError(
                f"control.ude2_filter_order must be one of {UDE2_FILTER_ORDERS}, got {order!r}"
            )


LawParams = pd.PdParams | fl.FlParams | ude.UdeParams
LawState = pd.PdState | fl.FlState | ude.UdeState

# The designs by their command-line / report name (one table for every CLI and report).
DESIGN_NAMES: dict[str, Design] = {
    "pd": Design.PD,
    "fl": Design.FL,
    "ude": Design.UDE,
    "ude2": Design.UDE2,
}


def go_diagonal(nominal: GimbalParams, control: ControlSpec) -> Vec3:
    """Diagonal of the UDE's g_o, 1/(kg m^2).

    go_entries "mass_diagonal": 1 / M_ii(0) of the nominal model, the inertia each joint
    really sees at the operating point (roll: I_ox + I_lx + I_px; yaw: I_lz + I_pz;
    pitch: I_py). "paper": 1/I_ox, 1/I_ly, 1/I_py as printed in Sec. V.
    go_sign "positive": + (torque and acceleration have the same sign, as M(q) is
    positive definite); "paper": the printed minus sign.
    """
    if control.go_entries == "mass_diagonal":
        m = np.diag(mass_matrix(nominal, ZERO3))
        entries = tuple(1.0 / float(v) for v in m)
    elif control.go_entries == "paper":
        i_ox = nominal.outer_kgm2[0]
        i_ly = nominal.inner_kgm2[1]
        i_py = nominal.platform_kgm2[1]
        entries = (1.0 / i_ox, 1.0 / i_ly, 1.0 / i_py)
    else:
        raise ConfigError(f"control.go_entries: unknown {control.go_entries!r}")
    sign = -1.0 if control.go_sign == "paper" else 1.0
    return tuple(sign * e for e in entries)  # type: ignore[return-value]


def ude_filter_order(design: Design, control: ControlSpec) -> int:
    """The UDE filter order of `design`: 1 for Design-3 (the paper's), the spec's
    ude2_filter_order (default 2) for Design-4."""
    if design is Design.UDE:
        return 1
    if design is Design.UDE2:
        return control.ude2_filter_order
    raise ConfigError(f"{design!r} has no UDE")


def make_params(design: Design, nominal: GimbalParams, control: ControlSpec) -> LawParams:
    """The law parameters of `design`, all from the nominal model and the spec."""
    gains = gains_from_spec(control.settling_time_s, control.damping_ratio)
    if design is Design.PD:
        pd_gains = pd_gains_from_linearization(
            nominal, control.settling_time_s, control.damping_ratio
        )
        return pd.PdParams(gains=pd_gains, torque_limit_nm=control.torque_limit_nm)
    if design is Design.FL:
        return fl.FlParams(nominal=nominal, gains=gains, torque_limit_nm=control.torque_limit_nm)
    if design in (Design.UDE, Design.UDE2):
        return ude.UdeParams(
            b_per_kgm2=go_diagonal(nominal, control),
            tau_s=control.ude_tau_s,
            gains=gains,
            torque_limit_nm=control.torque_limit_nm,
            filter_order=ude_filter_order(design, control),
        )
    raise ConfigError(f"unknown design {design!r}")


# each parameter type's pure step (one dict lookup per cycle, not an isinstance chain)
_STEPS = {pd.PdParams: pd.step, fl.FlParams: fl.step, ude.UdeParams: ude.step}


def initial_state(params: LawParams) -> LawState:
    """The law's state before its first sample."""
    if isinstance(params, pd.PdParams):
        return pd.PdState()
    if isinstance(params, fl.FlParams):
        return fl.FlState()
    return ude.initial_state(params)


@dataclass(frozen=True, slots=True)
class Law:
    """A design with its parameters: `step` dispatches to the pure law of the design."""

    design: Design
    params: LawParams

    def initial_state(self) -> LawState:
        return initial_state(self.params)

    def step(
        self, state: LawState, meas: Measurement, period_s: float
    ) -> tuple[LawState, LawOutput]:
        params = self.params
        law_step = _STEPS.get(type(params))
        if law_step is None:  # a subclass of a parameter type: the isinstance order
            if isinstance(params, pd.PdParams):
                law_step = pd.step
            else:
                law_step = fl.step if isinstance(params, fl.FlParams) else ude.step
        return law_step(params, state, meas, period_s)  # type: ignore[arg-type]


def make_law(design: Design, nominal: GimbalParams, control: ControlSpec) -> Law:
    """Convenience: parameters and dispatch in one object."""
    return Law(design=design, params=make_params(design, nominal, control))


def handover_state(old: Law, old_state: LawState, new: Law, period_s: float) -> LawState:
    """The new law's state at a bumpless design switch: between UDE designs (any filter
    orders) the disturbance estimate carries over (ude.handover_state); otherwise the new
    law's fresh state (PD and FL keep no state another design could fill; the loop's
    torque slew limit bounds the step)."""
    if (
        isinstance(old.params, ude.UdeParams)
        and isinstance(new.params, ude.UdeParams)
        and isinstance(old_state, ude.UdeState)
    ):
        return ude.handover_state(new.params, old_state, period_s)
    return new.initial_state()
