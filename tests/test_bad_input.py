"""Bad input to the three command lines: one clear line on stderr (or check's FAIL line) and
exit 2, never a traceback, a hang or a silent exit 0.

Each case through the command's ``main(argv)`` (in process, output captured), and the
scenario and configuration files once more through the installed entry points."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import main as controller_main
from controller.deploy.rt_setup import restore_gc
from controller.spec.scenario import SCENARIO_DIR
from plant_emulator.cli import main as hil_main

BIN = Path(sys.executable).parent
PAPER = (SCENARIO_DIR / "paper.toml").read_text()
ROCKING = (SCENARIO_DIR / "rocking-relative.toml").read_text()  # it has a [drive_safety]
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
EMULATOR_TOML = (CONFIG_DIR / "emulator.toml").read_text()


def _sub(text: str, pattern: str, repl: str) -> str:
    out, n = re.subn(pattern, repl, text, count=1, flags=re.M)
    assert n == 1, pattern
    return out


def _one_line(capsys, prefix: str) -> str:
    out, err = capsys.readouterr()
    assert out == "", out
    assert err.count("\n") == 1 and err.startswith(prefix) and "Traceback" not in err, err
    return err


# (case, file bytes, the message that must be in the one line)
SCENARIOS = [
    ("binary", b"\x89PNG\r\n\x1a\n\xff\xfe\x00", "not a text file (byte 0 is not UTF-8)"),
    ("empty", b"", "empty scenario file (no table, no key)"),
    ("truncated_mid_table", PAPER[: PAPER.index("[plant.inertia]") + 9].encode(),
     "not valid TOML"),
    ("truncated_at_a_table", PAPER[: PAPER.index("[plant.uncertainty]")].encode(),
     "missing table [plant.uncertainty]"),
    ("duration_1e12", _sub(PAPER, r"^duration_s = .*$", "duration_s = 1e12").encode(),
     "scenario.duration_s must be in (0, 86400] (at most MAX_RUN_DURATION_S = 24 h of "
     "simulated time), got 1000000000000.0"),
    ("duration_negative", _sub(PAPER, r"^duration_s = .*$", "duration_s = -1.0").encode(),
     "scenario.duration_s must be in (0, 86400]"),
    ("duration_zero", _sub(PAPER, r"^duration_s = .*$", "duration_s = 0").encode(),
     "scenario.duration_s must be in (0, 86400]"),
    ("duration_nan", _sub(PAPER, r"^duration_s = .*$", "duration_s = nan").encode(),
     "scenario.duration_s must be finite, got nan"),
    ("duration_inf", _sub(PAPER, r"^duration_s = .*$", "duration_s = inf").encode(),
     "scenario.duration_s must be finite, got inf"),
    ("duration_below_a_period", _sub(PAPER, r"^duration_s = .*$", "duration_s = 1e-5").encode(),
     "scenario.duration_s must be at least one sample period (0.001 s), got 1e-05"),
    ("period_zero", _sub(PAPER, r"^sample_period_s = \S+", "sample_period_s = 0.0").encode(),
     "scenario.sample_period_s must be in (0, 0.1], got 0.0"),
    ("period_negative", _sub(PAPER, r"^sample_period_s = \S+", "sample_period_s = -1").encode(),
     "scenario.sample_period_s must be in (0, 0.1], got -1"),
    ("period_nan", _sub(PAPER, r"^sample_period_s = \S+", "sample_period_s = nan").encode(),
     "scenario.sample_period_s must be finite, got nan"),
    ("period_inf", _sub(PAPER, r"^sample_period_s = \S+", "sample_period_s = inf").encode(),
     "scenario.sample_period_s must be finite, got inf"),
    ("period_1ns", _sub(PAPER, r"^sample_period_s = \S+", "sample_period_s = 1e-9").encode(),
     "scenario.duration_s = 10.0 at a period of 1e-09 s is 1e+10 cycles, over the limit of "
     "86400000 cycles of a run"),
    ("vehicle_rate_20", _sub(PAPER, r"^\[vehicle\].*$",
                             "[vehicle]\n[[vehicle.rocking]]\namplitude_deg = [60.0, 60.0, 60.0]\n"
                             "frequency_hz = 1.0").encode(),
     "vehicle: the rocking and turn can reach 19.74 rad/s on a case axis (the sum of their "
     "Euler-rate amplitudes), beyond the IMU's range +-3.2767 rad/s "
     "(VEHICLE_RATES.RateP/Q/R)"),
    ("vehicle_old_rate_keys", _sub(PAPER, r"^\[vehicle\].*$",
                                   "[vehicle]\nrate_amplitude_rad_s = [0.0, 0.1, 0.0]").encode(),
     "vehicle.rate_amplitude_rad_s is no longer read: the case motion is an attitude now; "
     "write [[vehicle.rocking]]"),
    ("initial_angle_1e6", _sub(PAPER, r"^angle_deg = .*$",
                               "angle_deg = [3.0, 3.0, 1e6]").encode(),
     "plant.initial.angle_deg[2] must be in [-180.0000771, 180.0000771] (the encoder's range, "
     "AXIS_FB_THETA.Angle), got 1000000.0"),
    ("initial_rate_2000", _sub(PAPER, r"^rate_deg_s = .*$",
                               "rate_deg_s = [2000.0, 0.0, 0.0]").encode(),
     "plant.initial.rate_deg_s[0] must be in [-1501.968753, 1501.968753] (the encoder's rate "
     "range, AXIS_FB_PHI.Rate), got 2000.0"),
    ("wrong_unit", _sub(PAPER, r"^ude_tau_s = .*$", "ude_tau_ms = 5").encode(),
     "missing key control.ude_tau_s (unknown key control.ude_tau_ms: wrong unit?)"),
    ("mode_without_its_profile", _sub(PAPER, r"^\[control\]$",
                                      '[control]\nstabilization = "inertial"').encode(),
     "control.stabilization = 'inertial' needs bus.wire_profile = 'inertial' or 'fd'"),
    ("second_encoder_half_given", _sub(ROCKING, r"^motor_encoder_bits = .*$", "").encode(),
     "drive_safety.motor_encoder_bits is missing: encoder_cross_tolerance_rad, "
     "encoder_cross_time_s, motor_encoder_bits come together (the second encoder channel)"),
    ("cross_tolerance_below_the_brakes_wind_up",
     _sub(ROCKING, r"^encoder_cross_tolerance_rad = .*$",
          "encoder_cross_tolerance_rad = 3e-4").encode(),
     "drive_safety.encoder_cross_tolerance_rad must exceed the braked drive train's wind-up"),
    ("cross_tolerance_below_the_torque_limits_wind_up",
     _sub(_sub(ROCKING, r"^encoder_cross_tolerance_rad = .*$",
               "encoder_cross_tolerance_rad = 2.4e-4"),
          r"^brake_torque_nm = .*$", "brake_torque_nm = 40.0").encode(),
     "drive_safety.encoder_cross_tolerance_rad must exceed the drive train's wind-up at the "
     "torque limit (60000 N.m / lock_stiffness_nm_rad)"),
    ("motor_encoder_bits_not_an_integer",
     _sub(ROCKING, r"^motor_encoder_bits = .*$", "motor_encoder_bits = 22.5").encode(),
     "drive_safety.motor_encoder_bits"),
    ("cross_tolerance_beyond_half_a_turn",  # |wrap(load - motor)| <= pi: it never trips
     _sub(ROCKING, r"^encoder_cross_tolerance_rad = .*$",
          "encoder_cross_tolerance_rad = 3.2").encode(),
     "drive_safety.encoder_cross_tolerance_rad must be < pi"),
    ("cross_time_negative",
     _sub(ROCKING, r"^encoder_cross_time_s = .*$", "encoder_cross_time_s = -0.004").encode(),
     "drive_safety.encoder_cross_time_s must be finite and >= 0"),
]


@pytest.mark.parametrize(("case", "content", "message"), SCENARIOS, ids=[s[0] for s in SCENARIOS])
def test_a_bad_scenario_is_one_line_and_exit_2(tmp_path, capsys, case, content, message):
    path = tmp_path / f"{case}.toml"
    path.write_bytes(content)
    assert hil_main(["run", "--scenario", str(path)]) == 2
    err = _one_line(capsys, f"gimbal-hil run: error: {path}: ")
    assert message in err, err


def test_a_scenario_path_that_is_a_directory(tmp_path, capsys):
    assert hil_main(["run", "--scenario", str(tmp_path)]) == 2
    assert _one_line(capsys, "gimbal-hil run: error: ") == (
        f"gimbal-hil run: error: {tmp_path}: is a directory, not a scenario file\n")


def _exit_code(main, argv: list[str]) -> int:
    """main's exit code, whether it returns it or argparse raises SystemExit with it."""
    try:
        return main(argv)
    except SystemExit as stop:
        return int(stop.code)


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "1e12"])
def test_duration_and_period_options_are_bounded(capsys, value):
    limit = ("must be in (0, 86400] s (at most MAX_RUN_DURATION_S = 24 h of simulated time), "
             f"got '{value}'")
    assert _exit_code(hil_main, ["run", f"--duration={value}"]) == 2
    err = _one_line(capsys, "gimbal-hil run: error: argument --duration: must be ")
    assert limit in err, err
    assert _exit_code(hil_main, ["run", f"--period={value}", "--duration", "0.01"]) == 2
    err = _one_line(capsys, "gimbal-hil run: error: argument --period: must be ")
    assert "in (0, 0.1] s" in err, err
    assert _exit_code(controller_main, ["run", "--config", "emulator", "--lockstep",
                                        f"--duration={value}"]) == 2
    err = _one_line(capsys, "gimbal-controller run: error: argument --duration: must be ")
    assert limit in err, err


