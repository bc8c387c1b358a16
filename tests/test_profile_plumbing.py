"""The wire profile on the bus: [bus] wire_profile in the scenario and the deployment
configuration, checked against the stabilization mode in the one validation layer; the node
and the emulator send and expect their profile's frame set; nodes on different profiles
refuse each other (IDENTITY's profile nibble and per-profile wire hash)."""

from __future__ import annotations

import dataclasses
from collections import Counter

import pytest

from controller.deploy.config import load_config
from controller.enums import Design, LifecycleState, WireProfile
from controller.errors import ConfigError
from controller.node.loop_config import LoopConfig
from controller.spec.scenario import load_scenario, scenario_from_dict
from controller.tables import read_toml
from controller.wire.samples import ControllerFault, DriveFault
from controller.wire.specs import frame_id
from plant_emulator.bench.harness import run_hil
from plant_emulator.plant.emulator import EmulatorConfig


def _paper(seconds: float):
    return dataclasses.replace(load_scenario("paper"), duration_s=seconds)


@pytest.mark.parametrize(("ctrl", "emu"), [
    (WireProfile.INERTIAL, WireProfile.RELATIVE),
    (WireProfile.RELATIVE, WireProfile.INERTIAL),
])
def test_nodes_on_different_profiles_refuse_each_other(ctrl, emu):
    sc = _paper(0.3)
    run = run_hil(sc, Design.UDE, loop=LoopConfig(wire_profile=ctrl),
                  emulator=EmulatorConfig(wire_profile=emu,
                                          torque_limit_nm=sc.control.torque_limit_nm))
    assert run.final_state is LifecycleState.FAULT
    assert run.fault_bits & ControllerFault.PROTOCOL_MISMATCH
    assert all(d["fault_bits"] & DriveFault.PROTOCOL_MISMATCH for d in run.drives.values())


def test_inertial_profile_frame_set_on_the_bus():
    """AXIS_FB at 500 Hz staggered (PHI in even cycles, PSI and THETA in odd ones), no
    VEHICLE_RATES or OPERATOR_SETPOINT; the loop runs without a held sample."""
    sc = dataclasses.replace(_paper(0.2), wire_profile=WireProfile.INERTIAL)
    run = run_hil(sc, Design.UDE)
    assert run.final_state is LifecycleState.ACTIVE
    assert run.controller.held_cycles == 0
    cycles = run.controller.cycles
    by_id = Counter(m.arbitration_id for m in run.frames)
    phi, psi = frame_id("AXIS_FB_PHI"), frame_id("AXIS_FB_PSI")
    # each frame once on the bus (the recorder sees the controller's view)
    assert by_id[phi] == pytest.approx(cycles / 2, abs=1)
    assert by_id[psi] == pytest.approx(cycles / 2, abs=1)
    assert by_id[frame_id("VEHICLE_RATES")] == 0
    assert by_id[frame_id("OPERATOR_SETPOINT")] == 0
    assert by_id[frame_id("POINTING_SETPOINT")] >= 1
    # the stagger: PHI answers even SYNCs, PSI odd ones
    sync = frame_id("SYNC")
    k, phase = -1, {phi: set(), psi: set()}
    for m in run.frames:
        if m.arbitration_id == sync and not m.is_rx:
            k += 1
        elif m.arbitration_id in phase:
            phase[m.arbitration_id].add(k % 2)
    assert phase == {phi: {0}, psi: {1}}


def _with(data: dict, **tables) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for name, values in tables.items():
        out.setdefault(name, {}).update(values)
    return out


def test_scenario_mode_needs_its_profile():
    data = read_toml("scenarios/paper.toml")
    with pytest.raises(ConfigError, match=r"control\.stabilization = 'inertial' needs "
                                          r"bus\.wire_profile = 'inertial' or 'fd'"):
        scenario_from_dict(_with(data, control={"stabilization": "inertial"}))
    ok = scenario_from_dict(_with(data, control={"stabilization": "inertial"},
                                  bus={"wire_profile": "inertial"}))
    assert ok.wire_profile is WireProfile.INERTIAL and ok.control.stabilization == "inertial"
    # relative on the inertial profile: the operator may switch it to inertial later
    rel = scenario_from_dict(_with(data, bus={"wire_profile": "inertial"}))
    assert rel.control.stabilization == "relative"
    with pytest.raises(ConfigError, match="did you mean 'inertial'"):
        scenario_from_dict(_with(data, bus={"wire_profile": "inertal"}))


