"""Error codes (protocol/errors.py): one enum, and its members are exactly their wire strings."""

from __future__ import annotations

import msgpack
import pytest
from pydantic import TypeAdapter

from protocol import ErrorCode, ErrorReply, ProtocolError, decode, encode
from protocol.base import Name


@pytest.mark.parametrize("code", list(ErrorCode))
def test_a_code_goes_on_the_wire_as_its_string(code: ErrorCode) -> None:
    TypeAdapter(Name).validate_python(code.value)  # a valid ErrorReply.code
    assert msgpack.packb(code) == msgpack.packb(code.value)
    reply = decode(encode(ErrorReply(code=code, message="m")), [ErrorReply])
    assert reply.code == code
    assert type(reply.code) is str


def test_a_protocol_error_names_its_code_by_value() -> None:
    exc = ProtocolError(ErrorCode.BAD_DB, "a write for db-a on the key of db-b")
    assert str(exc) == "bad_db: a write for db-a on the key of db-b"
    assert exc.code is ErrorCode.BAD_DB


def test_a_code_a_newer_sender_adds_still_decodes() -> None:
    # Message evolution (docs/contracts.md): ErrorReply.code is a string when decoded.
    raw = encode(ErrorReply(code=ErrorCode.BUSY, message="m")).replace(b"busy", b"bsy2")
    assert decode(raw, [ErrorReply]).code == "bsy2"
