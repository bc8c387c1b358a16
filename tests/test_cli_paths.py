"""The command lines on the integrator's path: a log cut while it was written or with a
corrupted line, figure outputs that cannot be written, a base install without the bench
extra, --version, and a reader that closes the pipe -- each one line and a documented exit
code, never a traceback nor a result lost at the end of the work."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

from controller.cli import main as controller_main
from controller.enums import WireProfile
from controller.wire.wire_hash import protocol_version, wire_hash
from plant_emulator.cli import main as hil_main

DATA = Path(__file__).resolve().parent / "data"
GOLDEN = DATA / "golden_ude.asc"
BIN = Path(sys.executable).parent
HINT = "(replay and plot read it up to there with --allow-truncated)"


def _exit(main, argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as stop:
        return int(stop.code)


def _err_line(capsys) -> str:
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert err.count("\n") == 1, err
    return err.rstrip("\n")


def _in_format(tmp_path: Path, suffix: str) -> Path:
    """The golden log rewritten in another format by python-can's writer."""
    path = tmp_path / f"run{suffix}"
    with can.Logger(str(path)) as writer:
        for msg in can.LogReader(str(GOLDEN)):
            writer.on_message_received(msg)
    return path


# ------------------------------------------------------------------ truncated logs


def _cut_mid_line(path: Path, tmp_path: Path) -> tuple[Path, int]:
    """The log cut a few characters into a line of its middle: (the cut copy, its last
    line's number)."""
    data = path.read_bytes()
    cut = data[: len(data) // 2]
    cut = cut[: cut.rindex(b"\n") + 9]
    out = tmp_path / f"cut{path.suffix}"
    out.write_bytes(cut)
    return out, cut.count(b"\n") + 1


@pytest.mark.parametrize("suffix", [".asc", ".log", ".csv"])
@pytest.mark.parametrize("command", ["replay", "plot"])
def test_a_text_log_cut_mid_line_is_one_line_naming_where_it_ends(tmp_path, capsys, suffix,
                                                                   command):
    src = _in_format(tmp_path, suffix) if suffix != ".asc" else GOLDEN
    cut, n = _cut_mid_line(src, tmp_path)
    argv = [command, str(cut)] + (["-o", str(tmp_path / "x.png")] if command == "plot" else [])
    assert _exit(hil_main, argv) == 2
    line = _err_line(capsys)
    assert line.startswith(f"gimbal-hil {command}: error: {cut}:{n}: the log ends in the "
                           f"middle of line {n} ("), line
    assert f"its last complete frame is at line {n - 1}, t = " in line and line.endswith(HINT)
    assert not (tmp_path / "x.png").exists()
    # asked for, the part before the cut is read, with the same line as a warning
    assert _exit(hil_main, [*argv, "--allow-truncated", "-q"] if command == "replay"
                 else [*argv, "--allow-truncated"]) == 0
    assert f"warning: {cut}:{n}: the log ends in the middle of line {n}" in \
        capsys.readouterr().out


def test_an_asc_log_without_its_end_is_one_line(tmp_path, capsys):
    text = GOLDEN.read_text()
    lines = text.splitlines(keepends=True)
    cut = tmp_path / "cut.asc"
    cut.write_text("".join(lines[:400]))  # whole lines, no End TriggerBlock
    assert _exit(hil_main, ["replay", str(cut)]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"gimbal-hil replay: error: {cut}:400: the log ends at line 400 "
                           f"without 'End TriggerBlock'"), line
    assert f"its last complete frame is at line 400, t = {float(lines[399].split()[0]):.6f} s" \
        in line and line.endswith(HINT)


def test_a_truncated_blf_is_one_line(tmp_path, capsys):
    blf = _in_format(tmp_path, ".blf")
    data = blf.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) // 2])
    assert _exit(hil_main, ["replay", str(cut)]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"gimbal-hil replay: error: {cut}: "), line
    assert "truncated" in line and "frame #" in line and "t = " in line, line


