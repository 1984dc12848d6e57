"""Codec properties: every kind round-trips; hostile input only ever raises ProtocolError."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import pytest
from golden_examples import examples
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from message_strategies import for_model

from protocol import (
    Command,
    ErrorCode,
    Message,
    ProtocolError,
    RobotDropped,
    RobotPose,
    TruthBatch,
    TruthFrame,
    decode,
    encode,
    registered_kinds,
    to_wire,
)
from protocol.batch import TRUTH_KINDS, truth_frames
from protocol.codec import MAX_DEPTH, MAX_PAYLOAD_BYTES, decode_strict

KINDS = registered_kinds()
EXAMPLES = examples()
any_message = st.one_of(*(for_model(m) for m in KINDS.values()))


@pytest.mark.parametrize("kind", sorted(KINDS))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_round_trip(kind: str, data: st.DataObject) -> None:
    message = data.draw(for_model(KINDS[kind]))
    wire = encode(message)
    back: Message = decode(wire)
    assert back == message
    assert type(back) is type(message)
    assert encode(back) == wire  # the encoding is canonical: a relay re-encodes the same bytes


@given(any_message)
@settings(max_examples=200, deadline=None)
def test_decode_limited_to_expected_kinds(message: Message) -> None:
    expected: list[type[Message]] = [Command]
    if isinstance(message, Command):
        assert decode(encode(message), expect=expected) == message
    else:
        with pytest.raises(ProtocolError) as info:
            decode(encode(message), expect=expected)
        assert info.value.code == "unknown_kind"
        assert "cmd" in info.value.reason


# -- hostile input ------------------------------------------------------------------------------

hostile_scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),  # everything msgpack can carry
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 2**63, -(2**63), 2**64 - 1]),
    st.text(max_size=20),
    st.binary(max_size=20),
)
msgpackable = st.recursive(
    hostile_scalar,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.dictionaries(
            st.one_of(st.text(max_size=8), st.sampled_from(["kind", "v"])), inner, max_size=5
        ),
    ),
    max_leaves=30,
)


def _assert_only_protocol_error(data: bytes) -> None:
    try:
        result: Message = decode(data)
    except ProtocolError as exc:
        error: ProtocolError | None = exc
    else:
        error = None
    if error is not None:
        assert error.reason  # a person-readable reason, always
        assert error.code
        return
    assert isinstance(result, Message)  # whatever decodes must be a registered model
    assert type(result) in KINDS.values()


@given(st.binary(max_size=512))
@settings(max_examples=500, deadline=None)
def test_random_bytes_only_protocol_error(data: bytes) -> None:
    _assert_only_protocol_error(data)


@given(msgpackable)
@settings(max_examples=500, deadline=None)
def test_random_msgpack_values_only_protocol_error(value: Any) -> None:
    _assert_only_protocol_error(msgpack.packb(value, use_bin_type=True))


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    """A valid message's map with one field replaced (possibly deep), removed, or added."""
    message = draw(any_message)
    wire = to_wire(message)
    node: Any = wire
    # walk down into nested maps/lists a few steps
    for _ in range(draw(st.integers(0, 3))):
        children = (
            list(node.items())
            if isinstance(node, dict)
            else list(enumerate(node))
            if isinstance(node, list)
            else []
        )
        children = [(k, v) for k, v in children if isinstance(v, dict | list) and v]
        if not children:
            break
        _, node = draw(st.sampled_from(children))
    if isinstance(node, dict) and node:
        key = draw(st.sampled_from(sorted(node, key=str)))
        action = draw(st.sampled_from(["replace", "remove", "add"]))
        if action == "replace":
            node[key] = draw(msgpackable)
        elif action == "remove":
            del node[key]
        else:
            node[draw(st.text(max_size=8))] = draw(msgpackable)
    elif isinstance(node, list) and node:
        node[draw(st.integers(0, len(node) - 1))] = draw(msgpackable)
    return bytes(msgpack.packb(wire, use_bin_type=True))


@given(mutated())
@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_mutated_messages_only_protocol_error(data: bytes) -> None:
    _assert_only_protocol_error(data)


