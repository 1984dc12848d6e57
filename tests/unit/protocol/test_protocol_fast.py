"""The compiled path for the per-cycle messages (protocol/fast.py) changes nothing but speed:
whatever bytes come, ``decode`` with it gives what ``decode`` without it gives -- the same
message, or the same refusal with the same code and reason."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import msgpack
import msgspec
import pytest
from golden_examples import examples
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from message_strategies import for_model
from pydantic import BaseModel, field_validator

from protocol import (
    BehaviourEvent,
    Command,
    CommandBatch,
    Message,
    Observation,
    ObservationBatch,
    ProtocolError,
    RobotDropped,
    RobotFinished,
    TrackOutRecord,
    TruthBatch,
    TruthFrame,
    decode,
    encode,
    to_wire,
)
from protocol import fast as fast_codec
from protocol.codec import check_fast, encode_wire, registered_kinds

FAST = [
    ObservationBatch,
    CommandBatch,
    TruthFrame,
    TruthBatch,
    Observation,
    Command,
    BehaviourEvent,
    TrackOutRecord,
    RobotFinished,
    RobotDropped,
]
GOLDEN = Path(__file__).resolve().parents[2] / "golden"
EXAMPLES = examples()


@contextmanager
def fast(on: bool) -> Iterator[None]:
    saved = fast_codec.ENABLED
    fast_codec.ENABLED = on
    try:
        yield
    finally:
        fast_codec.ENABLED = saved


def outcome(data: bytes, expect: list[type[Message]]) -> Message | tuple[str, str]:
    try:
        return decode(data, expect)
    except ProtocolError as exc:
        return exc.code, exc.reason


def assert_same(data: bytes, expect: list[type[Message]]) -> None:
    with fast(False):
        before = outcome(data, expect)
    with fast(True):
        after = outcome(data, expect)
    assert after == before
    assert type(after) is type(before)
    if isinstance(after, Message):
        assert isinstance(before, Message)
        assert after.model_fields_set == before.model_fields_set
        assert encode(after) == encode(before)


def test_the_path_takes_our_own_encodings() -> None:
    """Not a dead branch: each registered kind's golden bytes go through msgspec, to the
    message ``decode`` gave before, and re-encode to the golden bytes."""
    for model in FAST:
        kind = model.model_fields["kind"].default
        golden = (GOLDEN / f"{kind}.msgpack").read_bytes()
        got = fast_codec.try_decode(golden, [model])
        assert got is not None, kind
        with fast(False):
            assert got == decode(golden, [model]) == EXAMPLES[kind]
        assert encode(got) == golden
        with pytest.raises(ValueError, match="frozen"):
            got.v = 1  # type: ignore[misc]  # still a frozen model


hostile_scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -0.0, 1e308, 2**63, 1.0, 0, "", "a\n", "run-1\n"]),
    st.text(max_size=12),
    st.binary(max_size=12),
)
msgpackable = st.recursive(
    hostile_scalar,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.text(max_size=6), st.sampled_from(["kind", "v"])), inner),
    ),
    max_leaves=12,
)


@st.composite
def mutated(draw: st.DrawFn) -> tuple[bytes, type[Message]]:
    """A fast kind's valid map with one value (possibly nested) replaced, removed or added."""
    model = draw(st.sampled_from(FAST))
    wire: Any = to_wire(draw(for_model(model)))
    node: Any = wire
    for _ in range(draw(st.integers(0, 3))):
        kids = list(node.values()) if isinstance(node, dict) else node
        kids = [v for v in kids if isinstance(v, dict | list) and v]
        if not kids:
            break
        node = draw(st.sampled_from(kids))
    if isinstance(node, dict) and node:
        key = draw(st.sampled_from(sorted(node, key=str)))
        action = draw(st.sampled_from(["replace", "remove", "add"]))
        if action == "replace":
            node[key] = draw(msgpackable)
        elif action == "remove":
            del node[key]
        else:
            node[draw(st.one_of(st.text(max_size=6), st.integers(0, 3)))] = draw(msgpackable)
    elif isinstance(node, list) and node:
        node[draw(st.integers(0, len(node) - 1))] = draw(msgpackable)
    return bytes(msgpack.packb(wire, use_bin_type=True)), model


