"""Fault injection (plant_emulator.faults): specs validated like a scenario, each kind's
effect on the frames, determinism (the same seed gives the same frames, bit for bit),
the same plan through the proxy and at the emulator, and the command lines."""

from __future__ import annotations

import json
import math
from functools import cache

import can
import pytest

from controller.enums import Axis, Design, DriveState, LifecycleState
from controller.errors import ConfigError
from controller.laws.model import ZERO3
from controller.spec.scenario import load_scenario, scenario_from_dict
from controller.wire.codec import Decoder, Rejection, make_frame
from controller.wire.samples import (
    AxisFeedback,
    ControllerFault,
    ControllerStatus,
    DriveStatus,
    Sync,
    TorqueCommand,
    VehicleRates,
)
from controller.wire.specs import frame_id
from plant_emulator.bench.harness import run_hil
from plant_emulator.faults import (
    KINDS,
    FaultInjector,
    FaultPlan,
    fault_from_dict,
    parse_fault_arg,
    plan_from_table,
)
from plant_emulator.faults.campaign import BUS_KINDS, random_fault
from plant_emulator.faults.frames import uniform
from plant_emulator.faults.proxy import FaultProxy
from plant_emulator.faults.spec import FaultSpec

CYCLES = 320
T = 0.001
PSI_ID = frame_id("AXIS_FB_PSI")


def plan(*args: str, seed: int = 1) -> FaultPlan:
    return FaultPlan(seed, tuple(parse_fault_arg(a) for a in args))


@cache
def _run(args: tuple[str, ...], seed: int = 1):
    return run_hil(load_scenario("paper"), Design.UDE, cycles=CYCLES, faults=plan(*args, seed=seed))


def clean():
    return _run(())


def wire(run):
    return [(m.timestamp, m.arbitration_id, m.is_rx, bytes(m.data)) for m in run.frames]


def received(run, cls, window=(0.0, math.inf)):
    """Samples of class `cls` the controller received in [t0, t1) of its clock."""
    dec = Decoder()
    out = []
    for m in run.frames:
        r = dec.decode(m)
        if (
            m.is_rx
            and not isinstance(r, Rejection)
            and isinstance(r.sample, cls)
            and window[0] <= m.timestamp < window[1]
        ):
            out.append(r.sample)
    return out


def count_id(run, ident, rx=True):
    return sum(1 for m in run.frames if m.arbitration_id == ident and m.is_rx == rx)


# --------------------------------------------------------------------------- specs


def test_every_kind_parses_from_a_table_and_a_command_line():
    rows = {
        "drop": "target=AXIS_FB_PSI,count=3",
        "delay": "target=AXIS_FB,delay_s=0.002",
        "duplicate": "target=TORQUE_CMD,copies=2,rate=0.5",
        "reorder": "target=*",
        "corrupt": "target=SYNC,byte=0,xor=1",
        "replay": "target=AXIS_FB_THETA,age_frames=256",
        "stale": "target=VEHICLE_RATES",
        "stuck_encoder": "target=psi",
        "jump_encoder": "target=phi,offset_rad=0.5",
        "out_of_range": "target=AXIS_FB_PSI,signal=Angle",
        "forge": "target=TORQUE_CMD,signal=TorquePsi,value=1000",
        "babble": "frame_id=0x7FF,rate_hz=2000,dlc=3",
        "send_error": "target=TORQUE_CMD,rate=0.25",
        "imu_stop": "",
        "sensor_lost": "target=platform_gyro",
        "sensor_stuck": "target=case_imu,rate_rad_s=0.01",
        "sensor_saturated": "target=platform_gyro,component=2",
        "sensor_noisy": "target=platform_gyro,factor=10",
        "sensor_bias": "target=platform_gyro,rate_rad_s=1e-4",
        "drive_disable": "target=theta",
        "encoder_fail": "target=psi",
        "brake_fail": "target=phi",
        "power_loss": "target=theta",
        "encoder_frozen": "target=psi",
        "kill_controller": "",
        "kill_emulator": "",
    }
    assert set(rows) == set(KINDS)
    for kind, extra in rows.items():
        timing = "start_s=1.5" if KINDS[kind].layer == "process" else "start_s=1.5,duration_s=0.25"
        spec = parse_fault_arg(",".join(p for p in (kind, timing, extra) if p))
        assert spec.kind == kind and spec.start_s == 1.5
        table = {"kind": kind, "start_s": 1.5}
        if KINDS[kind].layer != "process":
            table["duration_s"] = 0.25
        for pair in filter(None, extra.split(",")):
            key, value = pair.split("=")
            table[key] = json.loads(value) if value[0].isdigit() and "x" not in value else value
        table = {
            k: (int(v, 16) if isinstance(v, str) and v.startswith("0x") else v)
            for k, v in table.items()
        }
        assert fault_from_dict(table) == spec, kind
    assert parse_fault_arg(
        "out_of_range,target=AXIS_FB_PSI,signal=Angle,start_s=0,duration_s=1"
    ).value == pytest.approx(3.141594 + 1.5e-6)
    assert parse_fault_arg("kill_emulator,start_s=2").duration_s == math.inf


