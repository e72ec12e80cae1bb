"""Campaigns on Dask: one task per combination, on a local cluster or an existing one.

A task is pure: it gets the resolved scenario (a plain dict) and the runner, and returns the
run's summary, or the error that ended it, as a row; it never raises, so one bad run cannot abort
a campaign. A worker that dies takes its task with it: the scheduler reschedules the task on
another worker (up to ``distributed.scheduler.allowed-failures`` times, 3 by default). Ctrl-C or
SIGTERM cancels what has not finished and keeps the rows that have.
"""

from __future__ import annotations

import logging
import os
import signal
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mecanum_hil.mecanum import config
from mecanum_hil.mecanum.errors import CampaignError, MecanumHilError
from mecanum_hil.mecanum.sweep import Plan

log = logging.getLogger(__name__)

CONNECT_TIMEOUT = 10.0
"""How long to wait for an existing scheduler to answer [s]."""
RUN_DIRECTORY_DIGITS = 4


def run_task(
    index: int,
    scenario: dict[str, Any],
    runner: str,
    controller: str,
    noise: bool,
    out: str | None,
) -> dict[str, Any]:
    """One combination, run where the scheduler put it; returns its row (never raises)."""
    from mecanum_hil.deploy.tools.campaign_runs import execute

    started, cpu = time.perf_counter(), time.process_time()
    summary: dict[str, Any] | None = None
    error: str | None = None
    try:
        resolved = config.validate(scenario, f"combination {index}")
        summary = execute(resolved, runner, controller, noise, Path(out) if out else None)
    except MecanumHilError as exc:
        error = str(exc)
    except Exception as exc:  # a run's failure is a result of the campaign, not its end
        error = f"{type(exc).__name__}: {exc}"
    if summary is not None and summary.get("error"):
        error = str(summary["error"])
    return {
        "index": index,
        "summary": summary,
        "error": error,
        "wall_time": time.perf_counter() - started,
        "cpu_time": time.process_time() - cpu,  # of the worker process: what the machine gave
    }


def _warm_up() -> None:
    """Import the runners on a worker, so the first task does not carry the imports."""
    import mecanum_hil.deploy.runs.lockstep
    import mecanum_hil.deploy.tools.simulate  # noqa: F401


def _suspicious(keys: list[str], dask_scheduler: Any = None) -> int:
    """Runs on the scheduler: how many times these tasks were lost with their worker."""
    tasks = dask_scheduler.tasks
    return sum(tasks[key].suspicious for key in keys if key in tasks)


@dataclass
class Cluster:
    """A connected Dask client, and what the campaign reports about where it ran."""

    client: Any
    scheduler: str
    workers: int
    local: bool
    dashboard: str | None = None


@contextmanager
def connect(
    workers: int | None = None, scheduler: str | None = None, dashboard: bool = False
) -> Iterator[Cluster]:
    """A client on a fresh local cluster (127.0.0.1, one thread per worker process), or on the
    existing scheduler at ``scheduler`` (tcp://HOST:PORT); the local cluster ends with the block.
    """
    if scheduler is not None:
        if workers is not None or dashboard:
            raise CampaignError(
                "--workers and --dashboard are for the local cluster, not with --scheduler"
            )
        yield from _existing_cluster(scheduler)
        return
    count = _local_workers(workers, dashboard)
    yield from _local_cluster(count, dashboard)


def _existing_cluster(scheduler: str) -> Iterator[Cluster]:
    """The cluster of the scheduler at ``scheduler`` (tcp://HOST:PORT), yielded once; the client
    closes after."""
    from distributed import Client

    try:
        client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise CampaignError(f"scheduler {scheduler}: cannot connect: {exc}") from None
    try:
        count = len(client.scheduler_info(n_workers=-1)["workers"])
        yield Cluster(client, scheduler, count, local=False)
    finally:
        client.close()


