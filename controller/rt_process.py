"""Set-up of a process that runs a fixed-period loop (the shell, not the core)."""

from __future__ import annotations

import gc
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)


def freeze_heap() -> None:
    """Call once, after set-up and before the loop: collect, then move every object alive
    now (modules, the DBC, the laws) out of the cyclic garbage collector's reach, so that
    a full collection during the loop scans only what the loop itself allocated instead of
    pausing it for milliseconds (:func:`gc.freeze`). The collector stays on."""
    gc.collect()
    gc.freeze()


class Terminated(SystemExit):
    """A stop signal, raised at a safe point (see StopRequest); code 128 + signal number."""

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name


class StopRequest:
    """SIGTERM and SIGINT as a request to stop, not an exception at a random point.

    A handler that raises (SystemExit, KeyboardInterrupt) can do so while the main thread
    holds a lock -- inside queue.Queue.put of python-can's virtual bus, say -- and the
    shutdown that follows then blocks on that lock forever. This handler only records the
    signal; the loops poll :meth:`requested` once per cycle (or per frame), end cleanly,
    and the caller raises :class:`Terminated` with :meth:`raise_if_requested` once the
    bus and the log are closed. A second signal raises at once (a loop that never polls
    still stops).
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def requested(self) -> bool:
        return self.signum is not None

    def raise_if_requested(self) -> None:
        if self.signum is not None:
            raise Terminated(self.signum)

    def _handle(self, signum: int, frame) -> None:  # noqa: ARG002
        if self.signum is not None:
            raise Terminated(signum)
        self.signum = signum

    @contextmanager
    def installed(self) -> Iterator[Callable[[], bool]]:
        """Install the handler for STOP_SIGNALS inside the block; yields `requested`."""
        previous = {s: signal.signal(s, self._handle) for s in STOP_SIGNALS}
        try:
            yield self.requested
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
