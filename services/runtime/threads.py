"""A service's own worker thread, awaited from the loop: the world's and the agents' cycle
threads (docs/performance.md, section 8.7).

``await run_in_thread(work, name=..., stop=..., stop_wait_s=...)`` runs ``work()`` in a daemon
thread and returns when it does, raising what it raised. A task cancelled meanwhile (a run's
abort or end, the service's stop) calls ``stop()`` (which must make ``work`` return soon: an
item in its inbox) and waits up to ``stop_wait_s`` for it before the cancellation goes on, so
that what the thread was doing (a step, a batch's command and events) is finished first.
Without ``stop`` (the world's warm-up, which cannot be asked), a cancellation goes on at once
and leaves the daemon thread to end by itself.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Callable


async def run_in_thread(
    work: Callable[[], None],
    *,
    name: str,
    stop: Callable[[], None] | None = None,
    stop_wait_s: float = 0.0,
) -> None:
    loop = asyncio.get_running_loop()
    done: asyncio.Future[BaseException | None] = loop.create_future()

    def settle(outcome: BaseException | None) -> None:
        if not done.done():
            done.set_result(outcome)

    def body() -> None:
        outcome: BaseException | None = None
        try:
            work()
        except BaseException as exc:  # handed to the task, which raises it
            outcome = exc
        with contextlib.suppress(RuntimeError):  # the loop has closed: stopping
            loop.call_soon_threadsafe(settle, outcome)

    threading.Thread(target=body, name=name, daemon=True).start()
    try:
        outcome = await asyncio.shield(done)
    except asyncio.CancelledError:
        if stop is None:
            raise
        stop()
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.shield(done), stop_wait_s)
        raise
    if outcome is not None:
        raise outcome
