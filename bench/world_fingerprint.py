"""A seeded fingerprint of the world core: one SHA-256 over every message of a few whole runs.

Speed work on the physics (plume, wind, sensors, bodies) must leave every bit of every run
unchanged: the world's tests and the committed study numbers depend on it. Run this before and
after a change; the digests must match.

Each run: fields M, S and N, 4 and 24 robots (the second a crowd that takes the contact-checked
path), seeds 1 and 2, 120 simulated seconds, every robot driving a fixed weave of commands
that depends on its observation (so any change in what it senses changes where it goes).

    .venv/bin/python bench/world_fingerprint.py          # about 10 s
"""

from __future__ import annotations

import hashlib
import math

from protocol.messages import Command, RunRequest
from services.world_sim.world import World

_CASES = [(f, n, s) for f in ("M", "S", "N") for n in (4, 24) for s in (1, 2)]


def fingerprint(field: str, n_robots: int, seed: int, sim_s: float = 120.0) -> str:
    """Hex SHA-256 of the JSON of every observation and truth frame of one run."""
    req = RunRequest(
        run="fp", field=field, method="stay", n_robots=n_robots, seed=seed, time_limit_s=sim_s
    )
    w = World(req)
    h = hashlib.sha256()
    obs = w.reset()
    while w.ended is None:
        for o in obs:
            h.update(o.model_dump_json().encode())
        cmds = {
            o.robot: Command(
                run="fp",
                robot=o.robot,
                k=o.k,
                v_m_s=0.1 * math.sin(0.05 * o.k + o.robot) + 0.001 * (o.gas % 7.0),
                omega_rad_s=0.3 * math.cos(0.07 * o.k) + 0.05 * o.wind_rel_u,
                done=o.k > 200 and o.robot % 5 == 0,
            )
            for o in obs
        }
        obs, truth = w.step(cmds)
        h.update(truth.model_dump_json().encode())
    return h.hexdigest()


def main() -> None:
    total = hashlib.sha256()
    for field, n, seed in _CASES:
        digest = fingerprint(field, n, seed)
        total.update(digest.encode())
        print(f"  field {field}  {n:3d} robots  seed {seed}: {digest[:16]}")
    print(f"world fingerprint: {total.hexdigest()}")


if __name__ == "__main__":
    main()
