"""The world service's cycle barrier as two pure state machines (no asyncio, no Zenoh, no clock).

One per clock (docs/world_sim.md), behind one Protocol (``Barrier``), each with named phases:

- ``LockstepBarrier`` (``LockstepPhase``): cycle k advances once every awaited robot's command
  for k is in; results depend only on the seed and the commands. A missing command's
  observation is re-sent every ``resend_s``; after ``cycle_timeout_s`` the silent robots are
  dropped. ``pace`` (simulated s per wall s) optionally holds each cycle for at least
  ``cycle_s / pace`` of wall time, so a person can watch; the commands applied are the same, so
  paced results equal unpaced ones.
- ``RealtimeBarrier`` (``RealtimePhase``): cycle k advances at ``t0 + (k + 1) * cycle_s`` (no
  drift) with the newest command of each live robot; a robot whose command is late keeps its
  previous one.

The shell feeds it events with the current time ``now_s`` (any monotonic seconds) and executes
the actions it returns::

    barrier = make_barrier(run, robots, clock="lockstep", settings=BarrierSettings(...))
    barrier.cycle_started(k=0, awaiting=world.awaiting, now_s=t)   # cycle 0's observations out
    barrier.command(cmd, channel_robot, now_s=t)    # -> [Reject] | [] | [Advance]
    barrier.robot_lost(robot, reason, now_s=t)      # -> [Drop, maybe Advance]
    barrier.timer(now_s=t)                          # -> [Resend] | [Drop...] | [Advance]
    barrier.deadline_s()                            # when to call ``timer`` next (None: never)

Actions: ``Reject(reason, detail)`` (count and log it), ``Resend(robots)`` (publish each robot's
last observation again), ``Drop(robot, reason)`` (``World.drop`` and publish the ``RobotDropped``),
``Advance(k, commands)`` (step the world with these commands, emit, then ``cycle_started``).
"""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import ClassVar, Generic, Literal, Protocol, TypeVar, assert_never

from protocol.errors import ErrorCode
from services.misuse import Misuse


class CommandLike(Protocol):
    """What the barrier reads of a command (``protocol.messages.Command`` has these)."""

    @property
    def run(self) -> str: ...
    @property
    def robot(self) -> int: ...
    @property
    def k(self) -> int: ...


C = TypeVar("C", bound=CommandLike)
Clock = Literal["lockstep", "realtime"]


@dataclass(frozen=True)
class BarrierSettings:
    resend_s: float = 2.0  # lock-step: re-send an observation whose command is missing
    cycle_timeout_s: float = 30.0  # lock-step: drop an awaited robot silent this long
    cycle_s: float = 0.1  # the simulated time of one cycle (realtime ticks, pacing)
    pace: float | None = None  # lock-step: at most this many simulated s per wall s
    # Lock-step, until the run's first command: Zenoh keeps nothing for a subscriber declared
    # later, and the world's wait for a subscriber can be met by an observer's (a recorder, a
    # benchmark's spy) before the agents' own, so the first observations are re-sent soon
    # rather than after resend_s (measured: a 2 s stall at cycle 0 under a spy).
    join_resend_s: float = 0.1


@dataclass(frozen=True)
class Reject:
    reason: ErrorCode  # WRONG_CHANNEL | NOT_IN_RUN | WRONG_CYCLE
    detail: str


@dataclass(frozen=True)
class Resend:
    robots: tuple[int, ...]


@dataclass(frozen=True)
class Drop:
    robot: int
    reason: str


@dataclass(frozen=True)
class Advance(Generic[C]):
    k: int  # the cycle these commands are for
    commands: dict[int, C]


Action = Reject | Resend | Drop | Advance[C]


