"""What the three programs' command lines share: the numeric option types, one-line usage
errors, ``--version``, and a pipe closed by the reader.

A numeric option's type is a :class:`controller.numbers.Number`, checked while the command
line is parsed, so a bad value is refused before any work starts (no bus opened, no
scenario run).  Bounds that another
layer owns (a deployment configuration's keys, checked by controller.tables when the
override is applied) are not repeated here: such an option is only required to be a finite
number.  ``tests/test_cli_numbers.py`` walks every
parser and requires a Number on every numeric option.

Nothing heavy is imported at module level (``--help`` stays fast); ``--version`` loads the
DBC only when it is asked for.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a usage error as one line on stderr (``prog: error: ...``, then where
    the usage is), exit 2, as every other bad input of these programs."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (usage: {self.prog} --help)\n")


def package_version() -> str:
    """The installed gimbal-hil's version (``(not installed)`` in a bare checkout)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gimbal-hil")
    except PackageNotFoundError:
        return "(not installed)"


def version_text(prog: str) -> str:
    """``prog <package version>`` and the wire it speaks: the DBC's protocol version and
    the wire hash of each profile, as the IDENTITY frames carry them."""
    package = package_version()
    from controller.enums import WireProfile
    from controller.wire.wire_hash import protocol_version, wire_hash

    hashes = ", ".join(f"{p.profile_name} {wire_hash(p):08x}" for p in WireProfile)
    return (f"{prog} {package}\n"
            f"wire protocol {protocol_version()}, wire hash {hashes}")


class VersionAction(argparse.Action):
    """``--version``: :func:`version_text` (the DBC checked first: one line and exit 2 for
    one that is not the wire contract), exit 0."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="the package version, the wire protocol version and wire hashes"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from controller.errors import GimbalError
        from controller.wire.contract import verify_dbc

        prog = parser.prog.split()[0]
        try:
            verify_dbc()
            text = version_text(prog)
        except GimbalError as err:
            parser.exit(2, f"{prog}: error: {err}\n")
        sys.stdout.write(text + "\n")
        parser.exit(0)


def add_version_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--version", action=VersionAction)


def exit_on_closed_pipe() -> int:
    """What a program does when the reader of its stdout went away (``... | head``):
    nothing more on stdout, no traceback, exit 128 + SIGPIPE as a shell reports a process
    that SIGPIPE ended.  Call it from an ``except BrokenPipeError``."""
    import signal

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python's own flush at exit must not fail
    except (OSError, ValueError):
        pass
    return 128 + int(signal.SIGPIPE)


class StdoutRefused(OSError):
    """stdout refused a write (a full disk under ``> report.txt``): the output is lost, the
    command did not fail (see :func:`guarded_stdout`)."""


class _GuardedStdout:
    """sys.stdout whose write and flush errors are StdoutRefused (a BrokenPipeError stays
    one: the reader went away); everything else is the stream's."""

    def __init__(self, inner) -> None:
        self._inner = inner

    def write(self, text: str) -> int:
        try:
            return self._inner.write(text)
        except BrokenPipeError:
            raise
        except OSError as err:
            raise StdoutRefused(err.errno, err.strerror) from None

    def flush(self) -> None:
        try:
            self._inner.flush()
        except BrokenPipeError:
            raise
        except OSError as err:
            raise StdoutRefused(err.errno, err.strerror) from None

    def __getattr__(self, name: str):
        return getattr(self._inner, name)


@contextmanager
def guarded_stdout() -> Iterator[None]:
    """A command's body with its stdout's write errors told apart from its own."""
    inner = sys.stdout
    sys.stdout = _GuardedStdout(inner)  # type: ignore[assignment]
    try:
        yield
    finally:
        sys.stdout = inner


def exit_on_refused_stdout(prog: str, err: OSError) -> int:
    """One line on stderr, exit 2 (the output could not be written, as a file named by an
    option that cannot be); stdout pointed at /dev/null so that the flush at exit does not
    fail again. Call it from an ``except StdoutRefused``."""
    print(f"{prog}: error: cannot write the output (stdout): {err.strerror or err}",
          file=sys.stderr)
    exit_on_closed_pipe()
    return 2


