"""Print the fd profile's attack campaign figures and its cost beside the classical profile.

    .venv/bin/python tools/fd_campaign.py [--cycles-bench N] [--rounds R]

The campaign is plant_emulator.bench.fd_campaign (tests/test_fd_attacks.py asserts its
figures).  The cost beside the classical profiles: the node cycle p50 (the controller
node's own cycle -- read, supervise, control, write, MAC sign and verify -- fed a recorded
run's frames by a peer whose own time is taken out, CPU time: tools/bench_worker.py's node
task) of the relative, the inertial and the fd profile, and of the fd one with its MACs made
no-ops (what its frames cost without them) and with its rate frames withheld (what the
platform gyro and case IMU frames cost), all run side by side in one process, interleaved
in blocks of cycles (bench_worker.task_nodes), each round's ratios paired; the frames the
node takes per cycle; the node's compute p50 (law, command, MAC) and the whole lockstep
cycle's wall time (both nodes, the bus, the trace), of runs that alternate; and the MAC's
own cost per cycle (1 sign + 5 verifies) timed alone, beside one MAC's cost amid the node's
cycles (each call timed, in both).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "tools"))
os.chdir(ROOT)  # bench_worker measures the tree of its working directory: this one

from controller.enums import Design  # noqa: E402
from controller.spec.scenario import load_scenario, profile_of  # noqa: E402
from controller.wire.frame_mac import FrameMac, freshness_value  # noqa: E402
from plant_emulator.bench import fd_campaign as c  # noqa: E402
from plant_emulator.bench.fd_bench import bench_fd_keys  # noqa: E402
from plant_emulator.bench.harness import run_hil  # noqa: E402


def campaign(sc) -> None:
    n = c.ATTACK_START + 2 * c.ATTACK_CYCLES
    a, b = c.ATTACK_START, c.ATTACK_START + c.ATTACK_CYCLES
    quiet = c.play(sc, [], n)
    t = c.play(sc, [c.torque_stream()], n)
    print(f"forged TORQUE_CMD_FD +60 kN.m x {c.ATTACK_CYCLES}: refused "
          f"{t.emu.fd.counts['mac_failures']}, "
          f"genuine taken {t.emu.fd.counts['commands_verified']}/{n - 1}, platform moved "
          f"{t.max_deviation_deg(quiet, a, b):.4f} deg (target < 0.1)")
    f = c.play(sc, [c.feedback_offset()], n)
    first = next(k for k in range(n) if f.fd_counts[k]["mac_failures"])
    print(f"forged smooth AXIS_FD_THETA offset: first rejected in cycle {first} (sent in {a}), "
          f"rejected {f.node.fd.counts['mac_failures']}/{c.ATTACK_CYCLES}, platform moved "
          f"{f.max_deviation_deg(quiet, a, b):.4f} deg")
    fb, cmd = (c.play(sc, [copy], n, prompt=True) for copy in c.forged_copies())
    print(f"forged copies right after the genuine frame, its counter and a valid CRC, x "
          f"{c.COPY_CYCLES}: AXIS_FD_PHI refused by its MAC {fb.node.fd.counts['mac_failures']}"
          f", duplicate frames {fb.node.counts['duplicate_frames']}, controller faults "
          f"{int(fb.node.faults)} + {int(fb.node.lifecycle.faults2)}, final state "
          f"{fb.states[-1].name}; TORQUE_CMD_FD refused by the drives' MAC "
          f"{cmd.emu.fd.counts['mac_failures']}, double commands "
          f"{cmd.emu.stats.double_commands}, genuine taken "
          f"{cmd.emu.fd.counts['commands_verified']}/{n - 1}")
    _, second, _ = c.replay_after_restart(sc, 600)
    ctrl, emu = second.node.fd.counts, second.emu.fd.counts
    print(f"replayed after a restart: controller rejected {ctrl['mac_failures']} feedback "
          f"frames, drives {emu['mac_failures']} commands and "
          f"{emu['freshness_syncs_refused']} FRESHNESS_SYNC; genuine verified "
          f"{ctrl['frames_verified']} + {emu['commands_verified']}")


RATE_FRAMES = "PLATFORM_RATES_FD,CASE_RATES_FD"
"""The fd profile's rate frames, each cycle's two MAC'd frames beside the three AXIS_FD."""


