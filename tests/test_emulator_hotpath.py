"""The emulator side's per-frame and per-sample short cuts do what the plain code does: the
fault windows rounded once (FaultSpec.window_ns) against FaultSpec.active, NodeFaults.at
against the plan's node_faults_at, a FaultBus poll against python-can's recv around the
same bus, AXIS_FB samples (and the node's measurement and torque command) built through
their slots (controller.records) against the dataclasses' constructors,
and an inertial score fed its window alone against one fed every instant, the gyro bias
bank's factors computed once per step against the Gauss-Markov step written out, the drive
stops' three torques in one call against each axis', and the in-process bus's memoised
routes against a receiver's new filters."""

from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import replace

import can
import pytest

from controller.enums import Axis, Design
from controller.laws.common import Measurement
from controller.records import builder, slot_setters
from controller.wire.codec import Encoder
from controller.wire.samples import AxisFeedback, Sync, TorqueCommand
from plant_emulator.bench.harness import run_hil
from plant_emulator.bench.inproc_bus import InProcessBus
from plant_emulator.faults import fault_from_dict
from plant_emulator.faults.bus import FaultBus
from plant_emulator.faults.injector import FaultInjector
from plant_emulator.faults.spec import FaultPlan, FaultSpec
from plant_emulator.plant.answer import axis_feedback
from plant_emulator.plant.fault_hooks import _AT_KINDS, NodeFaults

PERIOD_S = 0.001


def test_window_ns_is_active_on_its_grid():
    rng = random.Random(7)
    for _ in range(300):
        start = rng.choice([0.0, rng.uniform(0.0, 5.0), round(rng.uniform(0, 5), 3)])
        duration = rng.choice([math.inf, rng.uniform(1e-4, 2.0), 0.2, 0.001])
        f = FaultSpec("drop", start, duration)
        lo, hi = f.window_ns()
        for t in [start, start + duration, start - 1e-9, start + 1e-9,
                  *(k * PERIOD_S for k in range(int(start * 1000) - 2, int(start * 1000) + 3)),
                  rng.uniform(0.0, 8.0)]:
            if not math.isfinite(t):
                continue
            t_ns = round(t * 1e9)
            assert f.active(t) == (lo <= t_ns and (hi is None or t_ns < hi)), (start, duration, t)


def _node_plan() -> FaultPlan:
    faults = (
        {"kind": "drive_disable", "target": "psi", "start_s": 0.0105, "duration_s": 0.02},
        {"kind": "encoder_fail", "target": "phi", "start_s": 0.012, "duration_s": 0.005},
        {"kind": "encoder_frozen", "target": "theta", "start_s": 0.015, "duration_s": 0.01},
        {"kind": "drive_disable", "target": "theta", "start_s": 0.018, "duration_s": 0.004},
        {"kind": "drop", "target": "AXIS_FB_PHI", "start_s": 0.0, "duration_s": 1.0},
    )
    forever = FaultSpec("power_loss", 0.02, math.inf, target="phi", axis=Axis.PHI)
    return FaultPlan(3, (*(fault_from_dict(f) for f in faults), forever))


def test_node_faults_at_is_the_plans_node_faults_at():
    plan = _node_plan()
    fast = NodeFaults(plan)
    counted = {i: 0 for i, _ in fast.faults}
    seen = set()
    for k in range(40):
        t = k * PERIOD_S
        got = fast.at(t)
        assert got == tuple(plan.node_faults_at(t, kind) for kind in _AT_KINDS), k
        seen.update(i for i, axes in enumerate(got) if axes)
        for i, f in fast.faults:
            counted[i] += f.active(t)
    assert fast.samples == counted
    assert seen == {0, 1, 3, 4}  # every kind the plan sets (no brake_fail, slot 2)


def _frames() -> list[can.Message]:
    enc = Encoder()
    out = []
    for k in range(60):
        t = k * PERIOD_S
        out.append(enc.encode_frame(Sync(counter=k % 256), t))
        for axis in Axis:
            out.append(enc.encode_frame(
                AxisFeedback(axis, 0.01 * k, -0.02, k, True, True, False), t))
        out.append(enc.encode_frame(TorqueCommand(k, (1.0, -2.0, 3.0)), t))
    return out


