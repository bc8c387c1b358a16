"""Benchmark: what authentication costs (controller/secoc.py, controller/intrusion.py), and
what authenticating TORQUE_CMD itself would cost on the bus and in the 1 kHz cycle.

    .venv/bin/python tools/bench_secoc.py [--n 20000]

Per-call times, p50/p99 in microseconds, each call timed alone (perf_counter_ns; the timer's
own cost, printed first, is included).  It asserts nothing: timing belongs here, never in the
test suite (these machines are shared and noisy).
"""

from __future__ import annotations

import argparse
import gc
import time
from collections.abc import Callable

import numpy as np
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from controller.busload import compute_busload, frame_bits_worst_case
from controller.codec import frame_id, frame_ids_sent_by, load_database
from controller.intrusion import SentLedger
from controller.secoc import (
    MAC_BYTES,
    AuthCommand,
    FreshnessVerifier,
    OperatorAuthenticator,
    OperatorKey,
    mac_operator,
    sign_operator,
)

AUTH_ID = 0x181  # OPERATOR_AUTH of the v2 contract
SETPOINT = bytes([0x5A, 0x13, 0x10, 0x27, 0xF0, 0xD8, 0x00, 0x00])
BENCH_KEY = b"GIMBAL-HIL BENCH"


def _percentiles(fn: Callable[[int], object], n: int) -> tuple[float, float]:
    for i in range(min(n, 2000)):  # warm-up
        fn(i)
    samples = np.empty(n)
    gc.disable()
    try:
        for i in range(n):
            t0 = time.perf_counter_ns()
            fn(i)
            samples[i] = time.perf_counter_ns() - t0
    finally:
        gc.enable()
    p50, p99 = np.percentile(samples, [50, 99]) / 1000.0
    return float(p50), float(p99)


def fd_frame_bits(data_bytes: int) -> tuple[int, int]:
    """Worst-case bits of a CAN FD base frame with bit-rate switch: (bits at the nominal
    rate, bits at the data rate).  ISO 11898-1:2015 layout: SOF, 11-bit ID, RRS, IDE, FDF,
    res, BRS (17, nominal); ESI, DLC, data (5 + 8 n, data rate) with worst-case dynamic
    stuffing (one per 4 bits); stuff count (4) + CRC-17 (n <= 16) or CRC-21 + fixed stuff
    bits (one per 4 bits and one before), CRC delimiter (data rate); ACK slot, ACK
    delimiter, EOF 7, IFS 3 (12, nominal)."""
    valid = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
    if data_bytes not in valid:
        raise ValueError(f"CAN FD payloads are {valid} bytes, got {data_bytes}")
    nominal = 17 + (17 - 1) // 4 + 12
    dynamic = 5 + 8 * data_bytes
    crc = 17 if data_bytes <= 16 else 21
    fixed = 1 + (4 + crc) // 4
    data_phase = dynamic + dynamic // 4 + 4 + crc + fixed + 1
    return nominal, data_phase


