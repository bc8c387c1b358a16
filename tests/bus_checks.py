"""Checks shared by the tests that run the controller and the emulator as separate processes
on a bus that crosses processes: udp_multicast in a network namespace (test_cross_process)
and SocketCAN's vcan0 in the VM tier (test_vcan). The same contract on both buses:

* a lockstep run equals the one-process run (harness.run_hil) frame for frame, for every
  frame the controller's receive filters admit (its log holds what it saw and sent; the
  reference run's log holds the whole bus, the emulator's truth frames included);
* a lost emulator drives the controller to FAULT with zero torque after max_hold_cycles;
* a lost controller makes the emulator remove torque on all three drives.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import can

from controller.enums import DriveState, LifecycleState, SafeState, StopSource, WireProfile
from controller.laws.model import ZERO3
from controller.wire.bus import receive_filters
from controller.wire.codec import Decoded, Decoder, RejectReason
from controller.wire.samples import (
    AxisFeedback,
    ControllerFault,
    ControllerStatus,
    ControllerStatus2,
    DriveFault,
    DriveSafety,
    DriveStatus,
    TorqueCommand,
)
from controller.wire.specs import (
    AXIS_FB,
    CTRL_STATUS,
    DRIVE_SAFETY,
    DRIVE_STATUS,
    OPERATOR_AUTH,
    OPERATOR_SETPOINT,
    SYNC,
    TORQUE_CMD,
    TRUTH_ANGLES,
    TRUTH_DISTURBANCE,
    frame_id,
)

MAX_HOLD = 3  # gimbal-controller's default --max-hold-cycles
COMPARED_IDS = frozenset(
    [frame_id(SYNC), frame_id(TORQUE_CMD), *(frame_id(name) for name in AXIS_FB.values())]
)
"""SYNC, TORQUE_CMD and the three AXIS_FB: 5 frames a cycle, the loop itself."""
DRIVE_STATUS_IDS = frozenset(frame_id(name) for name in DRIVE_STATUS.values())
DRIVE_STOP_IDS = DRIVE_STATUS_IDS | frozenset(frame_id(name) for name in DRIVE_SAFETY.values())
STOP_FRAMES = 6
"""What the emulator sends when its drives stop: each drive's DRIVE_STATUS and DRIVE_SAFETY."""
OPERATOR_IDS = frozenset({frame_id(OPERATOR_SETPOINT), frame_id(OPERATOR_AUTH)})
TRUTH_IDS = frozenset({frame_id(TRUTH_ANGLES), frame_id(TRUTH_DISTURBANCE)})
ADMITTED_IDS = frozenset(f["can_id"] for f in receive_filters("CTRL"))
"""What the controller's receive filters pass (what it reads, and its own IDs)."""


def read_log(path: Path) -> list[can.Message]:
    assert path.exists(), f"no log {path.name}"
    return list(can.LogReader(str(path)))


def wire(frames: Iterable[can.Message], ids=COMPARED_IDS) -> list[tuple[int, bytes]]:
    """(ID, data) of the frames with one of `ids`, in order."""
    return [(m.arbitration_id, bytes(m.data)) for m in frames if m.arbitration_id in ids]


def divergence(got: list[can.Message], ref: list[can.Message], ids=COMPARED_IDS,
               context: int = 6) -> str:
    """Where wire(got) and wire(ref) part, as text for an assertion message: the index, both
    lengths and `context` frames either side with their log timestamps (a failure in the VM
    tier leaves nothing else behind)."""
    a = [m for m in got if m.arbitration_id in ids]
    b = [m for m in ref if m.arbitration_id in ids]
    i = next((n for n, (x, y) in enumerate(zip(a, b, strict=False))
              if (x.arbitration_id, bytes(x.data)) != (y.arbitration_id, bytes(y.data))),
             min(len(a), len(b)))

    def rows(frames: list[can.Message]) -> str:
        start = max(0, i - context)
        return "\n".join(f"  {n:5d} {m.timestamp:14.6f} {m.arbitration_id:03X}#{m.data.hex()}"
                          for n, m in enumerate(frames[start:i + context], start=start))

    return (f"first difference at {i} (got {len(a)} frames, reference {len(b)})\n"
            f" got:\n{rows(a)}\n reference:\n{rows(b)}")


def decode(frames) -> list:
    """Samples of all frames, through one Decoder in log order (E2E CRC and counters too);
    frames of IDs the DBC does not know (another node chattering) are skipped."""
    decoder = Decoder()
    samples = []
    for msg in frames:
        result = decoder.decode(msg)
        if getattr(result, "check", None) is RejectReason.UNKNOWN_ID:
            continue
        assert isinstance(result, Decoded), f"log frame rejected: {result}"
        samples.append(result.sample)
    return samples