NODE_VARIANTS = {
    "relative": ("relative", ""),
    "inertial": ("inertial", ""),
    "fd": ("fd", ""),
    "fd without MACs": ("fd", ""),  # every MAC sign and verify a no-op: macs_off
    "fd without rate frames": ("fd", RATE_FRAMES),
}
"""The node-cycle variants run side by side (bench_worker.task_nodes): the classical
profiles, the fd one, and the fd one with a part of its cost taken out."""


def cost(sc, cycles: int, rounds: int) -> None:
    """The fd profile's cost beside the classical ones. The node cycles of every variant
    run interleaved in blocks of 100 cycles in one process (bench_worker.task_nodes), so
    that all see the same machine at the same time; each round's ratios are paired. The
    whole lockstep runs (compute, wall) alternate; the load average is printed beside."""
    import bench_worker  # tools/: the node-cycle task of tools/bench.py (cwd: the repo)

    profiles = ("relative", "inertial", "fd")
    node: dict[str, list[float]] = {v: [] for v in NODE_VARIANTS}
    taken: dict[str, list[float]] = {v: [] for v in NODE_VARIANTS}
    compute: dict[str, list[float]] = {p: [] for p in profiles}
    wall: dict[str, list[float]] = {p: [] for p in profiles}
    for r in range(rounds):  # each round its own orders of the blocks
        res = bench_worker.task_nodes("ude", str(cycles), NODE_VARIANTS,
                                      around={"fd without MACs": macs_off}, seed=r)
        for label, r in res.items():
            assert r["state"] == "ACTIVE", (label, r)
            node[label].append(r["p50_us"])
            taken[label].append(r["frames_per_cycle"])
        for profile in profiles:
            run_sc = replace(sc, wire_profile=profile_of(profile))
            t0 = time.perf_counter()
            run = run_hil(run_sc, Design.UDE, cycles=cycles)
            wall[profile].append((time.perf_counter() - t0) / cycles * 1e6)
            compute[profile].append(run.controller.timing_us()["compute"]["p50"])
    load = os.getloadavg()[0]
    med = {name: {k: statistics.median(v) for k, v in d.items()}
           for name, d in (("node", node), ("compute", compute), ("wall", wall))}

    def pair(name: str, fmt: str, base: str = "relative", of: str = "fd") -> str:
        a, b = med[name][base], med[name][of]
        return f"classical {base} {a:{fmt}} us, {of} {b:{fmt}} us ({b / a:.2f}x)"

    def paired(base: str, of: str = "fd") -> str:
        """``of``'s node cycle over the base's in each round (side by side), median and
        range over the rounds."""
        r = sorted(f / b for f, b in zip(node[of], node[base], strict=True))
        return f"per round {statistics.median(r):.2f}x (range {r[0]:.2f}-{r[-1]:.2f})"

    ratio = med["node"]["fd"] / med["node"]["relative"]
    print(f"node cycle p50, the controller node's own cycle (read, supervise, control, write, "
          f"MAC sign and verify; the feeding peer's time taken out; CPU), every variant side "
          f"by side in blocks of 100 cycles, median of {rounds} rounds of {cycles} cycles, "
          f"load {load:.1f}:")
    print(f"  beside the relative profile (the default; no platform gyro or case IMU "
          f"frames): {pair('node', '.1f')}, {paired('relative')}: "
          f"{'within' if ratio <= 1.3 else 'above'} 1.3x")
    # the fd profile carries the platform gyro and case IMU frames the relative profile has
    # not: beside the classical profile that carries them too, the same law on both (its
    # AXIS_FB and CASE_RATES every 2 ms, the fd profile's AXIS_FD and CASE_RATES_FD every
    # 1 ms: the frames per cycle below)
    ratio = med["node"]["fd"] / med["node"]["inertial"]
    print(f"  beside the inertial profile (the classical one with the same sensors' frames): "
          f"{pair('node', '.1f', 'inertial')}, {paired('inertial')}: "
          f"{'within' if ratio <= 1.3 else 'above'} 1.3x")
    for label, what in (("fd without MACs", "every MAC sign and verify a no-op (what its "
                         "frames cost without their MACs)"),
                        ("fd without rate frames", "its platform gyro and case IMU frames "
                         "withheld (what those two MAC'd frames a cycle cost)")):
        bare = med["node"][label]
        print(f"  the fd profile with {what}: {bare:.1f} us "
              f"({bare / med['node']['relative']:.2f}x relative, "
              f"{bare / med['node']['inertial']:.2f}x inertial; {paired('relative', label)} "
              f"relative)")
    print("frames the node takes per cycle (accepted, every kind): " + ", ".join(
        f"{p} {statistics.median(taken[p]):.2f}" for p in profiles))
    print(f"node compute p50 (law + command + MAC): {pair('compute', '.1f')}")
    print(f"whole lockstep cycle (both nodes, bus, trace), wall per cycle: {pair('wall', '.0f')}")
    keys = bench_fd_keys()
    fv = freshness_value(1, 5)
    sign = FrameMac(keys.of("CTRL"), 0x101, 8)
    verifiers = [(FrameMac(keys.of("DRV_PHI"), 0x114, 12), bytes(16)),
                 (FrameMac(keys.of("PGYRO"), 0x109, 8), bytes(12))]
    signed = [(m, m.sign(d, fv)) for m, d in verifiers]
    frames = [signed[0]] * 3 + [signed[1]] * 2  # 3 AXIS_FD + 2 rate frames
    n, data = 20000, bytes(12)
    t0 = time.thread_time()
    for _ in range(n):
        sign.sign(data, fv)
        for m, f in frames:
            m.verify(f, fv)
    per_cycle_us = (time.thread_time() - t0) / n * 1e6
    print(f"MAC cost per cycle (1 sign + 5 verifies, CPU): {per_cycle_us:.1f} us")
    in_cycle, alone = mac_per_call_us(cycles, sign, frames, data, fv)
    print(f"one MAC (sign or verify), each call timed: {in_cycle:.2f} us amid the cycles of "
          f"the fd runs, {alone:.2f} us in the loop above ({in_cycle / alone:.1f}x: between "
          f"two MACs the cycle's other work runs); 6 a cycle amid it: {6 * in_cycle:.1f} us")


