"""The one error the wire contract raises: every way a payload can be bad ends here."""

from __future__ import annotations


class ProtocolError(ValueError):
    """A payload or key that does not satisfy the wire contract.

    ``reason`` is a sentence a person can act on; ``code`` is a short stable tag for counting.
    """

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(f"{code}: {reason}")
        self.code = code
        self.reason = reason
