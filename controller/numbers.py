"""The domains of numeric command-line options: :class:`Number`, an argparse type that
accepts a finite number within its bounds (open or closed, an integer or not, with its
unit) and refuses anything else with one line naming the domain, while the command line is
parsed, so a bad value is refused before any work starts.

The bottom of the controller's layers beside controller.tables (it imports nothing of the
project): the scenario takes its run-length and period bounds from here, the wire's bus
options and every command line their domains.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

MAX_RUN_DURATION_S = 86_400.0
"""The longest run a scenario or a bench command may ask for: 24 h of simulated time (a
day-long soak). Beyond it a duration is a typing error (1e12 s would run for ever), refused
with this limit named."""
MAX_RUN_CYCLES = 86_400_000
"""The most control cycles of one run: MAX_RUN_DURATION_S at the paper's 1 kHz."""
MAX_SAMPLE_PERIOD_S = 0.1
"""The longest control period a scenario (or a command's --period) takes: 10 Hz."""
MAX_DAMPING_RATIO = 0.999
"""The gains' settling-time formula wn = 4 / (zeta ts) is the underdamped one (zeta < 1)."""

MAX_SEED = 2**64 - 1
"""The largest random seed taken (numpy's and Python's generators take any 64-bit one)."""
MAX_CAMPAIGN_RUNS = 1_000_000
"""The most runs one campaign file may ask for (a million runs of 10 s: weeks on 2 cores)."""

MAX_BITRATE_BIT_S = 8_000_000
"""The highest CAN bit rate: ISO 11898-1 CAN FD's data phase tops out at 8 Mbit/s (the
arbitration phase at 1 Mbit/s)."""


@dataclass(frozen=True, slots=True)
class Number:
    """An argparse type: a finite number in a domain.  ``low``/``high`` None: unbounded on
    that side; ``integer``: the text must be an integer (``10``, not ``10.0``); ``unit``
    goes into the messages; ``why`` says where a bound comes from."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    unit: str = ""
    why: str = ""

    @property
    def __name__(self) -> str:  # argparse names the type in "invalid <name> value"
        return "integer" if self.integer else "number"

    def accepts(self, value: float | int) -> bool:
        """Whether `value` is in the domain (finite, within the bounds)."""
        if not isinstance(value, int) and not math.isfinite(value):
            return False
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return not (self.high is not None
                    and (value > self.high or (self.high_open and value == self.high)))

    def domain(self) -> str:
        """The domain in words: ``finite and > 0 s``, ``an integer in [1, 64]``."""
        unit = f" {self.unit}" if self.unit else ""
        kind = "an integer" if self.integer else "finite and"
        if self.low is not None and self.high is not None:
            left = "(" if self.low_open else "["
            right = ")" if self.high_open else "]"
            text = (f"{'an integer ' if self.integer else ''}in {left}{_bound(self.low)}, "
                    f"{_bound(self.high)}{right}{unit}")
        elif self.low is not None:
            text = f"{kind} {'>' if self.low_open else '>='} {_bound(self.low)}{unit}"
        elif self.high is not None:
            text = f"{kind} {'<' if self.high_open else '<='} {_bound(self.high)}{unit}"
        else:
            text = "an integer" if self.integer else "a finite number"
        return text + (f" ({self.why})" if self.why else "")

    def __call__(self, text: str) -> float | int:
        try:
            value: float | int = int(text, 10) if self.integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {self.domain()}, got {text!r}") from None
        if not self.accepts(value):
            raise argparse.ArgumentTypeError(f"must be {self.domain()}, got {text!r}")
        return value


def _bound(x: float) -> str:
    return str(int(x)) if isinstance(x, int) or (x.is_integer() and abs(x) < 1e15) else f"{x:g}"


def seconds(low: float = 0.0, high: float | None = None, *, low_open: bool = True,
            why: str = "") -> Number:
    """A time in seconds: > low (>= low with low_open=False), at most `high`."""
    return Number(low=low, high=high, low_open=low_open, unit="s", why=why)


def count(low: int = 1, high: int | None = None, *, why: str = "") -> Number:
    """A whole number >= low (at most `high`)."""
    return Number(low=low, high=high, integer=True, why=why)


POSITIVE_S = seconds()
"""A time > 0 s, unbounded above (a timeout, a run length that another check bounds)."""
NONNEGATIVE_S = seconds(low_open=False)
SEED = count(0, MAX_SEED, why="a 64-bit seed")
BITRATE = count(1, MAX_BITRATE_BIT_S, why="ISO 11898-1: at most 8 Mbit/s")
FINITE = Number()
"""A finite number whose range another layer checks (a configuration key's)."""
FINITE_INT = Number(integer=True)


MAX_PROCESSES = 64
"""The most worker processes a command starts (--jobs, --workers): a bound against a typing
error that would fork thousands, far above the runs of one command's batch."""

MAX_ENVELOPE_POINTS = 181
"""Grid points per angle of the margins' envelope: 1-degree steps over the +-90 deg that
the envelope may span."""

DATA_BITRATE = Number(low=0.0, low_open=True, high=MAX_BITRATE_BIT_S, unit="bit/s",
                      why="ISO 11898-1: at most 8 Mbit/s")
"""A CAN FD data-phase bit rate for the load analysis (5e6 or 5000000)."""
PROCESSES = count(1, MAX_PROCESSES, why="MAX_PROCESSES worker processes")


RUN_S = seconds(high=MAX_RUN_DURATION_S, why="at most MAX_RUN_DURATION_S = 24 h of simulated time")
"""A run length or a timeout: > 0 s, at most MAX_RUN_DURATION_S (a run checks its cycles)."""
PERIOD_S = seconds(high=MAX_SAMPLE_PERIOD_S, why="MAX_SAMPLE_PERIOD_S, as a scenario's")
"""A control period: > 0 s, at most MAX_SAMPLE_PERIOD_S, as a scenario's sample_period_s."""
DELAY_S = seconds(high=MAX_SAMPLE_PERIOD_S, low_open=False, why="at most MAX_SAMPLE_PERIOD_S")
"""An actuation delay: >= 0 s, at most MAX_SAMPLE_PERIOD_S (a run also wants it below its
period: the drives apply command k before command k + 1 comes)."""
