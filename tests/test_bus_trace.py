"""The trace built from decoded samples in bus order (bus_trace.TraceBuilder)."""

from __future__ import annotations

import math

import numpy as np

from controller.codec import AxisFeedback, Sync, TorqueCommand, TruthDisturbance, UdeTelemetry
from controller.enums import Axis, Design
from plant_emulator.bench.bus_trace import SampleTap, TraceBuilder, trace_from_samples


def _fb(axis: Axis, angle: float) -> AxisFeedback:
    return AxisFeedback(axis, angle, -angle, 0, True, True, False)


def test_cycles_unwrap_the_counter_and_drop_cycles_without_feedback():
    samples = [
        UdeTelemetry((9.0, 9.0, 9.0)),  # before the first SYNC: belongs to no cycle
        Sync(254), _fb(Axis.PHI, 0.1), _fb(Axis.PSI, 0.2), _fb(Axis.THETA, 0.3),
        TorqueCommand(254, (10.0, 20.0, 30.0)),
        Sync(255), _fb(Axis.PSI, 0.5), TruthDisturbance((1.0, 2.0, 3.0)),
        Sync(1),  # 0 was lost: k jumps by 2
        _fb(Axis.PHI, 0.7), _fb(Axis.PSI, 0.8), _fb(Axis.THETA, 0.9),
        UdeTelemetry((4.0, 5.0, 6.0)),
        Sync(2),  # the shutdown cycle: no feedback, left out
        TorqueCommand(2, (0.0, 0.0, 0.0)),
    ]
    tr = trace_from_samples(samples, 0.001, Design.UDE)
    assert tr.t_s.tolist() == [0.0, 0.001, 0.003]
    assert tr.angle_rad[0].tolist() == [0.1, 0.2, 0.3]
    assert tr.rate_rad_s[2].tolist() == [-0.7, -0.8, -0.9]
    assert math.isnan(tr.angle_rad[1][0]) and tr.angle_rad[1][1] == 0.5
    assert tr.torque_nm[0].tolist() == [10.0, 20.0, 30.0] and np.isnan(tr.torque_nm[1]).all()
    assert tr.d_true_rad_s2[1].tolist() == [1.0, 2.0, 3.0] and np.isnan(tr.d_true_rad_s2[0]).all()
    assert tr.d_hat_rad_s2[2].tolist() == [4.0, 5.0, 6.0] and np.isnan(tr.d_hat_rad_s2[0]).all()
    assert tr.saturated.shape == (3, 3) and not tr.saturated.any()


def test_tap_passes_decoded_samples_on_and_everything_else_through():
    from controller.codec import Decoder, Encoder

    seen: list = []
    builder = TraceBuilder()
    tap = SampleTap(Decoder(), lambda s: (seen.append(s), builder.add(s)))
    frame = Encoder().encode(Sync(7)).message
    assert tap.decode(frame).sample == Sync(7)
    bad = Encoder().encode(TorqueCommand(3, (2.0, 2.0, 2.0))).message
    bad.data[0] ^= 0xFF  # CRC broken: rejected, not passed on
    assert tap.decode(bad).check.name == "CRC"
    assert seen == [Sync(7)]
    assert sum(tap.rejection_counts.values()) == 1  # the wrapped decoder's own counters