class Barrier(Protocol[C]):
    """One run's barrier, whichever its clock. ``live``: robots in the run (``World.ids``);
    ``awaiting``: the live ones whose command the current cycle waits for (not parked at home)."""

    @property
    def clock(self) -> Clock: ...
    @property
    def run(self) -> str: ...
    @property
    def k(self) -> int: ...
    @property
    def live(self) -> set[int]: ...
    @property
    def late(self) -> int: ...  # (robot, cycle) pairs whose command missed the cycle

    def cycle_started(self, k: int, awaiting: Iterable[int], now_s: float) -> list[Action[C]]:
        """Cycle ``k``'s observations are out: start waiting for its commands."""
        ...

    def command(self, cmd: C, channel_robot: str, now_s: float) -> list[Action[C]]:
        """A decoded command arrived on ``robot/<channel_robot>/cmd`` of ``run``."""
        ...

    def robot_lost(self, robot: int, reason: str, now_s: float) -> list[Action[C]]:
        """Drop ``robot`` (its token vanished, it never joined, ...); no-op if not live."""
        ...

    def timer(self, now_s: float) -> list[Action[C]]: ...

    def deadline_s(self) -> float | None:
        """When ``timer`` has something to do next (it may be called earlier: harmless)."""
        ...


def make_barrier(
    run: str,
    live: set[int],
    *,
    clock: Clock = "lockstep",
    settings: BarrierSettings | None = None,
) -> Barrier[C]:
    """The barrier of ``clock`` for one run."""
    s = settings or BarrierSettings()
    match clock:
        case "lockstep":
            return LockstepBarrier(run, live, s)
        case "realtime":
            return RealtimeBarrier(run, live, s)
        case _:
            assert_never(clock)


@dataclass
class _Roster(Generic[C]):
    """What both clocks keep of a run: who is live, who the cycle awaits, and which cycle."""

    run: str
    live: set[int]
    k: int = 0
    awaiting: set[int] = field(default_factory=set)

    def start(self, k: int, awaiting: Iterable[int]) -> None:
        self.k = k
        self.awaiting = {r for r in awaiting if r in self.live}

    def screen(self, cmd: C, channel_robot: str) -> list[Action[C]] | None:
        """None if the barrier takes ``cmd``; else what to do instead (a reject, or nothing)."""
        if cmd.run != self.run or str(cmd.robot) != channel_robot:
            return [
                Reject(ErrorCode.WRONG_CHANNEL, f"{cmd.run}/{cmd.robot} on robot {channel_robot}")
            ]
        if cmd.robot not in self.live:
            return [Reject(ErrorCode.NOT_IN_RUN, f"robot {cmd.robot} is not live in {self.run}")]
        if cmd.k < self.k:
            return []  # a late answer to a re-sent observation
        if cmd.k > self.k + 1:
            return [Reject(ErrorCode.WRONG_CYCLE, f"k {cmd.k} while at {self.k}")]
        return None

    def drop(self, robot: int) -> bool:
        """Take ``robot`` out of the run; False if it was not live."""
        if robot not in self.live:
            return False
        self.live.discard(robot)
        self.awaiting.discard(robot)
        return True


# -- lock-step ----------------------------------------------------------------------------------
class LockstepPhase(enum.Enum):
    IDLE = "idle"  # between an Advance and the next cycle_started
    COLLECTING = "collecting"  # waiting for the awaited robots' commands (re-send, time out)
    HOLDING = "holding"  # every command is in; held until the pace allows the step