def test_a_duration_below_the_period_is_refused_after_parsing(capsys):
    """The domain of --duration alone cannot know the period: the run checks that."""
    assert _exit_code(hil_main, ["run", "--duration", "1e-5"]) == 2
    err = _one_line(capsys, "gimbal-hil run: error: --duration must be at least one sample "
                            "period (0.001 s), got 1e-05")
    assert err.endswith("got 1e-05\n"), err


# (case, a change of configs/emulator.toml or None for the raw bytes, the message)
CONFIGS = [
    ("interface_misspelt", _sub(EMULATOR_TOML, r'^interface = "virtual"',
                                'interface = "socketcann"').encode(),
     "bus.interface 'socketcann' is not a python-can interface (did you mean 'socketcan'? "
     "known: "),
    ("binary", b"\x00\x9f\x92\x96 not text", "not a text file (byte 1 is not UTF-8)"),
    ("empty", b"# nothing\n", "empty configuration file (no table, no key)"),
    ("truncated", EMULATOR_TOML[: EMULATOR_TOML.index("max_hold_cycles")].encode(),
     "missing key loop.max_hold_cycles"),
    ("wrong_unit", _sub(EMULATOR_TOML, r"^period_s = 0.001", "period_ms = 1").encode(),
     "missing key loop.period_s (unknown key loop.period_ms: wrong unit?)"),
    # beyond the OS's wait range: select() and Condition.wait raise OverflowError on it
    ("lockstep_wait_1e308", _sub(EMULATOR_TOML, r"^lockstep_wait_s = .*$",
                                 "lockstep_wait_s = 1e308").encode(),
     "loop.lockstep_wait_s must be in (0, 3600.0], got 1e+308"),
    ("hold_a_second", _sub(EMULATOR_TOML, r"^max_hold_cycles = .*$",
                           "max_hold_cycles = 1000").encode(),
     "loop.max_hold_cycles must hold the last sample for at most 0.1 s (<= 100 cycles of "
     "period_s=0.001), got 1000"),
]


