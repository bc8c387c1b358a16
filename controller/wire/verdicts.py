"""What a codec's generated authenticating decoder answers for a frame it did not decode.

:data:`REFUSED` (its MAC failed: nothing else of the frame was judged) and
:data:`VERIFIED` (the MAC held, then an E2E or range check failed), beside the decoded
sample it returns otherwise (controller.wire.codegen writes the decoders).
"""

from __future__ import annotations


class _Verdict:
    """What an authenticating decoder returns for a frame it did not decode (its name)."""

    __slots__ = ("name",)

    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return self.name


REFUSED = _Verdict("REFUSED")
"""An authenticating decoder's answer for a frame its ``verify`` refused: nothing else of
it was judged, no decoder state changed."""
VERIFIED = _Verdict("VERIFIED")
"""An authenticating decoder's answer for a frame ``verify`` took whose E2E or range checks
then failed (nothing changed past the MAC): the generic path (which never verifies) says
why."""
