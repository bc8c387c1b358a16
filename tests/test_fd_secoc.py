"""The fd profile's authentication: the CMAC32 of its frames, the freshness manager (the
persisted reset counter, FRESHNESS_SYNC, the receivers' reconstruction), the keys per
sender, the MAC length's figures, and a lockstep fd run against the classical one."""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import replace

import numpy as np
import pytest
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from controller.enums import Axis, Design, LifecycleState, WireProfile
from controller.node.supervision_config import SupervisionConfig
from controller.wire.fd_freshness import (
    FreshnessError,
    FreshnessReceiver,
    ResetCounterFile,
)
from controller.wire.fd_keys import FD_SENDERS, FdKeys, KeyRef, load_fd_keys
from controller.wire.frame_mac import (
    FailureWindow,
    FrameMac,
    forgery_probability,
    freshness_value,
    max_guess_rate_per_s,
    mean_time_to_forgery_s,
    sign_payload,
    split_freshness,
    verify_payload,
)
from controller.wire.secoc import BENCH_NODE_KEY_KCVS, KeyFileError, OperatorKey
from controller.wire.specs import FRESHNESS_SYNC, TORQUE_CMD_FD, message_specs
from plant_emulator.bench.fd_bench import FdBench, bench_fd_keys, bench_key_file
from plant_emulator.bench.harness import run_hil

KEY = bytes(range(16))


def _frame(n: int = 12) -> bytes:
    return bytes((7 * i + 3) & 0xFF for i in range(n))


def test_the_mac_is_aes_cmac_over_domain_id_payload_and_freshness():
    key = OperatorKey.from_bytes(KEY)
    data = _frame()
    fv = freshness_value(5, 123456)
    signed = sign_payload(key, 0x101, data, 8, fv)
    c = cmac.CMAC(algorithms.AES(KEY))
    c.update(b"GIMBAL-RT" + (0x101).to_bytes(2, "little") + data[:8] + fv.to_bytes(8, "little"))
    assert signed == data[:8] + c.finalize()[:4]
    assert verify_payload(key, 0x101, signed, 8, fv)


@pytest.mark.parametrize("change", ["bit", "fv", "reset", "id", "key", "length"])
def test_any_change_fails_the_mac(change):
    key = OperatorKey.from_bytes(KEY)
    fv = freshness_value(5, 1000)
    signed = bytearray(sign_payload(key, 0x114, _frame(16), 12, fv))
    args = [key, 0x114, bytes(signed), 12, fv]
    if change == "bit":
        signed[3] ^= 0x10
        args[2] = bytes(signed)
    elif change == "fv":
        args[4] = fv + 1
    elif change == "reset":
        args[4] = freshness_value(6, 1000)
    elif change == "id":
        args[1] = 0x115
    elif change == "key":
        args[0] = OperatorKey.from_bytes(bytes(16))
    else:
        args[2] = bytes(signed[:-1])
    assert not verify_payload(*args)


def test_freshness_value_layout_and_limits():
    assert freshness_value(1, 0) == 1 << 40
    assert split_freshness(freshness_value(0xABCDEF, 2**40 - 1)) == (0xABCDEF, 2**40 - 1)
    with pytest.raises(ValueError):
        freshness_value(1 << 24, 0)
    with pytest.raises(ValueError):
        freshness_value(0, 1 << 40)


def test_reset_counter_file_persists_and_increments(tmp_path):
    store = ResetCounterFile(tmp_path / "fd.reset")
    assert store.read() == 0
    assert [store.advance(), store.advance(), store.advance()] == [1, 2, 3]
    assert ResetCounterFile(tmp_path / "fd.reset").read() == 3  # a new process reads it
    assert (tmp_path / "fd.reset").read_text().splitlines()[-1] == "3"
    assert not (tmp_path / "fd.reset.tmp").exists()
    assert os.stat(tmp_path / "fd.reset").st_mode & 0o077 == 0


@pytest.mark.parametrize("text, match", [("x\n", "one decimal"), ("1\n2\n", "one decimal"),
                                         (f"{1 << 24}\n", "beyond 24 bits")])
