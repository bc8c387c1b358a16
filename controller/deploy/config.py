"""The deployment configuration (TOML): what the controller needs on the vehicle.

Separate from the bench scenario (which also describes the true plant, the disturbance and
the metrics window), and strict: every table and key must be there, spelt as below, each
physical key with its unit in its name; an unknown, missing or wrongly typed key, or a
value out of range, is a :class:`~controller.errors.ConfigError` naming ``table.key``.

Tables (see ``configs/vehicle-can0.toml`` for a complete, commented example):

* ``[bus]`` -> :class:`BusConfig` (python-can interface, channel, bit rate, filters, extra
  python-can keyword arguments in ``[bus.options]``);
* ``[loop]`` -> :class:`controller.node.loop_config.LoopConfig` (period, input deadline, hold
  cycles, input policy, ...; the status and telemetry rates come from the DBC);
* ``[design]`` -> :class:`DesignConfig`: the design and its gains specification
  (``[design.control]``, the scenario's validated :class:`~controller.laws.design.ControlSpec`)
  and the nominal model (``[design.model]``);
* ``[watchdogs]`` -> :class:`WatchdogConfig`, ``[realtime]`` -> :class:`RealtimeConfig`,
  ``[logging]`` -> :class:`LoggingConfig`;
* ``[fd]`` -> :class:`FdConfig`, optional: the fd wire profile's reset counter file and
  keys (:func:`fd_link`).

A table maps onto a frozen dataclass by its field names, the types from its annotations
(:func:`controller.tables.dataclass_from_table`, the validation layer every file of the
project goes through); adding a table is one field of :class:`DeploymentConfig`, adding
a key is one field of its dataclass. Validation stays in each dataclass's
``__post_init__``; a message that starts with a field name is prefixed with the table.
``[bus] interface`` must be one python-can can open (:func:`can_interfaces`).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import can

from controller.enums import Design, WireProfile
from controller.errors import ConfigError
from controller.laws.design import ControlSpec
from controller.laws.model import GimbalParams
from controller.node.loop_config import LoopConfig
from controller.resources import CONFIG_PACKAGE, config_path, names
from controller.spec.scenario import (
    PROFILE_NAMES,
    control_from_table,
    nominal_from_table,
    profile_of,
)
from controller.spec.vehicle import SensorsSpec, installed_sensors_from_table, require_presets
from controller.tables import (
    Table,
    check_choice,
    check_mode_profile,
    dataclass_from_table,
    in_file,
    read_toml,
)

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")
# python-can interfaces whose bit rate is not set by the program: SocketCAN's is the
# kernel's (`ip link set can0 type can bitrate ...`), the software buses have none
BITRATE_NOT_APPLIED = {
    "socketcan": "set by the kernel: ip link set {channel} type can bitrate {bitrate}",
    "virtual": "a software bus has no bit rate (used for the bus-load figure only)",
    "udp_multicast": "a software bus has no bit rate (used for the bus-load figure only)",
}


def can_interfaces() -> frozenset[str]:
    """The python-can interface names this install can open: python-can's own
    (``can.interfaces.VALID_INTERFACES``) and those of the ``can.interface`` entry points
    (this package's ``inproc``)."""
    plugins = {ep.name for ep in entry_points(group="can.interface")}
    return frozenset(can.interfaces.VALID_INTERFACES) | plugins


@dataclass(frozen=True, slots=True)
class BusConfig:
    """[bus]: the CAN bus, as python-can names it.

    interface: python-can interface (socketcan, virtual, udp_multicast, pcan, ...).
    channel: its channel (can0, vcan0, a multicast group, ...).
    bitrate_bit_s: the bus's bit rate, bit/s: passed to interfaces that set it, compared
    with the kernel's on socketcan (``check``), and the base of the bus-load figure.
    receive_filters: install acceptance filters (python-can ``can_filters``; in the kernel
    on socketcan) for the frames the controller reads and its own IDs (a frame of an own
    ID that this node did not send is foreign: the filters must admit them).
    options: further python-can keyword arguments ([bus.options]), e.g.
    ``receive_own_messages = false``.
    wire_profile: the frame set of the bus (``relative``, the default when the key is
    absent; ``inertial``; ``fd``): what the controller sends and expects, checked against
    [design.control] stabilization.
    """

    interface: str
    channel: str
    bitrate_bit_s: int
    receive_filters: bool
    options: Mapping[str, str | int | float | bool]
    wire_profile: str | None = None

    def __post_init__(self) -> None:
        if not self.interface:
            raise ConfigError("interface must not be empty")
        known = can_interfaces()
        if self.interface not in known:
            close = difflib.get_close_matches(self.interface, sorted(known), n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"interface {self.interface!r} is not a python-can interface "
                              f"({hint}known: {', '.join(sorted(known))})")
        if not 10_000 <= self.bitrate_bit_s <= 1_000_000:
            raise ConfigError(
                f"bitrate_bit_s must be in [10000, 1000000] (classical CAN), "
                f"got {self.bitrate_bit_s!r}"
            )
        reserved = sorted({"interface", "channel", "bitrate", "can_filters"} & set(self.options))
        if reserved:
            raise ConfigError(f"options: {reserved} have their own keys in [bus]")
        if self.wire_profile is not None:
            check_choice("wire_profile", self.wire_profile, PROFILE_NAMES)

    @property
    def profile(self) -> WireProfile:
        """The wire profile (relative when wire_profile is absent)."""
        return profile_of(self.wire_profile or WireProfile.RELATIVE.profile_name)

    def bitrate_note(self) -> str | None:
        """Why bitrate_bit_s is not applied by python-can on this interface, or None."""
        note = BITRATE_NOT_APPLIED.get(self.interface)
        return None if note is None else note.format(
            channel=self.channel, bitrate=self.bitrate_bit_s
        )


@dataclass(frozen=True, slots=True)
class DesignConfig:
    """[design]: design (pd, fl, ude, ... as the Design enumeration names them), the gains
    specification [design.control] and the nominal model [design.model] the laws use
    (friction_nms_rad, and [design.model.inertia] as a scenario's [plant.inertia])."""

    design: Design
    control: ControlSpec
    model: GimbalParams


# systemd's default start timeout (DefaultTimeoutStartSec=90s) less a margin for the set-up:
# a longer wait would be killed by systemd before it ends
BUS_READY_TIMEOUT_MAX_S = 60.0


@dataclass(frozen=True, slots=True)
class WatchdogConfig:
    """[watchdogs]: the supervision of this process and of its peers.

    service_watchdog: feed systemd's watchdog (WATCHDOG=1 on $NOTIFY_SOCKET, every half
    of $WATCHDOG_USEC) from the cycles that run; without WatchdogSec= in the unit it is
    inert.
    drive_seen_timeout_s: ``check`` waits this long (s, wall clock) for every drive's
    feedback and status frames, running SYNC and zero-torque cycles (never arming).
    bus_ready_timeout_s: ``run`` waits at most this long (s, wall clock, in total) for a bus
    that is not ready at start (a SocketCAN interface absent or down, a device not yet
    there), retrying with back-off and a log line per attempt (controller.deploy.bus_ready);
    0 = one attempt. Systemd before 254 has no RestartSteps=, so a late bus is waited for
    here rather than by restarts that would exhaust the unit's start limit.
    """

    service_watchdog: bool
    drive_seen_timeout_s: float
    bus_ready_timeout_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.bus_ready_timeout_s)
                and 0.0 <= self.bus_ready_timeout_s <= BUS_READY_TIMEOUT_MAX_S):
            raise ConfigError(f"bus_ready_timeout_s must be in [0, {BUS_READY_TIMEOUT_MAX_S:g}] "
                              f"s, got {self.bus_ready_timeout_s!r}")
        if not (math.isfinite(self.drive_seen_timeout_s) and 0.0 < self.drive_seen_timeout_s <= 60):
            raise ConfigError(
                f"drive_seen_timeout_s must be in (0, 60] s, got {self.drive_seen_timeout_s!r}"
            )


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """[realtime]: the process set-up before the first cycle (controller.deploy.rt_setup); each is
    optional, each is reported at start (applied, or why not).

    sched_fifo_priority: SCHED_FIFO priority 1..99; 0 keeps SCHED_OTHER. Under SCHED_FIFO
    the loop must block in its waits (busy_poll false) unless the kernel's RT throttling
    (/proc/sys/kernel/sched_rt_runtime_us) is configured on purpose.
    cpu_affinity: CPUs the process may run on ([] = any).
    lock_memory: mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop.
    gc_freeze: collect, then gc.freeze() everything alive before the loop.
    gc_collect_every_cycles: 0 leaves the automatic collector on; N > 0 disables it and
    collects the youngest generation after every N-th cycle, when that cycle's frames are
    out (so a collection never runs between reading the feedback and sending torque).
    """

    sched_fifo_priority: int
    cpu_affinity: tuple[int, ...]
    lock_memory: bool
    gc_freeze: bool
    gc_collect_every_cycles: int

    def __post_init__(self) -> None:
        if not 0 <= self.sched_fifo_priority <= 99:
            raise ConfigError(
                f"sched_fifo_priority must be 0 (off) or 1..99, got {self.sched_fifo_priority!r}"
            )
        if any(c < 0 for c in self.cpu_affinity) or len(set(self.cpu_affinity)) != len(
            self.cpu_affinity
        ):
            raise ConfigError(f"cpu_affinity must be distinct CPU numbers, got {self.cpu_affinity}")
        if self.gc_collect_every_cycles < 0:
            raise ConfigError(
                f"gc_collect_every_cycles must be >= 0, got {self.gc_collect_every_cycles!r}"
            )