@pytest.mark.parametrize(
    ("arg", "message"),
    [
        ("nope,start_s=0,duration_s=1", "unknown fault kind 'nope'"),
        ("drop,target=AXIS_FB_PSI,start_s=0", "missing key --fault drop.duration_s"),
        ("drop,target=AXIS_FB_PSI,start_s=0,duration_s=1,cout=3", "--fault drop.cout"),
        ("drop,target=AXIS_FB_PSX,start_s=0,duration_s=1", "unknown message 'AXIS_FB_PSX'"),
        ("drop,target=*,start_s=nan,duration_s=1", "start_s must be finite"),
        ("drop,target=*,start_s=0,duration_s=inf", "duration_s must be finite"),
        ("drop,target=*,start_s=0,duration_s=0", "duration_s must be > 0"),
        ("drop,target=*,start_s=0,duration_s=1,count=2,rate=0.5", "count or rate, not both"),
        ("drop,target=*,start_s=0,duration_s=1,rate=1.5", "rate must be in (0, 1], got 1.5"),
        ("delay,target=*,start_s=0,duration_s=1", "delay_s"),
        ("stuck_encoder,target=AXIS_FB_PSI,start_s=0,duration_s=1", "must be one of"),
        (
            "out_of_range,target=AXIS_FB_PSI,signal=Angle,value=1,start_s=0,duration_s=1",
            "must be outside",
        ),
        ("out_of_range,target=AXIS_FB,signal=Angle,start_s=0,duration_s=1", "one target message"),
        (
            "out_of_range,target=SYNC,signal=SyncCounter,start_s=0,duration_s=1",
            "no raw value outside",
        ),
        (
            "forge,target=TORQUE_CMD,signal=TorquePsi,value=1e6,start_s=0,duration_s=1",
            "must be in [-65534, 65534]",
        ),
        ("kill_emulator,start_s=1,duration_s=1", "--fault kill_emulator.duration_s"),
        ("imu_stop,target=SYNC,start_s=1,duration_s=1", "--fault imu_stop.target"),
        ("drop,target", "expected key=value"),
        ("sensor_bias,target=platform_gyro,start_s=0,duration_s=1,rate_rad_s=0",
         "--fault sensor_bias.rate_rad_s must be non-zero"),
    ],
)
def test_bad_fault_specs_name_the_key(arg, message):
    with pytest.raises(ConfigError) as err:
        parse_fault_arg(arg)
    assert message in str(err.value)


def test_scenario_faults_table_is_kept_raw_and_parsed_strictly(repo_root):
    import tomllib

    paper = tomllib.loads((repo_root / "scenarios" / "paper.toml").read_text())
    paper["faults"] = {
        "seed": 9,
        "fault": [
            {
                "kind": "drop",
                "target": "AXIS_FB_PSI",
                "start_s": 2.0,
                "duration_s": 0.5,
                "count": 3,
            },
            {"kind": "kill_controller", "start_s": 5.0},
        ],
    }
    scenario = scenario_from_dict(paper)
    got = plan_from_table(scenario.faults)
    assert got.seed == 9 and [f.kind for f in got.faults] == ["drop", "kill_controller"]
    assert got.faults[0].target_ids == frozenset({PSI_ID}) and got.faults[0].count == 3
    assert got.kill_time_s("kill_controller") == 5.0
    paper["faults"]["fault"][1]["duration_s"] = 1.0
    with pytest.raises(ConfigError, match=r"faults\.fault\[1\]\.duration_s"):
        plan_from_table(scenario_from_dict(paper).faults)
    paper["faults"] = {"seed": 1, "faults": []}
    with pytest.raises(ConfigError, match=r"faults\.faults"):
        plan_from_table(scenario_from_dict(paper).faults)
    assert plan_from_table(load_scenario("paper").faults) == FaultPlan()


def test_random_draws_are_pure_and_uniform():
    draws = [uniform(7, 0, 0x111, n) for n in range(20_000)]
    assert draws == [uniform(7, 0, 0x111, n) for n in range(20_000)]
    assert draws != [uniform(8, 0, 0x111, n) for n in range(20_000)]
    assert 0.49 < sum(draws) / len(draws) < 0.51 and 0.0 <= min(draws) and max(draws) < 1.0


