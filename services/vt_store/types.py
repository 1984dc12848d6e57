"""The VT store's interface as the robot agent sees it (design §3.5), shared by every implementation.

A virtual trail (VT) is <s, s', Q> plus an id. The agent reads "VTs whose start lies within r of
p" at the start and at the end of a Track-Out, and writes one batch at the end: the new VT (an
insert) and the Eq. 7 changes of the VTs it used, as deltas ``dq`` that the store *adds*, so
concurrent updates from several robots commute and none is lost (design §3.5, last paragraph).

Lock-step snapshot rule (design §7.1 and §7.2): a read made in cycle ``k`` sees
exactly the writes of cycles before ``k``. Every read and write therefore carries its cycle.

Ids are deterministic: ``VTId(order, origin)`` with ``order = k * ORDER_STRIDE + robot`` and
``origin`` the writing actor, so every replica and both wirings evict the same oldest VTs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

ORDER_STRIDE = 4096  # robots per run at most; order = k * ORDER_STRIDE + robot


class VTId(NamedTuple):
    order: int  # FIFO order key: larger is newer
    origin: str  # the writing actor, e.g. "r2"


def vt_id(k: int, robot: int, origin: str) -> VTId:
    return VTId(k * ORDER_STRIDE + robot, origin)


@dataclass(frozen=True, slots=True)
class VT:
    """A VT as read from the store: immutable geometry plus the current Q."""

    id: VTId
    sx: float  # start position s, m
    sy: float
    ex: float  # end position s', m
    ey: float
    q: float
    # What a context-aware method keeps of the Track-Out (design §6.3), e.g. (psi_L, u, action);
    # empty for the paper's VTs. Immutable, like the geometry.
    ctx: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class Insert:
    id: VTId
    sx: float
    sy: float
    ex: float
    ey: float
    q0: float
    ctx: tuple[float, ...] = ()  # see VT.ctx


@dataclass(frozen=True, slots=True)
class Delta:
    id: VTId
    dq: float  # added to the VT's Q (Eq. 7 step computed by the robot from the Q it read)


@dataclass(frozen=True, slots=True)
class WriteBatch:
    """One Track-Out's writes (design §3.5 policy evaluation), made in cycle ``k`` by ``actor``."""

    k: int
    actor: str
    inserts: Sequence[Insert] = field(default_factory=tuple)
    deltas: Sequence[Delta] = field(default_factory=tuple)


class NearQuery(NamedTuple):
    x: float
    y: float
    r: float


class StoreReader(Protocol):
    """Synchronous read side used by the pure agent core."""

    def near(self, db: str, x: float, y: float, r: float, *, k: int) -> list[VT]:
        """VTs of ``db`` whose start lies within ``r`` of (x, y), as of the start of cycle k."""
        ...


class StoreClient(StoreReader, Protocol):
    """The synchronous client (in process)."""

    def write(self, db: str, batch: WriteBatch) -> None:
        """Apply a batch; it becomes visible to reads of cycles after ``batch.k``."""
        ...


class AsyncStoreClient(Protocol):
    """The same interface over the bus (cVTF); a write returns once acknowledged."""

    async def near(self, db: str, x: float, y: float, r: float, *, k: int) -> list[VT]: ...

    async def write(self, db: str, batch: WriteBatch) -> None: ...