@dataclass(frozen=True, slots=True)
class LoggingConfig:
    """[logging]: level: the `logging` level of the process's own lines (stderr / journal).
    bus_log: a bus log of every frame sent and received ("" = none), the format by its
    extension, flushed once per control period (controller.wire.bus_log), stamped in epoch time
    in real time. bus_log_max_bytes: start a new numbered file past this size (0 = one
    file). stats_interval_s: a cycle-statistics line every this many seconds (0 = only at
    the end)."""

    level: str
    bus_log: str
    bus_log_max_bytes: int
    stats_interval_s: float

    def __post_init__(self) -> None:
        if self.level not in LOG_LEVELS:
            raise ConfigError(f"level must be one of {LOG_LEVELS}, got {self.level!r}")
        if self.bus_log_max_bytes < 0:
            raise ConfigError(f"bus_log_max_bytes must be >= 0, got {self.bus_log_max_bytes!r}")
        if not (math.isfinite(self.stats_interval_s) and self.stats_interval_s >= 0.0):
            raise ConfigError(f"stats_interval_s must be >= 0, got {self.stats_interval_s!r}")


def _design_from_table(table: Table) -> DesignConfig:
    """[design] through the scenario's own validation of the model and the spec."""
    design = table.enum("design", Design)
    model = table.table("model")
    nominal = nominal_from_table(model)
    model.close()
    control = control_from_table(table.table("control"))
    table.close()
    return DesignConfig(design=design, control=control, model=nominal)