def test_a_truncated_exo_log_is_refused(tmp_path, capsys):
    cut, _ = _cut_mid_line(GOLDEN, tmp_path)
    assert _exit(hil_main, ["run", "--duration", "0.01", "--exo", str(cut), "-q"]) == 2
    assert "the log ends in the middle of line" in _err_line(capsys)


# ------------------------------------------------------------------ corrupted ASC lines

FRAME = " 0.100000 1  110             Rx   d 8 "


@pytest.mark.parametrize("bad", [
    " 0.10000O 1  110             Rx   d 8 B9 30 10 DB 3F 60 15 FF",  # timestamp
    " 0.100000 1  110             Xx   d 8 B9 30 10 DB 3F 60 15 FF",  # direction
    " 0.100000 1  110             Rx   x 8 B9 30 10 DB 3F 60 15 FF",  # frame type
    " 0.100000  110             Rx   d 8 B9 30 10 DB 3F 60 15 FF",  # channel lost
    "line noise",
])
def test_a_corrupted_asc_line_is_named_not_a_divergence(tmp_path, capsys, bad):
    """python-can's ASCReader skips every line it does not recognise: before, the frame
    vanished and replay reported DIVERGED cycles later."""
    lines = GOLDEN.read_text().splitlines(keepends=True)
    n = next(i for i, s in enumerate(lines) if s.startswith(FRAME)) + 1
    lines[n - 1] = bad + "\n"
    path = tmp_path / "bad.asc"
    path.write_text("".join(lines))
    assert _exit(hil_main, ["replay", str(path), "-q"]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"gimbal-hil replay: error: {path}:{n}: corrupted "), line
    assert repr(bad.strip()) in line, line


@pytest.mark.parametrize("bad_id", ["1000000000", "20000000"])
def test_a_candump_id_beyond_29_bits_is_named_not_a_divergence(tmp_path, capsys, bad_id):
    """python-can reads it masked to 29 bits (0x1000000000 as extended ID 0): the frame
    became an unknown one, skipped with a warning, and replay reported DIVERGED, exit 1."""
    path = _in_format(tmp_path, ".log")
    lines = path.read_text().splitlines(keepends=True)
    n = len(lines) // 2
    stamp, channel, frame = lines[n - 1].split()[:3]
    bad = f"{stamp} {channel} {bad_id}#{frame.split('#', 1)[1]}"
    lines[n - 1] = bad + "\n"
    path.write_text("".join(lines))
    assert _exit(hil_main, ["replay", str(path), "-q"]) == 2
    assert _err_line(capsys) == (f"gimbal-hil replay: error: {path}:{n}: corrupted frame line "
                                 f"(CAN ID {bad_id!r} is more than 29 bits): {bad!r}")


def test_vector_extras_on_a_frame_line_still_read(tmp_path, capsys):
    lines = GOLDEN.read_text().splitlines(keepends=True)
    n = next(i for i, s in enumerate(lines) if s.startswith(FRAME))
    lines[n] = lines[n].rstrip("\n") + "  Length = 228000 BitCount = 118 ID = 272\n"
    lines.insert(n, "// a comment\n")
    path = tmp_path / "vector.asc"
    path.write_text("".join(lines))
    assert _exit(hil_main, ["replay", str(path), "-q"]) == 0
    assert "identical" in capsys.readouterr().out


# ------------------------------------------------------------------ figure outputs


@pytest.mark.parametrize(("output", "message"), [
    ("x.xyz", "-o {path}: unknown image format '.xyz'; the file name ends in one of "),
    ("x", "-o {path}: no image format; the file name ends in one of "),
    ("missing/dir/x.png", "-o {path}: the directory {parent} does not exist"),
])
def test_plot_output_is_checked_before_the_work(tmp_path, capsys, output, message):
    path = tmp_path / output
    assert _exit(hil_main, ["plot", str(GOLDEN), "-o", str(path)]) == 2
    line = _err_line(capsys)
    assert line.startswith("gimbal-hil plot: error: " + message.format(
        path=path, parent=path.parent)), line
    assert list(tmp_path.iterdir()) == []  # nothing written, no directory made


