"""The fd profile's keys: one AES-128 key per sending node, distributed as the operator key.

K_CTRL (TORQUE_CMD_FD, FRESHNESS_SYNC), K_DRV_PHI / K_DRV_PSI / K_DRV_THETA (AXIS_FD_*),
K_PGYRO (PLATFORM_RATES_FD), K_IMU (CASE_RATES_FD): which key a message is MAC'd with is
its DBC sender's.  Each key is a file of one 32-hex-character line, mode 0600 or stricter,
checked against a configured key check value (:func:`controller.wire.secoc.load_key`: the
same rules and messages as the operator key).  The committed bench keys
(``plant_emulator/bench/keys/``, KCVs :data:`controller.wire.secoc.BENCH_NODE_KEY_KCVS`) are
refused off the bench.  A node holds the keys it signs with and those of what it verifies:
the controller all six; a drive K_CTRL and its own (so a compromised drive can forge
TORQUE_CMD_FD for the others: outside the attacker model, a per-drive MAC would need 20-byte
frames).  Two senders with one key are refused (the gyro could sign TORQUE_CMD_FD).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

from controller.enums import WireProfile
from controller.errors import ConfigError
from controller.wire.secoc import KeyFileError, OperatorKey, load_key
from controller.wire.specs import message_specs

FD_SENDERS: tuple[str, ...] = ("CTRL", "DRV_PHI", "DRV_PSI", "DRV_THETA", "PGYRO", "IMU")
"""The DBC nodes that send MAC'd frames, each with its own key."""


@dataclass(frozen=True, slots=True)
class KeyRef:
    """Where one node's key is and its expected KCV (a configuration entry)."""

    path: str | os.PathLike[str]
    kcv_hex: str


@dataclass(frozen=True, slots=True, eq=False)
class FdKeys:
    """The keys a node holds, by DBC sender."""

    keys: Mapping[str, OperatorKey]

    def __post_init__(self) -> None:
        unknown = set(self.keys) - set(FD_SENDERS)
        if unknown:
            raise KeyFileError(f"not a MAC'd sender of the fd profile: {sorted(unknown)}")
        seen: dict[bytes, str] = {}
        for node in (n for n in FD_SENDERS if n in self.keys):
            other = seen.setdefault(_fingerprint(self.keys[node]), node)
            if other != node:  # a sender holding it could sign the other's frames
                raise KeyFileError(f"{other} and {node} hold the same key "
                                   f"({self.keys[other].source}, {self.keys[node].source}): "
                                   "every sender needs a key of its own")

    def of(self, node: str) -> OperatorKey:
        try:
            return self.keys[node]
        except KeyError:
            raise KeyFileError(f"no key of {node} loaded") from None

    def of_message(self, name: str) -> OperatorKey:
        """The key message ``name`` is MAC'd with: its DBC sender's."""
        (sender,) = message_specs()[name].dbc.senders
        return self.of(sender)

    def sender_holding(self, key: OperatorKey) -> str | None:
        """The sender whose key ``key`` is (another node's key, e.g. the operator's, must
        be none of these), or None."""
        mine = _fingerprint(key)
        return next((n for n, k in self.keys.items() if _fingerprint(k) == mine), None)

    @property
    def any_bench(self) -> bool:
        return any(k.is_bench for k in self.keys.values())

    @property
    def all_bench(self) -> bool:
        """Every key is a committed bench key: only then may a reset counter be lost (a
        bench restarts at 1), for every sender signs under the controller's reset counter."""
        return all(k.is_bench for k in self.keys.values())

    def kcvs(self) -> dict[str, str]:
        return {node: k.kcv_hex for node, k in self.keys.items()}


def _fingerprint(key: OperatorKey) -> bytes:
    """The whole 16-byte CMAC of the frame domain and a zero block: equal for equal keys
    (the 3-byte KCV can collide for two keys; this cannot, in practice)."""
    context = key._frame_mac_context()
    context.update(bytes(16))
    return context.finalize()


def load_fd_keys(refs: Mapping[str, KeyRef], *, allow_bench_key: bool) -> FdKeys:
    """Load and check every key of ``refs`` (node -> file and KCV); :class:`KeyFileError`
    (one line naming the file and the node, never the key) for the first bad one."""
    keys = {}
    for node, ref in refs.items():
        if node not in FD_SENDERS:
            raise KeyFileError(f"not a MAC'd sender of the fd profile: {node}")
        keys[node] = load_key(ref.path, expected_kcv_hex=ref.kcv_hex,
                              allow_bench_key=allow_bench_key, what=f"{node} key")
    return FdKeys(keys)


def check_fd_link(profile, link, node: str) -> None:
    """A node reads its wire profile from its configuration alone; its fd link (keys, the
    freshness store) must agree with it.  ``profile``: the configuration's WireProfile;
    ``link``: the node's fd side or None; ``node``: its name in the message.
    :class:`~controller.errors.ConfigError` (one line) for an fd link on a classical
    profile, or the fd profile without one (it could MAC nothing)."""
    if link is not None and profile is not WireProfile.FD:
        raise ConfigError(f"{node}: an fd link (keys, reset counter) needs wire_profile "
                          f"\"fd\"; the configuration says {profile.profile_name!r}")
    if link is None and profile is WireProfile.FD:
        raise ConfigError(f"{node}: wire_profile \"fd\" needs the fd link (the [fd] keys "
                          "and reset counter)")
