"""One measurement of tools/bench.py, in a fresh process, printed as one JSON line.

    python tools/bench_worker.py TASK [ARGS...]     (run by tools/bench.py, not by hand)

The code measured is whatever `controller` / `plant_emulator` this interpreter imports
(tools/bench.py points PYTHONPATH at the tree of each contender), so this file uses only
what every measured version has (the base commit too) and looks for the rest.
"""

from __future__ import annotations

import gc
import importlib
import json
import math
import resource
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

# The golden logs of the tree measured (the worker runs with its cwd there): another wire
# version's logs would not decode with that tree's DBC.
MEASURED = Path.cwd()
DESIGN_NAMES = ("pd", "fl", "ude")

# Another tree than this checkout is measured from its own files alone (PYTHONPATH). This
# checkout's editable install adds a finder that would resolve a module missing from that
# tree to this checkout's: controller.wire, the DBC's data package of a base commit, is the
# wire's code here (issue 21), and the base would not find its gimbal.dbc.
if MEASURED.resolve() != Path(__file__).resolve().parents[1]:
    sys.meta_path[:] = [
        f for f in sys.meta_path if not getattr(f, "__module__", "").startswith("__editable__")
    ]


def _module(path: str):
    """controller.<path> of the tree measured (e.g. "wire.codec"). A base commit laid out
    before controller/ had a folder per layer (issue 21) has it as controller.<last part>."""
    try:
        return importlib.import_module(f"controller.{path}")
    except ModuleNotFoundError:
        return importlib.import_module(f"controller.{path.rpartition('.')[2]}")


def _from(name: str, *paths: str):
    """`name` from the first controller.<path> (as :func:`_module` finds it) that has it: a
    name at its home of today first, then where a base commit has it (the DBC's names and
    look-ups were in wire.codec before the wire had a file per topic)."""
    for path in paths:
        try:
            module = _module(path)
        except ModuleNotFoundError:
            continue
        if hasattr(module, name):
            return getattr(module, name)
    raise AttributeError(f"{name} is in none of {paths}")


def _design(name: str):
    from controller.enums import Design

    return {"pd": Design.PD, "fl": Design.FL, "ude": Design.UDE}[name]


def _scenario(period_s: float, duration_s: float):
    load_scenario = _module("spec.scenario").load_scenario

    return replace(load_scenario("paper"), sample_period_s=period_s, duration_s=duration_s)


def _configs(scenario):
    """Loop and emulator as `gimbal-hil run --period P` builds them."""
    from plant_emulator.plant.emulator import EmulatorConfig

    LoopConfig = _module("node.loop_config").LoopConfig

    period = scenario.sample_period_s
    loop = LoopConfig(period_s=period, input_deadline_s=0.6 * period)
    emu = EmulatorConfig(
        period_s=period, actuation_delay_s=0.0002, torque_limit_nm=scenario.control.torque_limit_nm
    )
    return loop, emu


