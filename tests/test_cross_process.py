"""The controller and the emulator as separate OS processes (`gimbal-controller`,
`gimbal-emulator`) on python-can's udp_multicast bus, in lockstep, inside a private network
namespace (tools/netns-run.sh; never on the host's network) -- issue 4, item 6 and the
loss checks:

(a) the cross-process run gives exactly the one-process run's frames (harness.run_hil);
(b) a dead emulator (it stops after N SYNCs, or is SIGKILLed) drives the controller to
    FAULT with FEEDBACK_TIMEOUT and zero torque from the fault on;
(c) a SIGKILLed controller makes the emulator remove torque after --idle-timeout, also
    while another node keeps talking on the bus.

Needs `unshare`, `ip` and msgpack (python-can[multicast]); skipped with the reason when
any is missing or a network namespace cannot be made. Each test gets its own namespace.
(b) uses `gimbal-emulator --max-cycles` and `gimbal-controller --lockstep-wait`: after
max_hold_cycles the controller waits lockstep_wait per cycle for a dead peer (2 s default).
The last test needs EmulatorNode.serve to time out on SYNCs only, not on any frame.
"""

from __future__ import annotations

import json

import pytest
from bus_checks import (
    DRIVE_STOP_IDS,
    STOP_FRAMES,
    assert_same_admitted_frames,
    check_drives_stopped,
    check_fault_after_feedback_loss,
    check_final_json,
    decode,
    read_log,
    wire,
)
from netns import CHATTER_ID, ScriptResult, run_script, unavailable

from controller.cli import EXIT_FAULT  # a run that ends in FAULT
from controller.enums import Design, DriveState, LifecycleState
from controller.laws.model import ZERO3
from controller.wire.samples import ControllerFault, DriveStatus, TorqueCommand
from controller.wire.specs import MESSAGE_NAMES, frame_id
from plant_emulator.bench.harness import RunResult, run_hil
from plant_emulator.plant.emulator import EmulatorConfig

# the verdict needs this host to meet the 1 ms loop's wall-clock deadlines: `make test`
# runs these alone, after the rest of the suite ran on every core
pytestmark = pytest.mark.wallclock

CYCLES = 500  # 0.5 s at 1 kHz
CONTROLLER_KILLED_AT = 200  # SYNC seen by the watcher


@pytest.fixture(autouse=True)
def _netns_available() -> None:
    reason = unavailable()
    if reason is not None:
        pytest.skip(reason)


@pytest.fixture(scope="module")
def reference(paper) -> RunResult:
    """The one-process lockstep run on the virtual bus."""
    return run_hil(paper, Design.UDE, cycles=CYCLES)


# --------------------------------------------------------------------------- helpers
def summary(res: ScriptResult, name: str) -> dict:
    text = res.text(name).strip()
    assert text, f"{name} is empty\n{res.diagnostics()}"
    return json.loads(text.splitlines()[-1])


# --------------------------------------------------------------------------- (a)
def test_cross_process_run_equals_one_process_run(tmp_path, reference):
    res = run_script(
        """
emulator --idle-timeout 3 > emu.json 2> emu.err &
E=$!
wait_members 1 $E
report controller controller --design ude --arm --duration 0.5 --json --log ctrl.asc \
    > ctrl.json 2> ctrl.err
report emulator wait $E
""",
        tmp_path,
    )
    assert res.status == {"controller": 0, "emulator": 0}, res.diagnostics()
    ctrl = summary(res, "ctrl.json")
    keys = ("state", "fault_bits", "cycles", "input_misses")
    assert [ctrl[k] for k in keys] == ["ACTIVE", 0, CYCLES, 0], res.diagnostics()
    got = read_log(tmp_path / "ctrl.asc")
    # SYNC + TORQUE_CMD + 3 AXIS_FB per cycle, and the shutdown SYNC + TORQUE_CMD
    assert len(wire(got)) == len(wire(reference.frames)) == 5 * CYCLES + 2
    assert wire(got) == wire(reference.frames)
    # everything else the controller admits matches too (statuses, telemetry, IMU; its
    # receive filters keep the emulator's truth frames out), but for the operator frame:
    # run_hil arms through OPERATOR_AUTH, `gimbal-controller --arm` arms locally; and the
    # process ends with a final CTRL_STATUS after its zero-torque cycle
    assert_same_admitted_frames(got, reference.frames)
    emu, ref = summary(res, "emu.json"), reference.emulator
    keys = ("syncs", "commands_applied", "late_commands", "missing_commands")
    assert [emu[k] for k in keys] == [ref.syncs, ref.commands_applied, 0, 0]


