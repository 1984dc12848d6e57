"""The tracker's own CPU per run, truth frames stored as JSON against as the bytes that arrived.

    .venv/bin/python bench/tracker_store.py [--field S --method cvtf --seed 1 --rounds 5]

The tracker's share of a bus campaign is under a sixth of the deployment's CPU, and the machine's
noise moves a whole deployment's figure by more than that (docs/performance.md section 8), so
``bench/bus_cuts.py --cuts tracker`` sees the cut only in the tracker's own line. This script
times the tracker's core alone, in one process: one run (made in process, then turned into the
bytes a simulator publishes: a truth frame per cycle, the robots' Track-Outs and events) goes
through ``Collector`` and a ``RunStore`` file as the service does it: each message decoded and
stored on arrival, a commit every ``--commit-every`` frames (a campaign's cycles run at about
150/s and the service commits every 0.5 s), the run's end finalised, and its ``tracker/run``
reply packed. Both sides alternate within each round, on fresh databases:

- ``json``, the tracker before: each frame decoded into its message and stored as its
  ``model_dump_json``, parsed back by pydantic at the end; the reply's result parsed back from
  the stored text through the models and dumped again;
- ``wire``, the tracker now: each frame checked by the compiled path (no message built) and
  stored as its bytes, read back at the end by storage.py's msgspec Struct; the reply's result
  the JSON kept in memory when the run was stored.

The phases are where the cuts fall: ``arrive`` (storing the bytes), ``end`` (reading them back)
and ``reply``. It prints the CPU (``time.process_time``) of each phase per cycle, the medians
over the rounds, and whether both gave the same ``RunResult`` JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from protocol.codec import check_fast, decode, encode, unpack
from protocol.keys import TrackerRun
from protocol.messages import (
    BehaviourEvent,
    RobotTruth,
    RunEnded,
    RunRequest,
    RunStarted,
    TrackOutRecord,
    TruthFrame,
)
from services.experiments import inproc
from services.tracker.collector import Collector
from services.tracker.records import RunResult
from services.tracker.service import pack
from services.tracker.storage import RunStore

PHASES = ("arrive", "end", "reply")


def wire_of(res: RunResult) -> tuple[bytes, list[bytes], list[bytes], bytes]:
    """The run as a simulator and its agents publish it: announce, frames, records, end."""
    frames = []
    for i, k in enumerate(res.trajectory.k):
        robots = [
            RobotTruth(
                robot=r,
                x=pts[i][0],
                y=pts[i][1],
                theta=0.1 * r,
                conc=0.25,
                gas=0.5,
                wind_u=0.3,
                wind_v=-0.05,
            )
            for r, pts in res.trajectory.xy.items()
        ]
        hits = [c for kc, c in res.collisions if kc == k]
        frames.append(
            encode(TruthFrame(run=res.run, k=k, t_s=k * 0.5, robots=robots, collisions=hits))
        )
    records = [encode(r) for r in (*res.trackouts, *res.events)]
    return encode(res.started), frames, records, encode(res.ended)


def one_side(
    db: Path, wire: tuple[bytes, list[bytes], list[bytes], bytes], keep: bool, every: int
) -> tuple[dict[str, float], str]:
    """CPU seconds of each phase through a fresh store, and the reply's RunResult JSON."""
    announce, frames, records, end = wire
    col = Collector(RunStore(db))
    cpu: dict[str, float] = {}
    t0 = time.process_time()
    started = decode(announce, expect=(RunStarted,))
    col.on_announce(started)
    for n, body in enumerate(frames, 1):
        if keep:  # the service's way: the compiled path's check, the bytes kept
            fields = check_fast(body, TruthFrame)
            assert fields is not None, "our encoder's bytes take the compiled path"
            col.on_wire_truth(fields.run, fields.k, body)
        else:  # before: every sample decoded, the frame stored as its JSON
            col.on_truth(decode(body, expect=(TruthFrame,)))
        if n % every == 0:
            col.store.commit()
    for body in records:
        rec = decode(body, expect=(TrackOutRecord, BehaviourEvent))
        assert isinstance(rec, TrackOutRecord | BehaviourEvent)
        col.on_event(rec)
    col.store.commit()
    t1 = time.process_time()
    col.on_end(decode(end, expect=(RunEnded,)))
    col.finalise(started.run)
    t2 = time.process_time()
    if keep:
        reply = pack(col.answer(TrackerRun(started.run)))  # from the JSON kept in memory
    else:  # before: the stored text parsed back through the models and dumped again
        again = col.store.get_result(started.run)
        assert again is not None
        reply = pack({"run": started.run, "status": "ended", "result": again.to_json()})
    t3 = time.process_time()
    col.store.close()
    cpu = {"arrive": t1 - t0, "end": t2 - t1, "reply": t3 - t2}
    return cpu, json.dumps(unpack(reply)["result"])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--field", default="S")
    p.add_argument("--method", default="cvtf")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--commit-every", type=int, default=75)
    args = p.parse_args()
    res = inproc.run(
        RunRequest(run="bench-t", field=args.field, method=args.method, seed=args.seed)
    )
    wire = wire_of(res)
    cycles = len(wire[1])
    print(
        f"load average {os.getloadavg()[0]:.1f}; one run: {args.field} {args.method} seed "
        f"{args.seed}, {cycles} frames of {len(res.trajectory.xy)} robots, {len(wire[2])} records"
    )
    per: dict[str, dict[str, list[float]]] = {
        s: {ph: [] for ph in PHASES} for s in ("json", "wire")
    }
    same = True
    with tempfile.TemporaryDirectory(prefix="cpt-bench-tracker-") as tmp:
        for r in range(args.rounds):
            sides = ("json", "wire") if r % 2 == 0 else ("wire", "json")
            texts = {}
            for side in sides:
                cpu, texts[side] = one_side(
                    Path(tmp) / f"{side}-{r}.sqlite", wire, side == "wire", args.commit_every
                )
                for ph in PHASES:
                    per[side][ph].append(1e6 * cpu[ph] / cycles)
            same = same and texts["json"] == texts["wire"]
            print(
                f"  round {r + 1} (load {os.getloadavg()[0]:.1f}): "
                + "; ".join(
                    f"{s} "
                    + " + ".join(f"{ph} {per[s][ph][-1]:.0f}" for ph in PHASES)
                    + f" = {sum(per[s][ph][-1] for ph in PHASES):.0f} us/cycle"
                    for s in ("json", "wire")
                )
            )
    med = {s: {ph: statistics.median(v) for ph, v in per[s].items()} for s in per}
    tot = {s: sum(med[s].values()) for s in med}
    for s in ("json", "wire"):
        print(
            f"  {s}: median us/cycle "
            + ", ".join(f"{ph} {med[s][ph]:.1f}" for ph in PHASES)
            + f"; total {tot[s]:.1f}"
        )
    print(
        f"  wire against json: {100 * (tot['wire'] - tot['json']) / tot['json']:+.0f} % of the "
        f"tracker core's CPU per cycle; RunResult JSON identical: {same}"
    )


if __name__ == "__main__":
    main()
