"""`gimbal-controller check --config FILE`: is this deployment ready to run?

In order, each a line that says OK, WARN or FAIL: the configuration (every effective
value with its unit), the wire (DBC version and hash), the bus load at the configured
period and bit rate, the closed-loop poles of the chosen design (numpy, nominal model),
the real-time set-up this process can get, the bus (opened with its filters; on SocketCAN
the kernel's link state and bit rate), and every drive's frames within
watchdogs.drive_seen_timeout_s -- seen by running the READY protocol (SYNC and zero
torque, never arming) for at most that long; last, the robustness of the chosen design
(jitter margin, Ms and Mt, the inertial direct mode at each gyro preset's delay: after the bus
so that a peer waiting for SYNC is not kept waiting). Exit 0 when nothing failed; 2 for a
configuration that does not load (the message names the key); 3 when a check failed
(the summary names it).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Iterator, Mapping
from typing import Any

from controller.cli.common import add_config_arguments, load_from_args, make_laws, wire_identity
from controller.tables import unit_of

BUSLOAD_BUDGET = 0.70  # worst-case fraction of the bus (README: the 70 % budget)

def add_subparser(sub, name: str) -> None:
    p = sub.add_parser(name, help="validate a configuration and the bus, see the drives",
                       description=__doc__)
    add_config_arguments(p)
    p.add_argument("--offline", action="store_true",
                   help="do not open the bus (configuration, wire, load, poles only)")
    p.set_defaults(func=_do)


def _fmt(value: Any) -> str:
    if hasattr(value, "name") and hasattr(value, "value"):  # an enum member
        return value.name.lower()
    if isinstance(value, tuple):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def effective_values(obj: Any, prefix: str = "") -> Iterator[str]:
    """`table.key = value unit` for every configured value (recursively)."""
    from controller.deploy.config import DeploymentConfig
    from controller.laws.model import GimbalParams

    for f in dataclasses.fields(obj):
        if not f.init:
            continue  # derived, not configured
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        excluded = f.metadata.get("exclude", ()) if isinstance(obj, DeploymentConfig) else ()
        if isinstance(value, GimbalParams):  # as [design.model] spells it
            yield f"{key}.friction_nms_rad = {_fmt(value.friction_nms_rad)} N m s/rad"
            for body in ("outer_kgm2", "inner_kgm2", "platform_kgm2"):
                yield f"{key}.inertia.{body} = {_fmt(getattr(value, body))} kg m^2"
        elif dataclasses.is_dataclass(value):
            for line in effective_values(value, f"{key}."):
                leaf = line.split(" = ")[0].rsplit(".", 1)[-1]
                yield line + ("   (from the DBC)" if leaf in excluded else "")
        elif isinstance(value, Mapping):
            if not value:
                yield f"{key} = {{}}"
            for k, v in value.items():
                yield f"{key}.{k} = {_fmt(v)}"
        else:
            unit = unit_of(f.name)
            yield f"{key} = {_fmt(value)}" + (f" {unit}" if unit else "")


class Report:
    def __init__(self) -> None:
        self.failed: list[str] = []
        self.warned: list[str] = []

    def line(self, name: str, status: str, text: str) -> None:
        print(f"{name + ':':<10} {status:<4} {text}")
        if status == "FAIL":
            self.failed.append(name)
        elif status == "WARN":
            self.warned.append(name)


def _do(args: argparse.Namespace) -> int:
    from controller.errors import ConfigError

    try:
        path, cfg = load_from_args(args)
    except ConfigError as err:
        print(f"config:    FAIL {err}")
        print("check: FAIL (config)")
        return 2
    rep = Report()
    print(f"gimbal-controller check: {path}")
    rep.line("config", "OK", "every key present and valid; effective values:")
    for line in effective_values(cfg):
        print(f"    {line}")
    _wire(rep, cfg)
    _busload(rep, cfg)
    _poles(rep, cfg)
    _operator_key(rep, cfg)
    _fd_keys(rep, cfg)
    _realtime(rep, cfg)
    if args.offline:
        rep.line("bus", "WARN", "not opened (--offline)")
    else:
        _bus_and_drives(rep, cfg)
    _robustness(rep, cfg)  # after the bus: a peer that waits for SYNC is not kept waiting
    if rep.failed:
        print(f"check: FAIL ({', '.join(rep.failed)})")
        return 3
    print("check: PASS" + (f" (warnings: {', '.join(rep.warned)})" if rep.warned else ""))
    return 0


def _wire(rep: Report, cfg) -> None:
    """The DBC's version and the configured profile's wire hash (its IDENTITY frames')."""
    profile = cfg.bus.profile
    version, label, digest = wire_identity(profile)
    rep.line("wire", "OK", f'DBC VERSION "{version}", {label} {digest} '
                           f'(profile {profile.profile_name})')


def _operator_key(rep: Report, cfg) -> None:
    """[security]: the operator key loads (file, mode, content, KCV, bench rules), as
    `run` loads it at start; its key check value, never the key."""
    from controller.deploy.config import operator_key
    from controller.errors import ConfigError

    try:
        key = operator_key(cfg)
    except ConfigError as err:
        rep.line("key", "FAIL", str(err))
        return
    if key is None:
        rep.line("key", "WARN", "no operator key ([security] key_file = \"\"): nothing can arm "
                 "the loop but --arm on a bench")
    else:
        rep.line("key", "OK", f"operator key {key.source}: KCV {key.kcv_hex}"
                 + (" (the bench key)" if key.is_bench else ""))


def _fd_keys(rep: Report, cfg) -> None:
    """[fd] (the fd wire profile): its six keys load as `run` loads them, and its reset
    counter file reads (the next start's value); the key check values, never the keys."""
    if cfg.fd is None:
        return
    from controller.deploy.config import fd_link
    from controller.errors import ConfigError

    try:
        link = fd_link(cfg, cfg.loop.period_s)
        counter = link.store.read()
    except ConfigError as err:
        rep.line("fd", "FAIL", str(err))
        return
    kcvs = " ".join(f"{node} {kcv}" for node, kcv in link.keys.kcvs().items())
    rep.line("fd", "OK", f"fd keys: KCV {kcvs}" + (" (bench keys)" if link.keys.any_bench else "")
             + f"; reset counter {counter} in {cfg.fd.reset_counter_file} (the next start "
             f"runs on {counter + 1})")


def _busload(rep: Report, cfg) -> None:
    """The configured profile's load: a classical one at the configured bit rate and
    period, the fd one at the DBC's data-phase rate and its 1 ms cycle (its frames have
    two bit rates: `gimbal-hil busload --profile fd` gives the rest)."""
    from controller.wire import busload
    from controller.wire.profiles import profile_view
    from controller.wire.specs import load_database

    profile = cfg.bus.profile
    view = profile_view(profile)
    other = None
    if view.is_fd:
        nominal, worst = busload.load(busload.profile_frames(view), busload.profile_bus(view))
        at = (f"1 Mbit/s arbitration, {view.data_bitrate_bit_s / 1e6:g} Mbit/s data phase, "
              f"the profile's 1 ms cycle")
        if cfg.bus.bitrate_bit_s != 1_000_000 or abs(cfg.loop.period_s - 1e-3) > 1e-12:
            other = "; the configured bit rate or period is not analysed for fd"
    else:
        load = busload.compute_busload(load_database(), cfg.bus.bitrate_bit_s,
                                       cfg.loop.period_s, profile=profile)
        nominal, worst = load.total_nominal, load.total_worst_case
        at = f"{load.bitrate} bit/s with a {cfg.loop.period_s * 1e3:g} ms period"
    text = (f"{nominal * 100:.1f} % nominal, {worst * 100:.1f} % worst-case stuffing at {at}, "
            f"profile {profile.profile_name} (budget {BUSLOAD_BUDGET * 100:.0f} %)")
    status = ("FAIL" if worst > 1.0 else "WARN" if worst > BUSLOAD_BUDGET or other
              else "OK")
    rep.line("busload", status, text + (other or ""))


def _poles(rep: Report, cfg) -> None:
    """Closed-loop poles and margins of the configured design: the sampled loop per axis
    on the nominal model at q = 0 (controller.laws.linear / margins, numpy only; the same
    functions as `gimbal-hil margins`, cross-checked against python-control in
    tests/test_margins.py). No actuation delay is configured for the drives here: the
    delay margin says how much they may add."""
    import cmath

    import numpy as np

    from controller.laws.linear import loop_poles, sampled_loop, spectral_radius
    from controller.laws.margins import axis_margins
    from controller.laws.model import ZERO3

    design = cfg.design.design
    law = make_laws(cfg)[design]
    period = cfg.loop.period_s
    loop = sampled_loop(law.params, cfg.design.model, ZERO3, period, 0.0)
    radius = spectral_radius(loop.closed)
    status = "OK" if radius < 1.0 else "FAIL"
    rep.line("poles", status,
             f"design {design.name.lower()}: sampled loop on the nominal model at q = 0, "
             f"T = {period * 1e3:g} ms: max |z| = {radius:.6f} "
             f"({'stable' if radius < 1.0 else 'UNSTABLE'})")
    poles = sorted(loop_poles(loop), key=lambda z: (-abs(z), z.imag))
    seen: list[tuple[complex, int]] = []
    for z in poles:
        for i, (w, n) in enumerate(seen):
            if abs(w - z) < 1e-6:
                seen[i] = (w, n + 1)
                break
        else:
            seen.append((complex(z), 1))
    for z, count in seen:
        s_ = cmath.log(z) / period if abs(z) > 0 else complex(-np.inf)
        wn = abs(s_)
        zeta = -s_.real / wn if wn > 0 and np.isfinite(wn) else 1.0
        print(f"    z = {z.real:+.6f} {z.imag:+.6f}j  x{count}   "
              f"wn {wn:8.3f} rad/s  zeta {zeta:.4f}")
    if radius >= 1.0:
        return
    worst = None
    for axis, name in enumerate(("phi", "psi", "theta")):
        m = axis_margins(loop, axis, peaks=False)  # Ms, Mt: `jitter`, after the bus
        low = (f", gain may drop by {-m.gain_margin_low_db:.1f} dB (at "
               f"{m.gain_margin_low_rad_s / (2 * math.pi):.2f} Hz)"
               if m.gain_margin_low_db is not None else "")
        print(f"    {name:<5} margins: gain {m.gain_margin_db:.1f} dB{low}, phase "
              f"{m.phase_margin_deg:.1f} deg at {m.crossover_rad_s:.1f} rad/s, delay "
              f"{m.delay_margin_s * 1e3:.2f} ms")
        worst = m if worst is None or m.delay_margin_s < worst.delay_margin_s else worst
    if worst is not None and worst.delay_margin_s < period:
        rep.line("margins", "WARN", f"delay margin {worst.delay_margin_s * 1e3:.2f} ms is less "
                 f"than one period")


def _robustness(rep: Report, cfg) -> None:
    """The jitter margin of the configured design's loop (relative, nominal model, q = 0,
    as `poles`), and the design in the `inertial` direct mode closed through each platform
    gyro preset's group delay (controller.laws.gyro_delays), phi axis."""
    from controller.laws import inertial
    from controller.laws.gyro_delays import GYRO_GROUP_DELAY_SAMPLES
    from controller.laws.gyro_prediction import configured
    from controller.laws.linear import sampled_loop, spectral_radius
    from controller.laws.margins import axis_margins, jitter_margin_s
    from controller.laws.model import ZERO3

    design, period = cfg.design.design, cfg.loop.period_s
    law = make_laws(cfg)[design]
    loop = sampled_loop(law.params, cfg.design.model, ZERO3, period, 0.0)
    if spectral_radius(loop.closed) >= 1.0:
        return  # `poles` has failed already: an unstable loop has no margins
    per_axis = [axis_margins(loop, axis) for axis in range(3)]
    rep.line("jitter", "OK", f"design {design.name.lower()}: jitter margin "
             f"{jitter_margin_s(loop) * 1e3:.2f} ms (any extra delay in [0, J] per torque "
             "update; Kao & Lincoln 2004, sampled-data form)")
    print(f"    peak sensitivity Ms {max(m.ms for m in per_axis):.2f}, complementary Mt "
          f"{max(m.mt for m in per_axis):.2f} (worst axis)")
    by_delay: dict[float, list[str]] = {}
    for name, delay in GYRO_GROUP_DELAY_SAMPLES.items():
        by_delay.setdefault(delay, []).append(name)
    for delay, names in sorted(by_delay.items()):
        params = configured(inertial.make_params(design, cfg.design.model, cfg.design.control),
                            period, delay)  # as the node configures it
        loop = sampled_loop(params, cfg.design.model, ZERO3, period, 0.0, gyro_delay_samples=delay)
        m = axis_margins(loop, 0)  # phi: at q = 0 the axes agree (`gimbal-hil margins`)
        head = f"    inertial direct, gyro {delay:g} sample ({', '.join(names)}), phi:"
        if not m.stable:
            print(f"{head} UNSTABLE")
            continue
        predicted = ", rate predicted" if params.gyro_delay_samples is not None else ""
        print(f"{head} Ms {m.ms:.2f}, phase {m.phase_margin_deg:.1f} deg, delay "
              f"{m.delay_margin_s * 1e3:.2f} ms{predicted}")


def _realtime(rep: Report, cfg) -> None:
    from controller.deploy.rt_setup import probe_realtime

    steps = probe_realtime(cfg.realtime, busy_poll=cfg.loop.busy_poll)
    missing = [s.name for s in steps if s.requested and not s.applied]
    rep.line("realtime", "WARN" if missing else "OK",
             "a process like this one could not get: " + ", ".join(missing) if missing
             else "every requested step applies (tried in a child process)")
    for s in steps:
        print(f"    {s.line()}")


def _bus_and_drives(rep: Report, cfg) -> None:
    from controller.errors import BusError
    from controller.wire.bus import open_configured_bus

    try:
        bus, notes = open_configured_bus(cfg.bus)
    except BusError as err:
        rep.line("bus", "FAIL", str(err))
        return
    try:
        rep.line("bus", "OK", f"{cfg.bus.interface} {cfg.bus.channel} opened")
        for note in notes:
            print(f"    {note}")
        _drives(rep, cfg, bus)
    finally:
        bus.shutdown()


def drive_frames(profile=None) -> dict[str, dict[int, str]]:
    """Every drive node of `profile` (None: the default wire profile) and the IDs (with
    names) it sends."""
    from controller.wire.profiles import DEFAULT_PROFILE, profile_view

    out: dict[str, dict[int, str]] = {}
    for m in profile_view(DEFAULT_PROFILE if profile is None else profile).messages:
        for sender in m.senders:
            if sender.startswith("DRV_"):
                out.setdefault(sender, {})[m.frame_id] = m.name
    return dict(sorted(out.items()))


def _drives(rep: Report, cfg, bus) -> None:
    import can

    from controller.deploy.config import fd_link
    from controller.enums import LifecycleState, WireProfile
    from controller.errors import ConfigError
    from controller.node.clock import RealtimeClock
    from controller.node.runtime import ControllerNode

    fd = None
    if cfg.bus.profile is WireProfile.FD:  # the probe signs its frames: a counter of its own
        try:
            fd = fd_link(cfg, cfg.loop.period_s)
        except ConfigError as err:
            rep.line("drives", "FAIL", f"not probed: {err}")
            return
    wanted = drive_frames(cfg.bus.profile)
    ids = {i for frames in wanted.values() for i in frames}
    first_seen: dict[int, float] = {}
    t0 = time.monotonic()

    class Seen(can.Listener):
        def on_message_received(self, msg: can.Message) -> None:
            if msg.is_rx and msg.arbitration_id in ids:
                first_seen.setdefault(msg.arbitration_id, time.monotonic() - t0)

    timeout = cfg.watchdogs.drive_seen_timeout_s

    def done() -> bool:
        ready = node is not None and node.state is LifecycleState.READY
        return (ready and len(first_seen) == len(ids)) or time.monotonic() - t0 >= timeout

    node = None

    node = ControllerNode(bus, make_laws(cfg), cfg.design.design, cfg.loop, RealtimeClock(),
                          recorder=Seen(), should_stop=done, **({"fd": fd} if fd else {}))
    try:
        node.run(int(timeout / cfg.loop.period_s) + 1)  # READY protocol: never armed
    finally:
        node.shutdown()
    missing = []
    for drive, frames in wanted.items():
        parts = []
        for i, name in sorted(frames.items()):
            if i in first_seen:
                parts.append(f"{name} after {first_seen[i] * 1e3:.1f} ms")
            else:
                parts.append(f"{name} NOT seen")
                missing.append(name)
        print(f"    {drive}: {', '.join(parts)}")
    s = node.stats
    print(f"    READY protocol: {s.cycles} cycles, state {node.state.name}, "
          f"{s.frames_received} frames received, rejected {dict(s.rejected) or 0}, "
          f"input misses {s.input_misses}")
    if fd is not None:  # its frames were MAC'd on a reset counter of their own, persisted
        print(f"    fd: the probe ran on reset counter {fd.reset_counter} (persisted: the "
              "next start runs above it)")
    if missing:
        rep.line("drives", "FAIL",
                 f"not seen within {timeout} s (watchdogs.drive_seen_timeout_s): "
                 f"{', '.join(missing)}")
    elif node.state is not LifecycleState.READY:
        rep.line("drives", "FAIL", f"every drive answered, but the loop is {node.state.name}")
    else:
        rep.line("drives", "OK", f"every drive answered within {timeout} s; loop READY, "
                 "zero torque, never armed")
    sys.stdout.flush()
