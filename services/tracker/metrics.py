"""The paper's metrics (design §5), pure: from Track-Out records of runs to a campaign cell.

Definitions, and what we chose where design §5 is silent:

- **sr** = successful / completed Track-Outs, pooled over the cell's runs (Fig. 12a shows the
  fraction successes/total). Completed = success or failure; a Track-Out *cut* by the end of the
  run has no outcome and is counted apart (``cut``), never in sr.
- **cys** of a run = mean T_L at re-contact over its successful Track-Outs; a run without one
  has no cys (None) and drops out of the box plot (Fig. 12b). The cell's ``cys_mean`` and
  ``cys_median`` are over runs that have one.
- **rdo** of a successful Track-Out = |end - start| / (|source - start| - |source - end|)
  (Table 1). If it ends less than ``RDO_MIN_GAIN_M`` closer to the source the ratio means nothing
  (it explodes or turns negative): it is left out and counted. A run's rdo is the mean over its
  kept Track-Outs; ``rdo_mean`` is the mean of those per-run means (Table 1 averages per run),
  ``rdo_median`` the median over all kept Track-Outs of the cell (robust to the tail of small
  gains), ``rdo_left_out_share`` = left out / successful.
- **greedy share** = fraction of the learning family's Track-Outs (``Family.learns``: vtf, cvtf, vtf+, cvtf+ and
  learning plug-ins) whose heading the
  epsilon-greedy branch chose (branch "greedy" or its epsilon exploration "explore"), rather than
  the random branch of too few nearby VTs (design §3.5). ``exploit_share`` counts "greedy" alone.
  None for other methods.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from protocol.base import Point
from protocol.messages import TrackOutRecord
from protocol.methods import learns
from services.tracker.bootstrap import bootstrap_rng, mean_ci, ratio_ci

RDO_MIN_GAIN_M = 0.02  # design §5: ends less than 2 cm closer to the source -> no meaningful rdo
EPSILON_GREEDY_BRANCHES = frozenset({"greedy", "explore"})


def with_source_distances(rec: TrackOutRecord, source: Point | None) -> TrackOutRecord:
    """The record with its distances to the source filled in: the robot that sent it does not
    know where the source is (protocol/messages.py ``RunStarted``); whoever records the run
    does. A record that has them already, or a run without a known source, is left as it is."""
    if source is None or rec.source_dist_start_m is not None:
        return rec
    return rec.model_copy(
        update={
            "source_dist_start_m": math.hypot(rec.start.x - source.x, rec.start.y - source.y),
            "source_dist_end_m": math.hypot(rec.end.x - source.x, rec.end.y - source.y),
        }
    )


def source_distances(rec: TrackOutRecord) -> tuple[float, float]:
    """The Track-Out's distances to the source at its start and end (ValueError if they are not
    filled in: a record as the robot sent it, before ``with_source_distances``)."""
    if rec.source_dist_start_m is None or rec.source_dist_end_m is None:
        raise ValueError(f"Track-Out {rec.run}/{rec.robot}/{rec.index} has no source distances")
    return rec.source_dist_start_m, rec.source_dist_end_m


def source_gain_m(rec: TrackOutRecord) -> float:
    """How much closer to the source the Track-Out ended (ValueError as ``source_distances``)."""
    start, end = source_distances(rec)
    return start - end


def trackout_rdo(rec: TrackOutRecord) -> float | None:
    """rdo of one Track-Out (Table 1's definition), or None when its gain is under 2 cm (or
    its distances to the source are not known)."""
    if rec.source_dist_start_m is None or rec.source_dist_end_m is None:
        return None
    gain_m = rec.source_dist_start_m - rec.source_dist_end_m
    if gain_m < RDO_MIN_GAIN_M:
        return None
    travelled_m = math.hypot(rec.end.x - rec.start.x, rec.end.y - rec.start.y)
    return travelled_m / gain_m


@dataclass(frozen=True, slots=True)
class RunMetrics:
    """One run's share of every cell metric; everything a cell needs, nothing of wall time."""

    run: str
    seed: int
    trackouts: int  # completed: success + failure
    successes: int
    cut: int
    cys: float | None
    rdo_values: tuple[float, ...]  # kept rdo of each successful Track-Out
    rdo_left_out: int
    vtf_trackouts: int  # VTF-family Track-Outs, cut ones included (their heading was chosen)
    epsilon_greedy: int  # of those, chosen by the epsilon-greedy branch
    exploit: int  # of those, the greedy choice proper
    collisions: int
    timeout: bool
    end_reason: str

    @property
    def sr(self) -> float | None:
        return self.successes / self.trackouts if self.trackouts else None

    @property
    def rdo(self) -> float | None:
        return statistics.fmean(self.rdo_values) if self.rdo_values else None


