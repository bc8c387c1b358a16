"""The fd profile on the bench: the committed bench keys of its six senders and the
in-memory reset counter that stands for the controller's file across a bench's restarts.

The bench keys (``keys/<node>.key`` beside this file, KCVs
:data:`controller.wire.secoc.BENCH_NODE_KEY_KCVS`) are public: the controller refuses them
off the bench, as the operator's bench key.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources

from controller.node.fd_link import FdLink
from controller.wire import secoc
from controller.wire.fd_freshness import MemoryResetCounter
from controller.wire.fd_keys import FD_SENDERS, FdKeys
from controller.wire.secoc import OperatorKey
from plant_emulator.plant.fd_nodes import FdNodes


def bench_key_file(node: str):
    """Where the bench key of DBC node ``node`` is (package data)."""
    return resources.files("plant_emulator.bench").joinpath("keys", f"{node.lower()}.key")


def bench_fd_keys() -> FdKeys:
    """The six committed bench keys (read without the 0600 mode check: they are public)."""
    keys = {}
    for node in FD_SENDERS:
        text = bench_key_file(node).read_text()
        keys[node] = OperatorKey.from_bytes(secoc.parse_key_text(text, f"{node}.key"),
                                            source=f"bench {node.lower()}.key")
    return FdKeys(keys)


@dataclass
class FdBench:
    """The fd profile of one bench: keys and the controller's reset counter (one object
    across the restarts of a bench: each new controller increments it); drives_store: the
    emulated drives' persisted freshness (a ResetCounterFile), None: in memory."""

    keys: FdKeys = field(default_factory=bench_fd_keys)
    reset_counter: object = field(default_factory=MemoryResetCounter)
    drives_store: object = None

    def link(self, period_s: float) -> FdLink:
        """A controller's side (a new controller: the next reset counter at its start)."""
        return FdLink(self.keys, self.reset_counter, period_s)

    def nodes(self) -> FdNodes:
        """The emulated senders' side (a new emulator: its drives read drives_store)."""
        return FdNodes(self.keys, self.drives_store)
