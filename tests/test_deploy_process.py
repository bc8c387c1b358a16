"""The controller as the vehicle runs it: `gimbal-controller run --config FILE`, on the
wall clock until stopped, as an OS process against `gimbal-emulator` on udp_multicast in a
private network namespace (tests/netns.py). SIGTERM ends it: its log ends with a
zero-torque TORQUE_CMD and a final CTRL_STATUS, stamped in epoch time; exit 143."""

from __future__ import annotations

import time

import pytest
from netns import run_script, unavailable

from controller.codec import (
    CTRL_STATUS,
    TORQUE_CMD,
    ControllerStatus,
    Decoded,
    Decoder,
    TorqueCommand,
    frame_id,
)
from controller.enums import LifecycleState
from controller.model import ZERO3
from plant_emulator.log_io import read_log


@pytest.fixture(autouse=True)
def _netns_available() -> None:
    reason = unavailable()
    if reason:
        pytest.skip(reason)


def test_sigterm_ends_a_run_from_its_config_with_zero_torque_and_a_final_status(tmp_path):
    t_start = time.time()
    res = run_script(
        """
emulator --idle-timeout 5 > emu.json 2> emu.err &
E=$!
wait_members 1 $E
"$PY" -m controller.cli run --config emulator -i udp_multicast -c "$GROUP" --arm \
    --log ctrl.log > ctrl.txt 2> ctrl.err &
C=$!
# wall clock, until stopped: let it start (a loaded machine may take seconds) and run
for i in $(seq 300); do grep -q "event=state" ctrl.err && break; sleep 0.1; done
sleep 1.5
kill -TERM $C
report controller wait $C
kill -TERM $E
report emulator wait $E
""",
        tmp_path,
    )
    assert res.status == {"controller": 143, "emulator": 143}, res.diagnostics()
    err = res.text("ctrl.err")
    assert "event=start" in err and "clock=realtime" in err and "duration_s=until-stopped" in err
    assert "event=stop reason=SIGTERM" in err and "Traceback" not in err
    frames = read_log(tmp_path / "ctrl.log").frames
    assert len(frames) > 500, res.diagnostics()  # it ran for a while, not one cycle
    decoder = Decoder()
    last_two = [f.msg for f in frames[-2:]]
    assert [m.arbitration_id for m in last_two] == [frame_id(TORQUE_CMD), frame_id(CTRL_STATUS)]
    torque, status = (decoder.decode(m) for m in last_two)
    assert isinstance(torque, Decoded) and isinstance(torque.sample, TorqueCommand)
    assert torque.sample.torque_nm == ZERO3
    assert isinstance(status, Decoded) and isinstance(status.sample, ControllerStatus)
    # the stop disarmed it: READY, or FAULT if this shared machine stalled the loop longer
    # than max_hold_cycles (a real-time run here measures the machine; see rt-notes)
    assert status.sample.state in (LifecycleState.READY, LifecycleState.FAULT)
    # real time: the log is in epoch time, lining up with a candump taken beside it
    assert t_start - 5 < frames[0].msg.timestamp < frames[-1].msg.timestamp < time.time() + 5
    # it was armed and commanded torque before the stop
    torques = [decoder.decode(f.msg) for f in frames if f.msg.arbitration_id == 0x100]
    assert any(d.sample.torque_nm != ZERO3 for d in torques if isinstance(d, Decoded))
