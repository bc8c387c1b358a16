"""Stop signals as requests (controller.rt_process.StopRequest) and the loops that poll them."""

from __future__ import annotations

import itertools
import os
import signal

import pytest

from controller.codec import Decoder, Rejection, TorqueCommand
from controller.enums import Design, LifecycleState
from controller.model import ZERO3
from controller.rt_process import StopRequest, Terminated
from plant_emulator.harness import run_hil


def test_first_signal_is_recorded_second_raises_and_handlers_are_restored():
    before = signal.getsignal(signal.SIGTERM)
    stop = StopRequest()
    with stop.installed() as requested:
        assert not requested()
        os.kill(os.getpid(), signal.SIGTERM)  # delivered to this (main) thread
        assert requested() and stop.signum == signal.SIGTERM
        with pytest.raises(Terminated) as err:
            os.kill(os.getpid(), signal.SIGINT)
        assert err.value.code == 128 + signal.SIGINT and err.value.signal_name == "SIGINT"
        with pytest.raises(Terminated) as err:
            stop.raise_if_requested()
        assert err.value.code == 128 + signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before


def test_should_stop_ends_the_run_cleanly_with_zero_torque(paper):
    calls = itertools.count()
    result = run_hil(paper, Design.UDE, cycles=500, should_stop=lambda: next(calls) >= 120)
    assert result.controller.stopped and result.controller.cycles == 120
    assert result.final_state is LifecycleState.ACTIVE
    decoder, torques = Decoder(), []
    for msg in result.frames:
        r = decoder.decode(msg)
        if not isinstance(r, Rejection) and isinstance(r.sample, TorqueCommand):
            torques.append(r.sample.torque_nm)
    assert len(torques) == 121  # cycles 0..119 and the shutdown cycle
    assert torques[119] != ZERO3 and torques[120] == ZERO3
