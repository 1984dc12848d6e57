"""The in-process runner (``--transport inproc``): World + one Agent per robot + InprocStore.

The same cores the services run, wired in one process in the order docs/contracts.md fixes for
both wirings, so the same seed gives the same records as a run over the bus:

    per cycle k, for each robot in id order:
        reads = {q: store.near(db, q, k=k) for q in agent.reads_for(obs)}   # snapshot before k
        out = agent.step(obs, reads)
        store.write(db, out.writes)                                         # visible from k + 1
    obs, truth = world.step(commands)                                      # until world.ended
    then agent.finish(ended.k) for every agent (the last cycle's observations are not stepped)

VTF uses a private database per robot, ``f"{run}-r{robot}"``; cVTF the run's shared
``RunStarted.vt_db`` (design §3.4). At the end every agent reports a Track-Out still under way as
"cut". ``run`` is a module-level function, so a process pool can run it.
"""

from __future__ import annotations

import time

from protocol.messages import (
    BehaviourEvent,
    Command,
    Observation,
    RunRequest,
    RunStarted,
    TrackOutRecord,
)
from services.seeding import robot_rng
from services.tracker.metrics import with_source_distances
from services.tracker.records import RunResult, TrajectoryBuilder
from services.vt_store.fleet_memory import SequenceView, check_run_length, memory_db
from services.vt_store.types import StoreClient


class RunSetupError(ValueError):
    """A request the cores refuse (unknown parameter, bad value): said before any run starts."""


def database_for(started: RunStarted, robot: int, shared: bool) -> str:
    """The VT database a robot reads and writes (design §3.4: cVTF shared, VTF private; a run of
    a fleet-memory sequence names its private ones after the memory, design §6.2)."""
    if shared:
        if started.vt_db is None:
            raise RunSetupError(f"run {started.run} is {started.request.method} but has no vt_db")
        return started.vt_db
    memory = started.request.memory
    return f"{started.run}-r{robot}" if memory is None else memory_db(memory, robot)


def validate(request: RunRequest) -> None:
    """Raise ``RunSetupError`` if the agent or the world would refuse this request's parameters."""
    from services.robot_agent import AgentParams, ParamError
    from services.world_sim.params import WorldParams

    try:
        AgentParams.from_params(request.params, request.method)
    except ParamError as exc:
        raise RunSetupError(f"run {request.run}: {exc}") from None
    try:
        WorldParams.from_params(request.world)
    except ValueError as exc:
        raise RunSetupError(f"run {request.run}: {exc}") from None


def run(
    request: RunRequest, abort_at: int | None = None, store: StoreClient | None = None
) -> RunResult:
    """Run one request to its end in this process and return everything the tracker would store.

    ``abort_at``: abort the run at that cycle, as an ``AbortRun`` over the bus would (tests).
    ``store``: the VT store to use (a fleet-memory sequence's, ``run_sequence``); default a
    fresh one, so the run starts with empty databases (design §5).
    """
    from services.robot_agent import Agent, AgentParams
    from services.vt_store import InprocStore
    from services.world_sim.world import World

    t0 = time.perf_counter()
    world = World(request, sim_id="inproc")
    started: RunStarted = world.started
    params = AgentParams.from_params(request.params, request.method)
    if store is None:
        store = InprocStore(capacity=params.fifo_n)
    briefing = started.briefing()  # the robots are not told where the source is
    agents = {
        s.robot: Agent(
            briefing,
            s.robot,
            params,
            robot_rng(request.seed, s.robot),
            database_for(started, s.robot, params.shared_db) if params.learns else None,
        )
        for s in started.robots
    }
    trackouts: list[TrackOutRecord] = []
    events: list[BehaviourEvent] = []
    traj = TrajectoryBuilder()

    def collect(items: list[BehaviourEvent | TrackOutRecord]) -> None:
        for e in items:
            if isinstance(e, TrackOutRecord):
                trackouts.append(e)
            else:
                events.append(e)

    def cycle(obs: list[Observation]) -> dict[int, Command]:
        commands: dict[int, Command] = {}
        for o in sorted(obs, key=lambda o: o.robot):
            agent = agents[o.robot]
            db = agent.db
            queries = agent.reads_for(o)
            reads = {q: store.near(db, q.x, q.y, q.r, k=o.k) for q in queries} if db else {}
            out = agent.step(o, reads)
            if out.writes is not None and db is not None:
                store.write(db, out.writes)
            commands[o.robot] = out.command
            collect(out.events)
        return commands

    obs = world.reset()
    if world.truth is not None:
        traj.add(world.truth)  # cycle 0: where the robots start
    while world.ended is None:
        if abort_at is not None and obs and obs[0].k >= abort_at:
            world.abort("aborted by request")
            break
        obs, truth = world.step(cycle(obs))
        traj.add(truth)
    # The last cycle's observations (of cycle ended.k) are not stepped: no command is wanted for
    # them, and the agents report a Track-Out under way as cut at ended.k (``finish``). Over the
    # bus the same holds only if the simulator does not publish them, or the agents do not step
    # them before the end message (see the tracker's notes on the acceptance test).
    ended = world.ended
    assert ended is not None
    for robot in sorted(agents):
        collect(agents[robot].finish(ended.k))
    return RunResult(
        request=request,
        started=started,
        trackouts=tuple(with_source_distances(t, started.source) for t in trackouts),
        events=tuple(events),
        trajectory=traj.build(),
        collisions=tuple(traj.collisions),
        ended=ended,
        dropped=(),
        wall_s=time.perf_counter() - t0,
        transport="inproc",
    ).sorted()


def run_sequence(requests: list[RunRequest]) -> list[RunResult]:
    """The runs of one fleet-memory sequence, in order, over one store (design §6.2).

    Run i must name the sequence's memory with ``memory_index`` i; each run reads and writes
    through a ``SequenceView`` (the sequence's clock), so run i starts with what runs 0 to i-1
    left, as over the bus, where the replicated store keeps the named databases.
    """
    from services.robot_agent import AgentParams
    from services.vt_store import InprocStore
    from services.world_sim.params import WorldParams

    if not requests:
        return []
    memory = requests[0].memory
    for i, req in enumerate(requests):
        if req.memory is None or req.memory != memory or req.memory_index != i:
            raise RunSetupError(
                f"run {req.run} is not run {i} of sequence {memory!r} "
                f"(memory={req.memory!r}, memory_index={req.memory_index})"
            )
        check_run_length(req.time_limit_s, WorldParams.from_params(req.world).cycle_s)
    params = AgentParams.from_params(requests[0].params, requests[0].method)
    store = InprocStore(capacity=params.fifo_n)
    return [run(req, store=SequenceView(store, i)) for i, req in enumerate(requests)]
