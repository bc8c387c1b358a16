"""The fd profile's two nodes as programs for the SocketCAN tier (tests/test_vcan.py): the
controller and the emulator, each in a process of its own on a CAN FD socket, built as the
in-process harness builds them (plant_emulator.bench.harness.run_hil with fd=FdBench()).

    main(["-i", "socketcan", "-c", "vcan0", "ctrl", OUT, CYCLES])   # writes OUT/ctrl.frames
    main(["-i", "socketcan", "-c", "vcan0", "emu", OUT, MAX_CYCLES])

Until the configuration selects a wire profile ([bus] wire_profile), the programs
gimbal-controller and gimbal-emulator run the classical profile only; this is the fd
profile's stand-in for them. The controller's log is one line per frame it sent or
received: ``id is_fd tx|rx hex``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import can


def _bus(interface: str, channel: str) -> can.BusABC:
    return can.Bus(interface=interface, channel=channel, fd=True)


class _Lines(can.Listener):
    def __init__(self, path: Path) -> None:
        self.file = path.open("w")

    def on_message_received(self, msg: can.Message) -> None:
        self.file.write(f"{msg.arbitration_id:03X} {int(msg.is_fd)} "
                        f"{'rx' if msg.is_rx else 'tx'} {bytes(msg.data).hex()}\n")

    __call__ = on_message_received

    def stop(self) -> None:
        self.file.close()


def main(argv: list[str]) -> int:
    from controller.enums import Design, WireProfile
    from controller.laws.design import make_law
    from controller.node.clock import LockstepClock
    from controller.node.loop_config import LoopConfig
    from controller.node.operator import OperatorGate
    from controller.node.runtime import ControllerNode
    from controller.node.supervision_config import SupervisionConfig
    from controller.spec.scenario import load_scenario
    from plant_emulator.bench.fd_bench import FdBench
    from plant_emulator.bench.operator import BenchOperator, bench_key
    from plant_emulator.plant.emulator import EmulatorConfig, EmulatorNode

    _, interface, _, channel, role, out, cycles = argv
    sc = load_scenario("paper")
    period = sc.sample_period_s
    if role == "emu":
        cfg = EmulatorConfig(period_s=period, torque_limit_nm=sc.control.torque_limit_nm,
                             wire_profile=WireProfile.FD)
        emu = EmulatorNode(_bus(interface, channel), sc, cfg, fd=FdBench().nodes())
        try:
            emu.serve(60.0, max_cycles=int(cycles))
        finally:
            emu.bus.shutdown()
        print(f"syncs {emu.stats.syncs} refused {emu.fd.counts['mac_failures']}")
        return 0
    bus, op_bus = _bus(interface, channel), _bus(interface, channel)
    recorder = _Lines(Path(out) / "ctrl.frames")
    operator = BenchOperator(op_bus, Design.UDE, period)
    laws = {d: make_law(d, sc.nominal, sc.control) for d in Design}
    node = ControllerNode(
        bus, laws, Design.UDE, LoopConfig(period_s=period, lockstep_wait_s=30.0,
                                             wire_profile=WireProfile.FD),
        LockstepClock(),
        supervision=SupervisionConfig.bench(sc.control.torque_limit_nm, sc.nominal),
        operator=OperatorGate(bench_key()), recorder=recorder, on_cycle=operator.on_cycle,
        fd=FdBench().link(period))
    operator.arm()
    try:
        node.run(int(cycles))
        node.shutdown()
    finally:
        recorder.stop()
        bus.shutdown()
        op_bus.shutdown()
    print(f"state {node.state.name} faults {int(node.faults)} "
          f"verified {node.fd.counts['frames_verified']} timeouts {node.stats.lockstep_timeouts}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
