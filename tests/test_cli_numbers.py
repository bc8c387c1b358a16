"""Every numeric option of the three command lines, against NaN, infinities, negatives,
zero and huge values (hypothesis): a value outside the option's domain is one line on
stderr naming the option and its domain, exit 2, never a traceback; one inside it parses
to itself.  The domains are the options' own types (controller.numbers.Number), so the
first test requires one on every numeric option: a new ``type=float`` fails it.

The controller's options that override a configuration key (--lockstep-wait,
--input-deadline, --max-hold-cycles, the bus's bit rates) are checked where the key is,
by the configuration's validation: ``check --offline`` with the value either passes or
fails with the key's FAIL line and exit 2."""

from __future__ import annotations

import argparse
import contextlib
import io
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.cli import build_parser as controller_parser
from controller.cli import main as controller_main
from controller.numbers import Number
from plant_emulator.cli import build_parser as hil_parser
from plant_emulator.cli import emulator_main
from plant_emulator.cli import main as hil_main
from plant_emulator.cli.emulator import build_parser as emulator_parser

# python-can's own bus options (can.cli.add_bus_arguments) on gimbal-controller: their
# values become [bus] keys, which the configuration validates (the last test)
CONFIG_OPTIONS = ("--bitrate", "--data-bitrate", "--max-hold-cycles", "--lockstep-wait",
                  "--input-deadline")
NOT_NUMERIC = (str, Path)

# what each subcommand needs besides the option under test to get past argparse
REQUIRED = {
    "gimbal-hil replay": ["run.asc"],
    "gimbal-hil campaign run": ["smoke.toml", "--out", "results"],
    "gimbal-hil campaign replay": ["0", "--out", "results"],
    "gimbal-hil plot": ["run.asc", "-o", "x.png"],
    "gimbal-hil proxy": ["--a-interface", "virtual", "--a-channel", "a",
                         "--b-interface", "virtual", "--b-channel", "b"],
    "gimbal-controller run": ["--config", "emulator"],
    "gimbal-controller check": ["--config", "emulator"],
    "gimbal-controller rt-check": ["--config", "emulator"],
}


