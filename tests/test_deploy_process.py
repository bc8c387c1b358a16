"""The controller as the vehicle runs it: `gimbal-controller run --config FILE` as an OS
process against `gimbal-emulator` on udp_multicast in a private network namespace
(tests/netns.py), ended by SIGTERM: exit 143, and its log ends with a zero-torque
TORQUE_CMD and a final CTRL_STATUS. In lockstep (deterministic: armed, commanding torque
when the signal comes) and on the wall clock, the vehicle's default (its log in epoch
time; how far it gets on a loaded shared machine is the machine's business)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from netns import ScriptResult, run_script, unavailable

from controller.enums import LifecycleState
from controller.laws.model import ZERO3
from controller.wire.codec import Decoded, Decoder
from controller.wire.samples import ControllerStatus, TorqueCommand
from controller.wire.specs import CTRL_STATUS, TORQUE_CMD, frame_id
from plant_emulator.log_io import read_log

# the verdict needs this host to meet the 1 ms loop's wall-clock deadlines: `make test`
# runs these alone, after the rest of the suite ran on every core
pytestmark = pytest.mark.wallclock

SCRIPT = """
emulator --idle-timeout 30 > emu.json 2> emu.err &
E=$!
wait_members 1 $E
"$PY" -m controller.cli run --config emulator -i udp_multicast -c "$GROUP" --arm \
    --log ctrl.log {extra} > ctrl.txt 2> ctrl.err &
C=$!
# until stopped: let it start (a loaded machine may take seconds: the wall-clock run
# computes its fallback limits first) and run a while
for i in $(seq 300); do grep -q "{ready}" ctrl.err && break; sleep 0.1; done
sleep 1
kill -TERM $C
report controller wait $C
kill -TERM $E
report emulator wait $E
"""


@pytest.fixture(autouse=True)
def _netns_available() -> None:
    reason = unavailable()
    if reason:
        pytest.skip(reason)


def _ends_with_zero_torque_and_final_status(res: ScriptResult, log: Path):
    assert res.status == {"controller": 143, "emulator": 143}, res.diagnostics()
    err = res.text("ctrl.err")
    assert "event=start" in err and "event=stop reason=SIGTERM" in err, res.diagnostics()
    assert "Traceback" not in err
    frames = read_log(log).frames
    decoder = Decoder()  # over the whole log in order: it follows SYNC (the CRC freshness)
    decoded = [decoder.decode(f.msg) for f in frames]
    last_two = [f.msg for f in frames[-2:]]
    assert [m.arbitration_id for m in last_two] == [frame_id(TORQUE_CMD), frame_id(CTRL_STATUS)]
    torque, status = decoded[-2:]
    assert isinstance(torque, Decoded) and isinstance(torque.sample, TorqueCommand)
    assert torque.sample.torque_nm == ZERO3
    assert isinstance(status, Decoded) and isinstance(status.sample, ControllerStatus)
    assert status.sample.state is not LifecycleState.ACTIVE  # the stop disarmed it
    return frames, status.sample, decoded


def test_sigterm_ends_a_lockstep_run_with_zero_torque_and_a_final_status(tmp_path):
    res = run_script(SCRIPT.format(extra="--lockstep", ready="state=ACTIVE"), tmp_path)
    frames, status, decoded = _ends_with_zero_torque_and_final_status(res, tmp_path / "ctrl.log")
    assert status.state is LifecycleState.READY and status.fault_bits & 0x01 == 0
    assert "clock=lockstep" in res.text("ctrl.err")
    assert "design_fallback" not in res.text("ctrl.err")  # lockstep: no latency fallback
    torques = [d for f, d in zip(frames, decoded, strict=True) if f.msg.arbitration_id == 0x100]
    # it was armed and commanding torque until the signal came
    assert any(d.sample.torque_nm != ZERO3 for d in torques[:-1] if isinstance(d, Decoded))
    assert frames[0].msg.timestamp == 0.0  # lockstep: the virtual time


def test_sigterm_ends_a_wall_clock_run_with_zero_torque_and_a_final_status(tmp_path):
    t_start = time.time()
    res = run_script(SCRIPT.format(extra="", ready="event=state"), tmp_path)
    frames, _, _ = _ends_with_zero_torque_and_final_status(res, tmp_path / "ctrl.log")
    err = res.text("ctrl.err")
    assert "clock=realtime" in err and "duration_s=until-stopped" in err
    # the Design-4 -> Design-3 fallback's limits (controller.node.fallback): relative; none
    # for the direct source, which the relative profile cannot run (no platform gyro)
    assert "event=design_fallback_limits relative_ms=0.990/0.752 direct_ms=none" \
        in err, err
    assert len(frames) > 100, res.diagnostics()  # it ran for a while, not one cycle
    # real time: the log is in epoch time, lining up with a candump taken beside it
    assert t_start - 5 < frames[0].msg.timestamp < frames[-1].msg.timestamp < time.time() + 5
