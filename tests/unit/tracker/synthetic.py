"""Synthetic runs for testing the tracker's orchestration, figures and reports without a world.

``fake_run`` turns a RunRequest into a plausible RunResult deterministically from its seed: robots
walk from their start towards the source and make Track-Outs whose success odds depend on the
method, so cells differ and paired differences have something to find.
"""

from __future__ import annotations

import math

import numpy as np

from protocol.base import Point
from protocol.messages import (
    Collision,
    RobotSetup,
    RunEnded,
    RunRequest,
    RunStarted,
    TrackOutRecord,
)
from services.tracker.records import RunResult, Trajectory

SOURCE = Point(x=1.0, y=2.5)
ODDS = {"bus": 0.3, "rbus": 0.3, "vtf": 0.45, "cvtf": 0.55, "stay": 0.2, "vtf+": 0.5, "cvtf+": 0.6}


def fake_run(req: RunRequest) -> RunResult:
    rng = np.random.default_rng([req.seed, 99])
    n = req.n_robots
    setups = [
        RobotSetup(robot=i, start=Point(x=6.0, y=1.6 + 0.6 * i), end=Point(x=0.4, y=0.4 + 0.6 * i))
        for i in range(n)
    ]
    started = RunStarted(
        run=req.run,
        sim="fake",
        request=req,
        source=SOURCE,
        robots=setups,
        vt_db=f"{req.run}-db" if req.method.startswith("cvtf") else None,
    )
    steps = 120
    xy: dict[int, tuple[tuple[float, float], ...]] = {}
    recs: list[TrackOutRecord] = []
    for s in setups:
        pts = []
        for k in range(steps):
            f = k / (steps - 1)
            pts.append(
                (
                    s.start.x + f * (SOURCE.x - s.start.x) + 0.1 * math.sin(k / 5 + s.robot),
                    s.start.y + f * (SOURCE.y - s.start.y),
                )
            )
        xy[s.robot] = tuple(pts)
        for j in range(int(rng.integers(0, 6))):
            k0 = 10 + 18 * j
            if k0 + 18 >= steps:
                break
            win = rng.random() < ODDS[req.method]
            t_l = int(rng.integers(4, 18)) if win else 18
            k1 = k0 + t_l
            a, b = pts[k0], pts[k1]
            recs.append(
                TrackOutRecord(
                    run=req.run,
                    robot=s.robot,
                    index=j,
                    method=req.method,
                    k_start=k0,
                    k_end=k1,
                    outcome="success" if win else "failure",
                    t_l=t_l,
                    bias_rad=float(rng.uniform(-1.5, 1.5)),
                    branch="greedy"
                    if req.method in ("vtf", "cvtf", "vtf+", "cvtf+") and j % 2
                    else "random"
                    if req.method in ("vtf", "cvtf", "vtf+", "cvtf+")
                    else "fixed",
                    start=Point(x=a[0], y=a[1]),
                    end=Point(x=b[0], y=b[1]),
                    source_dist_start_m=math.dist(a, (SOURCE.x, SOURCE.y)),
                    source_dist_end_m=math.dist(b, (SOURCE.x, SOURCE.y)),
                    psi_l_rad=0.0,
                )
            )
    timeout = req.seed % 5 == 4
    return RunResult(
        request=req,
        started=started,
        trackouts=tuple(recs),
        events=(),
        trajectory=Trajectory(k=tuple(range(steps)), xy=xy),
        collisions=((5, Collision(a=0, b=1, x=3.0, y=2.0)),) if req.seed % 3 == 0 else (),
        ended=RunEnded(
            run=req.run,
            k=steps - 1,
            t_s=(steps - 1) * 0.5,
            reason="timeout" if timeout else "all_home",
        ),
        wall_s=0.01,
    )