def run_metrics(
    run: str,
    seed: int,
    trackouts: Iterable[TrackOutRecord],
    *,
    collisions: int,
    end_reason: str,
) -> RunMetrics:
    recs = list(trackouts)
    done = [r for r in recs if r.outcome != "cut"]
    wins = [r for r in done if r.outcome == "success"]
    rdos = [trackout_rdo(r) for r in wins]
    vtf = [r for r in recs if learns(r.method)]  # the learning family, plug-ins included
    return RunMetrics(
        run=run,
        seed=seed,
        trackouts=len(done),
        successes=len(wins),
        cut=len(recs) - len(done),
        cys=statistics.fmean(r.t_l for r in wins) if wins else None,
        rdo_values=tuple(x for x in rdos if x is not None),
        rdo_left_out=sum(1 for x in rdos if x is None),
        vtf_trackouts=len(vtf),
        epsilon_greedy=sum(1 for r in vtf if r.branch in EPSILON_GREEDY_BRANCHES),
        exploit=sum(1 for r in vtf if r.branch == "greedy"),
        collisions=collisions,
        timeout=end_reason == "timeout",
        end_reason=end_reason,
    )


def _mean(xs: Sequence[float]) -> float | None:
    return statistics.fmean(xs) if xs else None


def _median(xs: Sequence[float]) -> float | None:
    return float(statistics.median(xs)) if xs else None


def _ci(pair: tuple[float, float] | None) -> list[float] | None:
    return [pair[0], pair[1]] if pair is not None else None


def cell_salt(field: str, method: str) -> tuple[int, int]:
    # A stable integer salt per cell (not hash(): that is randomised per process).
    return int.from_bytes(field.encode(), "big"), int.from_bytes(method.encode(), "big")


def cell_summary(
    field: str, method: str, runs: Sequence[RunMetrics], *, seed: int = 0
) -> dict[str, object]:
    """One cell of summary.json (the issue's schema plus greedy share, rdo median and extras).

    ``runs`` in seed order; the per-run lists follow it and hold None where a run has no value.
    """
    runs = sorted(runs, key=lambda m: m.seed)
    trackouts = sum(m.trackouts for m in runs)
    successes = sum(m.successes for m in runs)
    cys_runs = [m.cys for m in runs if m.cys is not None]
    rdo_runs = [m.rdo for m in runs if m.rdo is not None]
    rdo_all = [x for m in runs for x in m.rdo_values]
    left_out = sum(m.rdo_left_out for m in runs)
    vtf_n = sum(m.vtf_trackouts for m in runs)
    salt = cell_salt(field, method)
    sr_ci = ratio_ci(
        [m.successes for m in runs], [m.trackouts for m in runs], bootstrap_rng(seed, 0, *salt)
    )
    cys_ci = mean_ci(cys_runs, bootstrap_rng(seed, 1, *salt))
    return {
        "field": field,
        "method": method,
        "runs": len(runs),
        "trackouts": trackouts,
        "successes": successes,
        "sr": successes / trackouts if trackouts else None,
        "sr_ci95": _ci(sr_ci),
        "cys_mean": _mean(cys_runs),
        "cys_median": _median(cys_runs),
        "cys_per_run": [m.cys for m in runs],
        "rdo_mean": _mean(rdo_runs),
        "rdo_per_run": [m.rdo for m in runs],
        "collisions": sum(m.collisions for m in runs),
        "timeouts": sum(1 for m in runs if m.timeout),
        # -- beyond the schema --
        "greedy_share": (sum(m.epsilon_greedy for m in runs) / vtf_n) if vtf_n else None,
        "exploit_share": (sum(m.exploit for m in runs) / vtf_n) if vtf_n else None,
        "rdo_median": _median(rdo_all),
        "rdo_left_out_share": left_out / successes if successes else None,
        "rdo_kept": len(rdo_all),
        "cut": sum(m.cut for m in runs),
        "cys_ci95": _ci(cys_ci),
        "sr_per_run": [m.sr for m in runs],
        "successes_per_run": [m.successes for m in runs],
        "trackouts_per_run": [m.trackouts for m in runs],
        "seeds": [m.seed for m in runs],
        "end_reasons": [m.end_reason for m in runs],
    }
