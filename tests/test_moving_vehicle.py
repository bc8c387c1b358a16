"""The moving vehicle on the bench: the scenario's [vehicle] and [sensors], the case motion
driving the plant, the case IMU behind VEHICLE_RATES, the platform gyro's sampling and the
--truth file, each checked against an independent computation (numpy rotation matrices,
the case rates integrated on their own)."""

from __future__ import annotations

import copy
import csv
import math
from dataclasses import replace

import numpy as np
import pytest

from controller.enums import Design
from controller.errors import ConfigError
from controller.spec.scenario import SCENARIO_DIR, load_scenario, scenario_from_dict
from controller.spec.vehicle import RandomSpec, RockingSpec, SensorsSpec, VehicleSpec
from controller.wire.codec import Decoder, make_frame
from controller.wire.samples import Sync, VehicleRates
from plant_emulator.bench.harness import run_hil
from plant_emulator.bench.truth_file import TRUTH_COLUMNS
from plant_emulator.cli import main as hil_main
from plant_emulator.plant.attitude import quat_exp, quat_mul, quat_to_matrix
from plant_emulator.plant.dynamics import Exogenous
from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode
from plant_emulator.plant.inertial import (
    BodyGyro,
    TruthSample,
    platform_gyro_sample,
    truth_at,
)
from plant_emulator.plant.motion import AngleSignal, CaseMotion, EulerMotion, Sinusoid
from plant_emulator.plant.sensors import ideal, tactical_fog
from plant_emulator.plant.vehicle import case_motion

ROCKING = VehicleSpec(rocking=(RockingSpec((5.0, 5.0, 5.0), (1.0, 1.0, 1.0),
                                           (0.0, 120.0, 240.0)),))


@pytest.fixture(scope="module")
def raw():
    import tomllib

    return tomllib.loads((SCENARIO_DIR / "rocking-relative.toml").read_text())


# ------------------------------------------------------------------ numpy, on its own


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _gimbal_matrix(phi, psi, theta):
    """The gimbal rotation X-Z-Y as matrices (not the quaternion code under test)."""
    return _rx(phi) @ _rz(psi) @ _ry(theta)


def _qmat(q):
    """The DCM of a scalar-first unit quaternion, by the textbook formula, in numpy."""
    w, x, y, z = q
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def _angle_deg(r):
    """The rotation angle of a rotation matrix."""
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(r) - 1.0) / 2.0))))


def _integrate_case(motion, t_end_s, dt_s, r0):
    """The case's DCM integrated from its body rates alone (RK4 on dR/dt = R [w x],
    re-orthonormalized), at the multiples of dt_s: independent of the profile's attitude."""

    def skew(w):
        return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])

    def f(t, r):
        return r @ skew(motion.state(t)[1])

    out = [r0]
    r, t, h = r0, 0.0, dt_s / 4
    for _ in range(round(t_end_s / dt_s)):
        for _ in range(4):
            k1 = f(t, r)
            k2 = f(t + h / 2, r + h / 2 * k1)
            k3 = f(t + h / 2, r + h / 2 * k2)
            k4 = f(t + h, r + h * k3)
            r = r + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        u, _, vt = np.linalg.svd(r)
        r = u @ vt
        out.append(r)
    return out


# ------------------------------------------------------------------ the scenario


def test_shipped_rocking_relative_scenario(raw):
    sc = load_scenario("rocking-relative")
    assert sc.vehicle == ROCKING and not sc.vehicle.is_still
    assert sc.vehicle.latitude_deg is None  # the Earth rate excluded
    assert sc.initial_angle_rad == (0.0, 0.0, 0.0)
    paper = load_scenario("paper")
    assert (sc.disturbance, sc.control, sc.nominal) == (
        paper.disturbance, paper.control, paper.nominal)


def _load(raw, vehicle=None, sensors=None, base_dir=None):
    data = copy.deepcopy(raw)
    if vehicle is not None:
        data["vehicle"] = vehicle
    if sensors is not None:
        data["sensors"] = sensors
    return scenario_from_dict(data, base_dir=base_dir)