def _local_workers(workers: int | None, dashboard: bool) -> int:
    """How many workers the local cluster starts (``--workers``, default one per CPU), refused
    below 1, and --dashboard refused without bokeh."""
    count = workers if workers is not None else os.cpu_count() or 1
    if count < 1:
        raise CampaignError(f"--workers {count}: must be at least 1")
    if dashboard:
        try:
            import bokeh  # noqa: F401
        except ImportError:
            hint = "pip install 'mecanum-hil[dashboard]'"
            raise CampaignError(f"--dashboard needs bokeh: {hint}") from None
    return count


def _local_cluster(count: int, dashboard: bool) -> Iterator[Cluster]:
    """A fresh local cluster of ``count`` workers and its client, yielded once; both close
    after."""
    from distributed import Client

    cluster = _start_local_cluster(count, dashboard)
    try:
        client = Client(cluster)
        try:
            yield Cluster(
                client,
                cluster.scheduler_address,
                count,
                local=True,
                dashboard=cluster.dashboard_link if dashboard else None,
            )
        finally:
            client.close()
    finally:
        cluster.close()


def _start_local_cluster(count: int, dashboard: bool) -> Any:
    """A LocalCluster of ``count`` single-threaded worker processes on 127.0.0.1, its dashboard
    on a free port if ``dashboard``."""
    from distributed import LocalCluster

    # Ctrl-C at a terminal reaches the whole process group: the workers are started ignoring it,
    # so that only this process reacts (it cancels the campaign and closes them in order).
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return LocalCluster(
            n_workers=count,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0" if dashboard else None,
            # Workers killed while the cluster closes (after Ctrl-C) log errors that say nothing
            # to the user; a worker lost during the campaign shows in sweep.json as retries.
            silence_logs=logging.CRITICAL,
            # The scheduler's HTTP routes (health, metrics) on a free port, not 8787.
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )
    finally:
        signal.signal(signal.SIGINT, previous)


@dataclass
class Outcome:
    """What a campaign produced: rows by combination index, and its own figures."""

    rows: dict[int, dict[str, Any]] = field(default_factory=dict)
    retries: int | None = 0
    interrupted: bool = False
    wall_time: float = 0.0
    """From the first submission to the last row [s]; the cluster's start-up excluded."""


def run_plan(
    cluster: Cluster,
    plan: Plan,
    runs: Path | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> Outcome:
    """Submit every combination, collect the rows as they finish (interruptible)."""
    from distributed import as_completed

    from mecanum_hil.deploy.pacing import termination_as_interrupt

    client = cluster.client
    client.run(_warm_up)
    campaign = uuid.uuid4().hex[:12]  # keys unique on a cluster shared by several campaigns
    outcome = Outcome()
    started = time.perf_counter()
    futures = []
    for combination in plan.combinations:
        out = None
        if runs is not None:
            out = str(runs / f"{combination.index:0{RUN_DIRECTORY_DIGITS}d}")
        futures.append(
            client.submit(
                run_task,
                combination.index,
                combination.scenario,
                plan.runner,
                plan.controller,
                plan.noise,
                out,
                key=f"mecanum-run-{campaign}-{combination.index}",
                pure=False,
            )
        )
    index_of = {future.key: c.index for future, c in zip(futures, plan.combinations, strict=True)}
    try:
        with termination_as_interrupt():
            for future in as_completed(futures):
                row = _row(future, index_of[future.key])
                outcome.rows[row["index"]] = row
                if on_row is not None:
                    on_row(row)
    except KeyboardInterrupt:
        outcome.interrupted = True
        client.cancel([f for f in futures if not f.done()])
    outcome.wall_time = time.perf_counter() - started
    try:
        outcome.retries = client.run_on_scheduler(_suspicious, [f.key for f in futures])
    except Exception as exc:  # a scheduler without the project installed cannot run it
        log.warning("retries not counted: %s", exc)
        outcome.retries = None
    return outcome


def _row(future: Any, index: int) -> dict[str, Any]:
    if future.status == "finished":
        return dict(future.result())
    # Lost with its workers more often than allowed (KilledWorker), or cancelled remotely.
    exception = future.exception() if future.status == "error" else future.status
    return {"index": index, "summary": None, "error": str(exception), "wall_time": None}