class LockstepBarrier(Generic[C]):
    """The lock-step clock: a cycle advances once every awaited robot's command is in."""

    clock: ClassVar[Literal["lockstep"]] = "lockstep"
    late: ClassVar[int] = 0  # a lock-step cycle waits for every command: none is late

    def __init__(self, run: str, live: set[int], settings: BarrierSettings | None = None) -> None:
        self.roster: _Roster[C] = _Roster(run, live)
        self.settings = settings or BarrierSettings()
        self.phase = LockstepPhase.IDLE
        self.commands: dict[int, dict[int, C]] = {}  # k -> robot -> command
        self.started_s = 0.0  # when the current cycle's wait began
        self.last_send_s = 0.0
        self.answered = False  # some command of this run was accepted: the join is over

    @property
    def run(self) -> str:
        return self.roster.run

    @property
    def k(self) -> int:
        return self.roster.k

    @property
    def live(self) -> set[int]:
        return self.roster.live

    # -- events ------------------------------------------------------------------------------
    def cycle_started(self, k: int, awaiting: Iterable[int], now_s: float) -> list[Action[C]]:
        if self.phase is not LockstepPhase.IDLE:  # the shell starts a cycle after an Advance
            raise Misuse(f"cycle_started({k}) while cycle {self.k} is {self.phase.value}")
        self.roster.start(k, awaiting)
        self.phase = LockstepPhase.COLLECTING
        self.started_s = self.last_send_s = now_s
        return self._maybe_advance(now_s)

    def command(self, cmd: C, channel_robot: str, now_s: float) -> list[Action[C]]:
        refused = self.roster.screen(cmd, channel_robot)
        if refused is not None:
            return refused
        self.commands.setdefault(cmd.k, {})[cmd.robot] = cmd  # a duplicate replaces its twin
        self.answered = True
        return self._maybe_advance(now_s)

    def robot_lost(self, robot: int, reason: str, now_s: float) -> list[Action[C]]:
        if not self.roster.drop(robot):
            return []
        return [Drop(robot, reason), *self._maybe_advance(now_s)]

    def timer(self, now_s: float) -> list[Action[C]]:
        match self.phase:
            case LockstepPhase.IDLE:
                return []
            case LockstepPhase.HOLDING:
                return self._maybe_advance(now_s)
            case LockstepPhase.COLLECTING:
                s = self.settings
                missing = self._missing()
                out: list[Action[C]] = []
                if missing and now_s - self.started_s >= s.cycle_timeout_s:
                    for r in missing:
                        self.roster.drop(r)
                        why = f"no command for cycle {self.k} in {s.cycle_timeout_s} s"
                        out.append(Drop(r, why))
                elif missing and now_s - self.last_send_s >= self._resend_s():
                    self.last_send_s = now_s
                    out.append(Resend(tuple(missing)))
                return out + self._maybe_advance(now_s)
            case _:
                assert_never(self.phase)

    def deadline_s(self) -> float | None:
        match self.phase:
            case LockstepPhase.IDLE:
                return None
            case LockstepPhase.HOLDING:
                return self._paced_until()
            case LockstepPhase.COLLECTING:
                s = self.settings
                return min(self.last_send_s + self._resend_s(), self.started_s + s.cycle_timeout_s)
            case _:
                assert_never(self.phase)

    # -- internals ---------------------------------------------------------------------------
    def _resend_s(self) -> float:
        """The re-send interval: short until any robot has answered (the join), then resend_s."""
        s = self.settings
        return s.resend_s if self.answered else min(s.join_resend_s, s.resend_s)

    def _missing(self) -> list[int]:
        have = self.commands.get(self.k, {})
        return sorted(r for r in self.roster.awaiting if r not in have)

    def _paced_until(self) -> float:
        pace = self.settings.pace
        return self.started_s + (self.settings.cycle_s / pace if pace else 0.0)

    def _maybe_advance(self, now_s: float) -> list[Action[C]]:
        if self.phase is LockstepPhase.IDLE:
            return []
        if self.phase is LockstepPhase.COLLECTING:
            # (a set test, not ``_missing``'s sorted list: this runs on every command)
            if not self.roster.awaiting <= self.commands.get(self.k, {}).keys():
                return []
            self.phase = LockstepPhase.HOLDING  # stays so: awaiting only shrinks until the step
        if not self.live or now_s < self._paced_until():
            return []  # held by the pace, or every robot dropped: the run ends, no step
        live = self.live
        got = {r: c for r, c in self.commands.pop(self.k, {}).items() if r in live}
        for old in [kk for kk in self.commands if kk < self.k]:
            del self.commands[old]
        self.phase = LockstepPhase.IDLE
        self.roster.k += 1  # as World.step: commands for the cycle just stepped are stale now
        return [Advance(self.k - 1, got)]