def check_fault_after_feedback_loss(samples: list, cycles: int) -> tuple[int, int]:
    """The controller's log after the emulator died: (last answered cycle m, fault cycle f).

    Cycles m+1..m+MAX_HOLD run on held feedback, cycle f = m+MAX_HOLD+1 latches FAULT
    (FEEDBACK_TIMEOUT): TORQUE_CMD is zero from f on, shutdown frame included.
    """
    feedback = [s for s in samples if isinstance(s, AxisFeedback)]
    torques = [s.torque_nm for s in samples if isinstance(s, TorqueCommand)]
    status = [s for s in samples if isinstance(s, ControllerStatus)]
    assert cycles <= 256  # SYNC counters (8 bit) are cycle numbers here
    assert len(torques) == cycles + 1  # one per cycle (index = cycle) and the shutdown one
    # every cycle up to m fully answered; a kill may still cut cycle m+1's three frames
    m = len(feedback) // 3 - 1
    answered = [s.cycle for s in feedback[: 3 * (m + 1)]]
    assert answered == [c for c in range(m + 1) for _ in range(3)]
    assert all(s.cycle == m + 1 for s in feedback[3 * (m + 1) :])
    f = m + MAX_HOLD + 1
    assert f < cycles - 1, f"emulator died too late (last answer {m}) to see the fault"
    assert all(t != ZERO3 for t in torques[1:f]), "the law ran (on held feedback) until f"
    assert all(t == ZERO3 for t in torques[f:]), f"nonzero torque after the fault at {f}"
    for s in status:
        faulted = s.cycle_count >= f
        assert (s.state is LifecycleState.FAULT) == faulted, s
        assert bool(s.fault_bits & ControllerFault.FEEDBACK_TIMEOUT) == faulted, s
    assert status[-1].cycle_count >= f
    return m, f


def assert_same_admitted_frames(got: list[can.Message], ref: list[can.Message]) -> None:
    """The controller process's log is the one-process run as its receive filters see it.

    The reference run's log is the whole bus; the process's log is what its filters admit
    (what it reads and its own frames). So: every frame of the reference with an admitted ID
    is in the process's log, in order, byte for byte (but the operator frames: run_hil arms
    through OPERATOR_AUTH, `--arm` arms locally), the process's log has no frame the filters
    refuse, and the process ends with a final CTRL_STATUS after its zero-torque cycle. The
    truth frames were on the reference's bus and are not in the process's log: the filters
    did keep something out."""
    ids = frozenset(m.arbitration_id for m in ref if m.arbitration_id in ADMITTED_IDS)
    ids -= OPERATOR_IDS
    assert wire(got, ids)[:-1] == wire(ref, ids)
    assert wire(got, ids)[-1][0] == frame_id(CTRL_STATUS)
    refused = {m.arbitration_id for m in got} - ADMITTED_IDS
    assert not refused, f"frames the filters refuse in the log: {sorted(map(hex, refused))}"
    assert TRUTH_IDS & {m.arbitration_id for m in ref} == TRUTH_IDS  # the bus carried them ...
    assert not TRUTH_IDS & {m.arbitration_id for m in got}  # ... the filters kept them out


def check_final_json(ctrl: dict, cycles: int) -> None:
    assert ctrl["state"] == "FAULT"
    assert ctrl["fault_bits"] & ControllerFault.FEEDBACK_TIMEOUT
    assert ctrl["last_torque_nm"] == [0.0, 0.0, 0.0]
    assert ctrl["cycles"] == cycles


def check_drives_stopped(emu: dict, frames: list[can.Message], killed_at: int) -> list:
    """The emulator's summary and what it sent after the controller died at or after
    SYNC(killed_at): its command watchdog tripped on all three drives, and its last six
    frames are their DRIVE_STATUS: FAULT (WATCHDOG), zero applied torque, and DRIVE_SAFETY:
    STO for a command loss, while the periodic status before had them enabled and torquing.
    Returns the decoded samples."""
    assert emu["watchdog_trips"] == 3, emu
    assert killed_at < emu["syncs"] < 3000, "the controller was killed mid-run"
    assert (emu["late_commands"], emu["missing_commands"]) == (0, 0)
    assert all(d == {"state": "FAULT", "fault_bits": int(DriveFault.WATCHDOG)}
               for d in emu["drives"].values()), emu["drives"]
    samples = decode(frames)
    feedback = [s for s in samples if isinstance(s, AxisFeedback)]
    assert feedback[-1].cycle == emu["syncs"] - 1
    assert {m.arbitration_id for m in frames[-STOP_FRAMES:]} == DRIVE_STOP_IDS
    for s in samples[-STOP_FRAMES:]:
        if isinstance(s, DriveSafety):
            assert (s.safe_state, s.stop_source) == (SafeState.STO, StopSource.COMMAND_LOSS)
            continue
        assert isinstance(s, DriveStatus)
        assert s.state is DriveState.FAULT
        assert s.fault_bits & DriveFault.WATCHDOG
        assert s.applied_torque_nm == 0.0
    periodic = [s for s in samples[:-STOP_FRAMES] if isinstance(s, DriveStatus)]
    assert all(s.state is DriveState.ENABLED and s.fault_bits == 0 for s in periodic[-3:])
    assert any(s.applied_torque_nm != 0.0 for s in periodic[-3:])
    return samples


def status2_samples(frames, profile: WireProfile) -> list[tuple[int, ControllerStatus2]]:
    """The CTRL_STATUS2 samples of a run's frames on `profile`, with the cycle each was sent
    in (the decoder follows SYNC)."""
    dec = Decoder(profile=profile)
    out = []
    for msg in frames:
        s = dec.decode_sample(msg)
        if type(s) is ControllerStatus2:
            out.append((dec.cycle, s))
    return out