SUPERVISION_PRESETS = ("bench", "vehicle")


@dataclass(frozen=True, slots=True)
class SupervisionSettings:
    """[supervision]: the safety supervision (controller.node.supervision_config).

    preset: "bench" (the paper's: soft start, slew limit and setpoint ramp off) or
    "vehicle" (all three on); the plausibility thresholds always derive from [design]
    (torque limit, nominal inertia) and the encoder's resolution (the DBC).
    operator_heartbeat: true = no verified OPERATOR_AUTH for operator_timeout_s disarms
    through a controlled stop; false switches the heartbeat off (explicitly, never by
    default). imu_timeout_s: VEHICLE_RATES silent this long -> IMU_TIMEOUT, zero vehicle
    rates. controlled_stop_s: how long a controlled stop holds the measured angles.
    """

    preset: str
    operator_heartbeat: bool
    operator_timeout_s: float
    imu_timeout_s: float
    controlled_stop_s: float

    def __post_init__(self) -> None:
        if self.preset not in SUPERVISION_PRESETS:
            raise ConfigError(f"preset must be one of {SUPERVISION_PRESETS}, got {self.preset!r}")
        for name in ("operator_timeout_s", "imu_timeout_s", "controlled_stop_s"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True, slots=True)
class SecurityConfig:
    """[security]: the operator key (controller.wire.secoc).

    key_file: the 16-byte operator key, hex, in a file of mode 0600 or stricter, outside
    the repository ("" = no key: nothing can arm the loop but ``--arm`` on a bench).
    key_kcv_hex: its key check value (the first 3 bytes of AES-CMAC(key, 0^16), hex),
    checked at start-up: a wrong key file is a start-up error, not a silent rejection of
    every operator frame. allow_bench_key: accept the committed bench key on an interface
    other than "virtual" (a bench between processes; never on a vehicle).
    freshness_tolerance_s: on the wall clock, the operator's freshness follows its clock
    (1 ms ticks since the epoch); at start the controller accepts nothing older than its
    own clock less this skew, so frames recorded before a restart are stale, s.
    freshness_file: the persisted reset counter and operator freshness floor
    (controller.deploy.freshness_store): a command that acts is written there before it
    acts, so none is accepted again after a restart ("" = none: allowed without a key_file,
    where no command is authenticated, and on the virtual interface, where nothing outlives
    the process).
    """

    key_file: str
    key_kcv_hex: str
    allow_bench_key: bool
    freshness_tolerance_s: float
    freshness_file: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.freshness_tolerance_s) and self.freshness_tolerance_s > 0):
            raise ConfigError(
                f"freshness_tolerance_s must be > 0, got {self.freshness_tolerance_s!r}"
            )


