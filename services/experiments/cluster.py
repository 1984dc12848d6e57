"""Campaign runs as tasks of a Dask cluster: ``--cluster local|ADDRESS`` (docs/experiments.md,
"On a cluster").

Each unit of a campaign, one run or one fleet-memory sequence of K runs (design §6.2), is one
task, ``run_unit``: the in-process cores (``inproc.run``, ``inproc.run_sequence``), pure: the
requests (seed and settings) in, the run records out. Workers hold no state of ours and never
open runs.sqlite; the campaign process writes each result as its task completes
(``campaign.execute``), so the database and the summary are those of ``--transport inproc``.

A task's key is the run's identity (the first run's id and a digest of every request of the
unit), so the scheduler holds at most one task per run: a task resubmitted under the same key
(a second client, a resumed campaign while the first one's task is still known) is the same
task, and its result reaches this process once. Losing a worker is the scheduler's business: it
moves the worker's tasks to the others (at most ``distributed.scheduler.allowed-failures`` times
per task, then the campaign fails with the run named). Ctrl-C cancels every task still queued or
under way; the results written so far stay, each in its own transaction.

``local`` starts a ``LocalCluster`` of ``--workers`` processes of one thread each (the cores are
single-threaded Python), scheduler and workers on 127.0.0.1; an address joins a running
scheduler whose workers were started by ``dask worker ADDRESS --nthreads 1`` on any host that
has the project installed.
"""

from __future__ import annotations

import hashlib
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from protocol.messages import RunRequest
from services.experiments.campaign import RunControlError
from services.tracker.records import RunResult

LOCAL = "local"


class ClusterError(RunControlError):
    """The cluster could not be reached, or a task failed there; the message says which run."""


def run_unit(requests: list[RunRequest]) -> list[RunResult]:
    """One task: one run, or the runs of one fleet-memory sequence in order (design §6.2)."""
    from services.experiments import inproc

    if len(requests) == 1 and requests[0].memory is None:
        return [inproc.run(requests[0])]
    return inproc.run_sequence(requests)


def task_key(unit: Sequence[RunRequest]) -> str:
    """The task's key: the run's id (readable on the dashboard) and a digest of its requests,
    so two different requests under one id (a changed setting) never share a task."""
    digest = hashlib.sha256("\n".join(r.model_dump_json() for r in unit).encode()).hexdigest()
    return f"cpt-run-{unit[0].run}-{digest[:16]}"


class ClusterRunner:
    """A client of one scheduler: runs a campaign's units as tasks and cancels them."""

    def __init__(self, client: Any) -> None:
        self.client = client
        self._futures: list[Any] = []

    @property
    def dashboard_link(self) -> str | None:
        """The scheduler's dashboard, if it has bokeh (its HTTP server runs either way, but
        without bokeh it only says to install it)."""
        versions = self.client.get_versions(packages=["bokeh"])
        if versions.get("scheduler", {}).get("packages", {}).get("bokeh") is None:
            return None
        link = self.client.dashboard_link
        return None if link is None else str(link)

    def workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def run_units(
        self, todo: Sequence[list[RunRequest]], finished: Callable[[RunResult], None]
    ) -> None:
        """Every unit as one task; ``finished`` gets each result in the order tasks complete."""
        from distributed import as_completed

        self._futures = [
            self.client.submit(run_unit, unit, key=task_key(unit), pure=False) for unit in todo
        ]
        # Ctrl-C is noted by a handler and acted on here: raised from the signal itself it can land
        # inside Dask's garbage-collection callback, which swallows it ("Exception ignored in"),
        # and the campaign then ran on to its end (seen in CI).
        interrupted = threading.Event()
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, lambda *_: interrupted.set()) if main else None
        try:
            pending = as_completed(self._futures)
            while True:
                if interrupted.is_set():
                    raise KeyboardInterrupt
                batch = pending.next_batch(block=False)
                if not batch:
                    if pending.is_empty():
                        break
                    time.sleep(0.05)
                    continue
                for fut in batch:
                    self._collect(fut, finished)
        except BaseException:
            self.cancel_all()
            raise
        finally:
            if main:
                signal.signal(signal.SIGINT, old)
            self._futures = []

    @staticmethod
    def _collect(fut: Any, finished: Callable[[RunResult], None]) -> None:
        try:
            results: list[RunResult] = fut.result()
        except Exception as exc:
            raise ClusterError(f"task {fut.key}: {type(exc).__name__}: {exc}") from exc
        for result in results:
            finished(result)
        fut.release()

    def cancel_all(self) -> None:
        """Cancel every task of this campaign still queued or under way."""
        if self._futures:
            self.client.cancel(self._futures, force=True)


CLOSE_TIMEOUT_S = 10.0  # a client's or a local cluster's close, at most


@contextmanager
def local_cluster(workers: int) -> Iterator[str]:
    """A ``LocalCluster`` of ``workers`` single-threaded processes on 127.0.0.1; yields the
    scheduler's address. The scheduler's HTTP server (the dashboard with bokeh, the ``dashboard``
    extra) is on a free loopback port: Dask's default, 8787, may be taken by another cluster."""
    from distributed import LocalCluster

    cluster = LocalCluster(
        n_workers=max(1, workers),
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address="127.0.0.1:0",
        worker_dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    try:
        yield str(cluster.scheduler_address)
    finally:
        # Bounded: after a Ctrl-C to the whole process group the nannies' workers are gone, and
        # an unbounded close waited on them for minutes on a loaded machine.
        cluster.close(timeout=CLOSE_TIMEOUT_S)


@contextmanager
def _scheduler(spec: str, workers: int) -> Iterator[str]:
    if spec != LOCAL:
        yield spec
        return
    with local_cluster(workers) as address:
        yield address


@contextmanager
def connect(spec: str, workers: int, *, announce: bool = True) -> Iterator[ClusterRunner]:
    """A runner on the cluster of ``spec`` (``local``: started for the block; else a scheduler
    address such as ``tcp://10.0.0.5:8786``). Prints the scheduler, its workers and the
    dashboard's link (if the scheduler has one) on stderr."""
    with _scheduler(spec, workers) as address:
        from distributed import Client

        try:
            client = Client(address, timeout="30s")
        except OSError as exc:
            raise ClusterError(f"cannot reach the scheduler at {address}: {exc}") from None
        try:
            runner = ClusterRunner(client)
            if announce:
                n = runner.workers()
                link = runner.dashboard_link
                print(
                    f"cluster {address}: {n} worker{'s' if n != 1 else ''}"
                    + ("" if n else " yet (tasks wait for the first)")
                    + (f"; dashboard {link}" if link else ""),
                    file=sys.stderr,
                    flush=True,
                )
            yield runner
        finally:
            client.close(timeout=CLOSE_TIMEOUT_S)