# --------------------------------------------------------------------------- (b)
def test_emulator_stops_after_200_cycles_controller_faults_to_zero_torque(tmp_path, paper):
    """Deterministic: the emulator answers exactly 200 SYNCs and exits (--max-cycles); the
    cross-process run equals the one-process run with the emulator silenced after 199."""
    cycles = 220
    res = run_script(
        f"""
emulator --max-cycles 200 --idle-timeout 5 > emu.json 2> emu.err &
E=$!
wait_members 1 $E
report controller controller --design ude --arm --duration {cycles / 1000} \
    --lockstep-wait 0.3 --json --log ctrl.asc > ctrl.json 2> ctrl.err
report emulator wait $E
""",
        tmp_path,
    )
    assert res.status == {"controller": EXIT_FAULT, "emulator": 0}, res.diagnostics()
    assert summary(res, "emu.json")["syncs"] == 200
    ctrl = summary(res, "ctrl.json")
    check_final_json(ctrl, cycles)
    assert ctrl["input_misses"] == cycles - 200
    got = read_log(tmp_path / "ctrl.asc")
    m, f = check_fault_after_feedback_loss(decode(got), cycles)
    assert (m, f) == (199, 203)
    assert ctrl["fault_cycles"] == [f]
    silenced = EmulatorConfig(
        period_s=paper.sample_period_s,
        silence_after_cycle=199,
        torque_limit_nm=paper.control.torque_limit_nm,
    )
    ref = run_hil(paper, Design.UDE, cycles=cycles, emulator=silenced)
    assert ref.final_state is LifecycleState.FAULT
    assert_same_admitted_frames(got, ref.frames)


def test_emulator_sigkilled_mid_run_controller_faults_to_zero_torque(tmp_path, reference):
    """A bus watcher SIGKILLs the emulator when it sees SYNC(200)."""
    cycles = 230
    res = run_script(
        f"""
emulator --idle-timeout 5 > emu.json 2> emu.err &
E=$!
echo $E > emu.pid
wait_members 1 $E
kill_at_sync 200 emu.pid KILL > watcher.txt 2>&1 &
W=$!
wait_members 2 $E $W
report controller controller --design ude --arm --duration {cycles / 1000} \
    --lockstep-wait 0.3 --json --log ctrl.asc > ctrl.json 2> ctrl.err
report emulator wait $E
report watcher wait $W
""",
        tmp_path,
    )
    assert res.status == {"controller": EXIT_FAULT, "emulator": 128 + 9, "watcher": 0}, \
        res.diagnostics()
    ctrl = summary(res, "ctrl.json")
    check_final_json(ctrl, cycles)
    got = read_log(tmp_path / "ctrl.asc")
    m, f = check_fault_after_feedback_loss(decode(got), cycles)
    assert 199 <= m < 220, res.diagnostics()
    assert ctrl["fault_cycles"] == [f]
    assert ctrl["input_misses"] == cycles - 1 - m
    # up to the kill, the run is the one-process run
    assert wire(got)[: 5 * (m + 1)] == wire(reference.frames)[: 5 * (m + 1)]


# --------------------------------------------------------------------------- (c)
def check_torque_removed(res: ScriptResult) -> None:
    """The emulator's summary and log after the controller was SIGKILLed mid-run."""
    assert res.text("ctrl.json") == ""  # killed: it never got to its summary
    check_drives_stopped(summary(res, "emu.json"), read_log(res.out / "emu.log"),
                         CONTROLLER_KILLED_AT)