FD_KEY_NODES = ("ctrl", "drv_phi", "drv_psi", "drv_theta", "pgyro", "imu")
"""The [fd] key prefixes: the fd profile's MAC'd senders (controller.wire.fd_keys)."""


@dataclass(frozen=True, slots=True)
class FdConfig:
    """[fd] (only for the fd wire profile; absent on a classical bus): the controller's
    persisted reset counter and the six senders' keys (controller.wire.fd_keys), each a
    file and its key check value, held as [security]'s operator key (mode 0600, outside the
    repository; the committed bench keys only where the operator's bench key is allowed).

    reset_counter_file: where the reset counter is incremented and fsync'd at every start,
    before the first MAC'd frame (a directory the service may write; it must survive
    reboots: the freshness of every MAC'd frame depends on it never going back).
    <node>_key_file / <node>_key_kcv_hex: node ctrl (TORQUE_CMD_FD, FRESHNESS_SYNC),
    drv_phi / drv_psi / drv_theta (AXIS_FD_*), pgyro (PLATFORM_RATES_FD), imu (CASE_RATES_FD).
    """

    reset_counter_file: str
    ctrl_key_file: str
    ctrl_key_kcv_hex: str
    drv_phi_key_file: str
    drv_phi_key_kcv_hex: str
    drv_psi_key_file: str
    drv_psi_key_kcv_hex: str
    drv_theta_key_file: str
    drv_theta_key_kcv_hex: str
    pgyro_key_file: str
    pgyro_key_kcv_hex: str
    imu_key_file: str
    imu_key_kcv_hex: str

    def __post_init__(self) -> None:
        if not self.reset_counter_file:
            raise ConfigError("reset_counter_file must not be empty")
        for node in FD_KEY_NODES:
            if not getattr(self, f"{node}_key_file"):
                raise ConfigError(f"{node}_key_file must not be empty")
            kcv = str(getattr(self, f"{node}_key_kcv_hex")).lower()
            if len(kcv) != 6 or any(ch not in "0123456789abcdef" for ch in kcv):
                raise ConfigError(f"{node}_key_kcv_hex must be 6 hex characters, got {kcv!r}")

    def key_refs(self):
        """DBC node -> (file, KCV) for controller.wire.fd_keys.load_fd_keys."""
        from controller.wire.fd_keys import KeyRef

        return {node.upper(): KeyRef(getattr(self, f"{node}_key_file"),
                                     getattr(self, f"{node}_key_kcv_hex"))
                for node in FD_KEY_NODES}


@dataclass(frozen=True, slots=True)
class DeploymentConfig:
    """The whole file: one field per table (metadata "exclude": fields of the table's
    dataclass that are not configured here; "parse": a parser of its own)."""

    bus: BusConfig
    loop: LoopConfig = field(  # a deployment always times its cycles (cycle_timing)
        metadata={"exclude": ("status_every", "telemetry_every", "wire_profile",
                              "cycle_timing")})
    design: DesignConfig = field(metadata={"parse": _design_from_table})
    watchdogs: WatchdogConfig
    realtime: RealtimeConfig
    logging: LoggingConfig
    supervision: SupervisionSettings
    security: SecurityConfig
    fd: FdConfig | None = field(default=None, metadata={"optional": True})
    sensors: SensorsSpec | None = field(default=None,
                                        metadata={"optional": True,
                                                  "parse": installed_sensors_from_table})


def supervision_config(cfg: DeploymentConfig):
    """The controller's SupervisionConfig: thresholds from [design], settings from
    [supervision]."""
    from controller.node.supervision_config import SupervisionConfig

    limit, nominal = cfg.design.control.torque_limit_nm, cfg.design.model
    sup = cfg.supervision
    base = (SupervisionConfig.vehicle if sup.preset == "vehicle" else SupervisionConfig.bench)(
        limit, nominal
    )
    return dataclasses.replace(
        base,
        operator_timeout_s=sup.operator_timeout_s if sup.operator_heartbeat else None,
        imu_timeout_s=sup.imu_timeout_s,
        controlled_stop_s=sup.controlled_stop_s,
    )