@pytest.mark.parametrize(("case", "content", "message"), CONFIGS, ids=[c[0] for c in CONFIGS])
def test_check_offline_refuses_a_bad_configuration(tmp_path, capsys, case, content, message):
    path = tmp_path / f"{case}.toml"
    path.write_bytes(content)
    assert controller_main(["check", "--config", str(path), "--offline"]) == 2
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert len(lines) == 2 and lines[1] == "check: FAIL (config)" and err == "", out + err
    assert lines[0].startswith(f"config:    FAIL {path}: ") and message in lines[0], out


def test_a_config_path_that_is_a_directory(tmp_path, capsys):
    assert controller_main(["check", "--config", str(tmp_path), "--offline"]) == 2
    out, _ = capsys.readouterr()
    assert out.splitlines()[0] == f"config:    FAIL {tmp_path}: is a directory, not a " \
                                  f"configuration file"


def test_a_key_file_over_4_kib_is_refused_not_read_as_no_key(tmp_path, capsys):
    key = tmp_path / "operator.key"
    key.write_text("# a comment\n" * 400 + "00112233445566778899aabbccddeeff\n")
    key.chmod(0o600)
    size = key.stat().st_size
    sets = ["--set", f'security.key_file="{key}"', "--set", 'security.key_kcv_hex="000000"']
    line = (f"{key}: over 4096 bytes ({size}): a key file is one line of 32 hex characters "
            f"and comments; is this the key file?")
    assert controller_main(["check", "--config", "emulator", "--offline", *sets]) == 3
    out, _ = capsys.readouterr()
    assert f"key:       FAIL {line}\n" in out and "check: FAIL (key)" in out, out
    assert controller_main(["run", "--config", "emulator", "--lockstep", "--duration", "0.01",
                            *sets]) == 2
    restore_gc()
    out, err = capsys.readouterr()  # after the start line of the log: the error, once
    assert err.splitlines()[-1] == f"gimbal-controller: error: {line}", err
    assert "Traceback" not in err and err.count("error:") == 1, err


