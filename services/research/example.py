"""The research API's example: train a contextual bandit through TrackOut-v0, then evaluate it as
the ``policy`` method against BUS and stay (docs/research_api.md).

    python -m services.research.example --train-episodes 12 --eval-runs 6

Training: linear Thompson sampling (``bandit.LinearTS``) on robot 0 of runs with seeds
``--train-seed`` .. + episodes (the other robots run ``--others``, BUS by default); one round per
Track-Out decision, payoff r / lambda (Eq. 2). Evaluation: a campaign of ``policy`` (every robot
runs the trained posterior mean, loaded from the saved file by ``--set policy=...``), ``bus``
and ``stay`` on common seeds ``--eval-seed`` .., in process, with the campaigns' statistics:
success rate with its Wilson interval, CYS, and paired bootstrap differences over the seeds.
Every seed is a development seed (below 9000). Outputs in ``--out``: the policy (bandit.npy),
summary.json, trackouts.csv and report.md, as ``cpt campaign`` writes them.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from protocol.messages import Field_, Method
from services.experiments import campaign as camp
from services.experiments import inproc, report
from services.experiments.overrides import Overrides
from services.experiments.text import fmt
from services.research.bandit import LinearTS
from services.research.trackout_env import DEV_SEEDS, TrackOutEnv
from services.seeding import training_rng

POLICY_REF = "services.research.bandit:load"
EVAL_METHODS = ("policy", "bus", "stay")
PAIRS = (("policy", "bus"), ("policy", "stay"), ("bus", "stay"))


def train(
    episodes: int, seed: int, *, field: str, others: str, n_robots: int
) -> tuple[LinearTS, list[tuple[int, int, float]]]:
    """The bandit after ``episodes`` runs; per episode (seed, decisions, mean payoff)."""
    env = TrackOutEnv(field=field, others=others, n_robots=n_robots)
    lam = env.params.lambda_cycles
    bandit = LinearTS(n_arms=env.params.n_actions)
    rng = training_rng(seed)  # the Thompson draws (services/seeding.py)
    log = []
    for ep in range(episodes):
        run_seed = seed + ep
        obs, _ = env.reset(seed=run_seed)
        payoffs: list[float] = []
        while obs.any():  # all zeros: the robot has no decision left (reset or terminal)
            arm = bandit.sample_arm(obs, rng)
            nxt, r, term, trunc, _ = env.step(arm)
            bandit.update(obs, arm, float(r) / lam)
            payoffs.append(float(r) / lam)
            obs = nxt
            if term or trunc:
                break
        log.append((run_seed, len(payoffs), float(np.mean(payoffs)) if payoffs else 0.0))
    return bandit, log


def evaluate(
    policy_file: Path, runs: int, seed: int, *, field: str, workers: int, out: Path
) -> dict[str, Any]:
    """A campaign of policy, bus and stay on common seeds; its summary (summary.json)."""
    name = "research-example"
    cells = [camp.Cell(cast(Field_, field), cast(Method, m)) for m in EVAL_METHODS]
    base = Overrides(params={"policy": POLICY_REF, "policy_arg": str(policy_file.resolve())})
    planned = camp.plan(name, cells, runs, seed, base)
    t0 = time.perf_counter()
    results = camp.execute(
        [p.request for p in planned], inproc.run, workers=workers, description="evaluation"
    )
    summary = camp.summarize(
        {"name": name, "kind": "research-example", "runs": runs, "seed": seed},
        planned,
        results,
        seed=seed,
        wall_s=time.perf_counter() - t0,
        pairs=PAIRS,
    )
    report.write_outputs(out, summary, results, title="Research API example: bandit vs BUS, stay")
    return summary


def table(summary: dict[str, Any]) -> list[str]:
    lines = [
        "| method | runs | Track-Outs | sr | sr 95 % CI | CYS mean |",
        "|---|---|---|---|---|---|",
    ]
    for c in summary["cells"]:
        lo, hi = c["sr_ci95"]
        lines.append(
            f"| {c['method']} | {c['runs']} | {c['trackouts']} | {fmt(c['sr'], pct=True)} | "
            f"{fmt(lo, pct=True)} … {fmt(hi, pct=True)} | {fmt(c['cys_mean'])} |"
        )
    lines += [
        "",
        "| A − B | seeds | Δsr | Δsr 95 % CI | P(Δsr ≤ 0) | ΔCYS | ΔCYS 95 % CI |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in summary["paired"]:
        sr, cys = p["sr"], p["cys"]
        lines.append(
            f"| {p['a']} − {p['b']} | {p['seeds']} | {fmt(sr['diff'], pct=True)} | "
            f"{fmt(sr['ci95_lo'], pct=True)} … {fmt(sr['ci95_hi'], pct=True)} | "
            f"{fmt(sr['p_le_0'])} | {fmt(cys['diff'])} | "
            f"{fmt(cys['ci95_lo'])} … {fmt(cys['ci95_hi'])} |"
        )
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m services.research.example", description=__doc__)
    p.add_argument("--train-episodes", type=int, default=12, help="runs to train on")
    p.add_argument("--eval-runs", type=int, default=6, help="runs per method in the evaluation")
    p.add_argument("--train-seed", type=int, default=0, help="first training seed")
    p.add_argument("--eval-seed", type=int, default=1000, help="first evaluation seed")
    p.add_argument("--field", default="S", help="M, S or N")
    p.add_argument("--others", default="bus", help="method of robots 1.. while training")
    p.add_argument("--n-robots", type=int, default=4)
    p.add_argument("--workers", type=int, default=2, help="evaluation runs at once")
    p.add_argument("--out", type=Path, default=Path("research-example"), help="output directory")
    args = p.parse_args(argv)
    for first, n, what in (
        (args.train_seed, args.train_episodes, "training"),
        (args.eval_seed, args.eval_runs, "evaluation"),
    ):
        if first < 0 or first + n > DEV_SEEDS:
            p.error(f"{what} seeds {first}..{first + n - 1}: seeds {DEV_SEEDS}+ are held out")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bandit, log = train(
        args.train_episodes,
        args.train_seed,
        field=args.field,
        others=args.others,
        n_robots=args.n_robots,
    )
    decisions = sum(n for _, n, _ in log)
    t_train = time.perf_counter() - t0
    print(
        f"trained on {len(log)} runs, {decisions} decisions in {t_train:.0f} s "
        f"({decisions / t_train:.1f} decisions/s); plays per arm: {bandit.n.tolist()}"
    )
    policy_file = args.out / "bandit.npy"
    bandit.policy().save(policy_file)
    summary = evaluate(
        policy_file,
        args.eval_runs,
        args.eval_seed,
        field=args.field,
        workers=args.workers,
        out=args.out,
    )
    print(
        f"\nfield {args.field}, seeds {args.eval_seed}..{args.eval_seed + args.eval_runs - 1}, "
        f"{summary['wall_s']:.0f} s:\n"
    )
    print("\n".join(table(summary)))
    print(f"\n-> {args.out}/ (bandit.npy, summary.json, trackouts.csv, report.md)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