def test_configuration_mode_needs_its_profile():
    _, cfg = load_config("emulator")
    assert cfg.bus.profile is WireProfile.RELATIVE and cfg.loop.wire_profile is cfg.bus.profile
    _, cfg = load_config("emulator", [("bus.wire_profile", "inertial"),
                                      ("design.control.stabilization", "inertial")])
    assert cfg.loop.wire_profile is WireProfile.INERTIAL
    with pytest.raises(ConfigError, match="design.control.stabilization = 'inertial' needs"):
        load_config("emulator", [("design.control.stabilization", "inertial")])


def test_pointing_setpoint_is_authenticated_in_its_own_domain():
    """An OPERATOR_AUTH verifies only over the setpoint kind it was signed for: the same
    bytes under the other kind fail the MAC; a changed pointing fails it too."""
    from controller.enums import OperatorCommandKind, RefFrame
    from controller.node.operator import OperatorGate, OperatorSender
    from controller.wire.codec import Decoder
    from controller.wire.samples import PointingSetpoint
    from controller.wire.secoc import AuthReject
    from plant_emulator.bench.operator import bench_key

    pointing = PointingSetpoint(RefFrame.SPACE_AT_ENGAGE, 0.25, -0.1, 0.05)
    sender = OperatorSender(bench_key())
    sp, auth = sender.frames(OperatorCommandKind.ARM, Design.UDE2, (0.0, 0.0, 0.0),
                             pointing=pointing)
    dec = Decoder(follow_bus=False, profile=WireProfile.INERTIAL)
    gate = OperatorGate(bench_key())
    gate.on_setpoint(bytes(sp.data), dec.decode_sample(sp))
    event = gate.on_auth(bytes(auth.data), dec.decode_sample(auth), 0.0)
    assert event.command is OperatorCommandKind.ARM
    assert event.pointing.yaw_rad == pytest.approx(0.25, abs=1e-4)
    # the same AUTH over another pointing: BAD_MAC (the freshness is newer: a fresh gate)
    other = OperatorSender(bench_key()).encoder.encode(
        PointingSetpoint(RefFrame.SPACE_AT_ENGAGE, 0.35, -0.1, 0.05)).message
    gate2 = OperatorGate(bench_key())
    gate2.on_setpoint(bytes(other.data), dec.decode_sample(other))
    assert gate2.on_auth(bytes(auth.data), dec.decode_sample(auth), 0.0) is AuthReject.BAD_MAC


def test_check_reports_the_configured_profiles_wire_hash_and_load(capsys):
    """`check` on an inertial configuration: the hash its IDENTITY frames carry on that bus
    and that profile's load (its AXIS_FB at 500 Hz, the rate frames), not the default
    profile's, which an integrator comparing hashes with a third-party node would find
    differ from every frame on the bus."""
    from controller.cli import main as controller_main
    from controller.wire.busload import compute_busload
    from controller.wire.specs import load_database
    from controller.wire.wire_hash import wire_hash

    code = controller_main(["check", "--config", "emulator", "--offline",
                            "--set", 'bus.wire_profile="inertial"',
                            "--set", 'design.control.stabilization="inertial"'])
    out = capsys.readouterr().out
    assert code == 0, out
    lines = {ln.split(":", 1)[0]: ln for ln in out.splitlines() if ":" in ln}
    inertial = wire_hash(WireProfile.INERTIAL)
    assert inertial != wire_hash(WireProfile.RELATIVE)
    assert f"wire hash {inertial:08x} (profile inertial)" in lines["wire"], lines["wire"]
    load = compute_busload(load_database(), profile=WireProfile.INERTIAL)
    assert f"{load.total_worst_case * 100:.1f} % worst-case" in lines["busload"]
    assert "profile inertial" in lines["busload"], lines["busload"]