def test_vehicle_profiles_parse(raw, tmp_path):
    sc = _load(raw, vehicle={
        "rocking": [{"amplitude_deg": [1, 2, 3], "frequency_hz": [0.1, 0.2, 0.3]},
                    {"amplitude_deg": [0, 0, 1], "frequency_hz": 2, "phase_deg": [0, 0, 90]}],
        "heading_deg": 30, "heading_rate_deg_s": 1.5, "latitude_deg": 45.0,
        "random": {"seed": 3, "rms_deg": [1, 1, 0.5], "corner_hz": 0.2, "cutoff_hz": 1.0},
    }, sensors={"case_imu": "adis16495", "case_imu_seed": 9})
    v = sc.vehicle
    assert v.rocking == (RockingSpec((1.0, 2.0, 3.0), (0.1, 0.2, 0.3)),
                         RockingSpec((0.0, 0.0, 1.0), (2.0, 2.0, 2.0), (0.0, 0.0, 90.0)))
    assert (v.heading_deg, v.heading_rate_deg_s, v.latitude_deg) == (30.0, 1.5, 45.0)
    assert v.random == RandomSpec(3, (1.0, 1.0, 0.5), 0.2, 1.0)
    assert v.random.damping_ratio == pytest.approx(1 / math.sqrt(2))
    assert sc.sensors == SensorsSpec(case_imu="adis16495", case_imu_seed=9)
    # a file, relative to the scenario's directory
    (tmp_path / "m.csv").write_text("t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n1,1,0,0\n")
    sc = _load(raw, vehicle={"file": {"path": "m.csv"}}, base_dir=tmp_path)
    assert sc.vehicle.file.path == tmp_path / "m.csv"
    assert case_motion(sc.vehicle).state(0.5)[1][0] != 0.0


@pytest.mark.parametrize(("vehicle", "sensors", "names"), [
    ({"rate_amplitude_rad_s": [0, 0, 0], "rate_frequency_hz": [0, 0, 0]}, None,
     "vehicle.rate_amplitude_rad_s is no longer read"),
    ({"rocking": [{"amplitude_deg": [5, 5, 5], "frequency_hz": 1, "phase_rad": [0, 0, 0]}]},
     None, "vehicle.rocking[0].phase_rad"),
    ({"rocking": [{"amplitude_deg": [5, -1, 5], "frequency_hz": 1}]}, None,
     "vehicle.rocking[0].amplitude_deg[1]"),
    ({"rocking": [{"amplitude_deg": [5, 5, 5], "frequency_hz": math.nan}]}, None,
     "vehicle.rocking[0].frequency_hz"),
    ({"latitude_deg": 91.0}, None, "vehicle.latitude_deg"),
    ({"random": {"seed": 1, "rms_deg": [1, 1, 1], "corner_hz": 0.0, "cutoff_hz": 1}}, None,
     "vehicle.random.corner_hz"),
    ({"random": {"seed": -1, "rms_deg": [1, 1, 1], "corner_hz": 1, "cutoff_hz": 1}}, None,
     "vehicle.random.seed"),
    ({"file": {"path": "x.csv"}, "heading_rate_deg_s": 1.0}, None, "replaces rocking"),
    ({}, {"case_imu": "fog"}, "sensors.case_imu"),
    ({}, {"platform_gyro_seed": 1.5}, "sensors.platform_gyro_seed"),
    ({}, {"case_imu_sed": 1}, "sensors.case_imu_sed"),
])
def test_bad_vehicle_and_sensors_name_the_key(raw, vehicle, sensors, names):
    with pytest.raises(ConfigError, match=names.replace("[", r"\[").replace("]", r"\]")):
        _load(raw, vehicle=vehicle, sensors=sensors)


