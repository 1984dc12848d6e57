"""The agents' command batch, encoded without validating again: the bytes pydantic writes."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import fast
from protocol.batch import CommandBatch
from protocol.codec import decode, encode
from protocol.messages import MAX_FLEET, Command
from services.robot_agent.service import command_batch_bytes

RUN = st.from_regex(r"[a-z][a-z0-9-]{0,20}", fullmatch=True)


@st.composite
def batches(draw: st.DrawFn) -> tuple[str, int, list[Command]]:
    run, k = draw(RUN), draw(st.integers(0, 1_000_000))
    robots = draw(st.lists(st.integers(0, 1023), max_size=8, unique=True))
    commands = [
        Command(
            run=run,
            robot=r,
            k=k,
            v_m_s=draw(st.floats(-1.0, 1.0)),
            omega_rad_s=draw(st.floats(-50.0, 50.0)),
            done=draw(st.booleans()),
        )
        for r in robots
    ]
    return run, k, commands


@given(batches())
@settings(max_examples=300, deadline=None)
def test_the_bytes_are_those_of_the_validated_batch(batch: tuple[str, int, list[Command]]) -> None:
    run, k, commands = batch
    want = encode(CommandBatch(run=run, k=k, commands=commands))
    assert command_batch_bytes(run, k, commands) == want
    assert decode(want, [CommandBatch]).commands == commands
    saved, fast.ENABLED = fast.ENABLED, False  # CPT_FAST_CODEC=0: pydantic's own path
    try:
        assert command_batch_bytes(run, k, commands) == want
    finally:
        fast.ENABLED = saved


def test_a_batch_over_the_fleet_bound_is_refused_as_the_model_would() -> None:
    commands = [
        Command(run="r", robot=i % 1024, k=0, v_m_s=0.0, omega_rad_s=0.0)
        for i in range(MAX_FLEET + 1)
    ]
    with pytest.raises(ValueError, match="over 1024"):
        command_batch_bytes("r", 0, commands)
