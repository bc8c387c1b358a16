"""The fd profile's freshness manager (SecOC's FvM): the persisted reset counter, the sender's
freshness value and the receivers' reconstruction.

FV = ResetCounter << 40 | k (:mod:`controller.wire.frame_mac`).  The controller is the
freshness master:

* at start it increments its reset counter and persists it (:class:`ResetCounterFile`:
  written to a temporary file in the same directory, fsync'd, renamed over the old one, the
  directory fsync'd) **before** its first MAC'd frame; if that fails it sends no MAC'd frame
  at all (FRESHNESS);
* it sends FRESHNESS_SYNC (the full FV, MAC'd with K_CTRL) before its first SYNC and then
  every 100 ms; every other MAC'd frame carries only the low bits of k it already has
  (AliveCounter: 4 bits, SyncCounter: 8 bits), which the codec rebuilds as the latest k'
  <= the receiver's own cycle.

A receiver (:class:`FreshnessReceiver`) takes R and the cycle number from the last verified
FRESHNESS_SYNC whose R is not below the highest it ever accepted, maps its own cycle onto
the controller's from there, and accepts a MAC'd frame only if its MAC verifies under the
rebuilt FV and that FV is above the last one accepted for its ID.  So a frame recorded
before a controller restart (a lower R) never verifies after it, and a FRESHNESS_SYNC of an
earlier run is refused.
"""

from __future__ import annotations

import fcntl
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from controller.errors import ConfigError
from controller.wire.frame_mac import (
    CYCLE_NUMBER_BITS,
    MAX_CYCLE_NUMBER,
    MAX_RESET_COUNTER,
    FrameMac,
    ReplayGuard,
    freshness_value,
)
from controller.wire.freshness import rebuild_cycle

RESET_COUNTER_HEADER = "# gimbal-hil fd profile reset counter (FV = ResetCounter << 40 | k)"

MAX_SYNC_STEP = 2
"""The most cycles one SYNC moves a receiver's k on (one SYNC lost at the receiver; CAN
retransmits a frame until every node took it, so more is not a loss): SYNC carries no MAC,
so a larger step (a copy of an older SYNC, a forged counter) is no cycle of the controller's.
It leaves the receiver without freshness until the next verified FRESHNESS_SYNC: a sender
that followed it would sign FVs the controller reaches only later (frames an attacker could
keep and play back then) and, once resynchronised, sign those FVs again over other
content."""


class FreshnessError(ConfigError):
    """The reset counter could not be read or persisted, or is exhausted: no MAC'd frame
    may be sent (the message names the file)."""