def operator_gate(cfg: DeploymentConfig, *, wall_clock: bool):
    """The controller's operator gate: the key of [security]; the persisted freshness
    (freshness_file: its reset counter incremented now, its floor kept, every command
    written before it acts); on the wall clock also a floor at this instant less the
    tolerated skew, with the clock as the freshness reference."""
    import time

    from controller.deploy.freshness_store import FreshnessStore
    from controller.node.operator import OperatorGate
    from controller.wire import secoc

    key = operator_key(cfg)
    floor, persist = 0, None
    if cfg.security.freshness_file:
        store = FreshnessStore(cfg.security.freshness_file)
        floor = store.start().operator_freshness
        persist = store.persist
    elif key is not None and cfg.bus.interface != "virtual":
        raise ConfigError(
            "[security] freshness_file is required with a key_file off the virtual bus "
            "(without it a command recorded before a restart is accepted after it)"
        )
    if not wall_clock:
        return OperatorGate(key, verifier=secoc.FreshnessVerifier(floor), persist=persist)
    ticks = lambda: secoc.wall_clock_ticks(time.time_ns())  # noqa: E731
    tolerance = round(cfg.security.freshness_tolerance_s / secoc.FRESHNESS_TICK_S)
    clock_floor = secoc.FreshnessVerifier.from_clock(ticks(), tolerance).last_accepted
    verifier = secoc.FreshnessVerifier(max(floor, clock_floor))
    return OperatorGate(key, verifier=verifier, clock_ticks=ticks, persist=persist)


def operator_key(cfg: DeploymentConfig):
    """The loaded operator key (None without a key file): controller.wire.secoc.load_key's
    checks (missing file, content, mode, KCV, the bench key off the bench) are start-up
    errors naming the file, never the key."""
    if not cfg.security.key_file:
        return None
    from controller.deploy.key_access import unreadable_reason
    from controller.wire.secoc import load_key

    unreadable = unreadable_reason(cfg.security.key_file)
    if unreadable is not None:  # the user, the owner and the mode, not a bare EACCES
        raise ConfigError(unreadable)
    bench_ok = cfg.security.allow_bench_key or cfg.bus.interface == "virtual"
    return load_key(
        cfg.security.key_file,
        expected_kcv_hex=cfg.security.key_kcv_hex,
        allow_bench_key=bench_ok,
    )


def fd_link(cfg: DeploymentConfig, period_s: float):
    """The controller's side of the fd profile (controller.node.fd_link.FdLink): [fd]'s six
    keys checked as the operator key is (errors name the file and node, never the key), and
    its reset counter file read (required unless all six are bench keys: any sender's)."""
    from controller.node.fd_link import FdLink
    from controller.wire.fd_freshness import ResetCounterFile

    keys = fd_keys(cfg)
    operator = operator_key(cfg)
    shared = None if operator is None else keys.sender_holding(operator)
    if shared is not None:
        raise ConfigError(f"{cfg.security.key_file}: the operator key is [fd]'s {shared} key "
                          "(the operator console could sign that node's frames): every "
                          "sender needs a key of its own")
    store = ResetCounterFile(cfg.fd.reset_counter_file, required=not keys.all_bench)
    store.read()  # missing (keys of their own) or bad: a start-up error before any bus
    return FdLink(keys, store, period_s)


def fd_keys(cfg: DeploymentConfig, interface: str | None = None):
    """The six keys of [fd] (controller.wire.fd_keys.FdKeys), loaded and checked as the
    operator key is; the committed bench keys only with [security] allow_bench_key or on the
    virtual interface (``interface``: the bus of the node that loads them, default the
    configuration's)."""
    if cfg.fd is None:
        raise ConfigError("the fd wire profile needs an [fd] table (reset counter, keys)")
    from controller.deploy.key_access import unreadable_reason
    from controller.wire.fd_keys import load_fd_keys

    refs = cfg.fd.key_refs()
    for ref in refs.values():
        unreadable = unreadable_reason(ref.path)
        if unreadable is not None:
            raise ConfigError(unreadable)
    on = cfg.bus.interface if interface is None else interface
    return load_fd_keys(refs, allow_bench_key=cfg.security.allow_bench_key or on == "virtual")


# ----------------------------------------------------------------------------- mapping


