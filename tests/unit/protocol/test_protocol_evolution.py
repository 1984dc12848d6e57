"""Additive evolution within v1: a message from a newer v1 sender decodes with today's models.

``tests/golden/future/<kind>.msgpack`` are committed bytes of such messages: today's golden
example of that kind with fields a later v1 might add (at the top level and inside nested maps).
They are never regenerated: they stand for a sender that does not exist yet.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgpack
import pytest
from golden_examples import examples

from protocol import ProtocolError, decode, encode, to_wire

GOLDEN = Path(__file__).resolve().parents[2] / "golden"
EXAMPLES = examples()

# kind -> (fields added at the top level, fields added to each map of a nested list)
ADDED: dict[str, tuple[set[str], tuple[str, set[str]] | None]] = {
    "cmd": ({"brake"}, None),
    "truth": ({"wind_map"}, ("robots", {"battery_v"})),
    "vt_write": ({"trace"}, ("inserts", {"width_m"})),
}


def _without(wire: dict[str, Any], kind: str) -> dict[str, Any]:
    top, nested = ADDED[kind]
    out = {k: v for k, v in wire.items() if k not in top}
    if nested is not None:
        field, extra = nested
        out[field] = [{k: v for k, v in item.items() if k not in extra} for item in out[field]]
    return out


@pytest.mark.parametrize("kind", sorted(ADDED))
def test_future_message_is_todays_plus_added_fields(kind: str) -> None:
    """The committed file really is today's message with unknown fields added (else the test
    below would prove nothing)."""
    future = msgpack.unpackb((GOLDEN / "future" / f"{kind}.msgpack").read_bytes())
    top, nested = ADDED[kind]
    assert top <= set(future)
    assert not top & set(to_wire(EXAMPLES[kind]))
    if nested is not None:
        assert all(nested[1] <= set(item) for item in future[nested[0]])
    assert _without(future, kind) == to_wire(EXAMPLES[kind])


@pytest.mark.parametrize("kind", sorted(ADDED))
def test_todays_receiver_accepts_a_newer_v1_message(kind: str) -> None:
    future = (GOLDEN / "future" / f"{kind}.msgpack").read_bytes()
    message = decode(future, [type(EXAMPLES[kind])])
    assert message == EXAMPLES[kind]
    # the encoder emits only the fields this build declares: today's golden bytes, unchanged
    assert encode(message) == (GOLDEN / f"{kind}.msgpack").read_bytes()


def test_unknown_fields_still_count_against_the_limits() -> None:
    """Ignoring a field is not trusting it: size and depth are checked on the whole payload."""
    wire = to_wire(EXAMPLES["cmd"])
    deep: Any = 0
    for _ in range(40):
        deep = [deep]
    with pytest.raises(ProtocolError, match="bad_bytes"):
        decode(msgpack.packb(wire | {"future": deep}))
    with pytest.raises(ProtocolError, match="oversize"):
        decode(msgpack.packb(wire | {"future": b"\x00" * (5 * 1024 * 1024)}))


def test_unknown_fields_do_not_relax_known_ones() -> None:
    wire = to_wire(EXAMPLES["cmd"])
    with pytest.raises(ProtocolError, match="invalid"):
        decode(msgpack.packb(wire | {"v_m_s": "fast", "brake": True}))
    with pytest.raises(ProtocolError, match="bad_version"):
        decode(msgpack.packb(wire | {"v": 2, "brake": True}))
