"""Controller-in-the-loop replay of bus logs (see replay.controller for the method)."""

from plant_emulator.replay.closed_loop import ClosedLoopResult, closed_loop_whatif  # noqa: F401
from plant_emulator.replay.compare import Comparison, Divergence, SignalSummary, compare_cycles  # noqa: F401
from plant_emulator.replay.controller import ReplayOptions, ReplayResult, replay_controller  # noqa: F401
from plant_emulator.replay.cycles import Cycle, CycleSplit, split_cycles  # noqa: F401
from plant_emulator.replay.frames import (  # noqa: F401
    CTRL,
    DEFAULT_MESSAGES,
    controller_messages,
    decode_signals,
    is_controller_frame,
)
from plant_emulator.replay.live import play_live, select_frames  # noqa: F401
from plant_emulator.replay.peer import ReplayPeer  # noqa: F401
