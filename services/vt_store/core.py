"""The pure core of one VT database: a delta-state CRDT with a deterministic FIFO window.

State (design §7.2; docs/vt_store.md, Semantics):

- an insert is immutable: ``InsertRec(id, k, s, s', q0)`` with ``k`` the cycle it was written in;
- Q updates arrive as *slots*: ``SlotRec(id, actor, seq, k, partial)``, the actor's cumulative
  contribution to that VT after its write number ``seq``. Merging keeps, per (VT, actor), the record
  with the larger ``(seq, k, partial)``, so duplicates, reordering and lost intermediate records are
  harmless, and concurrent actors live in different slots and all count;
- ``Q = q0 + math.fsum(partials)``: fsum is correctly rounded, so Q does not depend on the order in
  which slots arrived, bit for bit;
- the window keeps the ``capacity`` largest ids; ``floor`` is the largest id ever evicted (a join:
  max). An insert or a slot at or below the floor is ignored everywhere.

Rule for a delta whose insert has not arrived yet: its slot is kept as an *orphan*. It joins the VT
when the insert arrives and counts from then on; it is dropped, like the insert would be, once the
floor passes its id. Reads never see orphans. Every replica holding the same records therefore ends
with the same window, the same Q values and the same digest, whatever the order they arrived in.

Lock-step snapshot rule: a read for cycle ``k`` sees exactly the records of cycles before ``k``.
Records of cycle ``k`` or later are *held* (joined per cycle, no copy of the state); a read for
cycle ``k`` first folds the held cycles below ``k`` into the base state. That costs one merge per
record, once. A write of cycle ``k`` may fold too (the clients do): in lock-step, a robot writing
in cycle ``k`` means every robot has finished its reads of the cycles before ``k``. A read for a cycle below one already folded (only possible without lock-step, e.g.
robots on wall clocks) is answered from the base state, which then already holds a little more.
Digest, stats and dumps describe the *canonical* state: everything held folded in (on a copy).
"""

from __future__ import annotations

import hashlib
import heapq
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

from services.vt_store.spatial import DEFAULT_CELL_M, GridIndex
from services.vt_store.types import VT, VTId

DEFAULT_CAPACITY = 200  # N, design §3.6


class InsertRec(NamedTuple):
    id: VTId
    k: int  # cycle written in
    sx: float  # start s, m
    sy: float
    ex: float  # end s', m
    ey: float
    q0: float
    ctx: tuple[float, ...] = ()  # a context-aware method's context (design §6.3); immutable


class SlotRec(NamedTuple):
    id: VTId
    actor: str
    seq: int  # the actor's write number; larger supersedes
    k: int  # cycle written in
    partial: float  # the actor's cumulative contribution to Q(id)


Slot = tuple[int, int, float]  # (seq, k, partial): compared as a tuple, larger wins


@dataclass(slots=True)
class _Entry:
    rec: InsertRec
    slots: dict[str, Slot] = field(default_factory=dict)
    q: float = 0.0

    def requote(self) -> None:
        self.q = self.rec.q0 + math.fsum(s[2] for s in self.slots.values())  # Q = q0 + sum


@dataclass(slots=True)
class _Held:
    """The records of one cycle not visible yet, already joined: a duplicate adds nothing."""

    inserts: dict[VTId, InsertRec] = field(default_factory=dict)
    slots: dict[tuple[VTId, str], SlotRec] = field(default_factory=dict)

    def add_insert(self, rec: InsertRec) -> bool:
        """Join ``rec``; whether its id is new to this cycle."""
        old = self.inserts.get(rec.id)
        if old is None or rec < old:
            self.inserts[rec.id] = rec
        return old is None

    def add_slot(self, rec: SlotRec) -> None:
        key = (rec.id, rec.actor)
        old = self.slots.get(key)
        if old is None or (rec.seq, rec.k, rec.partial) > (old.seq, old.k, old.partial):
            self.slots[key] = rec

    def copy(self) -> _Held:
        return _Held(dict(self.inserts), dict(self.slots))