def test_reset_counter_file_refuses_a_bad_file(tmp_path, text, match):
    (tmp_path / "fd.reset").write_text(text)
    with pytest.raises(FreshnessError, match=match):
        ResetCounterFile(tmp_path / "fd.reset").advance()


def test_reset_counter_exhausted_and_unwritable(tmp_path):
    (tmp_path / "fd.reset").write_text(f"{(1 << 24) - 1}\n")
    with pytest.raises(FreshnessError, match="exhausted"):
        ResetCounterFile(tmp_path / "fd.reset").advance()
    with pytest.raises(FreshnessError, match="cannot persist"):
        ResetCounterFile(tmp_path / "no-such-dir" / "fd.reset").advance()


def test_two_processes_never_advance_to_one_reset_counter(tmp_path, monkeypatch):
    """A second node that starts on the same file while the first is between its read and
    its write (here: run inside the first's read) must not get the same reset counter."""
    path = tmp_path / "fd.reset"
    first, second = ResetCounterFile(path), ResetCounterFile(path)
    raced = []
    real_read = ResetCounterFile.read

    def read_then_race(self):
        value = real_read(self)
        if self is first and not raced:
            try:
                raced.append(second.advance())
            except FreshnessError as err:
                raced.append(err)
        return value

    monkeypatch.setattr(ResetCounterFile, "read", read_then_race)
    assert first.advance() == 1
    assert isinstance(raced[0], FreshnessError), f"both processes run on R = {raced[0]}"
    assert "another process" in str(raced[0])
    assert second.advance() == 2 and real_read(first) == 2  # once the first is done


def _freshness_sync(key, r, k):
    spec = message_specs()[FRESHNESS_SYNC]
    data = sign_payload(key, spec.frame_id, _frame(16), spec.crc_length, freshness_value(r, k))
    return spec, data


def test_receiver_takes_a_verified_freshness_sync_and_refuses_an_earlier_run():
    key = OperatorKey.from_bytes(KEY)
    rx = FreshnessReceiver()
    spec, data2 = _freshness_sync(key, 2, 0)
    mac = FrameMac(key, spec.frame_id, spec.crc_length)
    assert rx.on_freshness_sync(mac, data2, 2, 0)
    assert (rx.reset_counter, rx.cycle) == (2, 0)
    _, data1 = _freshness_sync(key, 1, 5000)  # recorded in the run before
    assert not rx.on_freshness_sync(mac, data1, 1, 5000)
    assert not rx.on_freshness_sync(mac, data2, 2, 0)  # replay
    forged = OperatorKey.from_bytes(bytes(16))
    _, bad = _freshness_sync(forged, 3, 0)
    assert not rx.on_freshness_sync(mac, bad, 3, 0)
    assert rx.reset_counter == 2
    for counter in (0, 1, 2, 3):  # SYNC(0) announced, then three more
        rx.on_sync(counter)
    assert rx.cycle == 3


def test_receiver_verifies_a_frame_once_and_only_of_this_run():
    key = OperatorKey.from_bytes(KEY)
    spec = message_specs()[TORQUE_CMD_FD]
    rx = FreshnessReceiver()
    data = sign_payload(key, spec.frame_id, _frame(12), spec.crc_length, freshness_value(2, 37))
    mac = FrameMac(key, spec.frame_id, spec.crc_length)
    assert rx.verify(mac, data, 37, 4) == "freshness"
    rx.master(2)
    rx.cycle = 40
    assert rx.verify(mac, data, 37, 4) is None  # k 37 <= 40
    assert rx.verify(mac, data, 37, 4) == "replay"
    rx.master(3)  # a restart: the frame of run 2 no longer verifies
    rx.cycle = 40
    assert rx.verify(mac, data, 37, 4) == "mac"


def test_failure_window_trips_on_the_third_failure_within_a_second():
    w = FailureWindow()
    assert [w.record(t) for t in (0.0, 0.4, 0.99)] == [False, False, True]
    slow = FailureWindow()
    assert not any(slow.record(t) for t in (0.0, 0.6, 1.2, 1.8, 2.4))  # 2 per second
    assert slow.total == 5
    with pytest.raises(ValueError):
        FailureWindow(limit=0)