@given(mutated())
@settings(max_examples=800, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_mutated_payloads_decode_as_before(case: tuple[bytes, type[Message]]) -> None:
    data, model = case
    assert_same(data, [model])
    assert_same(data, [CommandBatch, Command])  # the world's channel takes both


@given(st.one_of(*(for_model(m) for m in FAST)))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_valid_messages_decode_as_before(message: Message) -> None:
    data = encode(message)
    assert fast_codec.try_decode(data, [type(message)]) is not None
    assert_same(data, [type(message)])


@pytest.mark.parametrize(
    "change",
    [
        {"run": "run-7\n"},  # Python's $ matches before a final newline; the wire's does not
        {"run": ""},
        {"k": 1.0},
        {"k": True},
        {"v": True},
        {"v": 1.0},
        {"kind": "cmd"},
        {"t_s": math.nan},
        {"t_s": -1},
        {"future": [[[[[[[[[[[[[[[[[[1]]]]]]]]]]]]]]]]]]},  # deeper than MAX_DEPTH
        {"poses": [{"kind": "pose", "v": 1, "robot": 0, "x": 1.0, "y": 1.0}]},  # no theta
    ],
)
def test_hostile_fields_refused_as_before(change: dict[str, Any]) -> None:
    wire = to_wire(EXAMPLES["obs_batch"]) | change
    data = bytes(msgpack.packb(wire, use_bin_type=True))
    assert fast_codec.try_decode(data, [ObservationBatch]) is None
    assert_same(data, [ObservationBatch])


def test_trailing_bytes_and_duplicate_keys_as_before() -> None:
    golden = (GOLDEN / "cmd_batch.msgpack").read_bytes()
    assert_same(golden + b"\xc0", [CommandBatch])
    # a map whose "k" comes twice: msgpack and msgspec both keep the last
    wire = to_wire(EXAMPLES["cmd_batch"])
    body = b"".join(msgpack.packb(x) for kv in wire.items() for x in kv)
    dup = bytes([0x80 | (len(wire) + 1)]) + body + msgpack.packb("k") + msgpack.packb(9)
    assert_same(dup, [CommandBatch])


def test_models_it_cannot_mirror_are_refused() -> None:
    class Checked(Message):
        kind: Literal["checked"] = "checked"
        k: int

        @field_validator("k")
        @classmethod
        def _even(cls, k: int) -> int:
            return k

    with pytest.raises(TypeError, match="validators"):
        fast_codec.register(Checked)


@given(mutated())
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_the_check_without_the_message_takes_what_the_path_takes(
    case: tuple[bytes, type[Message]],
) -> None:
    """``check_fast`` (the tracker's truth frames, kept as bytes) accepts exactly what the
    compiled path decodes, and its fields are the message's that ``decode`` gives."""
    data, model = case
    fields = check_fast(data, model)
    message = fast_codec.try_decode(data, [model])
    assert (fields is None) == (message is None)
    if fields is not None:
        with fast(False):
            before = decode(data, [model])
        for name in model.model_fields:
            got = getattr(fields, name)
            want = getattr(before, name)
            if isinstance(want, list):
                assert len(got) == len(want)
            elif isinstance(want, BaseModel):  # a nested message: its Struct, field by field
                assert msgspec.to_builtins(got) == want.model_dump(), name
            else:
                assert got == want, name
    with fast(False):
        assert check_fast(data, model) is None  # CPT_FAST_CODEC=0: decode decides everything


def as_wire(value: Any, nested: bool = False) -> Any:
    """A message rebuilt as protocol/fast.py's wire Structs, field by field."""
    if isinstance(value, BaseModel):
        struct = fast_codec.wire(type(value), nested=nested)
        return struct(**{n: as_wire(getattr(value, n), True) for n in type(value).model_fields})
    if isinstance(value, list):
        return [as_wire(v, True) for v in value]
    return value


def test_the_wire_structs_encode_to_the_golden_bytes() -> None:
    """The compiled encoder (a sender that skips the models) writes what ``encode`` writes, for
    every kind of the wire; a kind whose model dumps itself its own way is refused, never
    written otherwise."""
    refused = {"vt_write", "vt_near_reply", "vt_dump", "vt_state", "vt_write_batch"}
    for kind in registered_kinds():
        golden = (GOLDEN / f"{kind}.msgpack").read_bytes()
        if kind in refused:
            with pytest.raises(TypeError, match=r"encode it with codec\.encode"):
                as_wire(EXAMPLES[kind])
        else:
            assert encode_wire(as_wire(EXAMPLES[kind])) == golden, kind


@given(st.one_of(*(for_model(m) for m in FAST)))
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_the_wire_structs_encode_as_the_models(message: Message) -> None:
    assert encode_wire(as_wire(message)) == encode(message)


def test_a_wire_struct_takes_the_models_defaults_and_no_unknown_field() -> None:
    frame = fast_codec.wire(TruthFrame)(run="r", k=0, t_s=0.0, robots=[])
    assert encode_wire(frame) == encode(TruthFrame(run="r", k=0, t_s=0.0, robots=[]))
    with pytest.raises(TypeError, match="Missing required argument 'k'"):
        fast_codec.wire(TruthFrame)(run="r", t_s=0.0, robots=[])
    with pytest.raises(TypeError, match="Unexpected keyword argument 'speed'"):
        fast_codec.wire(Command)(run="r", robot=0, k=0, v_m_s=0.0, omega_rad_s=0.0, speed=1)


def test_the_wire_encoder_keeps_the_size_limit() -> None:
    frames = [b"\x00" * 100_000] * 50  # 5 MB, over the 4 MiB limit
    with pytest.raises(ProtocolError) as err:
        encode_wire(fast_codec.wire(TruthBatch)(run="r", frames=frames))
    assert err.value.code == "oversize"


def test_the_wire_encoder_takes_numpy_floats_as_msgpack_does() -> None:
    import numpy as np

    frame = TruthFrame.model_construct(
        run="r", k=np.int64(3).item(), t_s=np.float64(1.5), robots=[], collisions=[], n_puffs=0
    )
    assert encode_wire(as_wire(frame)) == encode(frame)
    with pytest.raises(TypeError, match="cannot encode int64"):
        encode_wire(as_wire(frame.model_copy(update={"n_puffs": np.int64(2)})))


@given(for_model(Observation))
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_construct_builds_what_model_construct_builds(obs: Observation) -> None:
    given_fields = {n: getattr(obs, n) for n in Observation.model_fields if n not in ("kind", "v")}
    a = Observation.model_construct(**given_fields)
    b = fast_codec.construct(Observation, **given_fields)
    assert b == a
    assert list(b.__dict__) == list(a.__dict__)  # the same fields, in the model's order
    assert b.model_fields_set == a.model_fields_set
    assert encode(b) == encode(a)
    # a defaulted field left out takes its default, a factory's a fresh value each time
    del given_fields["others"]
    c = fast_codec.construct(Observation, **given_fields)
    assert c == Observation.model_construct(**given_fields)
    assert c.others == []
    assert c.others is not fast_codec.construct(Observation, **given_fields).others


def test_construct_refuses_unknown_and_missing_fields_and_private_state() -> None:
    with pytest.raises(TypeError, match=r"no field \['speed'\]"):
        fast_codec.construct(Command, run="r", robot=0, k=0, v_m_s=0.0, omega_rad_s=0.0, speed=1)
    with pytest.raises(TypeError, match=r"required \['omega_rad_s'\] not given"):
        fast_codec.construct(Command, run="r", robot=0, k=0, v_m_s=0.0)

    class Private(BaseModel):
        x: int = 0
        _cache: dict[str, int] = {}

    with pytest.raises(TypeError, match="private attributes"):
        fast_codec.construct(Private, x=1)
