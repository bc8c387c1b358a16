"""`gimbal-hil`'s parser: `--help` lists every subcommand without importing any of them
(numpy, cantools, the harness), a subcommand imports its own module only."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from plant_emulator.cli import build_parser, command_of
from plant_emulator.cli.commands import HELP

ROOT = Path(__file__).resolve().parents[1]

_PROBE = """
import sys
from plant_emulator.cli import main
try:
    main({argv!r})
except SystemExit:
    pass
heavy = ('numpy', 'cantools', 'can', 'plant_emulator.bench.harness')
print(sorted(m for m in sys.modules if m.startswith('plant_emulator.cli.')))
print(sorted(m for m in heavy if m in sys.modules))
"""


def _probe(argv: list[str]) -> tuple[str, list[str], list[str]]:
    res = subprocess.run([sys.executable, "-c", _PROBE.format(argv=argv)], cwd=ROOT,
                         capture_output=True, text=True, timeout=60, check=True)
    *out, cli_line, heavy_line = res.stdout.strip().splitlines()
    return "\n".join(out), ast.literal_eval(cli_line), ast.literal_eval(heavy_line)


def test_top_level_help_imports_no_subcommand():
    text, cli, heavy = _probe(["--help"])
    assert cli == ["plant_emulator.cli.commands"]
    assert heavy == []
    for name, help_text in HELP.items():
        assert name in text and help_text.split()[0] in text


def test_a_subcommand_imports_its_module_only():
    text, cli, _ = _probe(["margins", "--help"])
    assert cli == ["plant_emulator.cli.commands", "plant_emulator.cli.margins"]
    assert "--scenario" in text


def test_command_of_finds_the_first_word():
    assert command_of(["--help"]) == ""
    assert command_of(["compare", "--jobs", "2"]) == "compare"
    assert command_of(["-h", "run"]) == "run"
    assert command_of(["bogus"]) == ""
    assert command_of([]) == ""


def test_the_full_parser_has_every_subcommand_in_full():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert list(sub.choices) == list(HELP)
    assert any(a.dest == "jobs" for a in sub.choices["compare"]._actions)
