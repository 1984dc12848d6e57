"""The lock-step barrier against a plain model, over a lossy, duplicating, reordering network.

Robots answer each observation with a command that travels through ``net`` (a bag: any message
may be delivered, delivered again, or lost, in any order); stale, future and misaddressed commands
are injected too. The model remembers which commands were delivered and when the cycle began, and
judges every action the barrier returns.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from services.misuse import Misuse
from services.world_sim.lockstep import (
    Advance,
    Barrier,
    BarrierSettings,
    Clock,
    Drop,
    LockstepBarrier,
    Reject,
    Resend,
    make_barrier,
)

RUN = "r1"
RESEND_S = 1.0
JOIN_RESEND_S = 0.1
TIMEOUT_S = 5.0
CYCLE_S = 0.5


@dataclass(frozen=True)
class Cmd:
    run: str
    robot: int
    k: int
    tag: int  # tells duplicates of one send from a newer send


class LockstepVsModel(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.n = 3
        self.now = 0.0
        self.pace: float | None = None
        self.clock = "lockstep"
        self.barrier: Barrier[Cmd] | None = None
        self.net: list[Cmd] = []
        self.tag = 0
        self.live: set[int] = set(range(self.n))
        self.k = 0
        self.started = 0.0
        self.last_resend: dict[int, float] = {}
        self.delivered: dict[int, Cmd] = {}  # cycle k's commands delivered, newest per robot
        self.latest: dict[int, Cmd] = {}  # newest-k command delivered per robot (realtime)
        self.answered = False  # some command was accepted (the barrier's join is over)
        self.t0 = 0.0
        self.advances = 0
        self.ended = False
        self.pending_next: dict[int, Cmd] = {}  # cycle k+1's commands delivered early

    @initialize(
        clock=st.sampled_from(["lockstep", "realtime"]),
        pace=st.sampled_from([None, None, 0.5, 2.0]),
    )
    def start(self, clock: str, pace: float | None) -> None:
        self.clock, self.pace = clock, pace
        self.barrier = make_barrier(
            RUN,
            set(self.live),
            clock="lockstep" if clock == "lockstep" else "realtime",
            settings=BarrierSettings(RESEND_S, TIMEOUT_S, CYCLE_S, pace, JOIN_RESEND_S),
        )
        self.handle(self.barrier.cycle_started(0, range(self.n), self.now))
        self.t0 = self.started = self.now

    # -- the network ---------------------------------------------------------------------------
    @rule(robot=st.integers(0, 2), dk=st.sampled_from([0, 0, 0, 1, -1, 2]))
    @precondition(lambda self: self.barrier is not None and not self.ended)
    def robot_sends(self, robot: int, dk: int) -> None:
        self.tag += 1
        self.net.append(Cmd(RUN, robot, max(self.k + dk, 0), self.tag))

    @rule()
    @precondition(lambda self: self.barrier is not None and not self.ended)
    def every_live_robot_answers(self) -> None:
        for robot in sorted(self.live):
            self.tag += 1
            self.net.append(Cmd(RUN, robot, self.k, self.tag))

    @rule(robot=st.integers(0, 2))
    @precondition(lambda self: self.barrier is not None and not self.ended)
    def stranger_sends(self, robot: int) -> None:
        self.tag += 1
        self.net.append(Cmd("other", robot, self.k, self.tag))

    @rule(data=st.data(), keep=st.booleans())
    @precondition(lambda self: self.barrier is not None and bool(self.net) and not self.ended)
    def deliver(self, data: st.DataObject, keep: bool) -> None:
        """Deliver any message in flight; ``keep`` leaves a copy behind (a duplicate later)."""
        i = data.draw(st.integers(0, len(self.net) - 1))
        cmd = self.net[i] if keep else self.net.pop(i)
        assert self.barrier is not None
        actions = self.barrier.command(cmd, str(cmd.robot), self.now)
        if cmd.run != RUN:
            assert actions == [Reject("wrong_channel", f"other/{cmd.robot} on robot {cmd.robot}")]
            return
        if cmd.robot not in self.live:
            assert [type(a) for a in actions] == [Reject]
            assert actions[0].reason == "not_in_run"
            return
        if cmd.k > self.k + 1:
            assert [type(a) for a in actions] == [Reject]
            assert actions[0].reason == "wrong_cycle"
            return
        assert not any(isinstance(a, Reject) for a in actions)
        if cmd.k >= self.k:
            self.answered = True
        if cmd.k == self.k:
            self.delivered[cmd.robot] = cmd
        elif cmd.k == self.k + 1:
            self.pending_next[cmd.robot] = cmd
        prev = self.latest.get(cmd.robot)
        if cmd.k >= self.k and (prev is None or cmd.k >= prev.k):
            self.latest[cmd.robot] = cmd
        self.handle(actions)

    @rule(i=st.integers(0, 50))
    @precondition(lambda self: bool(self.net))
    def lose(self, i: int) -> None:
        self.net.pop(i % len(self.net))

    @rule(robot=st.integers(0, 2))
    @precondition(lambda self: self.barrier is not None and not self.ended)
    def token_lost(self, robot: int) -> None:
        assert self.barrier is not None
        actions = self.barrier.robot_lost(robot, "liveliness token vanished", self.now)
        if robot not in self.live:
            assert actions == []
            return
        assert actions[0] == Drop(robot, "liveliness token vanished")
        self.handle(actions)

    @rule(dt=st.sampled_from([0.1, 0.3, 0.5, 1.0, 2.5]))
    def time_passes(self, dt: float) -> None:
        assert self.barrier is not None
        self.now += dt
        actions = self.barrier.timer(self.now)
        assert not (self.ended and actions)
        self.handle(actions)

    # -- judging ------------------------------------------------------------------------------
    def handle(self, actions: list[object]) -> None:
        for a in actions:
            assert not self.ended, f"{a} after every robot was dropped"
            if isinstance(a, Drop):
                assert a.robot in self.live
                if a.reason.startswith("no command"):
                    assert self.clock == "lockstep"
                    assert self.now - self.started >= TIMEOUT_S
                    assert a.robot not in self.delivered
                self.live.discard(a.robot)
                if not self.live:
                    self.ended = True
            elif isinstance(a, Resend):
                assert self.clock == "lockstep"
                for r in a.robots:
                    assert r in self.live
                    assert r not in self.delivered
                    # Until the first command (the join) the barrier re-sends sooner.
                    interval = RESEND_S if self.answered else JOIN_RESEND_S
                    assert self.now - self.last_resend.get(r, self.started) >= interval
                    self.last_resend[r] = self.now
                missing = self.live - set(self.delivered)
                assert set(a.robots) == missing
            elif isinstance(a, Advance):
                self.check_advance(a)
            else:
                raise AssertionError(f"unexpected {a}")

    def check_advance(self, a: Advance[Cmd]) -> None:
        assert self.live, "a step with no robot left"
        assert a.k == self.k
        assert set(a.commands) <= self.live, "a dropped robot's command applied"
        if self.clock == "lockstep":
            assert set(a.commands) == self.live, "stepped before every command was in"
            assert a.commands == {r: self.delivered[r] for r in self.live}
            if self.pace:
                # The pace's end as the barrier computes it (start + cycle / pace): the difference
                # form disagrees in the last bit (2.3 - 1.3 < 1.0, a Hypothesis find).
                assert self.now >= self.started + CYCLE_S / self.pace
        else:
            assert self.now >= self.t0 + (self.k + 1) * CYCLE_S
            assert a.commands == {r: c for r, c in self.latest.items() if r in self.live}
        self.advances += 1
        self.k += 1
        self.delivered = {r: c for r, c in self.pending_next.items() if r in self.live}
        self.pending_next = {}
        self.started = self.now
        self.last_resend = {}
        assert self.barrier is not None
        self.handle(self.barrier.cycle_started(self.k, self.live, self.now))

    @invariant()
    def nothing_left_undone(self) -> None:
        """Every live robot's command in and the pace served: the cycle must have advanced; and
        the barrier always names a deadline while it waits."""
        if self.barrier is None or self.ended:
            return
        if self.clock == "lockstep":
            complete = self.live <= set(self.delivered)
            paced = not self.pace or self.now >= self.started + CYCLE_S / self.pace
            assert not (complete and paced), "every command in, yet no step"
        else:
            assert self.now < self.t0 + (self.k + 1) * CYCLE_S, "a realtime tick missed"
        assert self.barrier.deadline_s() is not None

    @invariant()
    def silent_robots_dropped_in_time(self) -> None:
        if self.barrier is None or self.ended or self.clock != "lockstep":
            return
        assert self.now - self.started < TIMEOUT_S or self.live <= set(self.delivered)


LockstepVsModel.TestCase.settings = settings(
    max_examples=150, stateful_step_count=60, deadline=None
)
TestLockstep = LockstepVsModel.TestCase


def test_same_commands_same_steps_whatever_the_pace() -> None:
    """Pacing only delays a step: the commands applied are the ones an unpaced barrier applies."""
    steps = []
    for pace in (None, 1.0):
        b: Barrier[Cmd] = make_barrier(
            RUN, {0, 1}, settings=BarrierSettings(cycle_s=0.5, pace=pace)
        )
        got = b.cycle_started(0, [0, 1], 0.0)
        got += b.command(Cmd(RUN, 1, 0, 1), "1", 0.1)
        got += b.command(Cmd(RUN, 0, 0, 2), "0", 0.2)
        got += b.timer(0.6)
        steps.append([a for a in got if isinstance(a, Advance)])
    assert steps[0] == steps[1]
    assert len(steps[0]) == 1


def test_first_observations_are_resent_soon_until_a_robot_answers() -> None:
    """Before the join (no command yet) a missing command is asked for again after
    join_resend_s; once a robot has answered, only after resend_s."""
    s = BarrierSettings(resend_s=2.0, join_resend_s=0.1)
    b: LockstepBarrier[Cmd] = LockstepBarrier(RUN, {0, 1}, s)
    b.cycle_started(0, [0, 1], 0.0)
    assert b.deadline_s() == 0.1
    assert b.timer(0.11) == [Resend((0, 1))]
    b.command(Cmd(RUN, 0, 0, 1), "0", 0.12)
    assert b.deadline_s() == 0.11 + 2.0
    assert b.timer(0.25) == []
    assert b.timer(2.2) == [Resend((1,))]


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_starting_a_cycle_before_the_last_advanced_is_misuse(clock: Clock) -> None:
    """The shell starts cycle k + 1 after cycle k's Advance; a late or duplicated command is
    the network's and stays harmless."""
    b: Barrier[Cmd] = make_barrier(RUN, {0}, clock=clock, settings=BarrierSettings(cycle_s=0.5))
    b.cycle_started(0, [0], 0.0)
    with pytest.raises(Misuse, match=r"cycle_started\(0\) while cycle 0 is"):
        b.cycle_started(0, [0], 0.1)
    got = b.command(Cmd(RUN, 0, 0, 1), "0", 0.2) + b.timer(0.5)
    assert [a.k for a in got if isinstance(a, Advance)] == [0]
    assert b.command(Cmd(RUN, 0, 0, 1), "0", 0.6) == []  # late twin of an applied command
    b.cycle_started(1, [0], 0.6)  # after the Advance: allowed