def test_campaign_draws_valid_faults_of_every_kind_reproducibly():
    drawn = [random_fault(5, n, 1.0, 0.5) for n in range(400)]
    assert drawn == [random_fault(5, n, 1.0, 0.5) for n in range(400)]
    assert {f.kind for f in drawn} == set(BUS_KINDS)
    assert all(isinstance(f, FaultSpec) for f in drawn)
    sensor = [random_fault(5, n, 1.0, 0.5, tuple(set(KINDS) - set(BUS_KINDS)))
              for n in range(40)]
    assert {f.kind for f in sensor} == set(KINDS) - set(BUS_KINDS)
    assert {f.target for f in sensor} == {"platform_gyro", "case_imu"}


# --------------------------------------------------------------------------- injector


def _axis_fb(k: int, counter: int, angle: float = 0.1) -> can.Message:
    sample = AxisFeedback(Axis.PSI, angle, 0.0, k % 256, True, True, False)
    msg = make_frame(sample, counter).message
    msg.timestamp = k * T
    return msg


def _sync(k: int) -> can.Message:
    return make_frame(Sync(k % 256), 0).message


def _stream(injector: FaultInjector, cycles: int, route="tx"):
    """Per cycle: SYNC observed, then one AXIS_FB_PSI through the injector; everything
    that comes out, in order, with the cycle it came out in."""
    out = []
    for k in range(cycles):
        injector.observe(_sync(k))
        out += [(k, m) for _, m in injector.due()]
        out += [(k, m) for m in injector.process(_axis_fb(k, k % 16, 0.001 * k), route, True)]
    return out


def test_injector_time_is_the_sync_time_in_lockstep():
    inj = FaultInjector(plan("drop,target=AXIS_FB_PSI,start_s=0.005,duration_s=0.003"), T)
    got = _stream(inj, 12)
    assert [k for k, _ in got] == [0, 1, 2, 3, 4, 8, 9, 10, 11]
    assert inj.counts() == {"0:drop:AXIS_FB_PSI": 3}


def test_injector_delay_reorder_replay_stale():
    inj = FaultInjector(
        plan("delay,target=AXIS_FB_PSI,start_s=0.003,duration_s=0.002,delay_s=0.0025"), T
    )
    got = _stream(inj, 8)
    # frames 3 and 4 come out at 5.5 and 6.5 ms: in cycles 6 and 7, before that cycle's own
    assert [(k, round(m.timestamp / T)) for k, m in got] == [
        (0, 0),
        (1, 1),
        (2, 2),
        (5, 5),
        (6, 3),
        (6, 6),
        (7, 4),
        (7, 7),
    ]
    inj = FaultInjector(plan("reorder,target=AXIS_FB_PSI,start_s=0.002,duration_s=0.003"), T)
    got = _stream(inj, 7)
    assert [round(m.timestamp / T) for _, m in got] == [0, 1, 3, 2, 4, 5, 6]
    inj = FaultInjector(plan("replay,target=AXIS_FB_PSI,start_s=0.3,duration_s=0.002"), T)
    got = _stream(inj, 303)
    assert [round(m.timestamp / T) for _, m in got[298:]] == [298, 299, 300 - 256, 301 - 256, 302]
    inj = FaultInjector(plan("stale,target=AXIS_FB_PSI,start_s=0.003,duration_s=0.003"), T)
    got = _stream(inj, 8)
    assert [round(m.timestamp / T) for _, m in got] == [0, 1, 2, 2, 2, 2, 6, 7]


def test_injector_stuck_encoder_keeps_the_counters_fresh_and_the_crc_valid():
    inj = FaultInjector(plan("stuck_encoder,target=psi,start_s=0.003,duration_s=0.004"), T)
    dec = Decoder(follow_bus=False)
    samples = []
    for k, m in _stream(inj, 9):
        dec.cycle = k
        samples.append(dec.decode(m))
    assert all(not isinstance(s, Rejection) and s.counter_gap == 0 for s in samples)
    angles = [round(s.sample.angle_rad, 5) for s in samples]  # 1.5e-6 rad LSB
    assert angles == [0.0, 0.001, 0.002, 0.002, 0.002, 0.002, 0.002, 0.007, 0.008]
    assert [s.sample.cycle for s in samples] == list(range(9))


def test_injector_send_error_raises_enobufs_only_on_send():
    inj = FaultInjector(plan("send_error,target=AXIS_FB_PSI,start_s=0,duration_s=1"), T)
    with pytest.raises(can.CanOperationError) as err:
        inj.process(_axis_fb(0, 0), "tx", can_fail=True)
    assert err.value.error_code == 105 and "No buffer space" in str(err.value)
    assert len(inj.process(_axis_fb(1, 1), "rx", can_fail=False)) == 1