def table_from_dict(cls: type, data: Any, path: str, exclude: tuple[str, ...] = ()) -> Any:
    """The frozen dataclass `cls` from the TOML table `data` named `path`
    (controller.tables.dataclass_from_table: one key per field, typed by the annotations,
    ``X | None`` optional, the dataclass's own errors prefixed with ``path``)."""
    return dataclass_from_table(cls, Table(data, path), exclude)


def config_from_dict(data: dict[str, Any]) -> DeploymentConfig:
    """Build and validate a DeploymentConfig from parsed TOML."""
    root = Table(data, "")
    hints = typing.get_type_hints(DeploymentConfig)
    kwargs = {}
    for f in dataclasses.fields(DeploymentConfig):
        cls = hints[f.name]
        if f.metadata.get("optional"):
            if f.name not in data:  # an optional table ([fd]) absent: None
                continue
            (cls,) = (a for a in typing.get_args(cls) if a is not type(None))
        table = root.table(f.name)
        parse = f.metadata.get("parse")
        if parse is not None:
            kwargs[f.name] = parse(table)
        else:
            kwargs[f.name] = dataclass_from_table(cls, table, f.metadata.get("exclude", ()))
    root.close()
    bus, design = kwargs["bus"], kwargs["design"]
    fd_profile = bus.profile is WireProfile.FD
    if fd_profile != (kwargs.get("fd") is not None):  # the profile and its link agree
        raise ConfigError('bus.wire_profile "fd" needs an [fd] table (reset counter, keys)'
                          if fd_profile else
                          f'fd: an [fd] table is for bus.wire_profile = "fd" (this bus is '
                          f'{bus.profile.profile_name!r})')
    check_mode_profile("design.control.stabilization", design.control.stabilization,
                       "bus.wire_profile", bus.profile.profile_name)
    if bus.profile is not WireProfile.RELATIVE and bus.interface != "virtual":
        require_presets(data.get("sensors"), bus.profile.profile_name, bus.interface)
    kwargs["loop"] = dataclasses.replace(kwargs["loop"], wire_profile=bus.profile)
    return DeploymentConfig(**kwargs)


def resolve_config_path(name_or_path: str | Path) -> Path:
    """A file path, or the name of a shipped example (``emulator``, ``vehicle-can0``)."""
    path = Path(name_or_path)
    if path.suffix or path.exists() or any(sep in str(name_or_path) for sep in "/\\"):
        return path
    if str(name_or_path) not in names(CONFIG_PACKAGE):
        raise ConfigError(
            f"no configuration file {name_or_path!r} and no shipped example of that name "
            f"(examples: {', '.join(names(CONFIG_PACKAGE))})"
        )
    return config_path(str(name_or_path))


def load_raw(name_or_path: str | Path) -> tuple[Path, dict[str, Any]]:
    """The parsed TOML of a configuration (file path or shipped example name)."""
    path = resolve_config_path(name_or_path)
    return path, read_toml(path, "configuration")


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Override ``table.key`` (or ``table.sub.key``) of parsed TOML in place; the tables on
    the way must exist (a misspelt table is an error here, a misspelt key at validation)."""
    *tables, key = dotted.split(".")
    if not tables or not key:
        raise ConfigError(f"an override names table.key, got {dotted!r}")
    node = data
    for i, name in enumerate(tables):
        node = node.get(name) if isinstance(node, dict) else None
        if not isinstance(node, dict):
            raise ConfigError(f"override {dotted}: no table [{'.'.join(tables[: i + 1])}]")
    node[key] = value


def parse_override(text: str) -> tuple[str, Any]:
    """``table.key=VALUE`` with VALUE in TOML syntax (``loop.period_s=0.002``,
    ``bus.channel="can1"``; a bare word is taken as a string)."""
    dotted, sep, value_text = text.partition("=")
    if not sep:
        raise ConfigError(f"an override is table.key=VALUE, got {text!r}")
    try:
        value = tomllib.loads(f"v = {value_text}")["v"]
    except tomllib.TOMLDecodeError:
        value = value_text
    return dotted.strip(), value


def load_config(
    name_or_path: str | Path, overrides: list[tuple[str, Any]] | None = None
) -> tuple[Path, DeploymentConfig]:
    """Load, override (``(table.key, value)`` pairs, applied in order) and validate."""
    path, data = load_raw(name_or_path)
    with in_file(path):
        for dotted, value in overrides or ():
            set_key(data, dotted, value)
        return path, config_from_dict(data)