def _walk(prog: str, words: list[str], parser: argparse.ArgumentParser):
    """(program, subcommand words, parser) of `parser` and its subcommands, at any depth
    (``gimbal-hil campaign run``)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [(prog, words, parser)]
    return [c for sub in subs for name, p in sub.choices.items()
            for c in _walk(prog, [*words, name], p)]


def _commands():
    """(program, subcommand words, parser) of every command of the three programs."""
    return [c for prog, parser in (("gimbal-hil", hil_parser()),
                                   ("gimbal-emulator", emulator_parser()),
                                   ("gimbal-controller", controller_parser()))
            for c in _walk(prog, [], parser)]


def _numeric_options():
    """(program, subcommand, option string, its type) of every option that takes a number."""
    out = []
    for prog, words, parser in _commands():
        for action in parser._actions:
            if not action.option_strings or action.type is None or action.type in NOT_NUMERIC:
                continue
            if getattr(action.type, "__name__", "") == "_parse_additional_config":
                continue  # python-can's --bus-kwargs: key=value words, not a number
            out.append((prog, words, action.option_strings[-1], action.type))
    return out


COMMANDS = _commands()
OPTIONS = _numeric_options()
PARSED = [o for o in OPTIONS if not (o[0] == "gimbal-controller" and o[2] in CONFIG_OPTIONS)]
MAINS = {"gimbal-hil": hil_main, "gimbal-emulator": emulator_main,
         "gimbal-controller": controller_main}


def _domain(kind) -> Number:
    """The Number of an option's type (a list option's type checks each element with one)."""
    return kind if isinstance(kind, Number) else kind.element


def test_every_numeric_option_declares_its_domain():
    assert len(OPTIONS) > 40, OPTIONS  # the walk finds the options
    nested = {(" ".join(w), o) for p, w, o, _ in OPTIONS if len(w) > 1}
    assert {("campaign run", "--jobs"), ("campaign run", "--limit")} <= nested, nested
    bare = [f"{p} {' '.join(w)} {o}" for p, w, o, kind in PARSED
            if not isinstance(getattr(kind, "element", kind), Number)]
    assert not bare, f"numeric options without a Number type: {bare}"
    for _, _, _, kind in PARSED:  # a domain never takes a non-finite value
        assert not any(_domain(kind).accepts(x) for x in (float("nan"), float("inf"),
                                                          float("-inf")))


BAD_TEXT = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "-1", "0", "-0", "0.0", "1e308", "1e12",
                     "-1e-300", "1e-300", "99999999999999999999999", "2.5", "ten", ""]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**30), 10**30).map(str),
)


def _argv(prog: str, words: list[str], option: str, text: str) -> list[str]:
    return [*words, *REQUIRED.get(" ".join([prog, *words]), []), f"{option}={text}"]


def _parser(prog: str, words: list[str]) -> argparse.ArgumentParser:
    return next(p for pr, w, p in COMMANDS if pr == prog and w == words)


def _value(kind, text: str):
    """What a valid `text` parses to (None: outside the domain)."""
    domain = _domain(kind)
    try:
        value = int(text, 10) if domain.integer else float(text)
    except ValueError:
        return None
    return value if domain.accepts(value) else None


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(option=st.sampled_from(PARSED), text=BAD_TEXT)
def test_a_value_outside_the_domain_is_one_line_and_exit_2(option, text):
    prog, words, flag, kind = option
    argv = _argv(prog, words, flag, text)
    if kind.__name__ == "list":
        text = f"{text},{text}"
        argv[-1] = f"{flag}={text}"
    value = _value(kind, text.split(",")[0])
    if value is not None:  # valid: parsed to itself, no work started here
        parser = {"gimbal-hil": hil_parser, "gimbal-emulator": emulator_parser,
                  "gimbal-controller": controller_parser}[prog]()
        args = parser.parse_args(argv)
        got = getattr(args, flag.lstrip("-").replace("-", "_"))
        assert (got[0] if isinstance(got, tuple | list) else got) == value  # lists, append
        return
    err = io.StringIO()
    out = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), \
            pytest.raises(SystemExit) as stop:
        MAINS[prog](argv)
    assert stop.value.code == 2, (argv, err.getvalue())
    lines = err.getvalue().splitlines()
    assert len(lines) == 1 and out.getvalue() == "", (argv, err.getvalue(), out.getvalue())
    named = "/".join(next(a.option_strings for a in _parser(prog, words)._actions
                          if flag in a.option_strings))
    assert lines[0].startswith(f"{' '.join([prog, *words])}: error: argument {named}: must be "
                               f"{_domain(kind).domain()}"), lines[0]
    assert "Traceback" not in lines[0]


CONFIG_PARSED = [o for o in OPTIONS if o[0] == "gimbal-controller" and o[1] == ["check"]
                 and o[2] in CONFIG_OPTIONS]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(option=st.sampled_from(CONFIG_PARSED), text=BAD_TEXT)
def test_a_configuration_override_is_checked_as_its_key(option, text):
    _, _, flag, _ = option
    argv = ["check", "--config", "emulator", "--offline", f"{flag}={text}"]
    err = io.StringIO()
    out = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = controller_main(argv)
        except SystemExit as stop:  # argparse: not a number at all
            code = stop.code
    if code == 0:
        assert "check: PASS" in out.getvalue()
        return
    assert code == 2, (argv, out.getvalue(), err.getvalue())
    assert "Traceback" not in out.getvalue() + err.getvalue()
    if out.getvalue():  # the configuration refused it: its FAIL line names the key
        fails = [ln for ln in out.getvalue().splitlines() if "FAIL" in ln]
        assert fails[0].startswith("config:    FAIL ") and fails[-1] == "check: FAIL (config)"
    else:  # argparse refused it: one line
        assert len(err.getvalue().splitlines()) == 1, err.getvalue()
        assert err.getvalue().startswith("gimbal-controller check: error: argument ")
        assert flag in err.getvalue().split(":")[2], err.getvalue()