def test_controller_sigkilled_mid_run_emulator_removes_torque(tmp_path):
    """A bus watcher SIGKILLs the controller when it sees SYNC(200); the emulator hears no
    SYNC for --idle-timeout, removes torque on all three drives and exits."""
    res = run_script(
        f"""
kill_at_sync {CONTROLLER_KILLED_AT} ctrl.pid KILL > watcher.txt 2>&1 &
W=$!
wait_members 1 $W
emulator --idle-timeout 5 --log emu.log > emu.json 2> emu.err &
E=$!
wait_members 2 $W $E
controller --design ude --arm --duration 3 --json > ctrl.json 2> ctrl.err &
C=$!
echo $C > ctrl.pid
report controller wait $C
report emulator wait $E
report watcher wait $W
""",
        tmp_path,
    )
    assert res.status == {"controller": 128 + 9, "emulator": 0, "watcher": 0}, res.diagnostics()
    check_torque_removed(res)


def test_controller_sigkilled_emulator_removes_torque_while_others_talk(tmp_path):
    """Another node sends a frame every 50 ms for 15 s: the emulator must still remove
    torque --idle-timeout after the last SYNC, not wait for the bus to fall silent."""
    res = run_script(
        f"""
kill_at_sync {CONTROLLER_KILLED_AT} ctrl.pid KILL > watcher.txt 2>&1 &
W=$!
wait_members 1 $W
chatter 0.05 15 > chatter.txt 2>&1 &
X=$!
wait_members 2 $W $X
emulator --idle-timeout 5 --log emu.log > emu.json 2> emu.err &
E=$!
wait_members 3 $W $X $E
controller --design ude --arm --duration 3 --json > ctrl.json 2> ctrl.err &
C=$!
echo $C > ctrl.pid
report controller wait $C
report emulator wait $E
report chatter_running kill -0 $X
report watcher wait $W
""",
        tmp_path,
        timeout_s=40.0,
    )
    expected = {"controller": 128 + 9, "emulator": 0, "chatter_running": 0, "watcher": 0}
    assert res.status == expected, res.diagnostics()
    check_torque_removed(res)
    assert CHATTER_ID not in {frame_id(name) for name in MESSAGE_NAMES}


def test_sigterm_stops_both_processes_cleanly(tmp_path):
    """SIGTERM is a request (controller.deploy.rt_process.StopRequest): the emulator, TERMed at
    SYNC(200), removes torque, closes its log and exits 143; the controller, TERMed once
    its FAULT is latched, sends its zero-torque shutdown cycle, prints its summary and
    exits 143."""
    res = run_script(
        """
emulator --idle-timeout 5 --log emu.log > emu.json 2> emu.err &
E=$!
echo $E > emu.pid
wait_members 1 $E
kill_at_sync 200 emu.pid TERM > watcher.txt 2>&1 &
W=$!
wait_members 2 $E $W
controller --design ude --arm --duration 30 --lockstep-wait 0.3 --json --log ctrl.asc \
    > ctrl.json 2> ctrl.err &
C=$!
echo $C > ctrl.pid
report emulator wait $E
report watcher wait $W
sleep 2  # the controller runs on: FAULT, then cycles without waiting
kill -TERM $C
report controller wait $C
""",
        tmp_path,
    )
    assert res.status == {"emulator": 143, "watcher": 0, "controller": 143}, res.diagnostics()
    assert "stopped by SIGTERM: torque removed" in res.text("emu.err")
    emu_frames = read_log(tmp_path / "emu.log")
    last = [s for s in decode(emu_frames)[-STOP_FRAMES:] if isinstance(s, DriveStatus)]
    assert {m.arbitration_id for m in emu_frames[-STOP_FRAMES:]} == DRIVE_STOP_IDS
    assert len(last) == 3
    assert all(s.state is DriveState.FAULT and s.applied_torque_nm == 0.0 for s in last)
    ctrl = summary(res, "ctrl.json")
    assert ctrl["state"] == "FAULT" and ctrl["fault_bits"] & ControllerFault.FEEDBACK_TIMEOUT
    assert ctrl["last_torque_nm"] == [0.0, 0.0, 0.0]
    assert "stopped by SIGTERM" in res.text("ctrl.err")
    frames = read_log(tmp_path / "ctrl.asc")  # complete: python-can reads it to the end
    torques = [s for s in decode(frames) if isinstance(s, TorqueCommand)]
    assert torques[-1].torque_nm == ZERO3 and len(torques) == ctrl["cycles"] + 1