class ResetCounterFile:
    """The controller's persisted reset counter, one decimal line in ``path`` (a
    configuration key: ``[fd] reset_counter_file``).  A missing file is 0 (a new key), or,
    with ``required``, a FreshnessError: a controller with keys of its own (not the bench's)
    whose file was lost would start again at 1 under the same keys, and every frame of its
    earlier runs recorded on the bus would verify again.  The file is made when the keys
    are (a file holding 0), and kept with them."""

    def __init__(self, path: str | os.PathLike[str], *, required: bool = False) -> None:
        self.path = Path(path)
        self.required = required

    def read(self) -> int:
        try:
            text = self.path.read_text(encoding="ascii")
        except FileNotFoundError:
            if self.required:
                raise FreshnessError(
                    f"{self.path}: no reset counter file: with keys of their own the fd "
                    "profile's counter must be kept, or the frames of earlier runs verify "
                    "again (new keys: create it holding 0)") from None
            return 0
        except (OSError, UnicodeDecodeError) as err:
            raise FreshnessError(f"{self.path}: cannot read the reset counter ({err})") from None
        lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
        if len(lines) != 1 or not lines[0].isdigit():
            raise FreshnessError(f"{self.path}: expected one decimal reset counter line")
        value = int(lines[0])
        if value > MAX_RESET_COUNTER:
            raise FreshnessError(f"{self.path}: reset counter {value} beyond 24 bits")
        return value

    def advance(self) -> int:
        """The next reset counter, durably on disk before it is returned."""
        with self._locked():
            value = self.read() + 1
            if value > MAX_RESET_COUNTER:
                raise FreshnessError(f"{self.path}: the reset counter is exhausted (2**24 "
                                     "starts): the keys of the fd profile must be replaced")
            self._write(value)
        return value

    def persist(self, value: int) -> None:
        """Write ``value`` durably (a receiver's highest accepted reset counter: the emulated
        drives keep theirs so), never below what the file holds."""
        with self._locked():
            self._write(value)

    @contextmanager
    def _locked(self):
        """An exclusive lock on ``<path>.lock`` around a read and its write: two processes
        on one file (a second controller started beside the first) would otherwise both
        read R and both run on R + 1, every FV of one repeating the other's.  The lock is
        not waited for: the second gets FreshnessError (it sends no MAC'd frame)."""
        try:
            fd = os.open(self.path.with_name(self.path.name + ".lock"),
                         os.O_RDWR | os.O_CREAT, 0o600)
        except OSError as err:
            raise FreshnessError(f"{self.path}: cannot persist the reset counter "
                                 f"({err.strerror})") from None
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                raise FreshnessError(f"{self.path}: another process holds this reset counter "
                                     "(two nodes on one file?)") from None
            yield
        finally:
            os.close(fd)  # (the lock goes with it)

    def _write(self, value: int) -> None:
        if not 0 <= value <= MAX_RESET_COUNTER or value < self.read():
            raise FreshnessError(f"{self.path}: a reset counter never goes back "
                                 f"({value} below {self.read()}) or beyond 24 bits")
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.write(fd, f"{RESET_COUNTER_HEADER}\n{value}\n".encode("ascii"))
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, self.path)
            dfd = os.open(self.path.parent, os.O_RDONLY)
            try:
                os.fsync(dfd)
            finally:
                os.close(dfd)
        except OSError as err:
            raise FreshnessError(f"{self.path}: cannot persist the reset counter "
                                 f"({err.strerror})") from None


class MemoryResetCounter:
    """A reset counter kept in memory (lockstep benches and tests: one object stands for
    the file across the restarts of a run)."""

    def __init__(self, value: int = 0) -> None:
        self.value = value

    def read(self) -> int:
        return self.value

    def advance(self) -> int:
        if self.value >= MAX_RESET_COUNTER:
            raise FreshnessError("the reset counter is exhausted (2**24 starts)")
        self.value += 1
        return self.value

    def persist(self, value: int) -> None:
        if not self.value <= value <= MAX_RESET_COUNTER:
            raise FreshnessError(f"a reset counter never goes back ({value} below "
                                 f"{self.value}) or beyond 24 bits")
        self.value = value