def test_rt_check_png_is_checked_before_the_run(tmp_path, capsys):
    path = tmp_path / "no" / "rt.png"
    argv = ["rt-check", "--config", "emulator", "--duration", "0.05", "--png", str(path)]
    assert controller_main(argv) == 2
    err = capsys.readouterr().err
    assert err.splitlines()[-1] == (f"gimbal-controller rt-check: error: --png {path}: the "
                                    f"directory {path.parent} does not exist"), err
    assert "event=rt" not in err  # refused before the run's real-time set-up


@pytest.mark.parametrize(("output", "message"), [
    ("missing/x.asc", "--out {path}: the directory {parent} does not exist"),
    ("x.xyz", "--out {path}: cannot write format '.xyz'; use one of .asc, .blf, .csv, .log, "
              ".trc, .mf4"),
    ("a_dir.asc", "--out {path}: is a directory, not a file"),
])
def test_replay_out_is_checked_before_the_log_is_read(tmp_path, capsys, output, message):
    """The check comes first: a corrupt log with a bad --out names the --out."""
    bad_log = tmp_path / "bad.asc"
    bad_log.write_text("not a log\n")
    path = tmp_path / output
    if output == "a_dir.asc":
        path.mkdir()
    before = sorted(tmp_path.iterdir())
    assert _exit(hil_main, ["replay", str(bad_log), "--out", str(path)]) == 2
    line = _err_line(capsys)
    assert line == "gimbal-hil replay: error: " + message.format(
        path=path, parent=path.parent), line
    assert sorted(tmp_path.iterdir()) == before  # nothing written, no directory made


@pytest.mark.parametrize(("argv", "line"), [
    (["run", "--duration", "0.05", "--log", "{f}", "--truth", "{f}"],
     "gimbal-hil run: error: --truth {f} is the same file as --log {f}: one would overwrite "
     "the other"),
    (["run", "--duration", "0.05", "--exo", "{f}", "--log", "{f}"],
     "gimbal-hil run: error: --log {f} is the same file as --exo {f}: one would overwrite "
     "the other"),
    (["replay", "{f}", "--out", "{f}"],
     "gimbal-hil replay: error: --out {f} is the same file as the log {f}: one would "
     "overwrite the other"),
])
def test_an_output_that_is_an_input_or_another_output_is_refused(tmp_path, capsys, argv,
                                                                   line):
    """One file named twice would be overwritten by the second writer (a recording lost,
    or a log and a truth file interleaved into one file): refused before any is opened."""
    f = tmp_path / "run.asc"
    f.write_bytes(GOLDEN.read_bytes())
    assert _exit(hil_main, [a.format(f=f) for a in argv]) == 2
    assert _err_line(capsys) == line.format(f=f)
    assert f.read_bytes() == GOLDEN.read_bytes()  # the input as it was


@pytest.mark.parametrize("argv", [
    ["compare", "--out"],
    ["campaign", "run", str(Path(__file__).resolve().parents[1] / "campaigns" / "smoke.toml"),
     "--out"],
])
def test_an_out_directory_that_cannot_be_made_is_one_line_before_the_work(tmp_path, capsys,
                                                                          argv):
    in_the_way = tmp_path / "a_file"
    in_the_way.write_text("")
    out = in_the_way / "results"
    assert _exit(hil_main, [*argv, str(out)]) == 2
    command = " ".join(argv[:1])
    assert _err_line(capsys) == (f"gimbal-hil {command}: error: --out {out}: cannot create "
                                 f"the directory (Not a directory)")


def test_sweep_png_is_checked_before_the_sweep(tmp_path, capsys):
    path = tmp_path / "no" / "s.png"
    argv = ["sweep", "--duration", "3600", "--png", str(path)]  # an hour's sweep: refused first
    assert _exit(hil_main, argv) == 2
    assert _err_line(capsys) == (f"gimbal-hil sweep: error: --png {path}: the directory "
                                 f"{path.parent} does not exist")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ base install

