"""The project's AES-CMAC against an RFC 4493 implementation of its own (the oracle,
tests/cmac_reference.py) and RFC 4493's test vectors: the fd profile's per-ID MAC
contexts (FrameMac), the operator MAC and cryptography's CMAC give the same tags."""

from __future__ import annotations

import pytest
from cmac_reference import AesCmac
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.wire.frame_mac import FrameMac, freshness_value
from controller.wire.secoc import FRAME_MAC_DOMAIN, MAC_DOMAIN, OperatorKey, mac_operator

# RFC 4493, section 4: the key and the four examples (message lengths 0, 16, 40, 64)
RFC_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC_MESSAGE = bytes.fromhex(
    "6bc1bee22e409f96e93d7e117393172a" "ae2d8a571e03ac9c9eb76fac45af8e51"
    "30c81c46a35ce411e5fbc1191a0a52ef" "f69f2445df4f9b17ad2b417be66c3710")
RFC_TAGS = {
    0: "bb1d6929e95937287fa37d129b756746",
    16: "070a16b46b4d4144f79bdd9dd04a287c",
    40: "dfa66747de9ae63030ca32611497c827",
    64: "51f0bebf7e3b9d92fc49741779363cfe",
}
RFC_SUBKEYS = ("fbeed618357133667c85e08f7236a8de", "f7ddac306ae266ccf90bc11ee46d513b")


@pytest.mark.parametrize("length", sorted(RFC_TAGS))
def test_reference_and_cryptography_give_the_rfc_4493_tags(length):
    message = RFC_MESSAGE[:length]
    assert AesCmac(RFC_KEY).tag(message).hex() == RFC_TAGS[length]
    c = cmac.CMAC(algorithms.AES(RFC_KEY))
    c.update(message)
    assert c.finalize().hex() == RFC_TAGS[length]


def test_reference_subkeys_are_the_rfc_4493_ones():
    ref = AesCmac(RFC_KEY)
    assert (f"{ref._k1:032x}", f"{ref._k2:032x}") == RFC_SUBKEYS


@settings(max_examples=300, deadline=None)
@given(key=st.binary(min_size=16, max_size=16), message=st.binary(max_size=80))
def test_reference_equals_cryptography_on_any_key_and_message(key, message):
    c = cmac.CMAC(algorithms.AES(key))
    c.update(message)
    want = c.finalize()
    ref = AesCmac(key)
    assert ref.tag(message) == want
    if 17 <= len(message) <= 32:
        assert ref.tag2(message[:16], message[16:]) == want
        assert ref.finish2(ref.first_blocks(message[:16]), message[16:]) == want


@settings(max_examples=300, deadline=None)
@given(key=st.binary(min_size=16, max_size=16), frame_id=st.integers(0, 0x7FF),
       crc_length=st.sampled_from([8, 12]), data=st.binary(min_size=16, max_size=16),
       reset_counter=st.integers(0, 2**24 - 1), cycle=st.integers(0, 2**40 - 1))
def test_frame_mac_equals_the_reference(key, frame_id, crc_length, data, reset_counter,
                                        cycle):
    """The fd frames' MAC (per-ID contexts, copied per frame) is the first 4 bytes of the
    CMAC of GIMBAL-RT || ID || bytes 0..DLC-5 || FV, as the reference computes it; sign and
    verify agree with it."""
    fv = freshness_value(reset_counter, cycle)
    payload = data[:crc_length + 4]
    mac = FrameMac(OperatorKey.from_bytes(key), frame_id, crc_length)
    want = AesCmac(key).tag(FRAME_MAC_DOMAIN + frame_id.to_bytes(2, "little")
                            + payload[:crc_length] + fv.to_bytes(8, "little"))[:4]
    assert mac.mac(payload, fv) == want
    signed = mac.sign(payload, fv)
    assert bytes(signed) == payload[:crc_length] + want
    assert mac.verify(signed, fv) and mac.verify(bytes(signed), fv)
    assert not mac.verify(signed, fv + 1)
    # the same context serves every frame: a second frame is not disturbed by the first
    assert mac.mac(payload, fv) == want


@settings(max_examples=100, deadline=None)
@given(key=st.binary(min_size=16, max_size=16), setpoint=st.binary(min_size=6, max_size=6),
       freshness=st.integers(0, 2**64 - 1), command=st.integers(0, 15),
       design=st.integers(0, 15))
def test_operator_mac_equals_the_reference(key, setpoint, freshness, command, design):
    got = mac_operator(OperatorKey.from_bytes(key), 0x181, command, design, setpoint, freshness)
    want = AesCmac(key).tag(MAC_DOMAIN + (0x181).to_bytes(2, "little")
                            + bytes([command | design << 4]) + setpoint
                            + freshness.to_bytes(8, "little"))[:4]
    assert got == want


def test_frame_mac_keeps_the_key_out_of_repr_and_pickle():
    import pickle

    mac = FrameMac(OperatorKey.from_bytes(RFC_KEY), 0x101, 8)
    assert RFC_KEY.hex() not in repr(mac)
    with pytest.raises(TypeError):
        pickle.dumps(mac)