@pytest.mark.parametrize("fault", [
    {"kind": "drop", "target": "AXIS_FB_PSI", "start_s": 0.01, "duration_s": 0.02, "rate": 0.5},
    {"kind": "delay", "target": "AXIS_FB_PHI", "start_s": 0.005, "duration_s": 0.03,
     "delay_s": 0.0025},
    {"kind": "duplicate", "target": "TORQUE_CMD", "start_s": 0.0, "duration_s": 0.05},
    {"kind": "reorder", "target": "*", "start_s": 0.02, "duration_s": 0.01},
    {"kind": "stale", "target": "AXIS_FB_THETA", "start_s": 0.01, "duration_s": 0.02},
])
def test_a_fault_bus_poll_reads_what_python_cans_recv_reads(fault):
    """Two FaultBus on two channels fed the same frames: one read by its poll (recv with
    timeout 0), the other by BusABC.recv itself; the same frames in the same order, the
    same counts."""
    plan = FaultPlan(11, (fault_from_dict(fault),))
    reads = []
    for name, recv in (("poll", FaultBus.recv), ("abc", can.BusABC.recv)):
        channel = f"hotpath-{name}-{fault['kind']}"
        sender, inner = InProcessBus(channel), InProcessBus(channel)
        bus = FaultBus(inner, FaultInjector(plan, PERIOD_S), frozenset())
        got = []
        try:
            for msg in _frames():
                sender.send(msg)
                while (m := recv(bus, timeout=0.0)) is not None:
                    got.append((m.arbitration_id, bytes(m.data), m.timestamp))
            got.append(("counts", bus.injector.counts()))
        finally:
            sender.shutdown()
            bus.shutdown()
        reads.append(got)
    assert reads[0] == reads[1]
    assert len(reads[0]) > 100


def test_axis_feedback_is_the_dataclass_built_through_its_slots():
    rng = random.Random(5)
    for _ in range(50):
        values = (rng.choice(list(Axis)), rng.uniform(-4, 4), rng.choice([-0.0, 0.0, 1e-9]),
                  rng.randrange(1 << 24), rng.random() < 0.5, rng.random() < 0.5,
                  rng.random() < 0.5)
        fast, plain = axis_feedback(*values), AxisFeedback(*values)
        assert type(fast) is AxisFeedback
        assert fast == plain and repr(fast) == repr(plain) and hash(fast) == hash(plain)
        assert [math.copysign(1.0, x) for x in (fast.rate_rad_s, plain.rate_rad_s)] == \
            [math.copysign(1.0, plain.rate_rad_s)] * 2
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.cycle = 3  # type: ignore[misc]


def test_slot_setters_refuse_what_a_constructor_does_more_for():
    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        x: float

        def __post_init__(self) -> None:
            pass

    @dataclasses.dataclass(frozen=True, slots=True)
    class Factory:
        x: list = dataclasses.field(default_factory=list)

    @dataclasses.dataclass(frozen=True, slots=True)
    class Derived:
        x: float
        y: float = dataclasses.field(init=False, default=0.0)

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        x: float

    for cls in (Checked, Factory, Derived, NoSlots, int):
        with pytest.raises(TypeError):
            builder(cls)
    assert len(slot_setters(AxisFeedback)) == len(dataclasses.fields(AxisFeedback))


def test_a_builder_takes_the_constructors_arguments_and_defaults():
    """controller.records.builder: the measurement and the torque command of every cycle,
    positional and by keyword, defaults left out or given: the objects the constructors
    build (the defaults the dataclass's own objects)."""
    v = (0.5, -0.0, 1e-300)
    calls = [((v, v), {}), ((v, v, v, v), {}), ((v, v, v, v, (v, v)), {}),
             ((v,), {"rate_rad_s": v, "setpoint_rad": v})]
    build = builder(Measurement)
    for args, kwargs in calls:
        fast, plain = build(*args, **kwargs), Measurement(*args, **kwargs)
        assert type(fast) is Measurement and fast == plain and repr(fast) == repr(plain)
    command = builder(TorqueCommand)
    assert command(7, v) == TorqueCommand(7, v)
    assert command(7, v).stop_request is TorqueCommand(7, v).stop_request
    assert command(7, v, (True, False, True), True) == TorqueCommand(7, v, (True, False, True),
                                                                    True)
    with pytest.raises(TypeError):
        build()  # a field without a default is required, as by the constructor


