"""Set-up of a process that runs a fixed-period loop (the shell, not the core)."""

from __future__ import annotations

import gc


def freeze_heap() -> None:
    """Call once, after set-up and before the loop: collect, then move every object alive
    now (modules, the DBC, the laws) out of the cyclic garbage collector's reach, so that
    a full collection during the loop scans only what the loop itself allocated instead of
    pausing it for milliseconds (:func:`gc.freeze`). The collector stays on."""
    gc.collect()
    gc.freeze()
