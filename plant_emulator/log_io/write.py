"""Writing bus logs: a flushed, lockstep-reproducible python-can Listener."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import can

from plant_emulator.log_io.common import _EPOCH_ASC, WRITE_SUFFIXES, LogError


class _LockstepASCWriter(can.ASCWriter):
    """ASCWriter whose header dates are the virtual time origin, not the wall clock."""

    def _format_header_datetime(self, dt: Any) -> str:  # noqa: ARG002
        return _EPOCH_ASC


class LogWriter(can.Listener):
    """A python-can writer (format by extension) that flushes once per control period.

    The file is flushed before the first frame whose timestamp is at least
    ``flush_period_s`` after the last flush, so at most one period's frames are ever
    unwritten; :meth:`flush` forces it, :meth:`stop` (idempotent) closes the log.
    """

    def __init__(
        self, path: str | Path, *, lockstep: bool = False, flush_period_s: float = 0.001
    ) -> None:
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in WRITE_SUFFIXES:
            raise LogError(
                f"{path}: cannot write log format {suffix or '(no extension)'!r}; "
                f"use one of {', '.join(WRITE_SUFFIXES)}"
            )
        if suffix == ".mf4":
            try:
                import asammdf  # noqa: F401
            except ImportError:
                raise LogError(
                    "writing .mf4 logs needs asammdf (pip install asammdf); or use .blf/.asc/.log"
                ) from None
        try:
            if suffix == ".asc" and lockstep:
                self.writer: can.Listener = _LockstepASCWriter(str(path))
            else:
                self.writer = can.Logger(str(path))
        except OSError as err:
            raise LogError(f"{path}: cannot open the log for writing: {err}") from err
        self.path = path
        self.flush_period_s = flush_period_s
        self._flushed_at: float | None = None
        self._stopped = False

    def on_message_received(self, msg: can.Message) -> None:
        if self._stopped:
            return
        ts = msg.timestamp or 0.0
        if self._flushed_at is None:
            self._flushed_at = ts
        elif ts - self._flushed_at >= self.flush_period_s * 0.999:
            self.flush()
            self._flushed_at = ts
        self.writer.on_message_received(msg)

    def flush(self) -> None:
        """Write everything received so far to the OS (survives a crash of this process)."""
        if self._stopped:
            return
        container = getattr(self.writer, "_flush", None)  # BLF: close the open container
        if isinstance(self.writer, can.BLFWriter) and callable(container):
            container()
        fh = getattr(self.writer, "file", None)
        if fh is not None and not fh.closed:
            fh.flush()

    def stop(self) -> None:
        if not self._stopped:
            self._stopped = True
            self.writer.stop()


def open_writer(
    path: str | Path, *, lockstep: bool = False, flush_period_s: float = 0.001
) -> LogWriter:
    """A :class:`LogWriter` for ``path`` (LogError for an unknown extension, no asammdf
    for .mf4, or a file that cannot be created)."""
    return LogWriter(path, lockstep=lockstep, flush_period_s=flush_period_s)


def write_log(path: str | Path, frames: Iterable[can.Message], *, lockstep: bool = True) -> Path:
    """Write frames to a log (format by extension); deterministic ASC header if lockstep."""
    writer = open_writer(path, lockstep=lockstep)
    try:
        for msg in frames:
            writer.on_message_received(msg)
    finally:
        writer.stop()
    return Path(path)