def _percentiles_us(wall_ns: list[int], cpu_ns: list[int]) -> dict[str, float]:
    """p50/p99 of the CPU time per call (this thread's: another process's load does not
    count), and of the wall time."""
    out: dict[str, float] = {"n": len(wall_ns)}
    for prefix, samples in (("", cpu_ns), ("wall_", wall_ns)):
        s = sorted(samples)
        for p in (50, 99):
            out[f"{prefix}p{p}_us"] = s[min(len(s) - 1, p * len(s) // 100)] / 1e3
    return out


def _timed(fn, *args) -> tuple[Any, float, float]:
    """fn(*args), its wall time and this process's CPU time, s."""
    c0, t0 = time.process_time(), time.perf_counter()
    result = fn(*args)
    return result, time.perf_counter() - t0, time.process_time() - c0


def _frames_digest(frames) -> str:
    import hashlib

    h = hashlib.sha256()
    for m in frames:
        h.update(m.arbitration_id.to_bytes(4, "little") + bytes(m.data))
        h.update(repr(m.timestamp).encode())
    return h.hexdigest()[:16]


def _warm_up() -> None:
    """A few cycles first: the DBC is parsed (and, where there is one, the codec compiled)
    once per process; a run's figure is its cycles, not that."""
    from plant_emulator.bench.harness import run_hil

    sc = _scenario(0.001, 0.02)
    loop, emu = _configs(sc)
    run_hil(sc, _design("ude"), loop=loop, emulator=emu)


# ------------------------------------------------------------------ tasks
def task_hil(design: str, rate_hz: str, duration_s: str, interface: str = "") -> dict[str, Any]:
    """A lockstep bus-level run as `gimbal-hil run` does it: wall time, real-time factor.
    `interface`: run_hil's bus where the tree lets one choose (default: the tree's)."""
    from plant_emulator.bench.harness import run_hil

    sc = _scenario(1.0 / float(rate_hz), float(duration_s))
    loop, emu = _configs(sc)
    kwargs = {"interface": interface} if interface else {}
    _warm_up()
    gc.collect()
    r, wall, cpu = _timed(
        lambda: run_hil(sc, _design(design), loop=loop, emulator=emu, **kwargs)
    )
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "realtime_factor": sc.duration_s / cpu,
        "wall_realtime_factor": sc.duration_s / wall,
        "us_per_cycle": cpu / sc.cycles * 1e6,
        "frames": len(r.frames),
        "digest": _frames_digest(r.frames),
        "state": r.final_state.name,
    }


def task_reference(design: str, rate_hz: str, duration_s: str) -> dict[str, Any]:
    """The in-process reference simulation (no bus), as `gimbal-hil compare` runs it."""
    from plant_emulator.bench.reference import simulate

    sc = _scenario(1.0 / float(rate_hz), float(duration_s))
    simulate(replace(sc, duration_s=0.02), _design(design))  # warm up
    c0, t0 = time.process_time(), time.perf_counter()
    simulate(sc, _design(design), actuation_delay_s=0.0002)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"wall_s": wall, "cpu_s": cpu, "realtime_factor": sc.duration_s / cpu}


def task_ivp(design: str, rate_hz: str, duration_s: str) -> dict[str, Any]:
    """The same closed loop without any bus, as a user would write it with scipy: the law
    at every sample on the exact state, its torque held (zero-order) from t_k + 0.2 ms,
    solve_ivp RK45 (default tolerances) over each piece of constant torque."""
    import numpy as np
    from scipy.integrate import solve_ivp

    from controller.laws.common import Measurement
    from controller.laws.design import make_law

    joint_acceleration = _module("laws.model").joint_acceleration
    sc = _scenario(1.0 / float(rate_hz), float(duration_s))
    law = make_law(_design(design), sc.nominal, sc.control)
    plant, dist = sc.plant, sc.disturbance
    amp = np.array(dist.acceleration_amplitude_rad_s2())
    omega = 2.0 * math.pi * dist.frequency_hz
    delay, period = 0.0002, sc.sample_period_s

    def rhs(t, y, torque):
        qdd = joint_acceleration(plant, tuple(y[:3]), tuple(y[3:]), torque)
        return np.concatenate((y[3:], np.asarray(qdd) + amp * math.sin(omega * t + dist.phase_rad)))

    y = np.array(sc.initial_angle_rad + sc.initial_rate_rad_s, dtype=float)
    state = law.initial_state()
    applied = (0.0, 0.0, 0.0)
    worst = 0.0
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(sc.cycles):
        t = k * period
        state, out = law.step(state, Measurement(tuple(y[:3]), tuple(y[3:])), period)
        for a, b, torque in ((t, t + delay, applied), (t + delay, t + period, out.torque_nm)):
            y = solve_ivp(rhs, (a, b), y, method="RK45", args=(torque,)).y[:, -1]
        applied = out.torque_nm
        if t >= 0.5 * sc.duration_s:
            worst = max(worst, float(np.max(np.abs(y[:3]))))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"wall_s": wall, "cpu_s": cpu, "realtime_factor": sc.duration_s / cpu,
            "peak_late_deg": math.degrees(worst)}