def test_the_mac_length_figures_of_the_docstring():
    rate = max_guess_rate_per_s(5_000_000)
    assert round(rate) == 17986
    assert mean_time_to_forgery_s(24, rate) / 60 == pytest.approx(15.5, abs=0.05)
    assert mean_time_to_forgery_s(32, rate) / 3600 == pytest.approx(66.3, abs=0.05)
    stop_s = SupervisionConfig.vehicle((60000.0,) * 3).controlled_stop_s  # the latch's tail
    detected = 3 + rate * stop_s  # a flood: 3 guesses, then the controlled stop's frames
    assert round(detected) == 8996
    assert forgery_probability(32, detected) == pytest.approx(2.1e-6, rel=0.02)
    assert forgery_probability(24, detected) == pytest.approx(5.4e-4, rel=0.01)
    assert forgery_probability(32, 100 * detected) == pytest.approx(2.1e-4, rel=0.02)
    assert mean_time_to_forgery_s(32, 2.0) / (365.25 * 86400) == pytest.approx(68.1, abs=0.1)
    assert forgery_probability(32, 2.0 * 365.25 * 86400) == pytest.approx(0.0147, abs=2e-4)


def test_bench_node_keys_load_on_the_bench_only(tmp_path):
    refs = {}
    for node in FD_SENDERS:
        path = tmp_path / f"{node}.key"
        shutil.copyfile(bench_key_file(node), path)
        path.chmod(0o600)
        refs[node] = KeyRef(path, BENCH_NODE_KEY_KCVS[node])
    keys = load_fd_keys(refs, allow_bench_key=True)
    assert keys.any_bench and keys.kcvs() == BENCH_NODE_KEY_KCVS
    assert keys.of_message("TORQUE_CMD_FD") is keys.of("CTRL")
    assert keys.of_message("AXIS_FD_PSI") is keys.of("DRV_PSI")
    with pytest.raises(KeyFileError, match="CTRL.key: this is the committed bench key"):
        load_fd_keys(refs, allow_bench_key=False)
    with pytest.raises(KeyFileError, match="differs from the configured"):
        load_fd_keys({"IMU": KeyRef(refs["IMU"].path, BENCH_NODE_KEY_KCVS["CTRL"])},
                     allow_bench_key=True)
    assert bench_fd_keys().kcvs() == BENCH_NODE_KEY_KCVS


def test_two_senders_with_one_key_are_refused(tmp_path):
    """Keys per sender: the same key configured for two (here K_CTRL as the platform gyro's
    too: the gyro could then sign TORQUE_CMD_FD) is a start-up error naming both."""
    path = tmp_path / "ctrl.key"
    shutil.copyfile(bench_key_file("CTRL"), path)
    path.chmod(0o600)
    copy = tmp_path / "pgyro.key"
    shutil.copyfile(path, copy)
    copy.chmod(0o600)
    refs = {"CTRL": KeyRef(path, BENCH_NODE_KEY_KCVS["CTRL"]),
            "PGYRO": KeyRef(copy, BENCH_NODE_KEY_KCVS["CTRL"])}
    with pytest.raises(KeyFileError, match="CTRL and PGYRO hold the same key"):
        load_fd_keys(refs, allow_bench_key=True)
    with pytest.raises(KeyFileError, match="CTRL and IMU hold the same key"):
        FdKeys({"CTRL": OperatorKey.from_bytes(KEY), "IMU": OperatorKey.from_bytes(KEY)})
    assert len(FdKeys({"CTRL": OperatorKey.from_bytes(KEY),
                       "IMU": OperatorKey.from_bytes(bytes(16))}).keys) == 2


# --------------------------------------------------------------------------- in lockstep