@contextmanager
def written(what: str) -> Iterator[None]:
    """A body that writes ``what`` (a figure): an OSError the disk raised (full, over a size
    limit) becomes one OutputError line naming it, exit 2; stdout's own refusals and a
    closed pipe stay theirs (:func:`run_guarded`)."""
    try:
        yield
    except (StdoutRefused, BrokenPipeError):
        raise
    except OSError as err:
        from controller.errors import OutputError

        raise OutputError(f"{what}: cannot be written ({err.strerror or err})") from None


def run_guarded(prog: str, body: Callable[[], int]) -> int:
    """body() with its stdout guarded: a reader gone away exits 141, a stdout that refuses
    the write (StdoutRefused) one line and 2; every other exception is body's."""
    try:
        with guarded_stdout():
            return body()
    except BrokenPipeError:
        return exit_on_closed_pipe()
    except StdoutRefused as err:
        return exit_on_refused_stdout(prog, err)


BENCH_EXTRA = "pip install 'gimbal-hil[bench]'"
"""How to install what the bench commands need beyond the base install."""


def require_bench(what: str, *modules: str) -> None:
    """ConfigError (one line, exit 2) naming the extra when one of `modules` (of the bench
    extra: scipy, matplotlib, ...) cannot be imported; checked before any work, so a base
    install does not run a command to its end and then lose its result."""
    import importlib

    missing = []
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(name)
    if missing:
        from controller.errors import ConfigError

        raise ConfigError(f"{what + ' ' if what else ''}needs {' and '.join(missing)}, of "
                          f"the bench extra: {BENCH_EXTRA}")


def figure_path(path: Path, option: str) -> Path:
    """The file a figure goes to, checked before the work that draws it: its format one that
    matplotlib writes (by the suffix), its directory an existing, writable one (none is
    created: a misspelt directory is an error, not a new tree); ConfigError naming `option`
    otherwise.  Needs matplotlib (require_bench first)."""
    from matplotlib.backend_bases import FigureCanvasBase

    from controller.errors import ConfigError

    formats = FigureCanvasBase.get_supported_filetypes()
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in formats:
        raise ConfigError(f"{option} {path}: {'no' if not suffix else 'unknown'} image format"
                          f"{'' if not suffix else ' ' + repr('.' + suffix)}; the file name "
                          f"ends in one of {', '.join('.' + f for f in sorted(formats))}")
    return output_path(path, option)


def output_path(path: Path, option: str, suffixes: tuple[str, ...] = ()) -> Path:
    """The file an output option names, checked before the work that fills it: its suffix one
    of `suffixes` (any, if empty), its directory an existing, writable one (none is created: a
    misspelt directory is an error, not a new tree), not a directory itself; ConfigError
    naming `option` otherwise."""
    from controller.errors import ConfigError

    suffix = path.suffix.lower()
    if suffixes and suffix not in suffixes:
        raise ConfigError(f"{option} {path}: cannot write format {suffix or '(no extension)'!r}; "
                          f"use one of {', '.join(suffixes)}")
    if path.is_dir():
        raise ConfigError(f"{option} {path}: is a directory, not a file")
    parent = path.parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise ConfigError(f"{option} {path}: the directory {parent} is not writable")
    return path


def output_dir(path: Path, option: str) -> Path:
    """The directory an output option names, created (with its parents) before the work
    that fills it; ConfigError naming `option` if it cannot be (a file in its way)."""
    from controller.errors import ConfigError

    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"{option} {path}: cannot create the directory "
                          f"({err.strerror or err})") from None
    return path


def distinct_files(*named: tuple[str, Path | None]) -> None:
    """The (option, path) pairs name each file at most once (None: not given): an output
    that is also an input, or a second output, would overwrite it; ConfigError naming both
    options otherwise."""
    from controller.errors import ConfigError

    seen: dict[Path, tuple[str, Path]] = {}
    for option, path in named:
        if path is None:
            continue
        key = Path(path).resolve()
        if key in seen:
            first, first_path = seen[key]
            raise ConfigError(f"{option} {path} is the same file as {first} {first_path}: "
                              f"one would overwrite the other")
        seen[key] = (option, Path(path))


def save_figure(fig, path: Path, dpi: int) -> Path:
    """``fig.savefig`` to a file beside `path`, then renamed onto it: a failure leaves no
    half-written figure (and an older figure of that name as it was)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with written(f"the figure {path}"):
            fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".").lower())
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path