@contextlib.contextmanager
def macs_off():
    """FrameMac.sign and verify made no-ops (the recorded frames' MACs taken as they are):
    the fd profile's frames and schedule without the MAC itself."""
    plain = FrameMac.sign, FrameMac.verify
    FrameMac.sign = lambda self, data, fv: data
    FrameMac.verify = lambda self, data, fv: True
    try:
        yield
    finally:
        FrameMac.sign, FrameMac.verify = plain


def mac_per_call_us(cycles: int, sign: FrameMac, frames, data: bytes,
                    fv: int) -> tuple[float, float]:
    """The median time of one FrameMac.sign / verify call, each call timed (perf_counter_ns;
    the median of an empty call's timing taken out of both): amid a run of the fd node task
    (its recorded lockstep run and its node cycles), and back to back as in the loop of
    :func:`cost`."""
    import bench_worker

    clock = time.perf_counter_ns
    calls: list[int] = []
    plain = FrameMac.sign, FrameMac.verify

    def timed(method):
        def call(self, *args):
            t0 = clock()
            result = method(self, *args)
            calls.append(clock() - t0)
            return result
        return call

    def nothing(*args) -> None:
        return None

    empty = timed(nothing)
    for _ in range(20000):
        empty(None)
    null_ns = statistics.median(calls)
    FrameMac.sign, FrameMac.verify = timed(plain[0]), timed(plain[1])
    try:
        calls.clear()
        r = bench_worker.task_node("ude", str(cycles), "inproc", "1", "fd")
        assert r["state"] == "ACTIVE" and r["mac_failures"] == 0, r
        in_cycle = statistics.median(calls) - null_ns
        calls.clear()
        for _ in range(20000):
            sign.sign(data, fv)
            for m, f in frames:
                m.verify(f, fv)
        alone = statistics.median(calls) - null_ns
    finally:
        FrameMac.sign, FrameMac.verify = plain
    return in_cycle / 1e3, alone / 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles-bench", type=int, default=3000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    sc = load_scenario("paper")
    campaign(sc)
    cost(sc, args.cycles_bench, args.rounds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