def task_law(design: str, samples: str) -> dict[str, Any]:
    """The control law alone, per sample, on the states of a reference run."""
    from controller.laws.common import Measurement
    from controller.laws.design import make_law
    from plant_emulator.bench.reference import simulate

    n = int(samples)
    sc = _scenario(0.001, n * 0.001)
    trace = simulate(sc, _design(design))
    law = make_law(_design(design), sc.nominal, sc.control)
    meas = [
        Measurement(tuple(map(float, a)), tuple(map(float, r)))
        for a, r in zip(trace.angle_rad, trace.rate_rad_s, strict=True)
    ]
    state = law.initial_state()
    step = law.step
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    wall_ns, cpu_ns = [], []
    gc.collect()
    gc.freeze()
    for m in meas:
        c0, t0 = cpu(), clock()
        state, _ = step(state, m, 0.001)
        t1, c1 = clock(), cpu()
        wall_ns.append(t1 - t0)
        cpu_ns.append(c1 - c0)
    return _percentiles_us(wall_ns[10:], cpu_ns[10:])


def _operator_kwargs() -> dict[str, Any]:
    """What arms a node of this tree: from wire v2 on, the bench operator's key (the run's
    recorded OPERATOR_AUTH frames arm it); before, nothing (a node armed itself)."""
    try:
        from plant_emulator.bench.operator import bench_key

        OperatorGate = _module("node.operator").OperatorGate
    except ImportError:
        return {}
    return {"operator": OperatorGate(bench_key())}


def _recorded(design: str, cycles: str, profile: str = "relative",
              without: str = "") -> tuple[Any, Any, dict[int, list]]:
    """A lockstep run of ``profile`` recorded once: (its scenario, its loop configuration,
    the frames the controller received, by cycle; ``without``'s messages left out)."""
    from plant_emulator.bench.harness import run_hil

    SYNC = _from("SYNC", "wire.specs", "wire.codec")
    frame_id = _from("frame_id", "wire.specs", "wire.codec")
    sc = _scenario(0.001, int(cycles) * 0.001)
    loop, emu = _configs(sc)
    fd_kwargs: dict[str, Any] = {}
    if profile != "relative":  # the configuration carries the profile (inertial: the
        # classical profile with the platform gyro and case IMU frames; fd: MAC'd), the
        # link agrees with it; the law is the relative one on every profile: only the
        # wire differs
        from controller.enums import WireProfile

        wire = WireProfile[profile.upper()]
        sc = replace(sc, wire_profile=wire)
        loop = replace(loop, wire_profile=wire)
        emu = replace(emu, wire_profile=wire)
    if profile == "fd":
        from plant_emulator.bench.fd_bench import FdBench

        fd_kwargs = {"fd": FdBench()}
    run = run_hil(sc, _design(design), loop=loop, emulator=emu, **fd_kwargs)
    sync_id = frame_id(SYNC)
    withheld = {frame_id(name) for name in without.split(",") if name}
    inputs: dict[int, list] = {}
    k = -1
    for m in run.frames:
        if m.arbitration_id == sync_id and not m.is_rx:
            k += 1
        elif m.is_rx and k >= 0 and m.arbitration_id not in withheld:
            inputs.setdefault(k, []).append(m)
    return sc, loop, inputs