def test_bad_vehicle_is_one_line_exit_2(tmp_path, capsys):
    text = (SCENARIO_DIR / "paper.toml").read_text().replace(
        "[vehicle]", "[vehicle]\nrate_amplitude_rad_s = [0.1, 0.0, 0.0]")
    path = tmp_path / "old.toml"
    path.write_text(text)
    assert hil_main(["run", "--scenario", str(path), "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "[[vehicle.rocking]]" in err and str(path) in err


# ------------------------------------------------------------------ the plant's inputs


def test_exogenous_takes_the_case_motion_and_keeps_the_still_fast_path(paper):
    exo = Exogenous(paper.disturbance, ROCKING)
    motion = case_motion(ROCKING)
    assert not exo.still_vehicle
    for t in (0.0, 0.123, 2.5):
        q, w, wd = motion.state(t)
        assert exo.vehicle_rate_rad_s(t) == w and exo.vehicle_accel_rad_s2(t) == wd
        assert exo.case_attitude(t) == q
    assert Exogenous(paper.disturbance, paper.vehicle).still_vehicle
    # a still heading (an offset, no turn) is still; the Earth rate is not
    assert Exogenous(paper.disturbance, VehicleSpec(heading_deg=40.0)).still_vehicle
    assert not Exogenous(paper.disturbance, VehicleSpec(latitude_deg=0.0)).still_vehicle


def _bits(q) -> list[str]:
    return [float(x).hex() for x in q]


@pytest.mark.parametrize("profile", [
    EulerMotion(),
    EulerMotion(roll=AngleSignal(offset_deg=-0.0), pitch=AngleSignal(offset_deg=2.5),
                yaw=AngleSignal(offset_deg=-137.25, rate_deg_s=-0.0)),
    # a sinusoid of frequency 0 is a constant too: a * sin(0 * t + phase)
    EulerMotion(yaw=AngleSignal(offset_deg=40.0, sinusoids=(Sinusoid(3.0, 0.0, -0.0),
                                                             Sinusoid(1.5, 0.0, 30.0)))),
])
def test_a_still_case_gives_the_attitudes_of_its_motion_bit_for_bit(paper, profile):
    """The still case's attitudes, computed once, are the motion's own floats at every
    t >= 0 (signed zeros included), and the motion's at t < 0."""
    motion = CaseMotion(profile)
    exo = Exogenous(paper.disturbance, motion)
    assert exo.still_vehicle
    for t in (0.0, 1e-300, 0.001, 0.123, 2.5, 3600.0, 86400.0, -0.001):
        assert _bits(exo.case_attitude(t)) == _bits(motion.state(t)[0])
        assert _bits(exo.reference_attitude(t)) == _bits(motion.reference_attitude(t))


class _Wire:
    """A bus stand-in: collects what the node sends."""

    def __init__(self):
        self.sent = []

    def send(self, msg, timeout=None):
        self.sent.append(msg)

    def recv(self, timeout=None):
        return None


def _drive(scenario, cycles, on_cycle=None):
    """An EmulatorNode answering `cycles` SYNCs (no torque commands): its VEHICLE_RATES."""
    wire = _Wire()
    node = EmulatorNode(wire, scenario, EmulatorConfig(period_s=scenario.sample_period_s))
    for k in range(cycles):
        node.handle(make_frame(Sync(k % 256), 0).message)
        if on_cycle is not None:
            on_cycle(k, node)
    dec = Decoder()
    rates = []
    for m in wire.sent:
        r = dec.decode(m)
        if isinstance(getattr(r, "sample", None), VehicleRates):
            s = r.sample
            rates.append((s.p_rad_s, s.q_rad_s, s.r_rad_s))
    return node, rates


def test_vehicle_rates_default_to_the_true_case_rate(paper):
    sc = replace(paper, vehicle=ROCKING)
    node, rates = _drive(sc, 50)
    every = node.frames.imu_every
    motion = case_motion(ROCKING)
    assert len(rates) == 10
    for i, got in enumerate(rates):
        want = motion.state(i * every * sc.sample_period_s)[1]
        assert got == pytest.approx(want, abs=0.5e-4 + 1e-12)  # the frame's LSB/2


def test_case_imu_preset_is_the_mean_rate_with_its_errors(paper):
    """[sensors] case_imu: "ideal" gives the case's exact rotation over each IMU period
    divided by it; the tactical FOG adds its errors (seeded: the same run twice is the
    same)."""
    sc = replace(paper, vehicle=ROCKING, sensors=SensorsSpec(case_imu="ideal"))
    node, rates = _drive(sc, 50)
    t_imu = node.frames.imu_every * sc.sample_period_s
    motion = case_motion(ROCKING)
    from plant_emulator.plant.attitude import rotation_increment

    for i, got in enumerate(rates):
        t = i * t_imu
        d = rotation_increment(motion.state(t - t_imu)[0], motion.state(t)[0])
        assert got == pytest.approx(tuple(x / t_imu for x in d), abs=0.5e-4 + 1e-12)
        assert abs(got[0] - motion.state(t)[1][0]) < 0.01  # a mean, near the rate
    fog = replace(sc, sensors=SensorsSpec(case_imu="tactical_fog", case_imu_seed=5))
    _, a = _drive(fog, 50)
    _, b = _drive(fog, 50)
    assert a == b and a != rates


def test_a_delayed_case_imu_has_run_before_the_start(paper):
    """The case's motion is defined before t = 0 and its IMU has run there: the tactical
    FOG (one sample of delay) gives from t = 0 on the mean rate over the interval before
    the last (its errors aside: < 2e-3 rad/s of ~0.5 rad/s), not its delay line's zeros
    (a case at rest while it turns)."""
    from plant_emulator.plant.attitude import rotation_increment

    fog = replace(paper, vehicle=ROCKING,
                  sensors=SensorsSpec(case_imu="tactical_fog", case_imu_seed=5))
    node, rates = _drive(fog, 50)
    t_imu = node.frames.imu_every * fog.sample_period_s
    motion = case_motion(ROCKING)
    for i, got in enumerate(rates[:5]):
        t = (i - 1) * t_imu
        d = rotation_increment(motion.state(t - t_imu)[0], motion.state(t)[0])
        assert got == pytest.approx(tuple(x / t_imu for x in d), abs=2e-3)


def test_platform_gyro_sampling_reproduces_the_platform_attitude(paper):
    """The platform gyro (ideal), sampled every SYNC of a rocking run: its delta angles
    summed as q <- q exp(delta) give the platform's true attitude back, to rounding; the
    tactical FOG's, one sample later (its group delay), differ from them by its errors
    (scale factor, misalignment, noise: < 1e-5 rad a sample) and nothing else."""
    sc = replace(paper, vehicle=ROCKING, initial_rate_rad_s=(0.3, -0.2, 0.1))
    got = []

    def on_cycle(k, node):
        # what the platform-rate frame will do on SYNC(k)
        truth = truth_at(node.integrator.exo, k * sc.sample_period_s, node.state.angle_rad)
        got.append((platform_gyro_sample(node.platform_gyro, truth), truth))

    _drive(sc, 300, on_cycle)
    assert got[0][0] is None  # its first interval starts at the first SYNC
    q = got[0][1].platform_inertial()
    for sample, truth in got[1:]:
        q = quat_mul(q, quat_exp(sample.delta_angle_rad))
        assert np.allclose(q, truth.platform_inertial(), atol=1e-12)
    # the same truth through a FOG model
    fog = BodyGyro(tactical_fog(sc.sample_period_s), 3, 0.0, got[0][1].platform_inertial())
    ref = BodyGyro(ideal(sc.sample_period_s), 3, 0.0, got[0][1].platform_inertial())
    a = [fog.sample(t.t_s, t.platform_inertial()).delta_angle_rad for _, t in got[1:]]
    b = [ref.sample(t.t_s, t.platform_inertial()).delta_angle_rad for _, t in got[1:]]
    assert a[0] == (0.0, 0.0, 0.0)  # nothing through the delay yet
    diff = [max(abs(x - y) for x, y in zip(u, v, strict=True))
            for u, v in zip(a[1:], b[:-1], strict=True)]
    assert 0.0 < max(diff) < 1e-5 < max(abs(x) for x in b[0])


# ------------------------------------------------------------------ the truth file


def test_truth_file_is_the_state_of_every_cycle(paper, tmp_path):
    """`--truth`: the columns exactly; one row per cycle; the case attitude equals the
    case's rates integrated on their own (numpy RK4 on the DCM); platform = case * Rx Rz Ry
    (numpy matrices)."""
    sc = replace(paper, vehicle=ROCKING, duration_s=0.3)
    path = tmp_path / "t.csv"
    run_hil(sc, Design.UDE2, truth_path=path)
    with path.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TRUTH_COLUMNS
    data = np.array(rows[1:], dtype=float)
    assert len(data) == sc.cycles + 1  # SYNC 0 .. N (the shutdown cycle's SYNC too)
    assert np.array_equal(data[:, 0], np.arange(len(data)) * sc.sample_period_s)
    r_case = _integrate_case(case_motion(ROCKING), data[-1, 0], sc.sample_period_s,
                             _qmat(data[0, 4:8]))
    for row, rc in zip(data, r_case, strict=True):
        assert np.allclose(_qmat(row[4:8]), rc, atol=1e-9)
        assert np.allclose(_qmat(row[8:12]), rc @ _gimbal_matrix(*row[1:4]), atol=1e-12)
    assert np.max(np.abs(data[:, 1:4])) > 1e-6  # the gimbal moved


def test_truth_file_bad_path_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "no" / "such" / "dir" / "t.csv"
    assert hil_main(["run", "--duration", "0.01", "--truth", str(bad)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "truth file" in lines[0] and str(bad) in lines[0]


def test_truth_sample_platform_is_case_times_gimbal():
    q = (0.9, 0.1, -0.3, 0.2)
    n = math.sqrt(sum(x * x for x in q))
    q = tuple(x / n for x in q)
    s = TruthSample(0.0, (0.2, -0.4, 1.1), q, (1.0, 0.0, 0.0, 0.0))
    assert np.allclose(np.array(quat_to_matrix(s.platform)),
                       _qmat(q) @ _gimbal_matrix(0.2, -0.4, 1.1), atol=1e-14)


# ------------------------------------------------------------------ the inertial score


def test_inertial_score_is_the_least_squares_of_its_samples():
    """Running means and co-moments give numpy's least-squares line: peak, RMS, drift rate
    (the slope's norm) and jitter (the residual's RMS) of a drifting, wobbling error."""
    from plant_emulator.bench.inertial_metrics import InertialScore

    rng = np.random.default_rng(4)
    t = np.arange(2000) * 1e-3
    e = np.stack([3e-5 + 2e-6 * t + 1e-5 * np.sin(7 * t),
                  -1e-5 * t + rng.normal(0, 2e-6, t.size),
                  4e-5 * np.cos(31 * t)], axis=1)
    score = InertialScore(0.0)
    for ti, ei in zip(t, e, strict=True):
        score.add(float(ti), tuple(float(x) for x in ei))
    m = score.metrics()
    a = np.stack([np.ones_like(t), t], axis=1)
    coef, *_ = np.linalg.lstsq(a, e, rcond=None)
    resid = e - a @ coef
    norm = np.linalg.norm(e, axis=1)
    assert m.samples == t.size
    assert m.peak_deg == pytest.approx(math.degrees(norm.max()), rel=1e-12)
    assert m.rms_deg == pytest.approx(math.degrees(math.sqrt(np.mean(norm**2))), rel=1e-12)
    assert m.drift_deg_s == pytest.approx(math.degrees(np.linalg.norm(coef[1])), rel=1e-9)
    assert m.jitter_deg == pytest.approx(
        math.degrees(math.sqrt(np.sum(resid**2) / t.size)), rel=1e-9)


def _truth_rows(path):
    return np.loadtxt(path, delimiter=",", skiprows=1)


def test_relative_mode_under_rocking_turns_the_platform_with_the_case(tmp_path):
    """Design-4 in relative mode, +-5 deg 1 Hz rocking (phases 0/120/240) and the paper's
    disturbance: the score's inertial error equals an independent computation (the case
    rates integrated by numpy, the gimbal rotation X-Z-Y as matrices) and is, to the
    gimbal-angle error, the case's own rotation from its attitude at t = 0."""
    sc = replace(load_scenario("rocking-relative"), duration_s=2.0)
    path = tmp_path / "t.csv"
    res = run_hil(sc, Design.UDE2, inertial_from_s=1.0, truth_path=path)
    m = res.inertial
    data = _truth_rows(path)
    r_case = _integrate_case(case_motion(sc.vehicle), data[-1, 0], sc.sample_period_s,
                             _qmat(data[0, 4:8]))
    hold = r_case[0].T
    inertial, case_only, gimbal = [], [], []
    for row, rc in zip(data, r_case, strict=True):
        if row[0] >= 1.0:
            rg = _gimbal_matrix(*row[1:4])
            inertial.append(_angle_deg(hold @ rc @ rg))
            case_only.append(_angle_deg(hold @ rc))
            gimbal.append(_angle_deg(rg))
    assert m.samples == len(inertial)
    assert m.peak_deg == pytest.approx(max(inertial), abs=1e-6)
    assert m.rms_deg == pytest.approx(math.sqrt(np.mean(np.square(inertial))), abs=1e-6)
    assert max(gimbal) < 0.01  # the relative laws hold the gimbal angles
    assert abs(m.peak_deg - max(case_only)) <= max(gimbal)
    assert 12.0 < m.peak_deg < 12.5  # the case's swing, 0/120/240 deg phases


def test_still_case_inertial_error_is_the_gimbal_error_composed(paper, tmp_path):
    """On a still case the platform's inertial error is the angle of Rx(phi) Rz(psi)
    Ry(theta) of the gimbal-angle errors (the paper's initial 3 deg included)."""
    sc = replace(paper, duration_s=1.0)
    path = tmp_path / "t.csv"
    m = run_hil(sc, Design.UDE, inertial_from_s=0.0, truth_path=path).inertial
    data = _truth_rows(path)
    composed = [_angle_deg(_gimbal_matrix(*row[1:4])) for row in data]
    assert 5.0 < composed[0] < 3.0 * math.sqrt(3)  # three 3 deg turns about other axes
    assert m.peak_deg == pytest.approx(max(composed), rel=1e-9)
    assert m.rms_deg == pytest.approx(math.sqrt(np.mean(np.square(composed))), rel=1e-6)


# ------------------------------------------------------------------ replay


ENCODER_LSB_DEG = math.degrees(1.5e-6)  # AXIS_FB Angle's resolution


@pytest.mark.slow
def test_moving_run_replays_to_its_figures_from_its_truth_file(tmp_path):
    """A recorded Design-4 run under rocking, replayed closed loop: from the log's
    VEHICLE_RATES (200 Hz, 1e-4 rad/s, central differences) the gimbal-angle figures move
    (theta's peak by more than half); from the run's truth file interpolated (the replay's
    scenario a rocking phase 1e-9 deg off, so not the recording's motion) they are the
    recorded ones to the encoder's LSB, and so are the platform's inertial error figures
    (tests/test_inertial_replay.py: with the recording's own scenario, bit for bit)."""
    from plant_emulator.log_io import read_log, write_log
    from plant_emulator.replay import ReplayOptions, closed_loop_whatif

    sc = replace(load_scenario("rocking-relative"), duration_s=2.0)
    live = run_hil(sc, Design.UDE2, truth_path=tmp_path / "t.csv", inertial_from_s=1.0)
    log = read_log(write_log(tmp_path / "r.asc", live.frames, lockstep=True))
    rates = closed_loop_whatif(log, ReplayOptions(sc))
    rocking = sc.vehicle.rocking[0]
    nudged = replace(rocking, phase_deg=tuple(p + 1e-9 for p in rocking.phase_deg))
    other = replace(sc, vehicle=replace(sc.vehicle, rocking=(nudged,)))
    truth = closed_loop_whatif(log, ReplayOptions(other), truth=tmp_path / "t.csv")
    assert truth.motion_source.startswith("the truth file (the case's attitude at t = 0")
    assert truth.recorded_inertial == live.inertial  # the file scores as the live run did
    for got, want in zip(truth.peak_angle_deg, truth.recorded_peak_angle_deg, strict=True):
        assert got == pytest.approx(want, abs=ENCODER_LSB_DEG)
    assert rates.peak_angle_deg[2] > 1.5 * rates.recorded_peak_angle_deg[2]
    m, r = truth.inertial, live.inertial
    assert m.samples == r.samples
    for name in ("peak_deg", "rms_deg", "jitter_deg"):
        assert getattr(m, name) == pytest.approx(getattr(r, name), abs=2 * ENCODER_LSB_DEG)
    assert abs(rates.inertial.peak_deg - r.peak_deg) > abs(m.peak_deg - r.peak_deg)


@pytest.mark.parametrize("vehicle", [
    ROCKING,
    # a turn from a roll offset of -0.0: the roll is -0.0 at t = -0.0, +0.0 at t = 0.0
    CaseMotion(EulerMotion(roll=AngleSignal(offset_deg=-0.0, rate_deg_s=1.0))),
])
def test_the_case_states_kept_are_the_motions_own_floats(paper, vehicle):
    """Exogenous keeps the last instants' case states: asked again, in any order, for the
    same and for other instants (0.0 and -0.0 among them), each is motion.state's."""
    motion = vehicle if isinstance(vehicle, CaseMotion) else case_motion(vehicle)
    exo = Exogenous(paper.disturbance, vehicle)
    rng = np.random.default_rng(3)
    times = [0.0, -0.0, 0.25, 1e-3, 0.25 + 1e-3, 7.0]
    times += [float(t) for t in rng.uniform(-1.0, 10.0, 40)]
    asked = [0.0, -0.0, 0.0, 0.25, 0.25, -0.0, 1e-3, 0.0]
    asked += [times[int(i)] for i in rng.integers(0, len(times), 400)]
    for t in asked:
        want = motion.state(t)
        got = exo.case_state(t)
        assert [[x.hex() for x in v] for v in got] == [[x.hex() for x in v] for v in want]
        assert _bits(exo.case_attitude(t)) == _bits(want[0])