def test_injector_babble_rate_and_determinism():
    def babble(seed):
        inj = FaultInjector(
            plan("babble,frame_id=0x123,rate_hz=3000,start_s=0.002,duration_s=0.004", seed=seed), T
        )
        out = []
        for k in range(10):
            inj.observe(_sync(k))
            out += [(k, bytes(m.data)) for r, m in inj.due() if r is None]
        return out

    got = babble(1)
    # at 2, 2.33, 2.67, ... 5.67 ms (12 in the 4 ms window), each out at the next cycle
    assert [k for k, _ in got] == [2, 3, 3, 3, 4, 4, 4, 5, 5, 5, 6, 6]
    assert got == babble(1) and got != babble(2)


# --------------------------------------------------------------------------- in a HIL run

KIND_CASES = {
    "drop_count": "drop,target=AXIS_FB_PSI,start_s=0.1,duration_s=0.1,count=3",
    "drop_rate": "drop,target=AXIS_FB_THETA,start_s=0.1,duration_s=0.1,rate=0.3",
    "delay": "delay,target=AXIS_FB_PHI,start_s=0.1,duration_s=0.0005,delay_s=0.0025",
    "duplicate": "duplicate,target=AXIS_FB_PSI,start_s=0.1,duration_s=0.01",
    "reorder": "reorder,target=AXIS_FB,start_s=0.1,duration_s=0.0005",
    "corrupt": "corrupt,target=AXIS_FB_PHI,start_s=0.1,duration_s=0.01,rate=0.5",
    "replay": "replay,target=AXIS_FB_PSI,start_s=0.28,duration_s=0.01",
    "stale": "stale,target=AXIS_FB_THETA,start_s=0.1,duration_s=0.01",
    "stuck_encoder": "stuck_encoder,target=psi,start_s=0.1,duration_s=0.1",
    "jump_encoder": "jump_encoder,target=theta,start_s=0.1,duration_s=0.0005,offset_rad=0.5",
    "out_of_range": "out_of_range,target=AXIS_FB_PHI,signal=Angle,start_s=0.1,duration_s=0.005",
    "forge": "forge,target=TORQUE_CMD,signal=TorquePsi,value=1000,start_s=0.1,duration_s=0.0005",
    "babble": "babble,frame_id=0x7FF,rate_hz=5000,start_s=0.1,duration_s=0.01",
    "send_error": "send_error,target=TORQUE_CMD,start_s=0.1,duration_s=0.003",
    "send_error_emu": "send_error,target=AXIS_FB_PSI,start_s=0.1,duration_s=0.02,rate=0.5",
    "imu_stop": "imu_stop,start_s=0.1,duration_s=0.1",
    "drive_disable": "drive_disable,target=psi,start_s=0.1,duration_s=0.05",
    "encoder_fail": "encoder_fail,target=phi,start_s=0.1,duration_s=0.05",
    "kill_controller": "kill_controller,start_s=0.2",
    "kill_emulator": "kill_emulator,start_s=0.2",
}


@pytest.mark.parametrize("case", sorted(KIND_CASES))
def test_each_kind_is_deterministic(case):
    """Two runs of the same plan and seed: the same frames, bit for bit and time stamp."""
    first = _run((KIND_CASES[case],))
    again = run_hil(
        load_scenario("paper"), Design.UDE, cycles=CYCLES, faults=plan(KIND_CASES[case])
    )
    assert wire(first) == wire(again)
    assert wire(first) != wire(clean())
    assert first.faults == again.faults
    assert sum(first.faults.values()) > 0 or case.startswith("kill")


@pytest.mark.parametrize("case", ["drop_rate", "corrupt", "send_error_emu", "babble"])
def test_random_kinds_follow_the_seed(case):
    assert wire(_run((KIND_CASES[case],), seed=1)) != wire(_run((KIND_CASES[case],), seed=2))


def _rejected(run, key):
    return run.controller.rejected.get(key, 0)