@pytest.mark.parametrize(("command", "content", "line"), [
    ("gimbal-hil run --scenario {path}", b"\xff\xfe\x00binary",
     "gimbal-hil run: error: {path}: not a text file (byte 0 is not UTF-8): a scenario file "
     "is TOML"),
    ("gimbal-emulator --scenario {path}", b"",
     "gimbal-emulator: error: {path}: empty scenario file (no table, no key)"),
    ("gimbal-controller run --config {path}", b"[bus\n",
     "gimbal-controller: error: {path}: not valid TOML: Expected ']' at the end of a table "
     "declaration (at line 1, column 5)"),
])
def test_the_entry_points_exit_2_with_one_line(tmp_path, command, content, line):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    argv = shlex.split(command.format(path=path))
    res = subprocess.run([str(BIN / argv[0]), *argv[1:]], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr == line.format(path=path) + "\n", res.stderr


def _header_commands() -> list[str]:
    """The commands of configs/emulator.toml's header: a line indented by 3 after ``#``
    starts one, deeper indented lines continue it (as bash reads them)."""
    commands: list[str] = []
    for raw in EMULATOR_TOML.splitlines():
        if not raw.startswith("#"):
            break
        body = raw[1:]
        indent = len(body) - len(body.lstrip())
        if indent == 3:
            commands.append(body.strip())
        elif indent > 3 and commands:
            commands[-1] += "\n" + body.strip()
    return commands


@pytest.mark.wallclock  # the header's check is a pair of processes on the wall clock
def test_the_emulator_config_header_says_what_passes():
    """Its header's commands run as written: check --offline on its own; with the emulator
    as a second process (udp_multicast in a private network namespace), check sees the
    drives and passes."""
    commands = _header_commands()
    assert commands[0] == "gimbal-controller check --config emulator --offline", commands
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ['PATH']}")
    res = subprocess.run(commands[0], shell=True, capture_output=True, text=True, env=env,
                         timeout=120)
    assert res.returncode == 0 and "check: PASS (warnings: key, bus)" in res.stdout, res.stdout
    import netns

    why = netns.unavailable()
    if why is not None:
        pytest.skip(f"the two-process commands need a network namespace: {why}")
    check = next(c for c in commands if "gimbal-controller check" in c and "netns" in c)
    res = subprocess.run(check, shell=True, capture_output=True, text=True, env=env,
                         timeout=120, cwd=CONFIG_DIR.parent)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "watchdogs.drive_seen_timeout_s = 10.0 s" in res.stdout, res.stdout  # the --set
    assert re.search(r"drives:\s+OK\s+every drive answered within 10.0 s", res.stdout), \
        res.stdout
    assert "check: PASS" in res.stdout, res.stdout