@given(st.binary(min_size=1, max_size=64), st.integers(1, 64))
@settings(max_examples=200, deadline=None)
def test_truncated_and_garbled_golden_bytes(noise: bytes, cut: int) -> None:
    for message in EXAMPLES.values():
        good = encode(message)
        _assert_only_protocol_error(good[: max(0, len(good) - cut)] or b"\x00")
        _assert_only_protocol_error(good + noise)
        _assert_only_protocol_error(noise + good)


POSE = {"kind": "pose", "v": 1, "robot": 1, "x": 1.0, "y": 2.0, "theta": 0.0}


@pytest.mark.parametrize(
    ("change", "code"),
    [
        ({"x": math.nan}, "invalid"),
        ({"theta": math.inf}, "invalid"),
        ({"y": -math.inf}, "invalid"),
        ({"x": 100.0}, "invalid"),  # outside the arena
        ({"x": -5.0}, "invalid"),
        ({"robot": -1}, "invalid"),
        ({"robot": True}, "invalid"),  # a bool is not a robot id
        ({"robot": 1.0}, "invalid"),  # nor a float
        ({"x": "1.5"}, "invalid"),  # nor a string a number
        ({"x": b"\x00"}, "invalid"),
        ({"v": 2}, "bad_version"),
        ({"v": True}, "bad_version"),
        ({"v": 1.0}, "bad_version"),
        ({"v": None}, "bad_version"),
        ({"kind": "teleport"}, "unknown_kind"),
        ({"kind": 7}, "unknown_kind"),
        ({"kind": ["pose"]}, "unknown_kind"),
        ({b"extra_field": 1}, "invalid"),  # a field name is a string (unknown ones are ignored)
    ],
)
def test_hostile_fields_have_readable_reasons(change: dict[str, Any], code: str) -> None:
    with pytest.raises(ProtocolError) as info:
        decode(msgpack.packb(POSE | change))
    assert info.value.code == code
    assert len(info.value.reason) > 10


def test_missing_version_and_non_map() -> None:
    no_v = {k: v for k, v in POSE.items() if k != "v"}
    with pytest.raises(ProtocolError, match="bad_version"):
        decode(msgpack.packb(no_v))
    for value in ([1, 2], 3, "pose", None):
        with pytest.raises(ProtocolError, match="bad_shape"):
            decode(msgpack.packb(value))


def test_int_for_float_is_accepted() -> None:
    """Other msgpack encoders pack 1.0 as 1; that is still a valid float field."""
    assert decode(msgpack.packb(POSE | {"x": 1, "theta": 0})) == RobotPose(
        robot=1, x=1.0, y=2.0, theta=0.0
    )


def test_oversize_payload() -> None:
    with pytest.raises(ProtocolError, match="oversize"):
        decode(b"\x00" * (MAX_PAYLOAD_BYTES + 1))
    big = POSE | {"pad": "x" * MAX_PAYLOAD_BYTES}
    with pytest.raises(ProtocolError, match="oversize"):
        decode(msgpack.packb(big))


def test_deep_nesting() -> None:
    deep: Any = 0
    for _ in range(MAX_DEPTH + 5):
        deep = [deep]
    with pytest.raises(ProtocolError, match="deep"):
        decode(msgpack.packb(POSE | {"x": deep}))
    # far deeper than msgpack's own stack: still a ProtocolError, never a crash
    very_deep = b"\x91" * 100_000 + b"\x00"
    with pytest.raises(ProtocolError):
        decode(very_deep)


def test_empty_and_non_bytes() -> None:
    with pytest.raises(ProtocolError, match="empty"):
        decode(b"")
    with pytest.raises(ProtocolError, match="not bytes"):
        decode("pose")  # type: ignore[arg-type]


def test_trailing_garbage() -> None:
    with pytest.raises(ProtocolError, match="bad_bytes"):
        decode(msgpack.packb(POSE) + b"\x01")