def test_drop_delay_duplicate_reorder_corrupt_effects():
    c = clean()
    run = _run((KIND_CASES["drop_count"],))
    assert count_id(c, PSI_ID) - count_id(run, PSI_ID) == 3
    assert run.controller.input_misses == 3 and run.final_state is LifecycleState.ACTIVE
    run = _run((KIND_CASES["drop_rate"],))
    dropped = run.faults["0:drop:AXIS_FB_THETA"]
    assert 15 <= dropped <= 45
    assert (
        count_id(c, frame_id("AXIS_FB_THETA")) - count_id(run, frame_id("AXIS_FB_THETA")) == dropped
    )
    run = _run((KIND_CASES["delay"],))
    assert run.controller.stale_feedback == 1 and run.controller.input_misses == 1
    run = _run((KIND_CASES["duplicate"],))
    assert _rejected(run, "AXIS_FB_PSI:COUNTER_REPEATED") == 10
    run = _run((KIND_CASES["reorder"],))
    fb = received(run, AxisFeedback, (0.1, 0.1005))
    assert [f.axis for f in fb] == [Axis.PSI, Axis.PHI]  # THETA held past the cycle
    run = _run((KIND_CASES["corrupt"],))
    assert _rejected(run, "AXIS_FB_PHI:CRC") == run.faults["0:corrupt:AXIS_FB_PHI"] > 0


def test_replay_by_256_frames_reproduces_old_frames_bit_for_bit():
    c, run = clean(), _run((KIND_CASES["replay"],))

    def psi(r):
        return [bytes(m.data) for m in r.frames if m.arbitration_id == PSI_ID and m.is_rx]

    assert psi(run)[280:290] == psi(c)[24:34]
    assert psi(run)[:280] == psi(c)[:280]
    # DBC v1 took them as fresh (the 8-bit SyncCounter and the 4-bit alive counter both
    # wrap) and the loop acted on 256-cycle-old angles; v2's CRC covers the cycle's unsent
    # bits: all ten are rejected, held like missing samples, and the loop goes on
    assert run.controller.rejected == {"AXIS_FB_PSI:CRC": 10}
    # the third CRC failure (crc_failure_limit) latches FEEDBACK_TIMEOUT on psi in 282, one
    # cycle before the hold of max_hold_cycles would run out (the reaction table's one-axis
    # row): psi's drive stops (StopReqPsi, no torque asked of it), phi and theta hold for
    # the controlled stop (0.5 s, past this run's end), so FAULT is not entered yet
    assert run.controller.held_cycles == 2 and run.controller.fault_cycles == []
    assert run.final_state is LifecycleState.ACTIVE
    assert run.fault_bits == ControllerFault.FEEDBACK_TIMEOUT
    stops = [t for t in _torque_commands(run) if 282 <= t.cycle < CYCLES]
    assert len(stops) == CYCLES - 282
    assert all(t.stop_request == (False, True, False) and t.torque_nm[1] == 0.0
               and t.torque_nm[0] != 0.0 for t in stops)


def _torque_commands(run) -> list[TorqueCommand]:
    """The TORQUE_CMD the controller sent, decoded (a Decoder that follows the SYNCs)."""
    dec = Decoder()
    out = []
    for m in run.frames:
        r = dec.decode(m)
        if not m.is_rx and not isinstance(r, Rejection) and isinstance(r.sample, TorqueCommand):
            out.append(r.sample)
    return out


def test_stale_stuck_jump_out_of_range_effects():
    run = _run((KIND_CASES["stale"],))
    assert _rejected(run, "AXIS_FB_THETA:COUNTER_REPEATED") == 10
    run = _run((KIND_CASES["stuck_encoder"],))
    psi = [f for f in received(run, AxisFeedback, (0.1, 0.2)) if f.axis is Axis.PSI]
    assert len(psi) == 100 and len({(f.angle_rad, f.rate_rad_s) for f in psi}) == 1
    assert [f.cycle for f in psi] == list(range(100, 200))
    assert run.controller.rejected == {}  # fresh counters, valid CRCs
    c, run = clean(), _run((KIND_CASES["jump_encoder"],))

    def theta(r):
        return [
            f.angle_rad for f in received(r, AxisFeedback, (0.1, 0.1005)) if f.axis is Axis.THETA
        ]

    assert theta(run)[0] - theta(c)[0] == pytest.approx(0.5, abs=2e-6)
    run = _run((KIND_CASES["out_of_range"],))
    assert _rejected(run, "AXIS_FB_PHI:RANGE") == 5


def test_forge_babble_send_error_imu_stop_effects():
    run = _run((KIND_CASES["forge"],))
    assert all(d["fault_bits"] == 0x40 and d["state"] == "FAULT" for d in run.drives.values())
    assert run.emulator.double_commands == 1
    run = _run((KIND_CASES["babble"],))
    assert run.controller.unknown_frames == 50  # 5 kHz for 10 ms
    run = _run((KIND_CASES["send_error"],))
    assert run.controller.send_errors == 3 and run.emulator.missing_commands == 3
    assert all(d["state"] == "ENABLED" for d in run.drives.values())  # within the watchdog
    run = _run((KIND_CASES["send_error_emu"],))
    assert run.emulator.send_errors == run.faults["0:send_error:AXIS_FB_PSI"] >= 1
    run = _run((KIND_CASES["imu_stop"],))
    assert received(run, VehicleRates, (0.1, 0.2)) == []
    assert len(received(clean(), VehicleRates, (0.1, 0.2))) == 20