@pytest.fixture(scope="module")
def runs(paper):
    cycles = 1500
    classical = run_hil(paper, Design.UDE, cycles=cycles)
    fd = run_hil(replace(paper, wire_profile=WireProfile.FD), Design.UDE, cycles=cycles,
                 fd=FdBench(), interface="virtual")
    return classical, fd, cycles


def test_fd_lockstep_run_controls_as_the_classical_one(runs):
    classical, fd, cycles = runs
    assert fd.final_state is LifecycleState.ACTIVE and fd.fault_bits == 0
    assert fd.controller.rejected == {} and fd.emulator.rejected == 0
    a, b = np.asarray(classical.trace.angle_rad), np.asarray(fd.trace.angle_rad)
    assert a.shape == b.shape
    assert np.array_equal(a, b)  # the same physics, the same law: bit-identical angles


def test_fd_run_frames_are_fd_and_mac_d(runs):
    _, fd, cycles = runs
    specs = {s.frame_id: s for s in message_specs().values()}
    names = [specs[m.arbitration_id].name for m in fd.frames]
    assert names.count("TORQUE_CMD_FD") == cycles + 1  # and the shutdown cycle's
    assert "TORQUE_CMD" not in names and "AXIS_FB_PHI" not in names
    assert names.count("FRESHNESS_SYNC") == 1 + math.ceil((cycles - 22) / 100)
    for m in fd.frames:
        if specs[m.arbitration_id].is_fd:
            assert m.is_fd and m.bitrate_switch and len(m.data) in (12, 16)


# --------------------------------------------------------------------------- configuration


def _fd_table(tmp_path) -> dict:
    table = {"reset_counter_file": str(tmp_path / "fd.reset")}
    for node in FD_SENDERS:
        path = tmp_path / f"{node.lower()}.key"
        shutil.copyfile(bench_key_file(node), path)
        path.chmod(0o600)
        table[f"{node.lower()}_key_file"] = str(path)
        table[f"{node.lower()}_key_kcv_hex"] = BENCH_NODE_KEY_KCVS[node]
    return table


def test_the_fd_table_is_optional_and_loads_the_keys_and_the_reset_counter(tmp_path):
    from controller.deploy.config import config_from_dict, fd_link, load_raw
    from controller.errors import ConfigError

    _, data = load_raw("emulator")
    assert config_from_dict(data).fd is None  # a classical bus: no [fd]
    with pytest.raises(ConfigError, match=r"needs an \[fd\] table"):
        fd_link(config_from_dict(data), 0.001)
    data = dict(data, bus=dict(data["bus"], wire_profile="fd"))
    cfg = config_from_dict(dict(data, fd=_fd_table(tmp_path)))
    link = fd_link(cfg, 0.001)  # the emulator config's bus is virtual: bench keys allowed
    assert link.keys.kcvs() == BENCH_NODE_KEY_KCVS
    assert link.store.advance() == 1 and (tmp_path / "fd.reset").exists()
    bad = dict(_fd_table(tmp_path), imu_key_kcv_hex="12345")
    with pytest.raises(ConfigError, match=r"fd\.imu_key_kcv_hex must be 6 hex"):
        config_from_dict(dict(data, fd=bad))
    off_bench = dict(data, fd=_fd_table(tmp_path),  # a real bus names its inertial sensors
                     bus=dict(data["bus"], interface="socketcan", channel="can0"),
                     sensors={"case_imu": "adis16495", "platform_gyro": "tactical_fog"})
    with pytest.raises(KeyFileError, match="ctrl.key: this is the committed bench key"):
        fd_link(config_from_dict(off_bench), 0.001)


