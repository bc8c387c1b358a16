"""A file the OS stops taking mid-run (a full disk, here /dev/full behind a name with the
format's suffix), and a run whose plant cannot be built after its buses are open: one line
and the documented exit, never a traceback; the controller's loop does not stop for its
bus log."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import can
import pytest

from controller.cli import main as controller_main
from controller.deploy.rt_setup import restore_gc
from controller.spec.scenario import SCENARIO_DIR
from controller.wire.bus_log import LogError, open_writer
from plant_emulator.cli import main as hil_main

BIN = Path(sys.executable).parent
FULL = Path("/dev/full")
pytestmark = pytest.mark.skipif(not FULL.exists(), reason="needs /dev/full (ENOSPC on write)")


def _full(tmp_path: Path, name: str) -> Path:
    """A path with `name`'s suffix whose writes fail as on a full disk."""
    path = tmp_path / name
    os.symlink(FULL, path)
    return path


def _drive_scenario(tmp_path: Path) -> Path:
    """The paper's scenario with its case moved by tmp_path/drive.csv ([vehicle.file])."""
    paper = (SCENARIO_DIR / "paper.toml").read_text()
    scenario = tmp_path / "drive.toml"
    scenario.write_text(re.sub(r"^\[vehicle\].*$", '[vehicle]\n[vehicle.file]\npath = '
                               '"drive.csv"', paper, count=1, flags=re.M))
    return scenario


def _refused(capsys, argv: list[str]) -> str:
    """gimbal-hil `argv` exits 2 with nothing on stdout: its stderr."""
    assert hil_main(argv) == 2
    out, err = capsys.readouterr()
    assert out == "", out
    return err


def _frame(t_s: float) -> can.Message:
    return can.Message(timestamp=t_s, arbitration_id=0x80, is_extended_id=False, data=b"\x01")


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log", ".csv"])
def test_a_log_the_disk_refuses_ends_with_its_error_once(tmp_path, suffix):
    lines: list[str] = []
    writer = open_writer(_full(tmp_path, f"run{suffix}"), lockstep=True,
                         on_error=lines.append)
    for k in range(20000):  # past the file object's buffer and BLF's container
        writer.on_message_received(_frame(k * 1e-3))
    writer.stop()
    assert len(lines) == 1 and lines[0] == writer.error, lines
    assert re.fullmatch(rf".*run\{suffix}: the log could not be written \(No space left on "
                        rf"device\): it ends after (no frame|\d+ frames, the last at t = "
                        rf"\d+\.\d{{6}} s) at most \(its last line may be cut\)", lines[0]), lines
    with pytest.raises(LogError, match="the log could not be written"):
        writer.raise_if_failed()