def test_node_faults_act_on_the_drive_model():
    run = _run((KIND_CASES["drive_disable"],))
    psi = [f for f in received(run, AxisFeedback, (0.1, 0.15)) if f.axis is Axis.PSI]
    assert len(psi) == 50 and not any(f.drive_enabled for f in psi)
    states = [s.state for s in received(run, DriveStatus, (0.1, 0.15)) if s.axis is Axis.PSI]
    assert states[0] is DriveState.DISABLED
    run = _run((KIND_CASES["encoder_fail"],))
    phi = [f for f in received(run, AxisFeedback, (0.1, 0.15)) if f.axis is Axis.PHI]
    assert not any(f.encoder_valid for f in phi)
    assert run.drives["phi"] == {"state": "FAULT", "fault_bits": 0x08}
    # DRIVE_FAULT on phi: psi and theta hold through the controlled stop (longer than
    # the run), phi's drive is stopped
    assert run.final_state is LifecycleState.ACTIVE
    assert run.fault_bits == ControllerFault.DRIVE_FAULT
    assert _torque_commands(run)[-1].stop_request == (True, False, False)


def test_killed_processes():
    run = _run((KIND_CASES["kill_controller"],))
    assert run.controller.cycles == 200
    assert all(d == {"state": "FAULT", "fault_bits": 0x01} for d in run.drives.values())
    assert run.emulator.watchdog_trips == 3
    sent = [m for m in run.frames if not m.is_rx and m.arbitration_id == frame_id("TORQUE_CMD")]
    assert len(sent) == 200  # no shutdown cycle: the process died
    run = _run((KIND_CASES["kill_emulator"],))
    assert run.emulator.syncs == 200  # nothing answered from 0.2 s on
    assert run.final_state is LifecycleState.FAULT and run.controller.fault_cycles == [203]
    dec = Decoder()  # follows SYNC through the log: the CRC covers the cycle
    torques = [
        r.sample
        for r in map(dec.decode, run.frames)
        if getattr(r, "sample", None).__class__.__name__ == "TorqueCommand"
    ]
    assert torques[-1].torque_nm == ZERO3


# --------------------------------------------------------------------------- proxy


def _proxied_run(faults: FaultPlan, cycles=CYCLES):
    """run_hil's wiring, with the emulator on another channel behind a FaultProxy."""
    from controller.laws.design import make_law
    from controller.node.clock import LockstepClock
    from controller.node.loop_config import LoopConfig
    from controller.node.operator import OperatorGate
    from controller.node.runtime import ControllerNode
    from controller.node.supervision_config import SupervisionConfig
    from plant_emulator.bench.harness import MemoryRecorder
    from plant_emulator.bench.operator import BenchOperator, bench_key
    from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

    sc = load_scenario("paper")
    a_name, b_name = f"proxy-a-{id(faults)}", f"proxy-b-{id(faults)}"
    ctrl = can.Bus(interface="virtual", channel=a_name, preserve_timestamps=True)
    op = can.Bus(interface="virtual", channel=a_name, preserve_timestamps=True)
    pa = can.Bus(interface="virtual", channel=a_name, preserve_timestamps=True)
    pb = can.Bus(interface="virtual", channel=b_name, preserve_timestamps=True)
    eb = can.Bus(interface="virtual", channel=b_name, preserve_timestamps=True)
    emu = EmulatorNode(eb, sc, EmulatorConfig(torque_limit_nm=sc.control.torque_limit_nm))
    proxy = FaultProxy(pa, pb, FaultInjector(faults, T, realize_node_faults=True))

    def peer():
        moved = proxy.pump()
        answered = emu.poll()
        return proxy.pump() or answered or moved

    rec = MemoryRecorder()
    laws = {d: make_law(d, sc.nominal, sc.control) for d in Design}
    operator = BenchOperator(op, Design.UDE, LoopConfig().period_s)  # as run_hil's
    node = ControllerNode(
        ctrl,
        laws,
        Design.UDE,
        LoopConfig(),
        LockstepClock(),
        recorder=rec,
        peer_poll=peer,
        supervision=SupervisionConfig.bench(sc.control.torque_limit_nm, sc.nominal),
        operator=OperatorGate(bench_key()),
        on_cycle=operator.on_cycle,
    )
    operator.arm()
    try:
        node.run(cycles)
        node.shutdown()
        peer()
    finally:
        for b in (ctrl, op, pa, pb, eb):
            b.shutdown()
    return rec.frames, emu, proxy


