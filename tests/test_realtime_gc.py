"""A real-time in-process run keeps the garbage collector out of its cycles: set-up
frozen, automatic collection off, generation 0 only, in the slack after a cycle's frames
(a full collection of the frames a run keeps took 11.8 ms at 0.5 s of a 1 kHz run and
latched OVERRUN in every 10 s run); the process's collector is restored afterwards."""

from __future__ import annotations

import gc
import threading
from dataclasses import replace

import pytest

from controller.enums import Design
from controller.spec.scenario import load_scenario
from plant_emulator.bench.harness import REALTIME_GC_EVERY_CYCLES, run_hil

# the verdict needs this host to meet the 1 ms loop's wall-clock deadlines: `make test`
# runs these alone, after the rest of the suite ran on every core
pytestmark = pytest.mark.wallclock


def test_realtime_run_collects_only_the_youngest_generation_in_its_slack():
    seen: list[tuple[bool, int]] = []  # (collector enabled, frozen objects) per cycle
    generations: list[int] = []  # collections inside the loop, by generation
    in_loop = [False]

    def should_stop() -> bool:  # polled once per cycle, inside the loop
        in_loop[0] = True
        seen.append((gc.isenabled(), gc.get_freeze_count()))
        return False

    def callback(phase: str, info: dict) -> None:
        # in the loop: after its first cycle began, while automatic collection is off (the
        # run restores it after its last cycle: what is collected after that is not the
        # loop's, whenever the machine lets it happen)
        if phase == "start" and in_loop[0] and not gc.isenabled():
            generations.append(info["generation"])

    enabled_before = gc.isenabled()
    gc.callbacks.append(callback)
    try:
        sc = replace(load_scenario("paper"), duration_s=0.3)
        run = run_hil(sc, Design.UDE, realtime=True, should_stop=should_stop)
    finally:
        gc.callbacks.remove(callback)
    # cycles run: real time, so a late wake-up skips cycles (in a full test session another
    # test's leftover thread can hold the GIL for a while): not a count to rely on
    assert seen, threading.enumerate()
    assert all(not enabled and frozen > 1000 for enabled, frozen in seen)
    # no automatic collection (it would run every ~700 allocations, several a cycle) and
    # never an older generation: at most one generation-0 collection per 100 cycles run
    assert set(generations) <= {0}
    assert len(generations) <= len(seen) // REALTIME_GC_EVERY_CYCLES + 1
    assert gc.isenabled() == enabled_before and gc.get_freeze_count() == 0
    assert len(run.frames) >= 2 * len(seen)  # each cycle run sent its SYNC and TORQUE_CMD


def test_lockstep_run_leaves_the_collector_alone():
    seen: list[bool] = []

    def should_stop() -> bool:
        seen.append(gc.isenabled())
        return False

    sc = replace(load_scenario("paper"), duration_s=0.05)
    run_hil(sc, Design.PD, should_stop=should_stop)
    assert seen and all(seen)
