"""Fault injection at the plant layer: a seeded, deterministic fault model for frames on
any python-can bus (imports only controller and log_io).

* spec: FaultSpec / FaultPlan, parsed from the scenario's ``[faults]`` table or ``--fault``
* frames: pure frame transforms (corrupt, rewrite signals with a valid CRC, seeded draws)
* injector: FaultInjector, the plan applied at one point of a bus
* bus: FaultBus, a bus wrapper for a node's own frames (the emulator uses it)
* proxy: FaultProxy, two buses joined through one injector (``gimbal-hil proxy``)
* campaign: random plans for soak runs
"""

from plant_emulator.faults.bus import FaultBus
from plant_emulator.faults.injector import FaultInjector
from plant_emulator.faults.spec import (
    KINDS,
    FaultPlan,
    FaultSpec,
    fault_from_dict,
    parse_fault_arg,
    plan_from_args,
    plan_from_table,
)

__all__ = [
    "KINDS",
    "FaultBus",
    "FaultInjector",
    "FaultPlan",
    "FaultSpec",
    "fault_from_dict",
    "parse_fault_arg",
    "plan_from_args",
    "plan_from_table",
]