@pytest.mark.parametrize(
    "case", ["drop_rate", "corrupt", "replay", "stuck_encoder", "duplicate", "delay", "forge"]
)
def test_proxy_gives_the_frames_of_the_emulators_own_injection(case):
    """The same plan through a proxy between the controller's and the drives' channels,
    or inside the emulator: the controller sees the same frames, bit for bit."""
    frames, _, proxy = _proxied_run(plan(KIND_CASES[case]))
    direct = _run((KIND_CASES[case],))
    key = [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in frames]
    assert key == [(m.timestamp, m.arbitration_id, bytes(m.data)) for m in direct.frames]
    assert proxy.injector.counts() == direct.faults


def test_proxy_shows_a_disabled_drive_on_the_frames_and_cuts_its_torque():
    frames, emu, _ = _proxied_run(
        plan("drive_disable,target=theta,start_s=0.1,duration_s=0.05"), cycles=200
    )
    dec = Decoder()  # over every frame in order: it follows SYNC for the CRC freshness
    decoded = [(m, dec.decode(m)) for m in frames]
    theta = [
        r
        for m, r in decoded
        if m.arbitration_id == frame_id("AXIS_FB_THETA") and 0.1 <= m.timestamp < 0.15
    ]
    assert all(not isinstance(r, Rejection) and not r.sample.drive_enabled for r in theta)
    assert len(theta) == 50
    assert emu.stats.rejected == 0  # the drive got valid commands, with theta's torque zero


def test_proxy_shows_a_frozen_load_encoder_on_its_axis_fb_alone():
    """encoder_frozen through a proxy (a node fault: TORQUE_CMD and the axis' DRIVE_STATUS
    match it too): AXIS_FB_THETA keeps one angle with rate 0 while it acts, the command
    and status frames pass as they are (the drive still applies its torque), and nothing
    in the proxy fails (in this in-process wiring an exception there is the controller's
    INTERNAL_ERROR; `gimbal-hil proxy` would die of it)."""
    frames, emu, _ = _proxied_run(
        plan("encoder_frozen,target=theta,start_s=0.1,duration_s=0.05"), cycles=200
    )
    dec = Decoder()  # over every frame in order: it follows SYNC for the CRC freshness
    decoded = [(m, dec.decode(m)) for m in frames]
    theta = [r.sample for m, r in decoded
             if m.arbitration_id == frame_id("AXIS_FB_THETA") and 0.1 <= m.timestamp < 0.15]
    assert len(theta) == 50
    assert len({s.angle_rad for s in theta}) == 1 and {s.rate_rad_s for s in theta} == {0.0}
    status = [r.sample for _, r in decoded if r.sample.__class__ is ControllerStatus]
    assert status  # (the frozen sample itself may be found implausible: that is the point)
    assert not any(s.fault_bits & ControllerFault.INTERNAL_ERROR for s in status)
    assert emu.stats.rejected == 0  # the commands reached the drives unchanged and valid


def test_proxy_drops_echoes_of_its_own_frames():
    a = can.Bus(interface="virtual", channel="proxy-echo-a", receive_own_messages=True)
    b = can.Bus(interface="virtual", channel="proxy-echo-b", receive_own_messages=True)
    node_a = can.Bus(interface="virtual", channel="proxy-echo-a")
    node_b = can.Bus(interface="virtual", channel="proxy-echo-b")
    proxy = FaultProxy(a, b, FaultInjector(FaultPlan(), T))
    try:
        node_a.send(_sync(1))
        for _ in range(3):
            proxy.pump()
        assert node_b.recv(timeout=0.0) is not None and node_b.recv(timeout=0.0) is None
        assert node_a.recv(timeout=0.0) is None  # nothing came back to A
        assert proxy.stats.echoes == 1 and proxy.stats.sent_b == 1
    finally:
        for bus in (a, b, node_a, node_b):
            bus.shutdown()


# --------------------------------------------------------------------------- command lines


def test_gimbal_hil_run_with_faults_reports_them(capsys):
    from plant_emulator.cli import main

    rc = main(
        [
            "run",
            "--duration",
            "0.3",
            "--json",
            "--fault",
            "drop,target=AXIS_FB_PSI,start_s=0.1,duration_s=0.1,count=2",
            "--fault",
            "kill_controller,start_s=0.25",
            "--fault-seed",
            "3",
        ]
    )
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["faults"] == {"0:drop:AXIS_FB_PSI": 2}
    assert rep["drives"]["psi"] == {"state": "FAULT", "fault_bits": 1}
    assert rep["cycles"] == 250