def test_an_inertial_score_fed_its_window_alone_scores_what_every_instant_gives(paper, tmp_path):
    """With a truth file the emulator hands the truth of every instant (the file's rows);
    without, the score gets its first sample and its window only: the same figures."""
    sc = replace(paper, duration_s=0.6)
    alone = run_hil(sc, Design.UDE, inertial_from_s=0.3).inertial
    every = run_hil(sc, Design.UDE, inertial_from_s=0.3, truth_path=tmp_path / "t.csv").inertial
    assert alone is not None and alone.samples == 301
    assert alone == every


def test_the_gyro_bias_bank_update_is_the_gauss_markov_step_written_out():
    """Gyro._update_bank with its factors computed once per step length gives each
    process exp(-step / tc) * gm + sigma * sqrt(-expm1(-2 step / tc)) * n, bit for bit,
    steps repeated and changed."""
    import copy

    from plant_emulator.plant.sensors import Gyro, preset

    g = Gyro(preset("industrial_mems", 0.005), 3)
    bank = g.spec.bias_bank
    assert bank
    for step in (0.01, 0.01, 0.013, 0.01, 0.0050000001):
        rng = copy.deepcopy(g._rng)
        before = [list(gm) for gm in g._gm]
        g._bank_elapsed = step
        g._update_bank()
        drawn = rng.standard_normal(3 * len(bank)).tolist()
        want = [[math.exp(-step / tc) * before[j][k]
                 + sigma * math.sqrt(-math.expm1(-2.0 * step / tc)) * drawn[j * len(bank) + k]
                 for k, (tc, sigma) in enumerate(bank)] for j in range(3)]
        assert g._gm == want
        assert g._bias_now == [g._bias[j] + sum(want[j]) for j in range(3)]


def test_drive_stops_torques_are_each_axis_torque():
    """DriveStops.torques, the three axes in one call, against torque() per axis: every
    drive running, one stopping (its hold), one without power, brakes applying torque."""
    from pathlib import Path

    from controller.enums import SafeState, StopSource
    from controller.spec.drive_safety import load_drive_safety
    from plant_emulator.plant.drive_stops import DriveStops
    from plant_emulator.plant.stop_function import select

    root = Path(__file__).resolve().parents[1]
    spec, _ = load_drive_safety(root / "configs" / "drive-safety-s210-bfk458-16.toml")
    stops = DriveStops(spec, (5000.0, 4000.0, 3000.0), (6e4, 6e4, 6e4), PERIOD_S)
    asked = (1200.5, -3.25, 0.0)

    def each():
        return tuple(stops.torque(i, asked[i]) for i in range(3))

    assert stops.torques(*asked) == each() == asked
    stops.brake_nm = [10.0, -20.0, 0.5]
    assert stops.torques(*asked) == each()
    stops.states[Axis.PSI] = select(stops.states[Axis.PSI], SafeState.SS1,
                                    StopSource.REQUEST, 0.1, 777.0)
    assert stops.torques(*asked) == each() and each()[1] == 777.0 - 20.0
    stops.power_lost = frozenset({Axis.THETA})
    assert stops.torques(*asked) == each() and each()[2] == 0.5


def test_a_senders_routes_follow_a_receivers_new_filters():
    """InProcessBus memoises per frame ID which filtered peers take a sender's frames;
    set_filters on a receiver rewires: its new filters decide from the next frame on."""
    channel = "hotpath-routes"
    sender, reader = InProcessBus(channel), InProcessBus(
        channel, can_filters=[{"can_id": 0x10, "can_mask": 0x7FF, "extended": False}])
    try:
        for ident in (0x10, 0x11, 0x10):
            sender.send(can.Message(arbitration_id=ident, is_extended_id=False, data=b"\x01"))
        assert [reader.recv(0.0).arbitration_id for _ in range(2)] == [0x10, 0x10]
        assert reader.recv(0.0) is None
        reader.set_filters([{"can_id": 0x11, "can_mask": 0x7FF, "extended": False}])
        for ident in (0x10, 0x11):
            sender.send(can.Message(arbitration_id=ident, is_extended_id=False, data=b"\x02"))
        assert reader.recv(0.0).arbitration_id == 0x11 and reader.recv(0.0) is None
    finally:
        sender.shutdown()
        reader.shutdown()