def fd_frame_time_s(data_bytes: int, nominal_bps: float, data_bps: float) -> float:
    nominal, data_phase = fd_frame_bits(data_bytes)
    return nominal / nominal_bps + data_phase / data_bps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20000, help="calls per figure")
    args = ap.parse_args(argv)
    n = args.n
    key = OperatorKey.from_bytes(BENCH_KEY)
    print(f"per call, {n} calls each; p50 / p99 in us")
    p = _percentiles(lambda i: None, n)
    print(f"  timer alone                              {p[0]:7.2f} / {p[1]:7.2f}")

    mac_p = _percentiles(lambda i: mac_operator(key, AUTH_ID, 1, 2, SETPOINT[2:8], i + 1), n)
    print(f"  mac_operator (AES-128-CMAC, 26 B input)  {mac_p[0]:7.2f} / {mac_p[1]:7.2f}")
    sign_p = _percentiles(
        lambda i: sign_operator(key, AUTH_ID, AuthCommand.HEARTBEAT, 2, SETPOINT, i + 1), n)
    print(f"  sign an OPERATOR_AUTH (operator tool)    {sign_p[0]:7.2f} / {sign_p[1]:7.2f}")

    signed = [sign_operator(key, AUTH_ID, AuthCommand.HEARTBEAT, 2, SETPOINT, i + 1)
              for i in range(n + 2000)]
    state = [OperatorAuthenticator(key, AUTH_ID)]

    def verify(i: int) -> None:
        s = signed[i]
        r = state[0].authenticate(SETPOINT, s.command, s.design, s.freshness_low, s.mac)
        state[0] = r.authenticator

    verify_p = _percentiles(verify, n)  # warm-up and samples walk the freshness forward
    assert state[0].verifier.last_accepted > 0
    print(f"  verify + accept (controller)             {verify_p[0]:7.2f} / {verify_p[1]:7.2f}")
    old = OperatorAuthenticator(key, AUTH_ID, FreshnessVerifier(10 ** 9))
    p = _percentiles(lambda i: old.authenticate(SETPOINT, 0, 2, 5, b"\0" * 4), n)
    print(f"  reject a stale frame (no AES)            {p[0]:7.2f} / {p[1]:7.2f}")
    forged = OperatorAuthenticator(key, AUTH_ID)
    p = _percentiles(lambda i: forged.authenticate(SETPOINT, 1, 2, 7, b"\0" * 4), n)
    print(f"  reject a forged MAC                      {p[0]:7.2f} / {p[1]:7.2f}")

    ledger = SentLedger(frame_ids_sent_by("CTRL"))
    tid = frame_id("TORQUE_CMD")
    frames = [i.to_bytes(8, "little") for i in range(n + 2000)]

    def echo(i: int) -> None:
        ledger.record(tid, frames[i])
        ledger.observe(tid, frames[i])

    p = _percentiles(echo, n)
    print(f"  ledger record + observe (one echo)       {p[0]:7.2f} / {p[1]:7.2f}")

    # a TORQUE_CMD MAC: 8 payload bytes + 2-byte ID + 3 implicit cycle bytes + 9 domain bytes
    ctx = cmac.CMAC(algorithms.AES(BENCH_KEY))
    ctx.update(b"GIMBAL-TQ")
    payload = bytes(range(8))

    def torque_mac(i: int) -> bytes:
        c = ctx.copy()
        c.update(payload + tid.to_bytes(2, "little") + (i & 0xFFFFFF).to_bytes(3, "little"))
        return c.finalize()[:MAC_BYTES]

    p_tq = _percentiles(torque_mac, n)
    print(f"  CMAC of one TORQUE_CMD (22 B input)      {p_tq[0]:7.2f} / {p_tq[1]:7.2f}")

    # ---------------------------------------------------------------- bus and cycle budget
    db = load_database()
    report = compute_busload(db, control_period_s=0.001)
    base = report.total_worst_case
    print(f"\nbus, 1 kHz, 1 Mbit/s classical (v1 DBC): worst case {base * 100:.1f} %")
    extra = frame_bits_worst_case(8) / 1e6 / 1e-3
    print(f"  + TORQUE_AUTH 8 B classical frame per cycle: +{extra * 100:.1f} % "
          f"-> {(base + extra) * 100:.1f} % (budget 70 %)")
    extra4 = frame_bits_worst_case(4) / 1e6 / 1e-3
    print(f"  + TORQUE_AUTH 4 B classical frame per cycle: +{extra4 * 100:.1f} % "
          f"-> {(base + extra4) * 100:.1f} %")
    classical_tq = frame_bits_worst_case(8) / 1e6
    print(f"  TORQUE_CMD today: 8 B classical, {classical_tq * 1e6:.0f} us worst case")
    for data_bps in (2e6, 5e6):
        for nbytes in (12, 16, 20):
            t = fd_frame_time_s(nbytes, 1e6, data_bps)
            print(f"  TORQUE_CMD as CAN FD {nbytes:2d} B, data {data_bps / 1e6:.0f} Mbit/s: "
                  f"{t * 1e6:5.1f} us worst case ({(t - classical_tq) / 1e-3 * 100:+.1f} % "
                  f"of the bus against today's frame)")
    for what, (p50, p99) in (("raw CMAC", p_tq), ("mac_operator-like call", mac_p)):
        print(f"\ncycle budget at 1 kHz ({what}): sign 1 TORQUE_CMD + verify 3 AXIS_FB = "
              f"4 MACs = {4 * p50:.1f} us p50 / {4 * p99:.1f} us p99 = "
              f"{4 * p50 / 10:.2f} % / {4 * p99 / 10:.2f} % of the 1000 us cycle")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