def test_gimbal_hil_run_rejects_a_bad_fault(capsys):
    from plant_emulator.cli import main

    assert main(["run", "--duration", "0.1", "--fault", "drop,target=*,start_s=0"]) == 2
    assert "missing key --fault drop.duration_s" in capsys.readouterr().err


@pytest.mark.wallclock  # the sender thread's 40 SYNCs must pass in the proxy's 1.0 s of wall time
def test_gimbal_hil_proxy_between_two_channels(capsys):
    """`gimbal-hil proxy` on two virtual channels: SYNCs sent on A come out on B, but for
    the 5 its drop fault takes; its JSON line says so."""
    import threading
    import time

    from plant_emulator.cli import main

    b_reader = can.Bus(interface="virtual", channel="test-proxy-cli-b")
    a_sender = can.Bus(interface="virtual", channel="test-proxy-cli-a")

    def send():
        from can.interfaces import virtual

        end = time.monotonic() + 20.0
        while len(virtual.channels.get("test-proxy-cli-a", ())) < 2:  # the proxy's side A
            assert time.monotonic() < end, "the proxy did not open its buses"
            time.sleep(0.01)
        for k in range(40):
            a_sender.send(_sync(k))

    thread = threading.Thread(target=send)
    thread.start()
    try:
        rc = main(
            [
                "proxy",
                "--a-interface",
                "virtual",
                "--a-channel",
                "test-proxy-cli-a",
                "--b-interface",
                "virtual",
                "--b-channel",
                "test-proxy-cli-b",
                "--duration",
                "1.0",
                "--lockstep",
                "--fault",
                "drop,target=SYNC,start_s=0.010,duration_s=1,count=5",
            ]
        )
        thread.join()
        got = []
        while (msg := b_reader.recv(timeout=0.0)) is not None:
            got.append(msg.data[0])
    finally:
        a_sender.shutdown()
        b_reader.shutdown()
    assert rc == 0
    assert got == list(range(10)) + list(range(15, 40))
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["faults"] == {"0:drop:SYNC": 5} and out["stats"]["forwarded_a2b"] == 40


@pytest.mark.parametrize("bad", [math.nan, math.inf, 0.0, -1.0])
def test_fault_timeouts_are_validated(bad):
    with pytest.raises(ConfigError, match="period_s"):
        FaultInjector(FaultPlan(), bad)
    a = can.Bus(interface="virtual", channel="test-proxy-validate-a")
    b = can.Bus(interface="virtual", channel="test-proxy-validate-b")
    try:
        proxy = FaultProxy(a, b, FaultInjector(FaultPlan(), T))
        with pytest.raises(ConfigError, match="duration_s"):
            proxy.serve(duration_s=bad)
        with pytest.raises(ConfigError, match="poll_s"):
            proxy.serve(duration_s=0.01, poll_s=bad)
    finally:
        a.shutdown()
        b.shutdown()


def test_a_drive_status_the_bus_refused_is_sent_again_with_a_fresh_counter():
    """The psi drive loses its enable input at 0.1 s while every DRIVE_STATUS_PSI send
    raises (ENOBUFS) for 25 ms: the DISABLED report goes out in the first cycle the bus
    takes it, not at the next 100 ms report, and its alive counter is the one after the
    last frame on the wire (25 refused tries spend none: no COUNTER_REPEATED)."""
    run = _run((KIND_CASES["drive_disable"],
                "send_error,target=DRIVE_STATUS_PSI,start_s=0.1,duration_s=0.025"))
    assert run.emulator.send_errors >= 20
    states = [s.state for s in received(run, DriveStatus, (0.1, 0.127)) if s.axis is Axis.PSI]
    assert states and states[0] is DriveState.DISABLED, states
    assert not any("DRIVE_STATUS" in name for name in run.controller.rejected), \
        run.controller.rejected


def test_a_bench_node_that_raises_is_the_benchs_failure_not_the_controllers(
        paper, monkeypatch):
    """The emulator raising inside the controller's cycle (its poll runs there, in
    lockstep): the controller's guard still ends that cycle in zero torque, but run_hil
    raises PeerFailed with the emulator's exception as its cause, instead of returning a
    run that blames the controller (INTERNAL_ERROR) for a failure of the bench."""
    from plant_emulator.bench.fault_run import PeerFailed
    from plant_emulator.plant.emulator import EmulatorNode

    plain, raised = EmulatorNode.poll, []

    def poll(self):
        if self.cycle == 150 and not raised:
            raised.append(True)
            raise KeyError("the bench's own bug")
        return plain(self)

    monkeypatch.setattr(EmulatorNode, "poll", poll)
    with pytest.raises(PeerFailed, match="not of the controller") as info:
        run_hil(paper, Design.UDE, cycles=300)
    assert isinstance(info.value.__cause__, KeyError)
