"""`gimbal-controller run`: the controller's loop on its bus, from a deployment config.

Vehicle-safe defaults: the wall clock, until stopped (SIGTERM / Ctrl-C: a last
zero-torque cycle and a final CTRL_STATUS, exit 128 + signal). The lockstep clock
(``--lockstep``) and a fixed length (``--duration``) are explicit bench options.
It starts in INIT, stays in READY (zero torque) until an operator arm (or ``--arm``).
A bus not ready at start is waited for (watchdogs.bus_ready_timeout_s, with back-off);
a run that ends in FAULT exits 5 (controller.cli.EXIT_CODES).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from pathlib import Path

from controller.cli.common import (
    add_config_arguments,
    kv,
    load_from_args,
    log,
    make_laws,
    run_deferring_stops,
    setup_logging,
    wire_identity,
)
from controller.numbers import RUN_S

RUN_FOREVER_CYCLES = 2**62  # "until stopped": 1.4e11 years at 1 kHz


def add_subparser(sub, name: str) -> None:
    p = sub.add_parser(name, help="run the controller (wall clock, until stopped)",
                       description=__doc__)
    add_config_arguments(p)
    p.add_argument("--lockstep", action="store_true",
                   help="bench: the lockstep clock (each cycle waits for the feedback)")
    p.add_argument("--duration", type=RUN_S, default=None, metavar="S",
                   help="bench: stop after this long (s; default: run until stopped)")
    p.add_argument("--arm", action="store_true",
                   help="bench: arm at start without an operator frame, and without the "
                        "operator heartbeat (there is no operator)")
    p.add_argument("--log", type=Path, default=None,
                   help="log all traffic (format by extension; overrides logging.bus_log)")
    p.add_argument("--json", action="store_true", help="print the statistics as JSON")
    p.set_defaults(func=_do)


class CycleHooks:
    """Called after every cycle that ran: state and fault lines, the service watchdog,
    the collector in the slack, the periodic statistics line, and in real time the
    Design-4 -> Design-3 fallback (controller.node.fallback; None: none)."""

    def __init__(self, notifier, collector, stats_every_cycles: int, fallback=None) -> None:
        self.notifier = notifier
        self.collector = collector
        self.stats_every = stats_every_cycles
        self.fallback = fallback
        self._last: tuple | None = None
        self._blocker: str | None = None

    def __call__(self, k: int, node) -> None:
        fallback = self.fallback
        if fallback is not None:
            switches = fallback.switches
            fallback(k, node)
            if fallback.switches != switches:  # the switch itself shows in the state line
                to = fallback.slow if fallback.state.fallen_back else fallback.fast
                log.warning(kv("design_fallback", cycle=k, to=to.name,
                               fallen_back=fallback.state.fallen_back))
        now = (node.state, int(node.faults), node.design)
        if now != self._last:
            self._changed(k, node, now)
        blocker = node.arm_blocker() if node.state.name == "READY" else None
        if blocker != self._blocker:
            self._blocker = blocker
            if blocker is not None:  # refusing to arm: say why (once per reason)
                log.info(kv("arm_refused", cycle=k, reason=blocker.replace(" ", "_")))
        self.notifier.cycle(time.monotonic())
        self.collector.cycle()
        if self.stats_every and k and k % self.stats_every == 0:
            log.info(stats_line(node))

    def _changed(self, k: int, node, now: tuple) -> None:
        from controller.wire.samples import ControllerFault

        state, faults, design = now
        old_state, old_faults, old_design = self._last or (None, 0, None)
        self._last = now
        log.info(kv("state", cycle=k, state=state.name,
                    previous=old_state.name if old_state is not None else "-",
                    design=design.name, faults=f"0x{faults:02X}"))
        new = faults & ~old_faults
        if new:
            names = "|".join(f.name for f in ControllerFault if f & new and f.name)
            log.warning(kv("fault", cycle=k, bits=f"0x{new:02X}", names=names,
                           state=state.name))
        self.notifier.status(f"{state.name} design={design.name} faults=0x{faults:02X} "
                             f"cycle={k}")


def stats_line(node) -> str:
    s = node.stats
    late = s.lateness_s.summary_us()
    comp = s.compute_s.summary_us()
    return kv("stats", cycles=s.cycles, state=node.state.name,
              missed_deadlines=s.missed_deadlines, input_misses=s.input_misses,
              held=s.held_cycles, send_errors=s.send_errors, recv_errors=s.recv_errors,
              lateness_p99_us=late["p99"], lateness_max_us=late["max"],
              compute_p99_us=comp["p99"], compute_max_us=comp["max"])


def exit_code(final_state: str, signum: int | None) -> int:
    """128 + N when stopped by signal N (a requested stop, whatever the state: its state
    is in the event=stop line); else 5 for a run that ended in FAULT, 4 for one that ended
    in INIT (no drive answered: the bus or its peers failed), 0 otherwise."""
    from controller.cli import EXIT_BUS, EXIT_FAULT, EXIT_OK, SIGNAL_BASE

    if signum is not None:
        return SIGNAL_BASE + signum
    return {"FAULT": EXIT_FAULT, "INIT": EXIT_BUS}.get(final_state, EXIT_OK)


def _open_bus(cfg, notifier):
    """The configured bus, waited for while it is not ready (a log line per attempt, the
    unit's STATUS= says so), at most watchdogs.bus_ready_timeout_s."""
    from controller.deploy.bus_ready import wait_for_bus

    def attempt(a) -> None:
        log.warning(kv("bus_wait", attempt=a.number, reason=a.reason,
                       waited_s=f"{a.waited_s:.2f}",
                       retry_in_s=f"{a.retry_in_s:.2f}" if a.retry_in_s is not None else "none",
                       timeout_s=cfg.watchdogs.bus_ready_timeout_s))
        notifier.status(f"waiting for the bus (attempt {a.number}): {a.reason}")

    return wait_for_bus(cfg.bus, cfg.watchdogs.bus_ready_timeout_s, on_attempt=attempt)


def _fd_link(cfg, period_s: float):
    """The fd profile's link from [fd] (its six keys loaded and checked, the reset counter
    file read; the counter is advanced when the node starts), or None on a classical bus."""
    from controller.deploy.config import fd_link
    from controller.enums import WireProfile

    if cfg.bus.profile is not WireProfile.FD:
        return None
    link = fd_link(cfg, period_s)
    log.info(kv("fd_keys", kcvs=",".join(f"{n}:{k}" for n, k in link.keys.kcvs().items()),
                bench=link.keys.any_bench, reset_counter_file=cfg.fd.reset_counter_file))
    return link


def _fallback(cfg, period_s: float):
    """The real-time node's Design-4 -> Design-3 fallback, its limits logged (a lockstep
    bench run has none: its frames do not depend on the machine's speed)."""
    from controller.enums import WireProfile
    from controller.node.fallback import monitor_for

    gyro = cfg.bus.profile is not WireProfile.RELATIVE  # the direct source can run
    monitor = monitor_for(cfg.design.model, cfg.design.control, cfg.sensors, period_s,
                          direct=gyro)

    def ms(lim) -> str:
        return ("none" if lim is None else
                f"{lim.fall_back_latency_s * 1e3:.3f}/{lim.come_back_latency_s * 1e3:.3f}")

    log.info(kv("design_fallback_limits", relative_ms=ms(monitor.limits),
                direct_ms=ms(monitor.direct_limits),
                window_cycles=monitor.limits.window_cycles))
    return monitor


def _do(args: argparse.Namespace) -> int:
    return run_deferring_stops("gimbal-controller", args, _run)


def _run(args: argparse.Namespace, stop) -> int:
    from dataclasses import replace

    from controller.cli.options import package_version
    from controller.deploy.config import operator_gate, supervision_config
    from controller.deploy.rt_setup import SlackCollector, apply_realtime
    from controller.deploy.sdnotify import Notifier
    from controller.enums import OperatorCommandKind
    from controller.laws.model import ZERO3
    from controller.node.clock import LockstepClock, RealtimeClock
    from controller.node.operator import OperatorEvent
    from controller.node.runtime import ControllerNode, format_timing_us
    from controller.node.stabilization import InertialSetup
    from controller.wire.bus_log import open_writer

    path, cfg = load_from_args(args)
    if args.duration is not None:  # a bench run's length, bounded as a scenario's
        from controller.spec.scenario import check_run_duration

        check_run_duration("--duration", args.duration, cfg.loop.period_s)
    setup_logging(cfg.logging.level)
    period = cfg.loop.period_s
    lockstep = args.lockstep
    version, hash_label, digest = wire_identity(cfg.bus.profile)
    log.info(kv("start", version=package_version(), config=path, dbc=version,
                **{hash_label.replace(" ", "_").replace("-", "_").lower(): digest[:16]},
                design=cfg.design.design.name, period_s=period,
                clock="lockstep" if lockstep else "realtime",
                duration_s=args.duration if args.duration is not None else "until-stopped",
                bus=f"{cfg.bus.interface}:{cfg.bus.channel}"))
    # a missing, wrong or too open key file stops here, before the bus: no frame, no torque
    gate = operator_gate(cfg, wall_clock=not lockstep)
    key = gate.key
    log.info(kv("operator_key", kcv=key.kcv_hex if key else "none",
                bench=bool(key and key.is_bench)))
    fd = _fd_link(cfg, period)  # the fd profile's keys: checked here too, before the bus
    fallback = None if lockstep else _fallback(cfg, period)  # its numpy, before the bus
    notifier = Notifier.from_env(watchdog=cfg.watchdogs.service_watchdog)
    bus, notes = _open_bus(cfg, notifier)
    for note in notes:
        log.info(kv("bus", note=note))
    writer = None
    node = None
    try:
        clock = LockstepClock() if lockstep else RealtimeClock()
        if cfg.logging.bus_log:
            writer = open_writer(
                cfg.logging.bus_log,
                lockstep=lockstep,
                flush_period_s=period,
                time_offset_s=None if lockstep else (lambda: clock.epoch_origin_s),
                max_bytes=cfg.logging.bus_log_max_bytes,
                # a full disk ends the log, not the loop: one ERROR line, the run goes on
                on_error=lambda line: log.error(kv("bus_log_failed", error=line)),
            )
            log.info(kv("bus_log", path=cfg.logging.bus_log,
                        stamps="virtual" if lockstep else "epoch",
                        max_bytes=cfg.logging.bus_log_max_bytes))
        collector = SlackCollector(cfg.realtime.gc_collect_every_cycles)
        stats_every = int(round(cfg.logging.stats_interval_s / period))
        supervision = supervision_config(cfg)
        if args.arm:
            supervision = replace(supervision, operator_timeout_s=None)
        node = ControllerNode(
            bus,
            make_laws(cfg),
            cfg.design.design,
            cfg.loop,
            clock,
            supervision=supervision,
            operator=gate,
            recorder=writer,
            on_cycle=CycleHooks(notifier, collector, stats_every, fallback),
            should_stop=stop.requested,
            inertial=InertialSetup.from_spec(cfg.design.model, cfg.design.control,
                                              cfg.sensors),
            fd=fd,
        )
        if args.arm:
            node.request(OperatorEvent(OperatorCommandKind.ARM, cfg.design.design, ZERO3, 0))
        for step in apply_realtime(cfg.realtime, busy_poll=cfg.loop.busy_poll):
            (log.info if step.applied or not step.requested else log.warning)(step.line())
        cycles = (RUN_FOREVER_CYCLES if args.duration is None
                  else int(round(args.duration / period)))
        notifier.ready(f"running {cfg.design.design.name} at {1 / period:.0f} Hz")
        try:
            stats = node.run(cycles)
        finally:
            final_state = node.state  # the loop's, before the stop disarms it
            node.shutdown()
            node.final_status()
            notifier.stopping("zero torque sent")
    finally:
        if writer is not None:
            writer.stop()
        bus.shutdown()
        notifier.close()
    reason = (signal.Signals(stop.signum).name if stop.signum is not None
              else "no_peer" if stats.peer_absent else "duration")
    log.info(kv("stop", reason=reason, cycles=stats.cycles, state=final_state.name,
                faults=f"0x{int(node.faults):02X}", missed_deadlines=stats.missed_deadlines,
                input_misses=stats.input_misses))
    summary = {
        "state": final_state.name,
        "fault_bits": int(node.faults),
        "cycles": stats.cycles,
        "missed_deadlines": stats.missed_deadlines,
        "input_misses": stats.input_misses,
        "fault_cycles": list(stats.fault_cycles),
        "frames_sent": stats.frames_sent,
        "frames_received": stats.frames_received,
        "send_errors": stats.send_errors,
        "recv_errors": stats.recv_errors,
        "lockstep_timeouts": stats.lockstep_timeouts,
        "last_torque_nm": list(node.last_torque_nm),
        "timing_us": stats.timing_us(),
    }
    code = exit_code(final_state.name, stop.signum)
    if stop.signum is None and final_state.name == "INIT":
        why = ("no drive answered" if not stats.frames_received else
               f"the drives never made it READY ({stats.frames_received} frames received)")
        if stats.lockstep_timeouts:
            stopped = ", the run stopped there" if stats.peer_absent else ""
            why += (f" ({stats.lockstep_timeouts} lockstep waits ran out{stopped}: is the "
                    f"emulator started, and not gone after its idle timeout?)")
        print(f"gimbal-controller: error: the run ended in INIT after {stats.cycles} cycles: "
              f"{why}", file=sys.stderr)
    if stop.signum is not None:
        print(f"gimbal-controller: stopped by {reason} after {stats.cycles} cycles",
              file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
        return code
    timing = summary.pop("timing_us")
    print(" ".join(f"{k}={v}" for k, v in summary.items()))
    print("\n".join(format_timing_us(timing)))
    return code