BASE = ("import sys\n"
        "for m in ('matplotlib', 'scipy', 'control', 'pyarrow', 'tqdm'):\n"
        "    sys.modules[m] = None  # a base install: no bench extra\n"
        "from {module} import main\n"
        "sys.exit(main(sys.argv[1:]))\n")


@pytest.mark.parametrize(("module", "argv", "line"), [
    ("plant_emulator.cli", ["compare", "-q"],
     "gimbal-hil compare: error: needs scipy, of the bench extra: pip install "
     "'gimbal-hil[bench]'"),
    ("plant_emulator.cli", ["compare", "-q", "--out", "figs"],
     "gimbal-hil compare: error: needs scipy and matplotlib, of the bench extra: pip install "
     "'gimbal-hil[bench]'"),
    ("plant_emulator.cli", ["plot", str(GOLDEN), "-o", "x.png"],
     "gimbal-hil plot: error: needs matplotlib, of the bench extra: pip install "
     "'gimbal-hil[bench]'"),
    ("plant_emulator.cli", ["sweep", "-q"],
     "gimbal-hil sweep: error: needs scipy and matplotlib, of the bench extra: pip install "
     "'gimbal-hil[bench]'"),
    ("plant_emulator.cli", ["campaign", "run", "smoke.toml", "--out", "results"],
     "gimbal-hil campaign: error: needs pyarrow, of the bench extra: pip install "
     "'gimbal-hil[bench]'"),
    ("plant_emulator.cli", ["campaign", "replay", "0", "--out", "results"],
     "gimbal-hil campaign: error: needs pyarrow, of the bench extra: pip install "
     "'gimbal-hil[bench]'"),
    ("controller.cli", ["rt-check", "--config", "emulator", "--duration", "0.05", "--png",
                        "rt.png"],
     "gimbal-controller rt-check: error: --png needs matplotlib, of the bench extra: pip "
     "install 'gimbal-hil[bench]'"),
])
def test_a_bench_command_on_a_base_install_names_the_extra(tmp_path, module, argv, line):
    res = subprocess.run([sys.executable, "-c", BASE.format(module=module), *argv],
                         capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.splitlines()[-1] == line and "Traceback" not in res.stderr, res.stderr
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ the tools the docs name


@pytest.mark.parametrize("argv", [
    ["soak_memory.py", "lockstep", "--seconds", "nan"],  # int(nan): ValueError
    ["soak_memory.py", "lockstep", "--seconds", "-1"],  # ran 0 cycles and passed, exit 0
    ["soak_memory.py", "lockstep", "--every", "0"],  # ZeroDivisionError at the first cycle
    ["case_accel.py", "--seconds", "nan"],
    ["case_accel.py", "--seconds", "-1"],  # a TypeError of numpy
])
def test_the_documented_tools_bound_their_seconds(argv):
    tool = Path(__file__).resolve().parents[1] / "tools" / argv[0]
    res = subprocess.run([sys.executable, str(tool), *argv[1:]], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stdout + res.stderr
    assert res.stderr.splitlines()[-1] == (
        f"{argv[0]}: error: argument {argv[-2]}: must be in (0, 86400] s (at most "
        f"MAX_RUN_DURATION_S = 24 h of simulated time), got {argv[-1]!r}"), res.stderr


# ------------------------------------------------------------------ --version, pipes


@pytest.mark.parametrize("prog", ["gimbal-hil", "gimbal-emulator", "gimbal-controller"])
def test_version_names_the_package_and_the_wire(prog):
    from importlib.metadata import version

    res = subprocess.run([str(BIN / prog), "--version"], capture_output=True, text=True,
                         timeout=60)
    hashes = ", ".join(f"{p.profile_name} {wire_hash(p):08x}" for p in WireProfile)
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert res.stdout == (f"{prog} {version('gimbal-hil')}\n"
                          f"wire protocol {protocol_version()}, wire hash {hashes}\n")


def test_a_closed_pipe_is_exit_141_without_a_traceback():
    res = subprocess.run(f"{BIN / 'gimbal-controller'} check --config emulator --offline "
                         f"| head -1; exit ${{PIPESTATUS[0]}}", shell=True,
                         executable="/bin/bash", capture_output=True, text=True, timeout=60)
    assert res.returncode == 141, res.stdout + res.stderr
    assert res.stdout.startswith("gimbal-controller check: ") and res.stderr == "", res.stderr


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
@pytest.mark.parametrize("argv", [
    ["gimbal-controller", "check", "--config", "emulator", "--offline"],
    ["gimbal-hil", "busload"],
    ["gimbal-hil", "run", "-q", "--duration", "0.05"],
])
def test_stdout_on_a_full_disk_is_one_line_not_a_traceback(argv):
    """`> report.txt` on a full disk: the print's OSError escaped as a traceback, exit 1
    (gimbal-controller's "internal error: a bug")."""
    with open("/dev/full", "w") as full:
        res = subprocess.run([str(BIN / argv[0]), *argv[1:]], stdout=full,
                             stderr=subprocess.PIPE, text=True, timeout=120)
    prog = " ".join(argv[:2])
    assert res.returncode == 2 and res.stderr == (
        f"{prog}: error: cannot write the output (stdout): No space left on device\n"), \
        res.stderr


def test_a_bus_without_an_interface_says_which_option(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc naming a default interface
    monkeypatch.delenv("CAN_INTERFACE", raising=False)
    assert _exit(hil_main, ["replay", str(GOLDEN), "--live"]) == 2
    line = _err_line(capsys)
    assert line.endswith("(no interface given, and none in python-can's configuration: "
                         "-i/--interface, e.g. -i socketcan -c can0)"), line


@pytest.mark.parametrize("command", ["plot", "margins"])
def test_a_figure_the_disk_refuses_is_one_line_and_exit_2(command, tmp_path, capsys,
                                                          monkeypatch):
    """The disk refuses a figure (full: ENOSPC from the writer) in `plot -o` and
    `margins --plot`: one line naming the file or directory and exit 2, as `run --log`
    does, not a traceback (exit 1 means a bug); `plot` leaves no half-written file."""
    import errno

    import matplotlib.figure

    log = tmp_path / "run.asc"
    assert _exit(hil_main, ["run", "--duration", "0.05", "--log", str(log)]) == 0
    capsys.readouterr()

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    argv = (["plot", str(log), "-o", str(tmp_path / "fig.png")] if command == "plot"
            else ["margins", "--design", "ude", "--no-modes", "--plot", str(tmp_path)])
    assert _exit(hil_main, argv) == 2
    line = _err_line(capsys)
    assert line.endswith("cannot be written (No space left on device)"), line
    assert str(tmp_path) in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.asc"]


def test_a_lockstep_run_whose_peer_never_answers_ends_at_once_with_exit_4(capsys):
    """`run --lockstep` on a channel where no emulator ever answers (not started, or gone
    after its idle timeout): the loop waits lockstep_wait_s a cycle for LOCKSTEP_GIVE_UP
    cycles (a peer still starting), then the run ends there, not after --duration's cycles
    at 2 s each; ended in INIT, it is one error line and exit 4 (0 would read as a run
    that went well)."""
    import time

    from controller.cli import EXIT_BUS
    from controller.node.inputs import LOCKSTEP_GIVE_UP

    start = time.monotonic()
    code = _exit(controller_main, ["run", "--config", "emulator", "-i", "virtual", "-c",
                                   f"nobody-answers-{os.getpid()}", "--lockstep",
                                   "--lockstep-wait", "0.1", "--duration", "10"])
    elapsed = time.monotonic() - start
    _, err = capsys.readouterr()
    assert code == EXIT_BUS
    errors = [line for line in err.splitlines() if "error:" in line]
    assert len(errors) == 1, errors
    assert f"ended in INIT after {LOCKSTEP_GIVE_UP} cycles: no drive answered" in errors[0]
    assert f"{LOCKSTEP_GIVE_UP} lockstep waits ran out, the run stopped there" in errors[0]
    assert "event=stop reason=no_peer" in err
    assert elapsed < LOCKSTEP_GIVE_UP * 0.1 + 30.0  # 10000 cycles at 0.1 s: 1000 s before
