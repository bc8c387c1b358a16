"""Controller-in-the-loop replay, golden logs, what-if, plant replay and live replay."""

from __future__ import annotations

import importlib.util
import json
import math
from dataclasses import replace
from pathlib import Path

import can
import pytest

from controller.enums import Design
from controller.errors import GimbalError
from controller.spec.scenario import load_scenario
from controller.wire import e2e
from controller.wire.freshness import freshness_bytes
from controller.wire.specs import (
    AXIS_FB_THETA,
    CTRL_STATUS,
    OPERATOR_AUTH,
    OPERATOR_SETPOINT,
    SYNC,
    TORQUE_CMD,
    TRUTH_DISTURBANCE,
    UDE_TELEMETRY,
    VEHICLE_RATES,
    data_ids,
    frame_id,
    load_database,
)
from plant_emulator.bench.harness import run_hil
from plant_emulator.cli import main
from plant_emulator.log_io import LogError, read_log, write_log
from plant_emulator.plant.exogenous import ReplayedExogenous, load_exogenous
from plant_emulator.replay import ReplayOptions, replay_controller, split_cycles

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
DESIGNS = ("pd", "fl", "ude")


def _tool():
    spec = importlib.util.spec_from_file_location("regen_golden", ROOT / "tools/regen_golden.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


regen = _tool()


@pytest.fixture(scope="module")
def fresh(tmp_path_factory) -> dict[str, Path]:
    """A fresh 0.5 s lockstep log of each design, made exactly as the golden ones."""
    out = tmp_path_factory.mktemp("fresh")
    return {d: regen.generate(d, out / f"golden_{d}.asc") for d in DESIGNS}


def _cli(capsys, *argv: str) -> tuple[int, str]:
    rc = main(["replay", *argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, out + err


def _with_torque_bit_flipped(src: Path, dst: Path, cycle: int, *, fix_crc: bool = True) -> Path:
    """The log with bit 0 of byte 2 (TorquePhi LSB) of TORQUE_CMD(cycle) flipped."""
    frames, k = [], -1
    for msg in can.LogReader(str(src)):
        if msg.arbitration_id == frame_id(SYNC):
            k += 1
        if msg.arbitration_id == frame_id(TORQUE_CMD) and k == cycle:
            data = bytearray(msg.data)
            data[2] ^= 0x01
            if fix_crc:
                data = bytearray(
                    e2e.protect(bytes(data), data[1] & 0x0F, data_ids(TORQUE_CMD))
                )
            msg.data = data
        frames.append(msg)
    return write_log(dst, frames)


# ----------------------------------------------------------------------- golden logs


def test_golden_logs_are_current(fresh):
    """Regenerating the golden logs changes nothing (else: behaviour changed)."""
    problems = [
        p for d in DESIGNS if (p := regen.difference(regen.golden_path(d), fresh[d])) is not None
    ]
    assert not problems, "\n".join(problems) + "\n" + regen.REGENERATE_HINT


def test_golden_logs_are_small():
    for d in DESIGNS:
        size = regen.golden_path(d).stat().st_size
        assert 50_000 < size < 1_000_000, (d, size)


@pytest.mark.parametrize("design", DESIGNS)
def test_golden_log_replays_identically(design):
    log = read_log(DATA / f"golden_{design}.asc")
    result = replay_controller(log, ReplayOptions(load_scenario("paper")))
    assert result.identical, [d.describe() for d in result.comparison.divergences[:5]]
    assert result.design is Design[design.upper()]
    assert (result.first_k, result.last_k) == (0, 500)
    compared = result.comparison.compared
    assert compared[TORQUE_CMD] == 501
    assert compared[CTRL_STATUS] >= 5
    assert compared[UDE_TELEMETRY] == (50 if design == "ude" else 0)
    assert not result.notes


@pytest.mark.parametrize("design", DESIGNS)
def test_replay_of_a_fresh_lockstep_log_exits_0(fresh, design, capsys):
    rc, out = _cli(capsys, str(fresh[design]))
    assert rc == 0, out
    assert f"design {design.upper()}" in out and f"recorded {design.upper()})" in out
    assert "identical" in out


def test_regen_tool_check_mode(capsys):
    assert regen.main(["--check", "--design", "pd"]) == 0
    assert "up to date" in capsys.readouterr().out


def test_regen_tool_reports_a_stale_log(tmp_path, monkeypatch, capsys):
    stale = tmp_path / "golden_pd.asc"
    lines = regen.golden_path("pd").read_text().splitlines(keepends=True)
    i = next(n for n in range(300, len(lines)) if " Rx " in lines[n])
    lines[i] = lines[i].replace(" Rx ", " Tx ")
    stale.write_text("".join(lines))
    monkeypatch.setattr(regen, "DATA_DIR", tmp_path)
    monkeypatch.setattr(regen, "golden_path", lambda d: tmp_path / f"golden_{d}.asc")
    assert regen.main(["--check", "--design", "pd"]) == 1
    out = capsys.readouterr().out
    assert "golden_pd.asc is stale: 1 line(s) differ" in out and f"line {i + 1}" in out
    assert "tools/regen_golden.py" in out


# ----------------------------------------------------------------------- divergence


def test_flipped_torque_bit_is_reported_with_its_cycle(tmp_path, capsys):
    bad = _with_torque_bit_flipped(DATA / "golden_ude.asc", tmp_path / "flip.asc", 321)
    rc, out = _cli(capsys, str(bad))
    assert rc == 1
    assert "DIVERGED: 1 of" in out
    first = next(line for line in out.splitlines() if line.startswith("first divergence"))
    assert "cycle 321 (t = 0.321 s) TORQUE_CMD.TorquePhi: recorded" in first
    assert "N.m" in first and "[line " in first
    # the same log, comparing only the other messages, is clean
    rc, out = _cli(capsys, str(bad), "--messages", "CTRL_STATUS,UDE_TELEMETRY")
    assert rc == 0, out


def test_flipped_bit_without_crc_fix(tmp_path, capsys):
    bad = _with_torque_bit_flipped(DATA / "golden_pd.asc", tmp_path / "flip.asc", 77, fix_crc=False)
    rc, out = _cli(capsys, str(bad))
    assert rc == 1
    assert "fail their E2E CRC" in out and "cycle 77 " in out


def test_json_report(tmp_path, capsys):
    bad = _with_torque_bit_flipped(DATA / "golden_fl.asc", tmp_path / "flip.asc", 5)
    rc, out = _cli(capsys, str(bad), "--json")
    assert rc == 1
    doc = json.loads(out)
    assert doc["identical"] is False and doc["divergent_frames"] == 1
    first = doc["first_divergence"]
    assert (first["cycle"], first["message"], first["signal"]) == (5, "TORQUE_CMD", "TorquePhi")
    assert abs(first["recorded"] - first["replayed"]) == 2  # one LSB of 2 N.m


def test_unknown_message_option_is_an_error(capsys):
    rc, out = _cli(capsys, str(DATA / "golden_pd.asc"), "--messages", "AXIS_FB_PHI")
    assert rc == 2 and "not sent by the controller" in out


# ----------------------------------------------------------------------- what-if


def test_what_if_another_design(capsys):
    golden = str(DATA / "golden_ude.asc")
    rc, out = _cli(capsys, golden, "--design", "pd", "--what-if")
    assert rc == 0
    assert "design PD (override; recorded UDE)" in out
    assert "what-if:" in out and "TORQUE_CMD.TorquePhi:" in out
    rc, out = _cli(capsys, golden, "--design", "pd")  # without --what-if: a divergence
    assert rc == 1 and "DIVERGED" in out


def test_what_if_other_gains():
    log = read_log(DATA / "golden_ude.asc")
    paper = load_scenario("paper")
    slow = replace(paper, control=replace(paper.control, ude_tau_s=0.02))
    result = replay_controller(log, ReplayOptions(slow))
    summary = result.comparison.summary[(TORQUE_CMD, "TorquePhi")]
    assert not result.identical and summary.differing > 400 and summary.max_abs_diff > 100
    # the recorded design's own gains reproduce the log
    assert replay_controller(log, ReplayOptions(paper)).identical


def test_closed_loop_what_if(capsys):
    rc, out = _cli(
        capsys, str(DATA / "golden_ude.asc"), "--closed-loop", "--design", "fl", "--cycles", "200"
    )
    assert rc == 0
    assert "closed-loop what-if" in out and "design FL" in out and "peak |angle|" in out


def test_closed_loop_with_the_recorded_design_reproduces_the_log():
    """Plant replay + the same controller: nearly the recorded run again (the inputs are
    exact at their 5 / 10 ms sample instants; in between the plant sees the interpolation
    of the quantized samples: ~20 torque LSB for PD)."""
    log = read_log(DATA / "golden_pd.asc")
    from plant_emulator.replay import closed_loop_whatif

    result = closed_loop_whatif(log, ReplayOptions(load_scenario("paper")))
    torque = result.comparison.summary[(TORQUE_CMD, "TorquePhi")]
    assert result.design is Design.PD
    assert torque.frames == 500 and torque.max_abs_diff <= 100  # N.m, of a 27.8 kN peak
    assert result.peak_angle_deg == pytest.approx(result.recorded_peak_angle_deg, abs=1e-3)


# ----------------------------------------------------------------------- segments


def _segment(src: Path, dst: Path, start_cycle: int) -> Path:
    log = read_log(src)
    cycles = split_cycles(log.frames).cycles
    keep = {id(f) for c in cycles[start_cycle:] for f in [c.sync, *c.inputs, *c.outputs]}
    return write_log(dst, [f.msg for f in log.frames if id(f) in keep])


@pytest.mark.parametrize("design", ["pd", "fl"])
def test_segment_of_a_stateless_design_replays_exactly(tmp_path, design):
    seg = _segment(DATA / f"golden_{design}.asc", tmp_path / "seg.asc", 250)
    result = replay_controller(read_log(seg), ReplayOptions(load_scenario("paper")))
    assert result.identical, [d.describe() for d in result.comparison.divergences[:5]]
    assert result.first_k == 250  # absolute, from CTRL_STATUS.CycleCount
    assert any("starts at cycle 250" in n for n in result.notes)
    assert any("armed at cycle 250" in n for n in result.notes)


def test_segment_of_ude_keeps_the_estimator_offset(tmp_path):
    """The UDE's integrator state is not on the bus: documented limit."""
    seg = _segment(DATA / "golden_ude.asc", tmp_path / "seg.asc", 250)
    result = replay_controller(read_log(seg), ReplayOptions(load_scenario("paper")))
    assert not result.identical
    assert result.comparison.first.cycle == 250
    status = result.comparison.summary[(CTRL_STATUS, "AliveCounter")]
    assert status.differing == 0  # counters resynced


def test_interrupted_log_drops_the_unfinished_cycle(tmp_path, capsys):
    """A run stopped mid-cycle: SYNC(k) recorded, TORQUE_CMD(k) not, then shutdown."""
    lines = (DATA / "golden_fl.asc").read_text().splitlines(keepends=True)
    n = next(i for i, s in enumerate(lines) if s.startswith(" 0.200000") and " 80 " in s)
    shutdown = [
        " 0.200000 1  80              Tx   d 1 C9\n",
        " 0.200000 1  100             Tx   d 8 00 09 00 00 00 00 00 00\n",
    ]
    data = list(
        load_database()
        .get_message_by_name("TORQUE_CMD")
        .encode(
            {"CRC": 0, "AliveCounter": 201 % 16, "TorquePhi": 0, "TorquePsi": 0, "TorqueTheta": 0,
             "StopReqPhi": 0, "StopReqPsi": 0, "StopReqTheta": 0, "StopImmediate": 0}
        )
    )
    fresh = freshness_bytes(201, 4)  # v2: the CRC covers the unsent cycle bits
    data = e2e.protect(bytes(data), 201 % 16, data_ids(TORQUE_CMD), fresh)
    shutdown[1] = f" 0.200000 1  100             Tx   d 8 {data.hex(' ').upper()}\n"
    path = tmp_path / "int.asc"
    path.write_text("".join(lines[: n + 3] + shutdown + ["End TriggerBlock\n"]))
    rc, out = _cli(capsys, str(path))
    assert rc == 0, out
    assert "cycle 200 is incomplete" in out


# ----------------------------------------------------------------------- plant replay


def test_plant_replay_from_a_log_resends_the_recorded_inputs():
    paper = load_scenario("paper")
    log = read_log(DATA / "golden_ude.asc")
    exo = ReplayedExogenous.from_log(log, period_s=paper.sample_period_s)
    assert exo.disturbance.mode == "acceleration"
    result = run_hil(paper, Design.UDE, cycles=500, exo=exo)
    ids = {frame_id(VEHICLE_RATES), frame_id(TRUTH_DISTURBANCE)}

    def pick(frames):
        return [bytes(m.data) for m in frames if m.arbitration_id in ids]

    assert pick(result.frames) == pick(log.messages())
    fb = frame_id(AXIS_FB_THETA)
    a = [m.data for m in log.messages() if m.arbitration_id == fb]
    b = [m.data for m in result.frames if m.arbitration_id == fb]
    assert len(a) == len(b) == 500


def test_plant_replay_from_csv(tmp_path):
    path = tmp_path / "field.csv"
    rows = ["t_s,p_rad_s,q_rad_s,r_rad_s,d_phi_rad_s2,d_psi_rad_s2,d_theta_rad_s2,extra"]
    for i in range(201):
        t = i * 0.005
        rows.append(
            f"{t:.3f},{0.1 * math.sin(2 * math.pi * t):.9f},0,-0.05,"
            f"{2 * math.sin(2 * math.pi * t):.9f},0,1.5,x"
        )
    path.write_text("\n".join(rows) + "\n")
    exo = load_exogenous(path)
    assert exo.vehicle_rate_rad_s(0.25) == pytest.approx((0.1, 0.0, -0.05), abs=1e-9)
    mid = exo.disturbance_rad_s2(0.0025)  # half-way between two samples: linear
    assert mid[0] == pytest.approx(
        0.5 * (exo.disturbance_rad_s2(0.0)[0] + exo.disturbance_rad_s2(0.005)[0])
    )
    assert exo.vehicle_accel_rad_s2(0.0)[0] == pytest.approx(0.2 * math.pi, rel=1e-3)
    assert exo.disturbance_rad_s2(5.0) == exo.disturbance_rad_s2(1.0)  # holds after the end
    assert exo.vehicle_accel_rad_s2(5.0) == (0.0, 0.0, 0.0)
    scenario = replace(load_scenario("paper"), duration_s=0.2)
    result = run_hil(scenario, Design.FL, exo=exo)
    assert result.final_state.name == "ACTIVE"


@pytest.mark.parametrize(
    "text, match",
    [
        ("t_s,p_rad_s\n0,0\n", "missing column"),
        (
            "t_s,p_rad_s,q_rad_s,r_rad_s,d_phi_rad_s2,d_psi_rad_s2,d_theta_rad_s2\n"
            "0,0,0,0,0,0,0\n0.1,0,zero,0,0,0,0\n",
            r":3: expected 7 numbers",
        ),
        (
            "t_s,p_rad_s,q_rad_s,r_rad_s,d_phi_rad_s2,d_psi_rad_s2,d_theta_rad_s2\n"
            "0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n",
            r":3: t_s 0.0 does not increase",
        ),
        ("t_s,p_rad_s,q_rad_s,r_rad_s,d_phi_rad_s2,d_psi_rad_s2,d_theta_rad_s2\n", "no samples"),
        ("", "empty file"),
    ],
)
def test_bad_exogenous_csv(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(LogError, match=match):
        load_exogenous(path)


def test_exogenous_from_a_log_without_inputs(tmp_path):
    msgs = [
        m
        for m in can.LogReader(str(DATA / "golden_pd.asc"))
        if m.arbitration_id in (frame_id(SYNC), frame_id(TORQUE_CMD))
    ]
    path = write_log(tmp_path / "x.asc", msgs)
    with pytest.raises(GimbalError, match="no VEHICLE_RATES or TRUTH_DISTURBANCE"):
        load_exogenous(path)


# ----------------------------------------------------------------------- live replay


@pytest.mark.wallclock
def test_live_replay_filtered_by_sender(capsys):
    channel = "test-live-replay"
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        rc = main(
            [
                "replay",
                str(DATA / "golden_ude.asc"),
                "--live",
                "-i",
                "virtual",
                "-c",
                channel,
                "--senders",
                "IMU,OPER",
                "--ignore-timestamps",
            ]
        )
        out = capsys.readouterr().out
        got = []
        while (msg := rx.recv(timeout=0.0)) is not None:
            got.append(msg)
    finally:
        rx.shutdown()
    assert rc == 0, out
    ids = {m.arbitration_id for m in got}
    assert ids == {
        frame_id(VEHICLE_RATES),
        frame_id(OPERATOR_SETPOINT),
        frame_id(OPERATOR_AUTH),
    }
    assert f"sent {len(got)} of" in out


@pytest.mark.wallclock
def test_live_replay_keeps_the_recorded_timing(tmp_path):
    from plant_emulator.replay import play_live

    msgs = [m for m in can.LogReader(str(DATA / "golden_pd.asc")) if m.timestamp <= 0.05]
    channel = "test-live-timing"
    tx = can.Bus(interface="virtual", channel=channel)
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        import time

        t0 = time.perf_counter()
        assert play_live(msgs, tx) == len(msgs)
        elapsed = time.perf_counter() - t0
        got = 0
        while rx.recv(timeout=0.0) is not None:
            got += 1
    finally:
        tx.shutdown()
        rx.shutdown()
    assert got == len(msgs)
    assert 0.045 <= elapsed < 0.5