@dataclass(slots=True)
class FreshnessReceiver:
    """A node's view of the controller's freshness (see the module docstring).

    reset_counter: R of the last verified FRESHNESS_SYNC (None: none yet, nothing MAC'd can
    be accepted; the controller sets its own); highest_reset_counter: the highest R ever
    accepted (an earlier run's FRESHNESS_SYNC is refused below it); cycle: the controller's
    cycle number k as of the last SYNC, followed from the FRESHNESS_SYNC by the SYNC
    counters (the controller sets it each cycle); guard: the last accepted FV per ID;
    restarted: highest_reset_counter was read from the receiver's store at its start, and
    the FVs it accepted in that run are gone with its memory: while it has taken no
    FRESHNESS_SYNC, one of that run (R = highest_reset_counter: recorded before the restart,
    replayed) is refused too, so that the run's recorded frames never verify again; only
    a new run's (a restarted controller) is taken.
    """

    highest_reset_counter: int = 0
    reset_counter: int | None = None
    cycle: int = 0
    guard: ReplayGuard = field(default_factory=ReplayGuard)
    restarted: bool = False
    lost: bool = False  # a SYNC stepped k by more than MAX_SYNC_STEP: no freshness until
    # the next verified FRESHNESS_SYNC (:meth:`on_sync`)

    def master(self, reset_counter: int) -> None:
        """The controller: its own (just persisted) reset counter."""
        self.reset_counter = self.highest_reset_counter = reset_counter
        self.guard = ReplayGuard()

    def on_freshness_sync(self, mac: FrameMac, data: bytes, reset_counter: int,
                          cycle_number: int, persist=None) -> bool:
        """A FRESHNESS_SYNC (E2E-checked by the codec) with its carried R and cycle number
        (the k of the SYNC sent last, or next at start), ``mac`` its FrameMac (K_CTRL): True
        if it verified and was taken (:meth:`judge_freshness_sync` is None)."""
        return self.judge_freshness_sync(mac, data, reset_counter, cycle_number,
                                         persist) is None

    def judge_freshness_sync(self, mac: FrameMac, data: bytes, reset_counter: int,
                             cycle_number: int, persist=None) -> str | None:
        """:meth:`on_freshness_sync`'s verdict: None if taken, else why not: ``"replay"``
        (of an earlier run, or its FV not above the last one taken: refused before its MAC
        is computed), ``"mac"`` (a fresh FV whose MAC does not verify: a forged frame, a
        guess the receiver must count as every failed MAC is), ``"store"`` (verified, but
        the new highest R could not be persisted).  ``persist``: called with a new highest
        R before it is taken (a receiver's store, so that a restart does not forget it); if
        it raises FreshnessError the frame is refused."""
        if reset_counter < self.highest_reset_counter or (
                self.restarted and reset_counter == self.highest_reset_counter
                and self.reset_counter is None):
            return "replay"  # of an earlier run, or of the run before our restart: replayed
        fv = freshness_value(reset_counter, cycle_number)
        frame_id = mac.frame_id
        if not self.guard.fresh(frame_id, fv):
            return "replay"
        if not mac.verify(data, fv):
            return "mac"
        if persist is not None and reset_counter > self.highest_reset_counter:
            try:
                persist(reset_counter)
            except FreshnessError:
                return "store"
        if reset_counter != self.reset_counter:
            self.guard = ReplayGuard()  # a new run: every FV starts over above the old R
        self.guard.accept(frame_id, fv)
        self.highest_reset_counter = self.reset_counter = reset_counter
        self.cycle = cycle_number
        self.lost = False
        return None

    @property
    def fresh(self) -> bool:
        """Whether the receiver knows the controller's R and k (a verified FRESHNESS_SYNC,
        and no SYNC since that stepped k beyond :data:`MAX_SYNC_STEP`)."""
        return self.reset_counter is not None and not self.lost

    def on_sync(self, counter: int) -> None:
        """A SYNC with its 8-bit counter: the controller's cycle moves on to the next k with
        those low bits, by 1 (or :data:`MAX_SYNC_STEP`); 0 cycles for the SYNC a
        FRESHNESS_SYNC announced, or a copy of the last one; any other step loses the
        freshness (:attr:`lost`) until the next verified FRESHNESS_SYNC."""
        step = (counter - self.cycle) % 256
        if step > MAX_SYNC_STEP:
            self.lost = True
        elif not self.lost:
            self.cycle += step

    def verify(self, mac: FrameMac, data: bytes, low: int, bits: int) -> str | None:
        """Judge a MAC'd frame (``mac``: the FrameMac of its ID and sender) that carries
        ``low`` (``bits`` bits of its k): None if accepted (its FV recorded), else why not:
        ``"freshness"`` (no FRESHNESS_SYNC yet), ``"mac"`` (the MAC does not verify under
        the rebuilt FV: forged, of another run, or of another key), ``"replay"`` (a genuine
        frame, but its FV not above the last accepted of its ID: a copy of one taken, a
        frame replayed).  The MAC is judged first: a forged copy of a frame already taken
        is a MAC failure, not a replay."""
        if not self.fresh:
            return "freshness"
        return self.verify_cycle(mac, data,
                                 rebuild_cycle(self.cycle, low & ((1 << bits) - 1), bits))

    def verify_cycle(self, mac: FrameMac, data: bytes, k: int) -> str | None:
        """:meth:`verify` for a frame whose k is known (the controller's decoder rebuilt it
        from its own cycle, the time master's)."""
        r = self.reset_counter
        if r is None or not 0 <= k <= MAX_CYCLE_NUMBER:
            return "freshness"
        fv = (r << CYCLE_NUMBER_BITS) | k
        if not mac.verify(data, fv):
            return "mac"
        last = self.guard.last
        frame_id = mac.frame_id
        if fv <= last.get(frame_id, -1):
            return "replay"
        last[frame_id] = fv
        return None
