"""The world service's cycle barrier as a pure state machine (no asyncio, no Zenoh, no clock).

The shell feeds it events with the current time ``now_s`` (any monotonic seconds) and executes
the actions it returns::

    barrier = Barrier(run, robots, clock="lockstep", settings=BarrierSettings(...))
    barrier.cycle_started(k=0, awaiting=world.awaiting, now_s=t)   # cycle 0's observations out
    barrier.command(cmd, channel_robot, now_s=t)    # -> [Reject] | [] | [Advance]
    barrier.robot_lost(robot, reason, now_s=t)      # -> [Drop, maybe Advance]
    barrier.timer(now_s=t)                          # -> [Resend] | [Drop...] | [Advance]
    barrier.deadline_s()                            # when to call ``timer`` next (None: never)

Actions: ``Reject(reason, detail)`` (count and log it), ``Resend(robots)`` (publish each robot's
last observation again), ``Drop(robot, reason)`` (``World.drop`` and publish the ``RobotDropped``),
``Advance(k, commands)`` (step the world with these commands, emit, then ``cycle_started``).

Clocks (docs/world_sim.md):
- **lockstep**: cycle k advances once every awaited robot's command for k is in; results depend
  only on the seed and the commands. A missing command's observation is re-sent every
  ``resend_s``; after ``cycle_timeout_s`` the silent robots are dropped. ``pace`` (simulated s
  per wall s) optionally holds each cycle for at least ``cycle_s / pace`` of wall time, so a
  person can watch; the commands applied are the same, so paced results equal unpaced ones.
- **realtime**: cycle k advances at ``t0 + (k + 1) * cycle_s`` (no drift) with the newest
  command of each live robot; a robot whose command is late keeps its previous one.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Generic, Literal, Protocol, TypeVar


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
    reason: str  # wrong_channel | not_in_run | wrong_cycle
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


@dataclass
class Barrier(Generic[C]):
    """One run's barrier. ``live``: robots in the run (``World.ids``); ``awaiting``: the live ones
    whose command the current cycle waits for (not parked at home)."""

    run: str
    live: set[int]
    clock: Clock = "lockstep"
    settings: BarrierSettings = field(default_factory=BarrierSettings)
    k: int = 0
    awaiting: set[int] = field(default_factory=set)
    commands: dict[int, dict[int, C]] = field(default_factory=dict)  # k -> robot -> command
    latest: dict[int, C] = field(default_factory=dict)  # realtime: newest per robot
    waiting: bool = False  # between cycle_started and Advance
    started_s: float = 0.0  # when the current cycle's wait began
    last_send_s: float = 0.0
    t0_s: float | None = None  # realtime: when cycle 0's wait began
    late: int = 0  # realtime: (robot, cycle) pairs whose command missed the cycle's tick
    answered: bool = False  # some command of this run was accepted: the join is over

    # -- events ------------------------------------------------------------------------------
    def cycle_started(self, k: int, awaiting: Iterable[int], now_s: float) -> list[Action[C]]:
        """Cycle ``k``'s observations are out: start waiting for its commands."""
        self.k = k
        self.awaiting = {r for r in awaiting if r in self.live}
        self.waiting = True
        self.started_s = self.last_send_s = now_s
        if self.t0_s is None:
            self.t0_s = now_s
        return self._maybe_advance(now_s)

    def command(self, cmd: C, channel_robot: str, now_s: float) -> list[Action[C]]:
        """A decoded command arrived on ``robot/<channel_robot>/cmd`` of ``self.run``."""
        if cmd.run != self.run or str(cmd.robot) != channel_robot:
            return [Reject("wrong_channel", f"{cmd.run}/{cmd.robot} on robot {channel_robot}")]
        if cmd.robot not in self.live:
            return [Reject("not_in_run", f"robot {cmd.robot} is not live in {self.run}")]
        if cmd.k < self.k:
            return []  # a late answer to a re-sent observation
        if cmd.k > self.k + 1:
            return [Reject("wrong_cycle", f"k {cmd.k} while at {self.k}")]
        self.commands.setdefault(cmd.k, {})[cmd.robot] = cmd  # a duplicate replaces its twin
        self.answered = True
        prev = self.latest.get(cmd.robot)
        if prev is None or cmd.k >= prev.k:
            self.latest[cmd.robot] = cmd
        return self._maybe_advance(now_s)

    def robot_lost(self, robot: int, reason: str, now_s: float) -> list[Action[C]]:
        """Drop ``robot`` (its token vanished, it never joined, ...); no-op if not live."""
        if robot not in self.live:
            return []
        return [*self._drop(robot, reason), *self._maybe_advance(now_s)]

    def timer(self, now_s: float) -> list[Action[C]]:
        if not self.waiting:
            return []
        if self.clock == "realtime":
            return self._maybe_advance(now_s)
        s = self.settings
        missing = self._missing()
        if missing and now_s - self.started_s >= s.cycle_timeout_s:
            out: list[Action[C]] = []
            for r in missing:
                out += self._drop(r, f"no command for cycle {self.k} in {s.cycle_timeout_s} s")
            return out + self._maybe_advance(now_s)
        out = []
        if missing and now_s - self.last_send_s >= self._resend_s():
            self.last_send_s = now_s
            out.append(Resend(tuple(missing)))
        return out + self._maybe_advance(now_s)

    def deadline_s(self) -> float | None:
        """When ``timer`` has something to do next (it may be called earlier: harmless)."""
        if not self.waiting:
            return None
        if self.clock == "realtime":
            assert self.t0_s is not None
            return self.t0_s + (self.k + 1) * self.settings.cycle_s
        s = self.settings
        if self._missing():
            return min(self.last_send_s + self._resend_s(), self.started_s + s.cycle_timeout_s)
        return self._paced_until()

    # -- internals ---------------------------------------------------------------------------
    def _resend_s(self) -> float:
        """The re-send interval: short until any robot has answered (the join), then resend_s."""
        s = self.settings
        return s.resend_s if self.answered else min(s.join_resend_s, s.resend_s)

    def _missing(self) -> list[int]:
        have = self.commands.get(self.k, {})
        return sorted(r for r in self.awaiting if r not in have)

    def _paced_until(self) -> float:
        pace = self.settings.pace
        return self.started_s + (self.settings.cycle_s / pace if pace else 0.0)

    def _drop(self, robot: int, reason: str) -> list[Action[C]]:
        self.live.discard(robot)
        self.awaiting.discard(robot)
        self.latest.pop(robot, None)
        return [Drop(robot, reason)]

    def _maybe_advance(self, now_s: float) -> list[Action[C]]:
        if not self.waiting or not self.live:
            return []  # not waiting yet, or every robot dropped: the run ends, no step
        if self.clock == "realtime":
            assert self.t0_s is not None
            if now_s < self.t0_s + (self.k + 1) * self.settings.cycle_s:
                return []
            self.commands.clear()
            # A command for this cycle not in by the tick is late: the previous one is applied.
            self.late += sum(
                1 for r in self.awaiting if (c := self.latest.get(r)) is None or c.k < self.k
            )
            got = {r: c for r, c in self.latest.items() if r in self.live}
        else:
            # (a set test, not ``_missing``'s sorted list: this runs on every command)
            if not self.awaiting <= self.commands.get(self.k, {}).keys():
                return []
            if now_s < self._paced_until():
                return []
            got = {r: c for r, c in self.commands.pop(self.k, {}).items() if r in self.live}
            for old in [kk for kk in self.commands if kk < self.k]:
                del self.commands[old]
        self.waiting = False
        self.k += 1  # as World.step: commands for the cycle just stepped are stale from now on
        return [Advance(self.k - 1, got)]
