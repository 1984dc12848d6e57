"""Fleet memory (design §6.2): the VT databases of a sequence of runs outlive each run.

A sequence is K runs in one field and layout whose robots keep their databases from run to run:
run i starts with what runs 0 to i-1 left. A run of a sequence names its memory in its request
(``RunRequest.memory``, ``memory_index`` = i); its databases are named after the memory, not the
run (``memory_db``), so every run of the sequence opens the same ones, in process and in the
replicated store alike.

Each run counts its cycles from 0, but a database's order keys (the FIFO window keeps the N
largest) and its lock-step snapshot (a read of cycle k sees the writes of cycles before k) need
one clock across the sequence, or run i's VTs would sort below run i-1's and be evicted first,
and run i-1's last writes would stay held until run i reached their cycle. ``SequenceView``
gives the store that clock: cycle k of run i is ``i * EPOCH_CYCLES + k`` in every read and write,
and a new VT's order key moves with it. Writers are named per run (``r0`` writes as ``r0s3`` in
run 3), so each run's Eq. 7 partials are summed on their own in either wiring and the Q values
agree bit for bit whether or not the robot agents' processes outlived the previous run.
"""

from __future__ import annotations

from dataclasses import replace

from protocol.base import CYCLE_MAX
from services.vt_store.types import (
    ORDER_STRIDE,
    VT,
    AsyncStoreClient,
    StoreClient,
    VTId,
    WriteBatch,
)

EPOCH_CYCLES = 1 << 20  # cycles reserved per run of a sequence (six days at 0.5 s cycles)
# A run of a sequence fits in its epoch's first half: what the store admits past an epoch's start
# (services/vt_store/admission.py), so no write of a run lands past the lead it allows.
RUN_CYCLES_MAX = EPOCH_CYCLES // 2
# The wire's cycles stop at CYCLE_MAX (10**7): the epochs whose whole first half fits below it,
# 0 to 9, so sequences of 10 runs.
MAX_SEQUENCE_RUNS = (CYCLE_MAX - RUN_CYCLES_MAX) // EPOCH_CYCLES + 1


def memory_db(memory: str, robot: int | None) -> str:
    """The database of a sequence: the shared one (robot None) or robot ``robot``'s own."""
    return memory if robot is None else f"{memory}-r{robot}"


def offset_cycles(index: int) -> int:
    if index < 0:
        raise ValueError(f"a run's position in its sequence must be >= 0, got {index}")
    if index >= MAX_SEQUENCE_RUNS:
        raise ValueError(
            f"a sequence holds at most {MAX_SEQUENCE_RUNS} runs (its cycles must stay within the "
            f"wire's 10**7), got position {index}"
        )
    return index * EPOCH_CYCLES


def check_run_length(time_limit_s: float, cycle_s: float) -> None:
    """A run must fit in its epoch's first half, or the store would refuse its late writes (and
    past the epoch its order keys would overlap the next run's)."""
    if time_limit_s / cycle_s >= RUN_CYCLES_MAX:
        raise ValueError(
            f"a run of a sequence may last at most {RUN_CYCLES_MAX} cycles; "
            f"time_limit_s={time_limit_s} at {cycle_s} s per cycle is longer"
        )


def shift(batch: WriteBatch, index: int) -> WriteBatch:
    """Run ``index``'s batch on the sequence's clock: its cycle, new VT ids and writer name.

    Deltas name VTs read from the store, whose ids are on the sequence's clock already.
    """
    off = offset_cycles(index)
    return WriteBatch(
        k=batch.k + off,
        actor=f"{batch.actor}s{index}",
        inserts=[
            replace(i, id=VTId(i.id.order + off * ORDER_STRIDE, i.id.origin)) for i in batch.inserts
        ],
        deltas=batch.deltas,
    )


class SequenceView:
    """A ``StoreClient`` for run ``index`` of a sequence over the sequence's store."""

    def __init__(self, store: StoreClient, index: int) -> None:
        self.store = store
        self.index = index
        self._off = offset_cycles(index)

    def near(self, db: str, x: float, y: float, r: float, *, k: int) -> list[VT]:
        return self.store.near(db, x, y, r, k=k + self._off)

    def write(self, db: str, batch: WriteBatch) -> None:
        self.store.write(db, shift(batch, self.index))


class AsyncSequenceView:
    """The same over the bus client (``AsyncStoreClient``)."""

    def __init__(self, store: AsyncStoreClient, index: int) -> None:
        self.store = store
        self.index = index
        self._off = offset_cycles(index)

    async def near(self, db: str, x: float, y: float, r: float, *, k: int) -> list[VT]:
        return await self.store.near(db, x, y, r, k=k + self._off)

    async def write(self, db: str, batch: WriteBatch) -> None:
        await self.store.write(db, shift(batch, self.index))