def test_hil_run_log_on_a_full_disk_is_one_line_exit_2(tmp_path, capsys):
    log = _full(tmp_path, "run.asc")
    assert hil_main(["run", "-q", "--duration", "0.05", "--log", str(log)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"gimbal-hil run: error: {log}: the log could not be written "
                          f"(No space left on device): it ends after "), err


def test_hil_run_truth_on_a_full_disk_is_one_line_exit_2(tmp_path, capsys):
    truth = _full(tmp_path, "t.csv")
    assert hil_main(["run", "-q", "--duration", "0.2", "--truth", str(truth)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "Traceback" not in err, err
    assert re.fullmatch(rf"gimbal-hil run: error: cannot write the truth file {truth}: No "
                        rf"space left on device; it ends after \d+ rows, the last at t = "
                        rf"[0-9.]+ s at most \(its last line may be cut\)\n", err), err


def test_the_controller_goes_on_when_its_bus_log_fails(tmp_path, capsys):
    """Lockstep with no peer: every cycle waits its bound for inputs, commands zero torque
    and goes on; the log fails at its first flush, the run does not (it ends in INIT: no
    drive answered, exit 4)."""
    log = _full(tmp_path, "ctrl.asc")
    code = controller_main(["run", "--config", "emulator", "--lockstep", "--duration", "0.01",
                            "--set", "loop.lockstep_wait_s=0.0005", "--log", str(log)])
    restore_gc()
    out, err = capsys.readouterr()
    assert code == 4 and "ended in INIT" in err, out + err
    assert "Traceback" not in err, err
    failed = [ln for ln in err.splitlines() if "event=bus_log_failed" in ln]
    assert len(failed) == 1 and " ERROR " in failed[0] and "No space left on device" in failed[0]
    assert re.search(r"event=stop reason=duration cycles=10 ", err), err  # < LOCKSTEP_GIVE_UP
    assert "cycles=10 " in out, out


def test_a_motion_file_refused_after_the_buses_opened_is_one_line(tmp_path):
    """The recorded motion is read when the emulator is built, after the bench's buses are
    open: they are shut down, and the refusal is the only line (python-can warns on stderr
    of a bus never shut down)."""
    (tmp_path / "drive.csv").write_text("t_s,p_rad_s,q_rad_s,r_rad_s\n0.0,0,0,0\n0.0,0,0,0\n")
    scenario = _drive_scenario(tmp_path)
    res = subprocess.run([str(BIN / "gimbal-hil"), "run", "-q", "--duration", "0.05",
                          "--scenario", str(scenario)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr == (f"gimbal-hil run: error: {tmp_path / 'drive.csv'}: t_s must increase "
                          f"strictly (row 1: 0.0 then 0.0)\n"), res.stderr


@pytest.mark.parametrize(("times", "span"), [
    ((0.0, 0.01, 0.02), "0.0 .. 0.02"),  # ends before the run
    ((0.01, 0.03, 0.06), "0.01 .. 0.06"),  # starts after t = 0
])
def test_a_recorded_motion_that_does_not_cover_the_run_is_refused(tmp_path, capsys, times,
                                                                    span):
    """Past its ends the rates would hold (the attitudes extrapolate): a motion never
    recorded, scored as if it had been."""
    (tmp_path / "drive.csv").write_text("t_s,p_rad_s,q_rad_s,r_rad_s\n" + "".join(
        f"{t},0.0,0.01,0.0\n" for t in times))
    scenario = _drive_scenario(tmp_path)
    err = _refused(capsys, ["run", "-q", "--duration", "0.05", "--scenario", str(scenario)])
    assert err == (
        f"gimbal-hil run: error: {tmp_path / 'drive.csv'}: the recorded motion covers t = "
        f"{span} s, the run t = 0 .. 0.049 s: past its ends it would be made up (shorten the "
        f"run, --duration or scenario.duration_s, or record from t = 0 to its end)\n"), err


def _emulator(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "gimbal-emulator"), "-i", "virtual", "-c",
                           f"r13-{os.getpid()}", "--idle-timeout", "0.1", *argv],
                          capture_output=True, text=True, timeout=120)


def test_the_emulator_refusing_its_plant_or_losing_its_log_is_one_line(tmp_path):
    """As for gimbal-hil run: a motion file refused once the bus is open leaves no bus
    unshut (python-can's warning was a second line); a log the disk refuses is exit 2."""
    (tmp_path / "drive.csv").write_text("t_s,p_rad_s,q_rad_s,r_rad_s\n0.0,0,0,0\n0.0,0,0,0\n")
    scenario = _drive_scenario(tmp_path)
    res = _emulator("--scenario", str(scenario))
    assert res.returncode == 2 and res.stderr == (
        f"gimbal-emulator: error: {tmp_path / 'drive.csv'}: t_s must increase strictly "
        f"(row 1: 0.0 then 0.0)\n"), res.stderr
    log = _full(tmp_path, "emu.asc")
    res = _emulator("--log", str(log))
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.startswith(f"gimbal-emulator: error: {log}: the log could not be "
                                 f"written (No space left on device): it ends after ")
    assert res.stderr.count("\n") == 1, res.stderr
    exo = tmp_path / "exo.csv"
    exo.write_text("t_s,p_rad_s,q_rad_s,r_rad_s,d_phi_rad_s2,d_psi_rad_s2,d_theta_rad_s2\n"
                   "0,0,0,0,0,0,0\n1,0,0,0,0,0,0\n")
    res = _emulator("--exo", str(exo), "--log", str(exo))
    assert res.returncode == 2 and res.stderr == (
        f"gimbal-emulator: error: --log {exo} is the same file as --exo {exo}: one would "
        f"overwrite the other\n"), res.stderr
    assert exo.read_text().startswith("t_s,p_rad_s")  # the recording as it was


EXO_HEADER = "t_s,p_rad_s,q_rad_s,r_rad_s,d_phi_rad_s2,d_psi_rad_s2,d_theta_rad_s2\n"


@pytest.mark.parametrize(("times", "span"), [
    ((0.0,), "0.0 .. 0.0"),  # one row: held for the whole run
    ((0.0, 0.01, 0.02), "0.0 .. 0.02"),  # ends before the run
    ((5.0, 5.01, 5.02), "5.0 .. 5.02"),  # stamped from later than t = 0
])
def test_an_exo_recording_that_does_not_cover_the_run_is_refused(tmp_path, capsys, times,
                                                                 span):
    exo = tmp_path / "field.csv"
    exo.write_text(EXO_HEADER + "".join(f"{t},0.0,0.1,0.0,1.0,1.0,1.0\n" for t in times))
    err = _refused(capsys, ["run", "-q", "--duration", "0.05", "--exo", str(exo)])
    assert err == (
        f"gimbal-hil run: error: {exo}: its vehicle rates cover t = {span} s, the run t = 0 "
        f".. 0.049 s: past their ends they would hold, a motion never recorded (shorten the "
        f"run: --duration)\n"), err


def test_an_exo_recording_covering_the_run_to_within_its_sampling_is_taken(tmp_path, capsys):
    """A 200 Hz recording of 0 .. 0.045 s covers a 0.05 s run (cycles 0 .. 0.049 s)."""
    exo = tmp_path / "field.csv"
    exo.write_text(EXO_HEADER + "".join(f"{k * 0.005!r},0.0,0.1,0.0,1.0,1.0,1.0\n"
                                        for k in range(10)))
    assert hil_main(["run", "-q", "--duration", "0.05", "--exo", str(exo)]) == 0
    assert "final state" in capsys.readouterr().out