def test_bad_bytes_reasons_name_the_payload_and_where_a_bad_string_is() -> None:
    """A refused payload's reason gives its size and first bytes; a string that is not UTF-8 is
    named as a string, its offset counted within it (Python's own message says "position 0" of
    the string, which once read as the sample's first byte: docs/deploy.md, The 0xbc sample)."""
    good = msgpack.packb(POSE)
    with pytest.raises(ProtocolError) as info:
        decode(good + good)
    assert f"{2 * len(good)} bytes, starting {good[:16].hex()}" in info.value.reason
    bad = msgpack.packb(POSE | {"future": "ab"}).replace(b"\xa2ab", b"\xa2\xbcb")
    with pytest.raises(ProtocolError) as info:
        decode(bad)
    assert info.value.code == "bad_bytes"
    assert "a string in the payload is not UTF-8: byte 0xbc at offset 0 of the 2-byte" in (
        info.value.reason
    )
    assert f"starting {bad[:16].hex()}" in info.value.reason


def test_encode_refuses_oversize_message() -> None:
    from protocol import ErrorReply

    class Huge(ErrorReply):
        pass

    huge = Huge.model_construct(code="x", message="y" * (MAX_PAYLOAD_BYTES + 10))
    with pytest.raises(ProtocolError, match="oversize"):
        encode(huge)


def test_models_are_frozen_and_refuse_nan() -> None:
    pose = RobotPose(robot=1, x=1.0, y=2.0, theta=0.0)
    with pytest.raises(ValueError, match="frozen"):
        pose.x = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="finite"):
        RobotPose(robot=1, x=math.nan, y=2.0, theta=0.0)


def _outcome(decoder: Any, data: bytes) -> Message | ProtocolError:
    try:
        result: Message = decoder(data)
    except ProtocolError as exc:
        return exc
    return result


@given(st.one_of(mutated(), any_message.map(encode)))
@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_strict_decoder_agrees_with_decode(data: bytes) -> None:
    """``decode_strict`` (the store's hot path) accepts what ``decode`` accepts, to the same
    message, and refuses what it refuses, with the same code; it is stricter only about a
    non-string map key inside an unknown field (which ``decode`` skips)."""
    kinds = list(KINDS.values())
    lax = _outcome(decode, data)
    strict = _outcome(lambda d: decode_strict(d, kinds), data)
    if isinstance(strict, ProtocolError):
        if isinstance(lax, ProtocolError):
            assert strict.code == lax.code, (strict, lax)
        else:
            assert "unexpected key" in strict.reason, strict
    else:
        assert not isinstance(lax, ProtocolError), lax
        assert strict == lax
        assert type(strict) is type(lax)


def test_strict_decoder_limits() -> None:
    kinds = list(KINDS.values())
    with pytest.raises(ProtocolError) as info:
        decode_strict(msgpack.packb(POSE | {b"extra_field": 1}), kinds)
    assert info.value.code == "invalid"
    deep: Any = 1
    for _ in range(MAX_DEPTH + 1):
        deep = [deep]
    with pytest.raises(ProtocolError) as info:
        decode_strict(msgpack.packb(POSE | {"future": deep}), kinds)
    assert info.value.code == "bad_bytes"
    with pytest.raises(ProtocolError) as info:
        decode_strict(b"\x00" * (MAX_PAYLOAD_BYTES + 1), kinds)
    assert info.value.code == "oversize"
    assert decode_strict(msgpack.packb(POSE | {"future": {"a": [1]}}), kinds) == decode(
        msgpack.packb(POSE)
    )


def test_a_truth_batch_unfolds_into_its_frames_each_checked() -> None:
    frames = [TruthFrame(run="r1", k=k, t_s=k / 2, robots=[]) for k in (4, 5)]
    batch = TruthBatch(run="r1", frames=[encode(f) for f in frames])
    assert truth_frames(decode(encode(batch), TRUTH_KINDS)) == frames
    alone = RobotDropped(run="r1", robot=1, k=6, reason="gone")
    assert truth_frames(alone) == [alone]
    alien = TruthBatch(run="r1", frames=[encode(TruthFrame(run="r2", k=4, t_s=2.0, robots=[]))])
    with pytest.raises(ProtocolError, match="a frame of r2 in a batch of r1"):
        truth_frames(alien)
    dropped_inside = TruthBatch(run="r1", frames=[encode(alone)])
    with pytest.raises(ProtocolError) as err:
        truth_frames(dropped_inside)  # a batch holds frames only
    assert err.value.code == ErrorCode.UNKNOWN_KIND
    with pytest.raises(ProtocolError):
        decode(encode(TruthBatch.model_construct(run="r1", frames=[])), TRUTH_KINDS)  # empty