def test_keys_of_their_own_need_the_reset_counter_file_that_was_made_with_them(tmp_path):
    """With keys that are not the bench's, a missing reset counter file is a start-up error:
    a controller whose file was lost would run on 1 again under the same keys, and the
    frames of its earlier runs recorded on the bus would verify. A file holding 0 (made
    with the keys) starts at 1; the bench keys still start from a missing file."""
    from controller.deploy.config import config_from_dict, fd_keys, fd_link, load_raw
    from controller.wire.fd_freshness import FreshnessError
    from controller.wire.secoc import key_check_value

    _, data = load_raw("emulator")
    table = {"reset_counter_file": str(tmp_path / "fd.reset")}
    for n, node in enumerate(FD_SENDERS):
        key = bytes(range(16 * n, 16 * n + 16))  # six distinct keys, none the bench's
        path = tmp_path / f"{node.lower()}.key"
        path.write_text(key.hex() + "\n")
        path.chmod(0o600)
        table[f"{node.lower()}_key_file"] = str(path)
        table[f"{node.lower()}_key_kcv_hex"] = key_check_value(key)
    cfg = config_from_dict(dict(data, bus=dict(data["bus"], wire_profile="fd"), fd=table))
    assert not fd_keys(cfg).any_bench
    with pytest.raises(FreshnessError, match=r"fd\.reset: no reset counter file"):
        fd_link(cfg, 0.001)  # the link is refused: no node can start on it
    assert not (tmp_path / "fd.reset").exists()  # nothing written: no MAC'd frame can go out
    (tmp_path / "fd.reset").write_text("0\n")
    link = fd_link(cfg, 0.001)
    assert link.store.advance() == 1 and ResetCounterFile(tmp_path / "fd.reset").read() == 1


def test_the_operator_key_must_not_be_a_fd_senders_key(tmp_path):
    """The operator console holding K_CTRL (one key file for both) could sign
    TORQUE_CMD_FD: refused at load, naming the file and the node."""
    from controller.deploy.config import config_from_dict, fd_link, load_raw
    from controller.errors import ConfigError

    _, data = load_raw("emulator")
    table = _fd_table(tmp_path)
    data = dict(data, bus=dict(data["bus"], wire_profile="fd"), fd=table,
                security=dict(data["security"], key_file=table["ctrl_key_file"],
                              key_kcv_hex=BENCH_NODE_KEY_KCVS["CTRL"]))
    with pytest.raises(ConfigError, match=r"ctrl\.key: the operator key is \[fd\]'s CTRL key"):
        fd_link(config_from_dict(data), 0.001)


def test_a_node_that_cannot_persist_its_reset_counter_sends_no_mac_d_frame(tmp_path, paper):
    from controller.wire.samples import ControllerFault

    fd = FdBench(reset_counter=ResetCounterFile(tmp_path / "missing-dir" / "fd.reset"))
    run = run_hil(replace(paper, wire_profile=WireProfile.FD), Design.UDE, cycles=50, fd=fd)
    names = {message_specs_by_id_name(m.arbitration_id) for m in run.frames if not m.is_rx}
    assert not names & {"TORQUE_CMD_FD", "FRESHNESS_SYNC"}  # nothing MAC'd went out
    assert run.final_state is LifecycleState.FAULT
    assert run.fault_bits & ControllerFault.COMMS
    assert run.emulator.rejected == 0


def message_specs_by_id_name(fid: int) -> str:
    from controller.wire.specs import message_specs_by_id

    return message_specs_by_id()[fid].name


def test_delta_quantizer_sums_to_the_integral_within_half_an_lsb_and_clamps():
    from plant_emulator.plant.fd_nodes import DeltaQuantizer

    lsb, limit = 1e-6, 1e-3
    q = DeltaQuantizer(lsb, limit)
    rng = np.random.default_rng(19)
    total, sent = np.zeros(3), np.zeros(3)
    for _ in range(2000):
        d = rng.normal(0.0, 2e-4, 3)
        out, saturated = q.step(tuple(d))
        assert not saturated
        assert all(abs(round(v / lsb) * lsb - v) < 1e-15 for v in out)  # on the LSB
        total += d
        sent += out
        assert np.all(np.abs(total - sent) <= 0.5 * lsb + 1e-12)
    out, saturated = q.step((5e-3, -5e-3, 0.0))
    assert saturated and out[0] == limit and out[1] == -limit


