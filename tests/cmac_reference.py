"""An AES-128-CMAC written from RFC 4493 (NIST SP 800-38B), the test oracle of the project's
MAC (controller.wire.frame_mac.FrameMac and the operator MAC, ``cryptography``'s CMAC).

It shares no code with ``cryptography``'s CMAC: only AES itself (one block per call of a
reused AES-ECB encryptor), the subkeys K1 = dbl(L), K2 = dbl(K1) of L = AES_K(0^128)
derived here (:func:`_dbl`), the CBC chaining and the last block's padding and subkey done
on Python ints.  It was also measured as a candidate for the fd profile's hot path (two
block encryptions per frame of <= 32 bytes, no CMAC object per frame): in CPython it is
the slower of the two (the XORs on Python ints cost more than copying cryptography's
context), so it stays a test oracle.
"""

from __future__ import annotations

from cryptography.hazmat.primitives.ciphers import Cipher, algorithms, modes

BLOCK_BYTES = 16
"""The AES block, bytes."""

_R128 = 0x87
"""The reduction constant of GF(2^128) in CMAC's subkey doubling (RFC 4493, 2.3)."""
_MASK128 = (1 << 128) - 1
_PAD = tuple(b"\x80" + bytes(BLOCK_BYTES - 1 - n) for n in range(BLOCK_BYTES))
"""The 10* padding of an incomplete last block of n bytes (RFC 4493, 2.4: padding(x))."""


def _dbl(value: int) -> int:
    """Doubling in GF(2^128) as CMAC derives its subkeys: shift left one bit, and if the
    bit shifted out was set, XOR the reduction constant."""
    shifted = (value << 1) & _MASK128
    return shifted ^ _R128 if value >> 127 else shifted


class AesCmac:
    """AES-128-CMAC under one key (see the module docstring).  :meth:`tag` gives the 16
    bytes of the MAC of any message; :meth:`tag2` the same for a message of 17..32 bytes
    given as its first block and the rest (the fd profile's frames: no slicing of the
    whole)."""

    __slots__ = ("_encrypt", "_k1", "_k2")

    def __init__(self, key: bytes) -> None:
        if len(key) != BLOCK_BYTES:
            raise ValueError(f"an AES-128 key is {BLOCK_BYTES} bytes, got {len(key)}")
        self._encrypt = Cipher(algorithms.AES(bytes(key)), modes.ECB()).encryptor().update
        k1 = _dbl(int.from_bytes(self._encrypt(bytes(BLOCK_BYTES)), "big"))
        self._k1, self._k2 = k1, _dbl(k1)

    def __repr__(self) -> str:
        return "AesCmac(<key hidden>)"

    def __reduce__(self):  # never pickled: it holds the key
        raise TypeError("AesCmac is not picklable")

    def tag(self, message: bytes) -> bytes:
        """The 16-byte CMAC of ``message`` (any length, the empty message included)."""
        encrypt = self._encrypt
        n = len(message)
        full = (n - 1) // BLOCK_BYTES if n else 0  # blocks before the last
        x = 0
        for i in range(0, full * BLOCK_BYTES, BLOCK_BYTES):
            block = int.from_bytes(message[i:i + BLOCK_BYTES], "big")
            x = int.from_bytes(encrypt((x ^ block).to_bytes(BLOCK_BYTES, "big")), "big")
        last = message[full * BLOCK_BYTES:]
        if len(last) == BLOCK_BYTES:
            y = int.from_bytes(last, "big") ^ self._k1
        else:
            y = int.from_bytes(last + _PAD[len(last)], "big") ^ self._k2
        return encrypt((x ^ y).to_bytes(BLOCK_BYTES, "big"))

    def tag2(self, first_block: bytes, rest: bytes) -> bytes:
        """The 16-byte CMAC of ``first_block + rest``, a 16-byte first block and 1..16
        more bytes: two block encryptions."""
        encrypt = self._encrypt
        x = int.from_bytes(encrypt(first_block), "big")
        if len(rest) == BLOCK_BYTES:
            y = int.from_bytes(rest, "big") ^ self._k1
        else:
            y = int.from_bytes(rest + _PAD[len(rest)], "big") ^ self._k2
        return encrypt((x ^ y).to_bytes(BLOCK_BYTES, "big"))

    def first_blocks(self, blocks: bytes) -> bytes:
        """AES of several first blocks at once (one encryptor call for n * 16 bytes: ECB
        encrypts each block alone), for :meth:`finish2`."""
        return self._encrypt(blocks)

    def finish2(self, encrypted_first: bytes, rest: bytes) -> bytes:
        """:meth:`tag2` from the AES of its first block (:meth:`first_blocks`)."""
        x = int.from_bytes(encrypted_first, "big")
        if len(rest) == BLOCK_BYTES:
            y = int.from_bytes(rest, "big") ^ self._k1
        else:
            y = int.from_bytes(rest + _PAD[len(rest)], "big") ^ self._k2
        return self._encrypt((x ^ y).to_bytes(BLOCK_BYTES, "big"))