@dataclass(frozen=True, slots=True)
class Changes:
    """What a merge removed, for the persistence layer to delete."""

    evicted: tuple[VTId, ...] = ()
    floor: VTId | None = None
    superseded: tuple[tuple[VTId, str, int], ...] = ()  # (VT, actor, seq) records replaced


class Database:
    """One named database's state (base plus held records), with its spatial index."""

    def __init__(
        self, name: str, capacity: int = DEFAULT_CAPACITY, *, cell_m: float = DEFAULT_CELL_M
    ) -> None:
        if capacity < 1:
            raise ValueError(f"database {name!r}: capacity must be >= 1, got {capacity}")
        self.name = name
        self.capacity = capacity
        self._cell_m = cell_m
        self.floor: VTId | None = None
        self.visible_k = 0  # base holds every record of cycles < visible_k
        # The database's own clock: the largest cycle of any record it accepted (merged or held).
        # Writes are admitted only within a window of it (services/vt_store/admission.py).
        self.clock = 0
        self._entries: dict[VTId, _Entry] = {}
        self._orphans: dict[VTId, dict[str, Slot]] = {}
        self._heap: list[VTId] = []  # ids in the window, min first (lazy: may hold evicted ids)
        self._held: dict[int, _Held] = {}
        # Inserts held, counted per cycle (an id held in two cycles counts twice): a bound that
        # answers lowest_kept() at once while the window cannot fill.
        self._held_inserts = 0
        self._grid: GridIndex[VTId, _Entry] | None = GridIndex(cell_m)
        self._evicted: list[VTId] = []
        self._superseded: list[tuple[VTId, str, int]] = []

    # -- writing ------------------------------------------------------------------------------
    def apply(self, inserts: Iterable[InsertRec] = (), slots: Iterable[SlotRec] = ()) -> Changes:
        """Merge records (any order, duplicates allowed). Records of cycles >= visible_k are held."""
        for rec in inserts:
            if rec.k > self.clock:
                self.clock = rec.k
            if rec.k < self.visible_k:
                self._merge_insert(rec)
            else:
                self._held_inserts += self._hold(rec.k).add_insert(rec)
        for srec in slots:
            if srec.k > self.clock:
                self.clock = srec.k
            if srec.k < self.visible_k:
                self._merge_slot(srec)
            else:
                self._hold(srec.k).add_slot(srec)
        return self._take_changes()

    def _hold(self, k: int) -> _Held:
        held = self._held.get(k)
        if held is None:
            held = self._held[k] = _Held()
        return held

    def apply_floor(self, floor: VTId | None) -> Changes:
        """Join a floor learnt from another replica: evict everything at or below it."""
        if floor is not None and (self.floor is None or floor > self.floor):
            self.floor = floor
            self._evict_to_floor()
        return self._take_changes()

    def fold(self, k: int) -> Changes:
        """Make every record of cycles < k visible (the snapshot of the start of cycle k)."""
        if k > self.visible_k:
            for kk in sorted(c for c in self._held if c < k):
                held = self._held.pop(kk)
                self._held_inserts -= len(held.inserts)
                for rec in held.inserts.values():
                    self._merge_insert(rec)
                for srec in held.slots.values():
                    self._merge_slot(srec)
            self.visible_k = k
        return self._take_changes()

    # -- reading ------------------------------------------------------------------------------
    def near(self, x: float, y: float, r: float, *, k: int) -> list[VT]:
        """VTs whose start lies at distance <= r of (x, y) as of the start of cycle k, by id."""
        self.fold(k)
        assert self._grid is not None
        found = sorted(self._grid.within(x, y, r), key=lambda e: e.rec.id)
        return [_vt(e) for e in found]

    def visible(self) -> list[VT]:
        """The base window (what a read of cycle visible_k sees), by id."""
        return [_vt(self._entries[i]) for i in sorted(self._entries)]

    @property
    def size(self) -> int:
        """VTs in the base window (the canonical size may be larger by held inserts)."""
        return len(self._entries)

    @property
    def orphan_count(self) -> int:
        """VT ids with slots but no insert: orphans, and held slots naming no VT known yet."""
        pending = {i for h in self._held.values() for i, _ in h.slots}
        if pending:
            pending -= self._entries.keys()
            pending -= self._orphans.keys()
            for h in self._held.values():
                pending -= h.inserts.keys()
        return len(self._orphans) + len(pending)

    def knows(self, i: VTId) -> bool:
        """Whether ``i`` is a VT of the window or a held insert, or already has orphan slots."""
        return (
            i in self._entries
            or i in self._orphans
            or any(i in h.inserts for h in self._held.values())
        )

    def lowest_kept(self) -> VTId | None:
        """The smallest id the window keeps once the held records are folded in, if it is full
        then (a new insert below it would be evicted at once); None while it is not full."""
        if len(self._entries) + self._held_inserts < self.capacity:
            return None  # cannot be full, even if every held insert is new to the window
        held = sorted({i for h in self._held.values() for i in h.inserts} - self._entries.keys())
        excess = len(self._entries) + len(held) - self.capacity
        if excess < 0:
            return None
        if not held:
            while self._heap[0] not in self._entries:  # the heap is lazy: drop evicted ids
                heapq.heappop(self._heap)
            return self._heap[0]
        # The (excess + 1)-th smallest of window and held inserts is among the excess + 1
        # smallest of each.
        base = heapq.nsmallest(excess + 1, (i for i in self._heap if i in self._entries))
        return sorted(base + held[: excess + 1])[excess]

    @property
    def held_count(self) -> int:
        return sum(len(h.inserts) + len(h.slots) for h in self._held.values())

    # -- the canonical state (everything folded) ----------------------------------------------
    def canonical(self) -> Database:
        """A copy with every held record folded in (no index): what digests and dumps describe."""
        twin = Database(self.name, self.capacity, cell_m=self._cell_m)
        twin._grid = None
        twin.floor = self.floor
        twin.visible_k = self.visible_k
        twin.clock = self.clock
        twin._entries = {i: _Entry(e.rec, dict(e.slots), e.q) for i, e in self._entries.items()}
        twin._orphans = {i: dict(s) for i, s in self._orphans.items()}
        twin._heap = list(self._heap)
        twin._held = {c: h.copy() for c, h in self._held.items()}
        twin._held_inserts = self._held_inserts
        if twin._held:
            twin.fold(max(twin._held) + 1)
        twin._evicted.clear()
        twin._superseded.clear()
        return twin

    def records(self) -> tuple[list[InsertRec], list[SlotRec]]:
        """Every record this database holds (base, orphans and held): a full state for a peer."""
        inserts = [e.rec for e in self._entries.values()]
        slots = [
            SlotRec(i, actor, s[0], s[1], s[2])
            for i, e in self._entries.items()
            for actor, s in e.slots.items()
        ]
        slots += [
            SlotRec(i, actor, s[0], s[1], s[2])
            for i, o in self._orphans.items()
            for actor, s in o.items()
        ]
        for held in self._held.values():
            inserts += held.inserts.values()
            slots += held.slots.values()
        return inserts, slots

    def entries(self) -> list[VT]:
        """The canonical window, by id."""
        return self.canonical().visible()

    def digest(self) -> str:
        """A hash of the canonical state: equal on two replicas iff they hold the same state."""
        return self.canonical()._own_digest()

    def _own_digest(self) -> str:
        twin = self
        h = hashlib.blake2b(digest_size=16)
        h.update(f"N={twin.capacity};floor={_id_text(twin.floor)}\n".encode())
        for i in sorted(twin._entries):
            e = twin._entries[i]
            r = e.rec
            h.update(
                f"e {_id_text(i)} {r.k} {_hex(r.sx)} {_hex(r.sy)} {_hex(r.ex)} {_hex(r.ey)} "
                f"{_hex(r.q0)}{_ctx_text(r.ctx)}\n".encode()
            )
            _hash_slots(h, e.slots)
        for i in sorted(twin._orphans):
            h.update(f"o {_id_text(i)}\n".encode())
            _hash_slots(h, twin._orphans[i])
        return h.hexdigest()

    def stats(self) -> dict[str, object]:
        twin = self.canonical()
        qs = [e.q for e in twin._entries.values()]
        return {
            "db": self.name,
            "size": len(qs),
            "capacity": self.capacity,
            "digest": twin._own_digest(),
            "q_mean": math.fsum(qs) / len(qs) if qs else 0.0,
            "q_min": min(qs) if qs else 0.0,
            "q_max": max(qs) if qs else 0.0,
            "floor": _id_text(twin.floor) if twin.floor is not None else "",
            "orphans": len(twin._orphans),
            "visible_k": self.visible_k,
            "held": self.held_count,
        }

    # -- merging ------------------------------------------------------------------------------
    def _merge_insert(self, rec: InsertRec) -> None:
        i = rec.id
        if self.floor is not None and i <= self.floor:
            self._orphans.pop(i, None)
            return
        old = self._entries.get(i)
        if old is not None:
            # The same id with other contents is a writer's bug; keep the smaller record so that
            # every replica keeps the same one whatever the order.
            if rec < old.rec:
                self._reindex(old, rec)
            return
        entry = _Entry(rec, self._orphans.pop(i, {}))
        entry.requote()
        self._entries[i] = entry
        heapq.heappush(self._heap, i)
        if self._grid is not None:
            self._grid.add(i, rec.sx, rec.sy, entry)
        while len(self._entries) > self.capacity:
            self._evict_min()

    def _merge_slot(self, rec: SlotRec) -> None:
        i = rec.id
        if self.floor is not None and i <= self.floor:
            return  # a late write to an evicted VT: ignored everywhere
        entry = self._entries.get(i)
        slots = entry.slots if entry is not None else self._orphans.setdefault(i, {})
        new = (rec.seq, rec.k, rec.partial)
        old = slots.get(rec.actor)
        if old is None or new > old:
            slots[rec.actor] = new
            if entry is not None:
                entry.requote()
            if old is not None and old[0] != new[0]:
                self._superseded.append((i, rec.actor, old[0]))
        elif new[0] != old[0]:
            self._superseded.append((i, rec.actor, new[0]))

    def _reindex(self, entry: _Entry, rec: InsertRec) -> None:
        entry.rec = rec
        entry.requote()
        if self._grid is not None:
            self._grid.add(rec.id, rec.sx, rec.sy, entry)

    def _evict_min(self) -> None:
        while True:
            i = heapq.heappop(self._heap)
            if i in self._entries:
                break
        self._drop(i)
        if self.floor is None or i > self.floor:
            self.floor = i
        self._drop_orphans()

    def _evict_to_floor(self) -> None:
        floor = self.floor
        assert floor is not None
        while self._heap and self._heap[0] <= floor:
            i = heapq.heappop(self._heap)
            if i in self._entries:
                self._drop(i)
        self._drop_orphans()

    def _drop(self, i: VTId) -> None:
        del self._entries[i]
        if self._grid is not None:
            self._grid.remove(i)
        self._evicted.append(i)

    def _drop_orphans(self) -> None:
        floor = self.floor
        if self._orphans and floor is not None:
            for i in [i for i in self._orphans if i <= floor]:
                del self._orphans[i]

    def _take_changes(self) -> Changes:
        if not self._evicted and not self._superseded:
            return Changes(floor=self.floor)
        out = Changes(tuple(self._evicted), self.floor, tuple(self._superseded))
        self._evicted.clear()
        self._superseded.clear()
        return out


def _vt(e: _Entry) -> VT:
    r = e.rec
    return VT(r.id, r.sx, r.sy, r.ex, r.ey, e.q, r.ctx)


def _ctx_text(ctx: tuple[float, ...]) -> str:
    # Empty for the paper's VTs, so their digests are what they were before contexts existed.
    return " c " + " ".join(_hex(c) for c in ctx) if ctx else ""


def _id_text(i: VTId | None) -> str:
    return "-" if i is None else f"{i.order}:{i.origin}"


def _hash_slots(h: hashlib.blake2b, slots: dict[str, Slot]) -> None:
    for actor in sorted(slots):
        seq, k, partial = slots[actor]
        h.update(f"  {actor} {seq} {k} {_hex(partial)}\n".encode())


def _hex(v: float) -> str:
    return float(v).hex()  # exact: two states hash equal only if every bit is equal
