"""Golden bytes: the committed encoding of one example per kind must not change by accident.

A deliberate wire change: run ``pytest tests/unit/protocol --regen-golden`` and review the diff.
"""

from __future__ import annotations

from pathlib import Path

import msgpack
import pytest
from golden_examples import examples

from protocol import Message, decode, encode, registered_kinds

GOLDEN = Path(__file__).resolve().parents[2] / "golden"
EXAMPLES = examples()


def test_every_registered_kind_has_an_example() -> None:
    missing = set(registered_kinds()) - set(EXAMPLES)
    assert not missing, (
        f"kinds without a golden example: {sorted(missing)}; add them to "
        "tests/unit/protocol/golden_examples.py and run pytest --regen-golden"
    )


@pytest.mark.parametrize("kind", sorted(EXAMPLES))
def test_golden_bytes(kind: str, request: pytest.FixtureRequest) -> None:
    message: Message = EXAMPLES[kind]
    path = GOLDEN / f"{kind}.msgpack"
    if request.config.getoption("--regen-golden"):
        path.write_bytes(encode(message))
    assert path.exists(), f"no golden file {path}; run pytest --regen-golden"
    golden = path.read_bytes()
    assert encode(message) == golden, (
        f"the encoding of {kind} changed; if deliberate, --regen-golden"
    )
    assert decode(golden) == message


@pytest.mark.parametrize("kind", sorted(EXAMPLES))
def test_golden_map_is_plain_msgpack_with_kind_and_version_first(kind: str) -> None:
    wire = msgpack.unpackb((GOLDEN / f"{kind}.msgpack").read_bytes())
    assert list(wire)[:2] == ["kind", "v"]
    assert wire["kind"] == kind
    assert wire["v"] == 1
