"""A child that dies with its supervisor: ``cpt up``'s children must not outlive a ``kill -9``.

A supervisor that is killed outright (SIGKILL, the OOM killer) runs no clean-up, and children in
their own sessions (so that a terminal's Ctrl-C reaches only the supervisor) kept running as
orphans: a router still on 7447, replicas, world, agents, so the next ``cpt up`` met a half-alive
system. The supervisor names itself in ``CPT_PARENT_PID``; a child that finds it asks
the Linux kernel for SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``), which stops it
through its ordinary graceful path, and stops at once if that parent is already gone. Elsewhere
(no prctl) it does nothing.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PARENT_ENV = "CPT_PARENT_PID"
PR_SET_PDEATHSIG = 1


def die_with_parent() -> bool:
    """Arm the lifeline if the supervisor asked for one; True if armed."""
    expected = os.environ.get(PARENT_ENV)
    if not expected or not expected.isdigit():
        return False
    return die_with(int(expected))


def die_with(parent: int) -> bool:
    """SIGTERM to this process when ``parent`` (the process that started it) dies; True if armed.

    Also a campaign's pool workers' initializer (services/experiments/campaign.py): a campaign
    killed outright must not leave its workers waiting on a queue nobody will fill."""
    if sys.platform != "linux":
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        return False
    if os.getppid() != parent:  # the parent died before the lifeline was armed
        os.kill(os.getpid(), signal.SIGTERM)
    return True


def parent_env() -> dict[str, str]:
    """What a supervisor adds to its children's environment."""
    return {PARENT_ENV: str(os.getpid())}