class _NodeBench:
    """One controller node fed a recorded lockstep run's inputs (:func:`_recorded`) by a
    peer whose own time is taken out (:func:`task_node`): built once, then driven a cycle
    at a time (:meth:`cycle`), so that several can run interleaved (:func:`task_nodes`)."""

    def __init__(self, design: str, cycles: str, interface: str, profile: str,
                 recorded: tuple[Any, Any, dict[int, list]], rep: int = 0) -> None:
        # rep: a number that sets this bench's in-process bus channel apart from any other
        # alive at the same time
        import can

        from controller.enums import Design
        from controller.laws.design import make_law
        from plant_emulator.replay.peer import ReplayPeer

        LockstepClock = _module("node.clock").LockstepClock
        ControllerNode = _module("node.runtime").ControllerNode

        n = self.n = int(cycles)
        self.profile = profile
        sc, loop, inputs = recorded
        laws = {d: make_law(d, sc.nominal, sc.control) for d in Design}
        channel = f"bench-node-{design}-{profile}-{rep}"
        self.buses = (can.Bus(interface=interface, channel=channel, preserve_timestamps=True),
                      can.Bus(interface=interface, channel=channel, preserve_timestamps=True))
        peer = ReplayPeer(self.buses[1], {c: list(v) for c, v in inputs.items()},
                          list(range(n)))
        self.peer_ns = peer_ns = [0, 0]
        clock_ns, cpu_clock = time.perf_counter_ns, time.thread_time_ns

        def timed_poll() -> bool:
            c0, t0 = cpu_clock(), clock_ns()
            sent = peer.poll()
            t1, c1 = clock_ns(), cpu_clock()
            peer_ns[0] += t1 - t0
            peer_ns[1] += c1 - c0
            return sent

        self.clock = LockstepClock()
        self.period_s = loop.period_s
        node_fd = {}
        if profile == "fd":
            from plant_emulator.bench.fd_bench import FdBench

            node_fd = {"fd": FdBench().link(loop.period_s)}
        self.node = ControllerNode(self.buses[0], laws, _design(design), loop, self.clock,
                                   peer_poll=timed_poll, **_operator_kwargs(), **node_fd)
        self.wall_ns: list[int] = []
        self.cpu_ns: list[int] = []

    def cycle(self, k: int) -> None:
        """Cycle k of the node, timed (from cycle 20 on) less the peer's time."""
        clock_ns, cpu_clock, peer_ns = time.perf_counter_ns, time.thread_time_ns, self.peer_ns
        self.clock.sleep_until(k * self.period_s)
        peer_ns[0] = peer_ns[1] = 0
        c0, t0 = cpu_clock(), clock_ns()
        self.node.run_cycle(k)
        t1, c1 = clock_ns(), cpu_clock()
        if k >= 20:
            self.wall_ns.append(t1 - t0 - peer_ns[0])
            self.cpu_ns.append(c1 - c0 - peer_ns[1])

    def shutdown(self) -> None:
        for bus in self.buses:
            bus.shutdown()

    def result(self) -> dict[str, Any]:
        node = self.node
        res = _percentiles_us(self.wall_ns, self.cpu_ns)
        res["state"] = node.state.name
        # the frames the node took (accepted, every kind) per cycle: the fd profile's five
        # MAC'd frames a cycle against the classical profiles' AXIS_FB and rates at theirs
        res["frames_per_cycle"] = node.stats.frames_received / self.n
        if self.profile == "fd":
            res["mac_failures"] = node.fd.counts["mac_failures"]
        return res


def task_node(design: str, cycles: str, interface: str, reps: str = "1",
              profile: str = "relative", without: str = "") -> dict[str, Any]:
    """The controller's whole node cycle (SYNC out, decode 3 feedback frames and the IMU,
    law, torque and status out; no recorder), fed the inputs of a recorded lockstep run by
    a peer whose own time is taken out; `reps` passes over the same inputs. ``profile`` fd:
    the fd profile's run (its MAC'd frames verified, TORQUE_CMD_FD signed: the node under
    test starts with the recorded run's reset counter, so the recorded MACs verify).
    ``without``: message names (comma-separated) whose recorded frames the peer withholds
    (what those frames cost the node: tools/fd_campaign.py)."""
    wall_ns: list[int] = []
    cpu_ns: list[int] = []
    bench = None
    recorded = _recorded(design, cycles, profile, without)  # once: every pass the same
    for rep in range(int(reps)):
        bench = _NodeBench(design, cycles, interface, profile, recorded, rep)
        bench.wall_ns, bench.cpu_ns = wall_ns, cpu_ns  # one sample over every pass
        gc.collect()
        gc.freeze()
        try:
            for k in range(bench.n):
                bench.cycle(k)
        finally:
            bench.shutdown()
    return bench.result()