def test_a_sync_step_beyond_one_lost_frame_leaves_the_senders_without_freshness():
    """SYNC carries no MAC. A copy of an older SYNC, or a forged counter, steps a sender's k
    by more than MAX_SYNC_STEP: followed, the drive would sign FVs the controller reaches
    only later (frames to keep and play back then) and, once a FRESHNESS_SYNC set it
    right, sign those FVs again over other content. Now such a step leaves the senders
    without freshness: they sign nothing until the next verified FRESHNESS_SYNC, and no
    sender ever signs one (ID, FV) twice, not even for a copy of this cycle's SYNC."""
    import can

    from controller.wire.fd_freshness import MAX_SYNC_STEP
    from controller.wire.specs import AXIS_FD
    from plant_emulator.plant.fd_nodes import FdNodes

    keys = bench_fd_keys()
    nodes = FdNodes(keys)
    sync = message_specs()[FRESHNESS_SYNC]
    ctrl = FrameMac(keys.of("CTRL"), sync.frame_id, sync.crc_length)
    phi = message_specs()[AXIS_FD[Axis.PHI]]
    check = FrameMac(keys.of_message(phi.name), phi.frame_id, phi.crc_length)

    def freshness_sync(k: int) -> bool:
        data = ctrl.sign(_frame(16), freshness_value(1, k))
        return nodes.on_freshness_sync(bytes(data), 1, k, 0.0, None)

    def signed_k() -> int | None:
        """The k this cycle's AXIS_FD_PHI is signed under, or None: not sent."""
        msg = can.Message(arbitration_id=phi.frame_id, data=bytes(16), is_fd=True)
        if not nodes.sign(msg):
            return None
        (k,) = [k for k in range(90, 400) if check.verify(msg.data, freshness_value(1, k))]
        return k

    assert freshness_sync(100)
    nodes.on_sync(100)  # the SYNC it announced: no step
    assert signed_k() == 100
    nodes.on_sync(101)
    assert signed_k() == 101
    nodes.on_sync(101)  # a copy of this cycle's SYNC: no step, and k 101 was signed
    assert signed_k() is None
    nodes.on_sync(101 + MAX_SYNC_STEP)  # one SYNC lost at the drive: still followed
    assert signed_k() == 101 + MAX_SYNC_STEP
    nodes.on_sync(102)  # a copy of an older SYNC: 255 cycles ahead if followed
    assert nodes.receiver.lost and signed_k() is None
    nodes.on_sync(104)  # the genuine next one: still no freshness
    assert signed_k() is None
    assert freshness_sync(104)  # the controller's next FRESHNESS_SYNC
    assert not nodes.receiver.lost
    nodes.on_sync(105)
    assert signed_k() == 105
    assert nodes.counts["not_signed"] == 3


@pytest.mark.parametrize("late_periods", [2.5, 3.5])
def test_a_tolerated_overrun_on_the_fd_profile_keeps_the_drives_fresh(paper, monkeypatch,
                                                                       late_periods):
    """One wake-up 2.5 or 3.5 periods late (2 or 3 cycles skipped, within max_hold_cycles):
    the SYNC counter jumps by more than MAX_SYNC_STEP, which a sender takes as no cycle of
    the controller's. The controller announces FRESHNESS_SYNC(k) before that SYNC(k), so the
    drives keep their freshness and the run stays ACTIVE with no fault, as on the classical
    profiles (without it: FEEDBACK_TIMEOUT and DRIVE_FAULT, the drives silent until the
    next periodic FRESHNESS_SYNC)."""
    import plant_emulator.bench.harness as harness
    from controller.node.clock import LockstepClock

    class Late(LockstepClock):
        def sleep_until(self, deadline_s):
            super().sleep_until(deadline_s)
            if round(deadline_s / 0.001) == 600:
                self._now_s = deadline_s + late_periods * 0.001
                return late_periods * 0.001
            return 0.0

    monkeypatch.setattr(harness, "LockstepClock", Late)
    run = run_hil(replace(paper, wire_profile=WireProfile.FD), Design.UDE, cycles=1000,
                  fd=FdBench())
    assert run.controller.missed_deadlines == int(late_periods)
    assert run.final_state is LifecycleState.ACTIVE and run.fault_bits == 0
    assert run.controller.rejected == {}
