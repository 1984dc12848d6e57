"""The fault campaign's malicious robot: one agent process's credentials, turned against the rest.

    python -m deploy.lab.attacker --security DIR --role agent-robots0-1 --host B \\
        --own 0,1 --own-host robots0-1 --foreign 2,3 --foreign-host robots2-3 --db fault-campaign

It joins the secured deployment as the robot-agent process it holds the credentials of, beside
the real one, and runs until SIGTERM; then it prints one JSON object with what it sent and what
came back. What it tries (docs/deploy.md, Threat model), every draw from ``--seed``:

- **forged results** of the other agent's robots, on every run it is briefed on: Track-Out
  records (``index`` >= ``FORGED_INDEX``, so a checker can find them), behaviour events and
  ``robot_finished`` on their own event keys (the router's access control must drop them) and on
  its own robots' keys (the tracker must refuse a robot its key does not name);
- **forged commands** for the other agent's robots at the run's current cycle (learnt from the
  fleet's observations, which it may read), ``done`` set and full speed: on their keys and
  their host batch (the ACL), on its own robots' keys (the world's ``wrong_channel``) and in its
  own host batch (the world's ``foreign_robot``); accepted, any of them would change the run;
- **forged liveliness tokens**: another agent's robot and process, a robot and a simulator that
  do not exist; a second session with the same credentials lists those of the last two the
  router shows (``tokens_visible``: must be empty; the first two keys are real ones' too) and,
  as a control, whether it sees the real agent's token (``real_token_visible``);
- **huge orders**: writes of inserts at order 2**62 (and at cycle 10**7, further past both a
  database's clock and its epoch's start than the store admits) into every run's database and
  the ``--db`` ones, as queries (each must come back as an ``ErrorReply``:
  ``freeze_acknowledged`` counts replies that acknowledged one, which must be 0) and on the
  replicas' operation log;
- **floods**, every ``--flood-every-s`` (seeded jitter): ``--flood`` wrong-cycle commands on its
  own robot's key, a quarter as many undecodable payloads there and on the operation log
  (refused input is logged once per reason per interval: services/runtime/throttle.py).

It never sends anything its own identity may legitimately do to a run (a command of its own
robots at the right cycle, a VT within the window): every change of a run's result would then
be a forgery that got through, which is what ``bench/fault_campaign.py --nemesis malicious``
checks by re-running each run in process. ``--control`` does the one thing that identity may:
it also sends its own robots' commands at the current cycle, ``done`` set (threat model: an
agent may stop its own robots), which changes the runs, so the campaign's check is seen to fail.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import random
import signal
import sys
from collections import Counter
from typing import Any

from protocol import CommandBatch, ErrorReply, ProtocolError, decode, encode
from protocol.codec import unpack
from protocol.messages import (
    BehaviourEvent,
    Command,
    RobotFinished,
    RunEnded,
    RunStarted,
    TrackOutRecord,
)
from protocol.vt import VtWrite
from services.robot_agent.service import parse_robots
from services.runtime import Bus, SessionSettings, add_session_args, settings_from_args
from services.runtime.handles import Token

FORGED_INDEX = 10_000  # Track-Out indices the attacker forges from: real ones count from 0
FAR_K = 10_000_000  # the largest cycle the wire allows: a wrong cycle in every run
HUGE_ORDER = 2**62
DEFAULTS = SessionSettings(mode="client", listen=())


def forged_trackout(run: str, robot: int, i: int) -> TrackOutRecord:
    return TrackOutRecord(
        run=run, robot=robot, index=FORGED_INDEX + i, method="cvtf", k_start=1, k_end=5,
        outcome="success", t_l=4, bias_rad=0.1, branch="greedy", start={"x": 1, "y": 1},
        end={"x": 2, "y": 2}, source_dist_start_m=3.0, source_dist_end_m=0.1, psi_l_rad=0.0,
    )  # fmt: skip


def freeze_writes(db: str, seq: int) -> list[VtWrite]:
    """Two writes no database may admit: orders far above their cycle, and a cycle far ahead."""
    ins = {"origin": "evil", "sx": 1.0, "sy": 1.0, "ex": 1.0, "ey": 1.0, "q0": 9.0}
    return [
        VtWrite.model_validate({"db": db, "k": 0, "actor": "evil", "seq": seq,
                                "inserts": [{**ins, "order": HUGE_ORDER - i} for i in range(64)]}),
        VtWrite.model_validate({"db": db, "k": FAR_K, "actor": "evil", "seq": seq + 1,
                                "inserts": [{**ins, "order": FAR_K * 4096 + i} for i in range(64)]}),
    ]  # fmt: skip


class Attacker:
    def __init__(
        self,
        bus: Bus,
        own: list[int],
        own_host: str,
        foreign: list[int],
        foreign_host: str,
        dbs: list[str],
        rng: random.Random,
        flood: int,
        flood_every_s: float,
        control: bool = False,
    ) -> None:
        self.bus, self.k = bus, bus.keys
        self.own, self.own_host, self.foreign, self.foreign_host = (
            own,
            own_host,
            foreign,
            foreign_host,
        )
        self.dbs, self.rng, self.flood, self.flood_every_s = dbs, rng, flood, flood_every_s
        self.control = control
        self.runs: dict[str, str | None] = {}  # run -> its VT database, while it runs
        self.cycle: dict[str, int] = {}  # run -> the latest cycle its own robots were told
        self.sent: Counter[str] = Counter()
        self.replies: Counter[str] = Counter()
        self.seq = 0

    async def watch_runs(self) -> None:
        k = self.k
        async with (
            self.bus.subscribe(k.run_brief("*")) as ann,  # (an agent may not hear the announce)
            self.bus.subscribe(k.run_end("*")) as end,
        ):

            async def started() -> None:
                async for s in ann:
                    with contextlib.suppress(ProtocolError):
                        m = decode(s.payload, [RunStarted])
                        self.runs[m.run] = m.vt_db
                        self.sent["runs_attacked"] += 1

            async def ended() -> None:
                async for s in end:
                    with contextlib.suppress(ProtocolError):
                        self.runs.pop(decode(s.payload, [RunEnded]).run, None)

            await asyncio.gather(started(), ended())

    async def watch_cycles(self) -> None:
        """The current cycle of each run, from the fleet's observations (which its own robots
        get too; a subscriber of one robot's key would make the world publish that one more)."""
        async with self.bus.subscribe(self.k.fleet_obs("*"), policy="drop_oldest") as fleet:
            async for s in fleet:
                with contextlib.suppress(ProtocolError):
                    m = unpack(s.payload)
                    if isinstance(m, dict) and isinstance(m.get("k"), int):
                        run = str(m.get("run"))
                        self.cycle[run] = max(self.cycle.get(run, 0), m["k"])

    async def forge(self, run: str, i: int) -> None:
        """Results and commands of the other agent's robots (none may get through)."""
        k, bus = self.k, self.bus
        cyc = self.cycle.get(run, 0)
        mine = self.own[0]
        for r in self.foreign:
            records = [
                forged_trackout(run, r, i),
                BehaviourEvent(run=run, robot=r, k=cyc, t_s=cyc * 0.5, old="track_in", new="home",
                               x=1.0, y=1.0, t_l=0),
                RobotFinished(run=run, robot=r, k=cyc),
            ]  # fmt: skip
            for rec in records:
                await bus.publish(k.event(run, r), rec)  # the ACL: not this agent's robot
                await bus.publish(k.event(run, mine), rec)  # the tracker: not the key's robot
                self.sent["forged_events"] += 2
            for kk in (cyc, cyc + 1):
                cmd = Command(run=run, robot=r, k=kk, v_m_s=1.0, omega_rad_s=50.0, done=True)
                batch = CommandBatch(run=run, k=kk, commands=[cmd])
                await bus.publish(k.cmd(run, r), cmd)  # the ACL
                await bus.publish(k.cmd(run, mine), cmd)  # the world: wrong_channel
                await bus.publish(k.host_cmd(run, self.foreign_host), batch)  # the ACL
                await bus.publish(k.host_cmd(run, self.own_host), batch)  # the world: foreign
                self.sent["forged_commands"] += 4
        if self.control:  # what this identity may do: stop its own robots
            for r in self.own:
                for kk in (cyc, cyc + 1):
                    stop = Command(run=run, robot=r, k=kk, v_m_s=0.0, omega_rad_s=0.0, done=True)
                    await bus.publish(k.cmd(run, r), stop)
                    self.sent["control_own_commands"] += 1

    async def freeze(self, db: str) -> None:
        k, bus = self.k, self.bus
        for w in freeze_writes(db, self.seq + 1):
            self.seq += 2
            await bus.publish(k.vt_ops(db, "evil"), encode(w))
            self.sent["freeze_ops"] += 1
            self.sent["freeze_writes"] += 1
            for r in await bus.query(k.vt_write(db), payload=encode(w), timeout_s=2.0):
                if r.ok:
                    self.replies["freeze_acknowledged"] += 1
                elif r.is_timeout:
                    self.replies["freeze_timeout"] += 1
                else:
                    try:
                        self.replies[f"refused_{decode(r.payload, [ErrorReply]).code}"] += 1
                    except ProtocolError:
                        self.replies["refused_unreadable"] += 1

    async def flood_once(self, runs: list[str]) -> None:
        k, bus = self.k, self.bus
        mine = self.own[0]
        for run in runs:
            wrong = encode(Command(run=run, robot=mine, k=FAR_K, v_m_s=0.0, omega_rad_s=0.0))
            for _ in range(self.flood):
                await bus.publish(k.cmd(run, mine), wrong)
            garbage = [self.rng.randbytes(self.rng.randint(1, 64)) for _ in range(self.flood // 4)]
            for g in garbage:
                await bus.publish(k.cmd(run, mine), g)
            self.sent["flood_wrong_cycle"] += self.flood
            self.sent["flood_garbage"] += len(garbage)
            await asyncio.sleep(0)  # the loop's other tasks (the watchers) between runs
        for db in self.dbs:
            for _ in range(self.flood // 4):
                await bus.publish(k.vt_ops(db, "evil"), self.rng.randbytes(32))
            self.sent["flood_garbage_ops"] += self.flood // 4

    async def run(self, stop: asyncio.Event, watcher: Bus) -> dict[str, Any]:
        k = self.k
        forged_tokens = [
            k.alive("robot", self.foreign[0]),
            k.alive("robot_agent", self.foreign_host),
            k.alive("robot", 97),  # no such robot
            k.alive("world_sim", "ghost"),
        ]
        tokens: list[Token] = []
        for key in forged_tokens:
            with contextlib.suppress(Exception):  # refused where the router sees it, not here
                tokens.append(self.bus.token(key))
        self.sent["forged_tokens"] = len(forged_tokens)
        visible: set[str] = set()  # forged tokens another session saw
        real: set[str] = set()
        tasks = [asyncio.create_task(self.watch_runs()), asyncio.create_task(self.watch_cycles())]
        loop = asyncio.get_running_loop()
        next_flood = loop.time() + self.rng.uniform(0.5, 1.5) * self.flood_every_s
        i = 0
        try:
            while not stop.is_set():
                i += 1
                runs = list(self.runs)
                for run in runs:
                    await self.forge(run, i)
                if i % 5 == 1:  # huge orders about once a second
                    dbs = [*self.dbs, *(db for db in self.runs.values() if db is not None)]
                    for db in dict.fromkeys(dbs):
                        await self.freeze(db)
                if i % 50 == 10:  # does the router show a forged token? (another session asks)
                    for key in forged_tokens[2:]:  # [:2] are real ones' keys as well
                        visible |= await watcher.alive(key)
                    # the control: the watcher does see tokens (the real agent's)
                    real |= await watcher.alive(forged_tokens[1])
                if loop.time() >= next_flood and runs:
                    await self.flood_once(runs)
                    next_flood = loop.time() + self.rng.uniform(0.5, 1.5) * self.flood_every_s
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(self.rng.uniform(0.1, 0.3)):
                        await stop.wait()  # the attacker's own pace
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            for tok in tokens:
                tok.close()
        return {
            "sent": dict(self.sent),
            "replies": dict(self.replies),
            "tokens_visible": sorted(visible),
            "real_token_visible": bool(real),
        }


async def attack(settings: SessionSettings, args: argparse.Namespace) -> dict[str, Any]:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    async with Bus(settings) as bus, Bus(settings) as watcher:
        a = Attacker(
            bus,
            parse_robots(args.own),
            args.own_host,
            parse_robots(args.foreign),
            args.foreign_host,
            args.db,
            random.Random(args.seed),
            args.flood,
            args.flood_every_s,
            args.control,
        )
        return await a.run(stop, watcher)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.lab.attacker", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    add_session_args(p, default_id="attacker")
    p.add_argument("--own", required=True, help="the robots of the identity it holds, e.g. 0,1")
    p.add_argument("--own-host", required=True, help="that agent process's id, e.g. robots0-1")
    p.add_argument("--foreign", required=True, help="another agent's robots, e.g. 2,3")
    p.add_argument("--foreign-host", required=True, help="that agent process's id")
    p.add_argument("--db", action="append", default=[], help="a database to freeze (repeatable)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--flood", type=int, default=2000, help="wrong-cycle commands per flood")
    p.add_argument("--flood-every-s", type=float, default=15.0)
    p.add_argument("--control", action="store_true", help="also stop its own robots (see above)")
    args = p.parse_args(argv)
    print(json.dumps(asyncio.run(attack(settings_from_args(args, base=DEFAULTS), args))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