def task_nodes(design: str, cycles: str, variants: dict[str, tuple[str, str]],
               block: int = 100, around: dict[str, Any] | None = None, seed: int = 0
               ) -> dict[str, dict[str, Any]]:
    """:func:`task_node` of several variants (label: (profile, withheld frames)) run
    interleaved in one process: each node runs ``block`` cycles in turn, in an order drawn
    anew for every block (seeded by ``seed``: the same on every run), so that a machine whose speed
    changes over the run moves every variant's figures alike (side by side, not one after
    the other) and no variant always follows the same one. ``around``: per label, a
    context manager factory entered around each of that variant's blocks."""
    import contextlib
    import random

    around = around or {}
    benches = {label: _NodeBench(design, cycles, "inproc", profile,
                                 _recorded(design, cycles, profile, without), rep=i)
               for i, (label, (profile, without)) in enumerate(variants.items())}
    labels = list(benches)
    n = benches[labels[0]].n
    gc.collect()
    gc.freeze()
    try:
        order = random.Random(seed)
        for first in range(0, n, block):
            order.shuffle(labels)
            for label in labels:
                bench = benches[label]
                with around.get(label, contextlib.nullcontext)():
                    for k in range(first, min(n, first + block)):
                        bench.cycle(k)
    finally:
        for bench in benches.values():
            bench.shutdown()
    return {label: bench.result() for label, bench in benches.items()}


def task_mac(number: str) -> dict[str, Any]:
    """The fd profile's MAC cost per control cycle at the controller: 1 sign
    (TORQUE_CMD_FD, 12 bytes) + 5 verifies (3 AXIS_FD of 16 bytes, 2 rate frames of 12),
    CPU time, the best of 5; on the per-ID FrameMac the nodes hold where the tree has it."""
    from controller.wire import frame_mac
    from plant_emulator.bench.fd_bench import bench_fd_keys

    freshness_value, sign_payload, verify_payload = (
        frame_mac.freshness_value, frame_mac.sign_payload, frame_mac.verify_payload)
    key = bench_fd_keys().of("CTRL")
    fv = freshness_value(1, 12345)
    small, big = bytes(12), bytes(16)
    s12 = sign_payload(key, 0x101, small, 8, fv)
    s16 = sign_payload(key, 0x114, big, 12, fv)
    if hasattr(frame_mac, "FrameMac"):  # built once per ID, as the nodes do
        m101, m114, m109 = (frame_mac.FrameMac(key, i, n)
                            for i, n in ((0x101, 8), (0x114, 12), (0x109, 8)))

        def cycle() -> None:
            m101.sign(small, fv)
            for _ in range(3):
                m114.verify(s16, fv)
            for _ in range(2):
                m109.verify(s12, fv)
    else:
        def cycle() -> None:
            sign_payload(key, 0x101, small, 8, fv)
            for _ in range(3):
                verify_payload(key, 0x114, s16, 12, fv)
            for _ in range(2):
                verify_payload(key, 0x109, s12, 8, fv)

    n = int(number)
    best = math.inf
    for _ in range(5):
        c0 = time.thread_time_ns()
        for _ in range(n):
            cycle()
        best = min(best, (time.thread_time_ns() - c0) / n / 1e3)
    return {"per_cycle_us": best, "per_mac_us": best / 6}


