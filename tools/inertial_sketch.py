"""The inertial laws closed around the true plant, without the bus: a validation sketch.

    python tools/inertial_sketch.py [--scenario scenarios/paper.toml] [--duration-s 10]
    python tools/inertial_sketch.py --prediction-scan 2,3,4,6

The plant is the scenario's true plant (nominal + its uncertainty fractions) integrated by
RK4 at the control period (torque held, the case motion and the disturbance evaluated at
the stages); the disturbance is the scenario's (the paper's, in acceleration mode: M_true(q)
a(t)); the case rocks +-5 deg at 1 Hz about its three axes together as Euler angles
(plant_emulator.plant.motion.rocking: case = Rz(yaw) Ry(pitch) Rx(roll), phases roll 0,
pitch 120, yaw 240 deg), its rate and acceleration analytic. Sensors, ideal but sampled
and quantized as on the bus:

* encoders: the angle with the AXIS_FB LSB 1.5e-6 rad, the rate with 1e-4 rad/s, at the
  control instant;
* platform gyro: the true integral of w_p over each period (integrated with the plant),
  quantized to 1e-7 rad with the remainder carried, delivered `gyro_latency` periods late;
  or, with `--gyro PRESET` (run's `gyro`), that integral handed to the emulator's own gyro
  model (plant_emulator.plant.sensors.Gyro: the preset's data-sheet errors, seeded, its
  own group delay the only latency) and carried as PLATFORM_RATES carries it (the DBC's
  LSB, the remainder carried: rate_frames.WireDelta), so that a sketch run and a bus run
  with the same preset and seed see the same sensor errors, sample for sample;
* case IMU: the true case rate sampled at `case_rate_hz` with the VEHICLE_RATES LSB 1e-4
  rad/s, delivered one control period after its time of validity (known to the law).

The platform starts at rest in space, at zero gimbal angles, holding that attitude. The
figure is the platform's inertial error, the angle of q_ref^-1 q_platform_true, peak and RMS
over t >= 2 s. No Earth rotation in the truth, none configured in the law.
`--prediction-scan F1,F2,...` prints instead, for Design-4 direct on that gyro one sample
late, each filter of the rate prediction (in UDE time constants) with its Ms, its latency
fallback limits (controller.node.fallback) and the loop's own error.
Exit status 0; 2 with one line on stderr for a bad scenario file or scan.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from controller.enums import Design  # noqa: E402
from controller.errors import GimbalError  # noqa: E402
from controller.laws import _model_generated as gen  # noqa: E402
from controller.laws import inertial  # noqa: E402
from controller.laws import kinematics as kin  # noqa: E402
from controller.laws.common import Measurement  # noqa: E402
from controller.laws.design import make_law  # noqa: E402
from controller.laws.gyro_prediction import configured  # noqa: E402
from controller.laws.margins import ms_worst  # noqa: E402
from controller.laws.model import ZERO3, joint_acceleration  # noqa: E402
from controller.spec.scenario import Scenario, load_scenario  # noqa: E402
from controller.spec.vehicle import GYRO_PRESETS  # noqa: E402
from controller.wire.specs import PLATFORM_RATES, load_database  # noqa: E402
from plant_emulator.plant import motion as motion_profiles  # noqa: E402
from plant_emulator.plant.rate_frames import WireDelta  # noqa: E402
from plant_emulator.plant.sensors import Gyro, GyroSpec, preset  # noqa: E402

ROCKING_AMPLITUDE_DEG = 5.0
ROCKING_FREQUENCY_HZ = 1.0
ROCKING_PHASES_DEG = (0.0, 120.0, 240.0)  # roll, pitch, yaw
ENCODER_ANGLE_LSB_RAD = 1.5e-6  # AXIS_FB.Angle
ENCODER_RATE_LSB_RAD_S = 1e-4  # AXIS_FB.Rate
CASE_RATE_LSB_RAD_S = 1e-4  # VEHICLE_RATES.Rate*
GYRO_DELTA_LSB_RAD = 1e-7  # a 16-bit delta-angle of +-3.3 mrad per 1 ms sample
SETTLE_S = 2.0  # the error is scored from here on


ROCKING = motion_profiles.rocking(
    (ROCKING_AMPLITUDE_DEG,) * 3, (ROCKING_FREQUENCY_HZ,) * 3, ROCKING_PHASES_DEG
)
STILL = motion_profiles.EulerMotion()


def _platform_rates_wire() -> WireDelta:
    """PLATFORM_RATES' delta-angle carry: the DBC's LSB and range."""
    msg = load_database().get_message_by_name(PLATFORM_RATES)
    sig = next(s for s in msg.signals if s.name.startswith("DeltaAngle"))
    return WireDelta(float(sig.scale), float(sig.maximum))


def _quantize(x: float, lsb: float) -> float:
    return round(x / lsb) * lsb


@dataclass
class Result:
    design: str
    mode: str
    peak_error_deg: float
    rms_error_deg: float
    peak_torque_nm: float
    max_abs_psi_deg: float
    finite: bool


def run(
    scenario: Scenario,
    design: Design,
    mode: str,
    *,
    motion: motion_profiles.MotionProfile = ROCKING,
    duration_s: float | None = None,
    gyro_latency: int | None = None,
    gyro: GyroSpec | None = None,
    gyro_seed: int = 1,
    case_rate_hz: float = 200.0,
    prediction: bool = True,
    prediction_tau_factor: float | None = None,
    pointing_ramp: tuple[float, float] | None = None,
    reference: inertial.ReferenceParams | None = None,
    gyro_lost_s: float | None = None,
    trace=None,
) -> Result:
    """One closed-loop run; mode "direct", "indirect" or "relative" (the relative law of
    the same design under the same motion, for comparison). pointing_ramp (psi_deg,
    ramp_s): the pointing command turns about the reference z to psi_deg over ramp_s from
    t = 0.5 s (the gimbal-lock check). gyro_lost_s: from then on the platform gyro is
    silent (direct falls back to indirect). gyro: the platform gyro's error model (a
    sensors.GyroSpec at the control period, seeded by gyro_seed; None: the ideal,
    quantized sensor of the module docstring). gyro_latency: samples of transport delay
    on top of the sensor (None: 1 for the ideal sensor, 0 with a model, whose own group
    delay is then the latency, as on the bus). prediction: the latency's prediction, of
    the case rate (indirect) or of the gyro's rate as the node configures it
    (direct, controller.laws.gyro_prediction); False: the rate as measured.
    prediction_tau_factor: the prediction's filter time constant in UDE time constants
    (None: the law's, controller.laws.rate_prediction.PREDICTION_TAU_FACTOR).
    trace(t, q_platform_true, q, state, out) is called every cycle if given."""
    period = scenario.sample_period_s
    n = int(round((duration_s or scenario.duration_s) / period))
    plant = scenario.plant
    inertia = plant.inertia
    dist = scenario.disturbance
    acc_amp = dist.acceleration_amplitude_rad_s2()
    om_d = 2.0 * math.pi * dist.frequency_hz
    torque_mode = dist.mode == "torque"

    def deriv(t, q, qd, torque):
        _, w, wd = motion.state(t)
        s = math.sin(om_d * t + dist.phase_rad)
        if torque_mode:
            td = tuple(a * s for a in dist.amplitude_nm)
        else:
            a = tuple(x * s for x in acc_amp)
            m = gen.mass_matrix(q, inertia)
            td = tuple(m[i][0] * a[0] + m[i][1] * a[1] + m[i][2] * a[2] for i in range(3))
        tot = (torque[0] + td[0], torque[1] + td[1], torque[2] + td[2])
        qdd = joint_acceleration(plant, q, qd, tot, w, wd)
        return qd, qdd, kin.platform_rate(q, qd, w)

    def rk4(t, q, qd, torque):
        def add(x, k, h):
            return tuple(x[i] + h * k[i] for i in range(3))

        k1 = deriv(t, q, qd, torque)
        k2 = deriv(t + period / 2, add(q, k1[0], period / 2), add(qd, k1[1], period / 2), torque)
        k3 = deriv(t + period / 2, add(q, k2[0], period / 2), add(qd, k2[1], period / 2), torque)
        k4 = deriv(t + period, add(q, k3[0], period), add(qd, k3[1], period), torque)

        def comb(j):
            return tuple(
                period / 6 * (k1[j][i] + 2 * k2[j][i] + 2 * k3[j][i] + k4[j][i]) for i in range(3)
            )

        dq, dqd, dth = comb(0), comb(1), comb(2)
        return add(q, dq, 1.0), add(qd, dqd, 1.0), dth

    # the platform at rest in space at zero gimbal angles: qd = -J^-1 R^T w(0)
    q = (0.0, 0.0, 0.0)
    case0, w0, _ = motion.state(0.0)
    r0 = kin.case_rate_in_platform(q, w0)
    qd = kin.joint_rates(q, (-r0[0], -r0[1], -r0[2]), math.cos(kin.PSI_TRAVEL_LIMIT_RAD))
    hold = kin.platform_attitude(case0, q)  # the attitude held (reference frame = case at t0's)

    if gyro_latency is None:
        gyro_latency = 1 if gyro is None else 0
    relative = mode == "relative"
    if relative:
        law = make_law(design, scenario.nominal, scenario.control)
        lstate = law.initial_state()
    else:  # the law's rate prediction for the gyro's whole delay, as a node configured
        # with it would run (its preset's group delay and the transport latency here)
        delay = gyro_latency + (0.0 if gyro is None else gyro.delay_samples)
        params = inertial.make_params(design, scenario.nominal, scenario.control, reference)
        if prediction_tau_factor is not None:
            params = replace(params, prediction_tau_s=prediction_tau_factor * params.tau_s)
        if prediction:
            params = configured(params, period, delay)
        lstate = inertial.initial_state(params, q, case0)
    sensor = None if gyro is None else Gyro(gyro.with_period(period), gyro_seed)
    wire = _platform_rates_wire()
    gyro_cum_true = [0.0, 0.0, 0.0]
    gyro_cum_q = [0.0, 0.0, 0.0]
    gyro_queue: list[tuple[float, float, float]] = []
    case_period = 1.0 / case_rate_hz
    case_next_s = 0.0
    case_pending: list[tuple[float, tuple[float, float, float]]] = []  # (t_valid, w)
    case_latest: tuple[float, tuple[float, float, float]] | None = None
    torque = (0.0, 0.0, 0.0)
    peak = 0.0
    sq = 0.0
    count = 0
    peak_torque = 0.0
    max_psi = 0.0
    finite = True
    for k in range(n):
        t = k * period
        # sensors at t
        while case_next_s <= t + 1e-12:
            w_s = tuple(_quantize(x, CASE_RATE_LSB_RAD_S) for x in motion.state(case_next_s)[1])
            case_pending.append((case_next_s, w_s))  # type: ignore[arg-type]
            case_next_s += case_period
        case_new = False
        while case_pending and case_pending[0][0] + period <= t + 1e-12:
            case_latest = case_pending.pop(0)
            case_new = True
        angle = tuple(_quantize(x, ENCODER_ANGLE_LSB_RAD) for x in q)
        rate = tuple(_quantize(x, ENCODER_RATE_LSB_RAD_S) for x in qd)
        pointing = hold
        if pointing_ramp is not None:
            psi_deg, ramp_s = pointing_ramp
            frac = min(1.0, max(0.0, (t - 0.5) / ramp_s))
            pointing = kin.multiply(hold, kin.about_z(math.radians(psi_deg) * frac))
        if relative:
            meas = Measurement(angle, rate, case_latest[1] if case_latest else (0.0, 0.0, 0.0))
            lstate, out = law.step(lstate, meas, period)
        else:
            delta = gyro_queue[-1 - gyro_latency] if len(gyro_queue) > gyro_latency else None
            lost = gyro_lost_s is not None and t >= gyro_lost_s
            if mode == "indirect" or delta is None or lost:
                delta_in = None
            else:
                delta_in = delta
            if delta_in is None and case_latest is None:
                delta_in = (0.0, 0.0, 0.0)
            age = (t - case_latest[0]) if case_latest else 0.0
            meas = inertial.InertialMeasurement(
                angle_rad=angle,
                rate_rad_s=rate,
                pointing=pointing,
                gyro_delta_rad=delta_in,
                case_rate_rad_s=case_latest[1] if case_latest else None,
                case_rate_age_s=age if prediction else 0.0,
                case_rate_new=case_new,
            )
            lstate, out = inertial.step(params, lstate, meas, period)
        torque = out.torque_nm
        if trace is not None:
            trace(t, kin.platform_attitude(motion.state(t)[0], q), q, lstate, out)
        finite = finite and all(math.isfinite(x) for x in torque)
        # truth
        if t >= SETTLE_S - 1e-12:
            qe = kin.multiply(kin.conjugate(pointing), kin.platform_attitude(motion.state(t)[0], q))
            err = math.degrees(kin.angle_rad(qe))
            peak = max(peak, err)
            sq += err * err
            count += 1
            peak_torque = max(peak_torque, max(abs(x) for x in torque))
        max_psi = max(max_psi, abs(math.degrees(q[1])))
        # plant over [t, t + T]
        q, qd, dth = rk4(t, q, qd, torque)
        # the gyro: the integral of w_p, quantized with the remainder carried
        if sensor is not None:  # the emulator's model, then the wire's carry
            sample = sensor.sample(t + period, dth)
            d_wire, _ = wire.put(sample.delta_angle_rad, sample.saturated != 0)
            gyro_queue.append(d_wire)
        else:
            d_out = []
            for i in range(3):
                gyro_cum_true[i] += dth[i]
                qv = _quantize(gyro_cum_true[i], GYRO_DELTA_LSB_RAD)
                d_out.append(qv - gyro_cum_q[i])
                gyro_cum_q[i] = qv
            gyro_queue.append(tuple(d_out))  # type: ignore[arg-type]
        if len(gyro_queue) > 8:
            gyro_queue.pop(0)
        if not all(math.isfinite(x) for x in q + qd):
            finite = False
            break
    return Result(
        design=design.name,
        mode=mode + ("" if prediction or mode == "relative" else " (no prediction)"),
        peak_error_deg=peak,
        rms_error_deg=math.sqrt(sq / count) if count else math.nan,
        peak_torque_nm=peak_torque,
        max_abs_psi_deg=max_psi,
        finite=finite,
    )


CASES = (
    (Design.UDE2, "direct", {}),
    (Design.UDE2, "direct", {"prediction": False}),
    (Design.UDE, "direct", {}),
    (Design.UDE2, "indirect", {}),
    (Design.UDE2, "indirect", {"prediction": False}),
    (Design.FL, "direct", {}),
    (Design.PD, "direct", {}),
    (Design.UDE2, "relative", {}),
)


@dataclass
class PredictionChoice:
    """Design-4 direct with its gyro one sample late, the rate predicted with a filter of
    `factor` UDE time constants: the peak sensitivity (nominal model, q = 0), the latency
    fallback's limits (controller.node.fallback) and the loop's own error (ideal gyro)."""

    factor: float
    ms: float
    fall_back_s: float
    come_back_s: float
    peak_error_deg: float
    rms_error_deg: float


def prediction_choice(scenario: Scenario, factor: float, duration_s: float | None = None
                      ) -> PredictionChoice:
    """The margins and the error of one prediction filter (see PredictionChoice)."""
    from controller.node.fallback import fallback_limits  # the node's shell: this tool only

    period = scenario.sample_period_s
    params = inertial.make_params(Design.UDE2, scenario.nominal, scenario.control, None)
    params = replace(params, prediction_tau_s=factor * params.tau_s, gyro_delay_samples=1.0)
    limits = fallback_limits(params, params.nominal, period, gyro_delay_samples=1.0)
    r = run(scenario, Design.UDE2, "direct", duration_s=duration_s,
            prediction_tau_factor=factor)
    return PredictionChoice(
        factor, ms_worst(params, params.nominal, ZERO3, period, 0.0, gyro_delay_samples=1.0),
        limits.fall_back_latency_s, limits.come_back_latency_s, r.peak_error_deg,
        r.rms_error_deg)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.toml"))
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--gyro", choices=GYRO_PRESETS, default=None,
                    help="the platform gyro's error model (a preset of the emulator's)")
    ap.add_argument("--seed", type=int, default=1, help="the gyro model's seed")
    ap.add_argument("--prediction-scan", metavar="FACTORS", default=None,
                    help="instead of the table: Design-4 direct, gyro one sample late, for "
                         "each prediction filter (comma-separated, in UDE time constants) "
                         "its Ms, its latency fallback limits and its own error")
    args = ap.parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
    except (GimbalError, OSError) as err:
        print(f"inertial_sketch: {err}", file=sys.stderr)
        return 2
    if args.prediction_scan is not None:
        try:
            factors = [float(f) for f in args.prediction_scan.split(",")]
            if not all(math.isfinite(f) and f > 0.0 for f in factors):
                raise ValueError
        except ValueError:
            print(f"inertial_sketch: --prediction-scan needs positive numbers, got "
                  f"{args.prediction_scan!r}", file=sys.stderr)
            return 2
        print(f"{'filter':8} {'Ms':>6} {'fall back ms':>13} {'come back ms':>13} "
              f"{'peak deg':>10} {'RMS deg':>10}")
        for factor in factors:
            c = prediction_choice(scenario, factor, args.duration_s)
            print(f"{c.factor:4.2f} tau {c.ms:6.3f} {c.fall_back_s * 1e3:13.3f} "
                  f"{c.come_back_s * 1e3:13.3f} {c.peak_error_deg:10.5f} {c.rms_error_deg:10.5f}")
        return 0
    print(f"{'design':7} {'mode':26} {'peak deg':>10} {'RMS deg':>10} {'peak torque N.m':>16}")
    gyro = None if args.gyro is None else preset(args.gyro, scenario.sample_period_s)
    for design, mode, kw in CASES:
        r = run(scenario, design, mode, duration_s=args.duration_s, gyro=gyro,
                gyro_seed=args.seed, **kw)
        print(
            f"{r.design:7} {r.mode:26} {r.peak_error_deg:10.5f} {r.rms_error_deg:10.5f}"
            f" {r.peak_torque_nm:16.0f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