# -- real time ----------------------------------------------------------------------------------
class RealtimePhase(enum.Enum):
    IDLE = "idle"  # before the first cycle_started, and between an Advance and the next
    TICKING = "ticking"  # the cycle's observations are out: it steps at its tick


class RealtimeBarrier(Generic[C]):
    """The real-time clock: cycle k steps at ``t0 + (k + 1) * cycle_s`` with the newest command
    of each live robot."""

    clock: ClassVar[Literal["realtime"]] = "realtime"

    def __init__(self, run: str, live: set[int], settings: BarrierSettings | None = None) -> None:
        self.roster: _Roster[C] = _Roster(run, live)
        self.settings = settings or BarrierSettings()
        self.phase = RealtimePhase.IDLE
        self.latest: dict[int, C] = {}  # newest command per robot
        self.t0_s = 0.0  # when cycle 0's wait began (set by the first cycle_started)
        self.started = False  # t0_s is set
        self.late = 0  # (robot, cycle) pairs whose command missed the cycle's tick

    @property
    def run(self) -> str:
        return self.roster.run

    @property
    def k(self) -> int:
        return self.roster.k

    @property
    def live(self) -> set[int]:
        return self.roster.live

    # -- events ------------------------------------------------------------------------------
    def cycle_started(self, k: int, awaiting: Iterable[int], now_s: float) -> list[Action[C]]:
        if self.phase is not RealtimePhase.IDLE:  # the shell starts a cycle after an Advance
            raise Misuse(f"cycle_started({k}) while cycle {self.k} is {self.phase.value}")
        self.roster.start(k, awaiting)
        self.phase = RealtimePhase.TICKING
        if not self.started:
            self.t0_s, self.started = now_s, True
        return self._maybe_advance(now_s)

    def command(self, cmd: C, channel_robot: str, now_s: float) -> list[Action[C]]:
        refused = self.roster.screen(cmd, channel_robot)
        if refused is not None:
            return refused
        prev = self.latest.get(cmd.robot)
        if prev is None or cmd.k >= prev.k:
            self.latest[cmd.robot] = cmd
        return self._maybe_advance(now_s)

    def robot_lost(self, robot: int, reason: str, now_s: float) -> list[Action[C]]:
        if not self.roster.drop(robot):
            return []
        self.latest.pop(robot, None)
        return [Drop(robot, reason), *self._maybe_advance(now_s)]

    def timer(self, now_s: float) -> list[Action[C]]:
        match self.phase:
            case RealtimePhase.IDLE:
                return []
            case RealtimePhase.TICKING:
                return self._maybe_advance(now_s)
            case _:
                assert_never(self.phase)

    def deadline_s(self) -> float | None:
        match self.phase:
            case RealtimePhase.IDLE:
                return None
            case RealtimePhase.TICKING:
                return self._tick_s()
            case _:
                assert_never(self.phase)

    # -- internals ---------------------------------------------------------------------------
    def _tick_s(self) -> float:
        return self.t0_s + (self.k + 1) * self.settings.cycle_s

    def _maybe_advance(self, now_s: float) -> list[Action[C]]:
        if self.phase is RealtimePhase.IDLE or not self.live or now_s < self._tick_s():
            return []  # not waiting, every robot dropped (the run ends), or before the tick
        # A command for this cycle not in by the tick is late: the previous one is applied.
        k = self.k
        self.late += sum(
            1 for r in self.roster.awaiting if (c := self.latest.get(r)) is None or c.k < k
        )
        live = self.live
        got = {r: c for r, c in self.latest.items() if r in live}
        self.phase = RealtimePhase.IDLE
        self.roster.k += 1  # as World.step: commands for the cycle just stepped are stale now
        return [Advance(k, got)]