def task_codec(number: str) -> dict[str, Any]:
    """Per message: cantools and (where this tree has one) the compiled codec on raw values
    (encode raw -> bytes, decode bytes -> raw); the project codec on samples (Encoder.encode
    sample -> frame with E2E, Decoder.decode frame -> sample with checks)."""
    import timeit

    from plant_emulator.log_io import read_log

    codec = _module("wire.codec")

    reps = int(number)
    db = _from("load_database", "wire.specs", "wire.codec")()
    try:
        wire_compiled = _module("wire.wire_compiled")
        compiled = wire_compiled.compile_database(db.messages)
    except ImportError:
        compiled = None
    # per message, the first frame of the golden logs that a decoder following the bus
    # accepts, and the cycle that decoder was at (a Cycle24 frame of wire v2 decodes only
    # at its own cycle: TORQUE_CMD, AXIS_FB_*)
    frames: dict[int, Any] = {}
    cycles: dict[int, int | None] = {}
    for path in sorted((MEASURED / "tests" / "data").glob("golden_*.asc")):
        follower = codec.Decoder()
        for f in read_log(path).frames:
            fid = f.msg.arbitration_id
            cycle = getattr(follower, "cycle", None)
            if isinstance(follower.decode(f.msg), codec.Decoded) and fid not in frames:
                frames[fid], cycles[fid] = f.msg, cycle
    def us(fn) -> float:  # CPU time per call, the best of 5 (timeit's advice)
        timer = timeit.Timer(fn, timer=time.process_time)
        return min(timer.repeat(repeat=5, number=reps)) / reps * 1e6

    out: dict[str, Any] = {}
    for msg in db.messages:
        frame = frames.get(msg.frame_id)
        if frame is None:
            continue
        data = bytes(frame.data)
        raw = dict(msg.decode(data, decode_choices=False, scaling=False))
        row = {
            "cantools_encode_us": us(lambda m=msg, r=raw: m.encode(r, scaling=False,
                                                                  padding=False, strict=False)),
            "cantools_decode_us": us(lambda m=msg, d=data: m.decode(d, decode_choices=False,
                                                                   scaling=False)),
        }
        if compiled is not None:
            c = compiled[msg.name]
            row["compiled_encode_us"] = us(lambda c=c, r=raw: c.encode(r))
            row["compiled_decode_us"] = us(lambda c=c, d=data: c.decode(d))
        decoder = _decoder_at(codec, cycles[msg.frame_id])
        result = decoder.decode(frame)
        if isinstance(result, codec.Decoded):
            encoder = codec.Encoder()
            sample = result.sample
            row["project_encode_us"] = us(lambda e=encoder, s=sample: e.encode(s))

            def decode_once(dec=decoder, fr=frame):
                dec.reset_counters()
                return dec.decode(fr)

            if isinstance(decode_once(), codec.Decoded):  # what is timed is an acceptance
                row["project_decode_us"] = us(decode_once)
        out[msg.name] = row
    return out


def _decoder_at(codec, cycle: int | None):
    """A decoder at `cycle` that does not follow the bus (as the controller's), where the
    tree has that (wire v2); otherwise a plain one."""
    if cycle is None:
        return codec.Decoder()
    decoder = codec.Decoder(follow_bus=False)
    decoder.cycle = cycle
    return decoder


def task_duration(duration_s: str) -> dict[str, Any]:
    """A UDE run_hil of `duration_s` keeping every frame and cycle (its default, as the
    tests use it; `gimbal-hil run` streams: tools/bench.py's run-rss rows): wall time and
    how much the resident set grew."""
    from plant_emulator.bench.harness import run_hil

    sc = _scenario(0.001, float(duration_s))
    loop, emu = _configs(sc)
    _warm_up()
    gc.collect()
    rss0 = _rss_mib()
    peak0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    r, wall, cpu = _timed(lambda: run_hil(sc, _design("ude"), loop=loop, emulator=emu))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "realtime_factor": sc.duration_s / cpu,
        "rss_growth_mib": _rss_mib() - rss0,
        "peak_growth_mib": peak - peak0,
        "frames": len(r.frames),
    }


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * resource.getpagesize() / 2**20


TASKS = {
    "hil": task_hil,
    "reference": task_reference,
    "ivp": task_ivp,
    "law": task_law,
    "node": task_node,
    "codec": task_codec,
    "duration": task_duration,
    "mac": task_mac,
}


def main(argv: list[str]) -> int:
    task, *args = argv
    result = TASKS[task](*args)
    import controller

    result["_tree"] = str(Path(controller.__file__).resolve().parents[1])
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
