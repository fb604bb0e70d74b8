"""Run a campaign on Dask (dask.distributed): a local cluster of worker processes by default, or
an existing scheduler. Trials go to the workers in batches sized from their measured cost;
each finished batch is written to a :class:`~fleetctl.campaign.store.ResultStore` as one part;
a resumed campaign runs only the trials missing from the store.

Trial k of a campaign runs grid point ``k mod G`` (G = number of grid points) with seed
``trial_seed(campaign_seed, k)``, so results are identical whatever the number of workers, the
batching, the completion order, or interruptions.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from fleetctl.campaign.store import ResultStore
from fleetctl.campaign.trial import CampaignWork, compiled_engine, run_batch, warm_up
from fleetctl.campaign.vary import Vary, grid, validate_grid
from fleetctl.errors import CampaignError, UsageError


@dataclass
class CampaignSpec:
    """What a campaign runs. ``varies`` define the grid; ``trials`` is the total number of trials
    (spread evenly over the grid points)."""

    mission_path: str
    trials: int
    varies: list[Vary] = field(default_factory=list)
    seed: int | None = None
    collision_distance: float | None = None
    alignment_tol: float = 0.05
    engine: str = "auto"

    def to_manifest(self, mission) -> dict:
        return {
            "version": 1,
            "mission_path": self.mission_path,
            "mission": mission.to_dict(),
            "trials": self.trials,
            "varies": [{"path": v.path, "values": list(v.values)} for v in self.varies],
            "seed": self.seed if self.seed is not None else int(mission.model.seed),
            "thresholds": self.thresholds(mission),
            "engine": self.engine,
        }

    def thresholds(self, mission) -> dict[str, float]:
        cd = self.collision_distance
        if cd is None:
            cd = float(mission.model.flight.min_separation)
        return {"collision_distance": float(cd), "alignment_tol": float(self.alignment_tol)}


@dataclass
class CampaignOutcome:
    """What happened: trials finished now and before, failures, wall time, throughput."""

    out: Path
    total: int
    done_before: int
    done_now: int
    failed_chunks: int
    wall_s: float

    @property
    def complete(self) -> bool:
        return self.done_before + self.done_now >= self.total

    @property
    def trials_per_s(self) -> float:
        return self.done_now / self.wall_s if self.wall_s > 0 else 0.0


def work_of(manifest: dict, mission, token: str = "") -> CampaignWork:
    """The :class:`~fleetctl.campaign.trial.CampaignWork` of a manifest (its mission object given)."""
    varies = [Vary(v["path"], tuple(v["values"])) for v in manifest["varies"]]
    points = tuple(grid(varies)) if varies else ({},)
    return CampaignWork(mission, points, int(manifest["seed"]), dict(manifest["thresholds"]),
                        manifest.get("engine", "auto"), token)


def plan(manifest: dict) -> list[tuple[int, int, dict[str, Any], int]]:
    """All trials of a manifest as ``(trial, combo, params, seed)``."""
    work = work_of(manifest, None)
    return [work.item(k) for k in range(manifest["trials"])]


class BatchSizer:
    """Trials per Dask task, from the measured cost of the trials finished so far.

    ``fixed`` (``--chunk``): always that many. Otherwise the first batches (before any has been
    measured) hold ``first`` trials; then a batch holds ``target_s`` CPU seconds of work at the mean
    measured CPU cost per trial, and at most 1/``tail`` of the trials not yet handed out per worker slot, so
    that batches shrink towards the end and the workers finish together. Always 1..``cap``.
    """

    def __init__(self, fixed: int | None = None, target_s: float = 0.5, first: int = 2,
                 tail: int = 4, cap: int = 10_000):
        self.fixed, self.target_s, self.first, self.tail, self.cap = fixed, target_s, first, tail, cap
        self.trials = 0
        self.busy_s = 0.0

    def observe(self, n: int, busy_s: float) -> None:
        """A batch of ``n`` trials took ``busy_s`` CPU seconds of trial work."""
        self.trials += n
        self.busy_s += busy_s

    @property
    def cost_s(self) -> float | None:
        """Mean seconds per trial measured so far (None before the first batch)."""
        return self.busy_s / self.trials if self.trials else None

    def size(self, remaining: int, slots: int) -> int:
        """Trials in the next batch, ``remaining`` trials not yet handed out, ``slots`` worker threads."""
        if self.fixed:
            return self.fixed
        if self.cost_s is None:
            n = self.first
        else:
            n = int(self.target_s / max(self.cost_s, 1e-9))
            n = min(n, -(-remaining // (self.tail * max(1, slots))))
        return max(1, min(n, self.cap))


# Dask settings of the local cluster (scheduler, nannies and client in this process, workers in
# their own): no statistical profiler (it samples every thread's stack every 10 ms), and an event
# loop health check every 1 s instead of every 20 ms (with 2 workers it alone cost 2-3 % of a
# core in this process and 1 % in each idle worker; benchmarks/profile_sweep.py).
LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s"}


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None, timeout_s: float = 10.0):
    """A Dask client: to ``scheduler`` if given, else to a new LocalCluster of ``workers``
    single-threaded worker processes (default: one per core) with :data:`LOCAL_CLUSTER_CONFIG`."""
    import os

    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{timeout_s}s")
        except (OSError, TimeoutError) as e:
            raise CampaignError(f"cannot reach Dask scheduler {scheduler}: {e}") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # the workers are started ignoring SIGINT (a spawned Python keeps an ignored SIGINT ignored):
    # Ctrl-C in a terminal reaches the whole process group, and the campaign's own process is
    # the one that stops them, after the finished batches are on disk
    with dask.config.set(LOCAL_CLUSTER_CONFIG), _sigint_ignored():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=40)
        client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored in this process (and so in the processes it spawns) for the block; a no-op
    off the main thread."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def _quiet_dask():
    """Dask's and tornado's loggers silenced for the block: after a Ctrl-C the client tears
    down futures that were still running, and Dask logs each of them as an error with a
    traceback."""
    import logging

    # Dask's logging config gives some children their own levels (tornado.application: error)
    names = ["distributed", "tornado"] + [n for n in logging.root.manager.loggerDict
                                          if n.split(".")[0] in ("distributed", "tornado")]
    loggers = [logging.getLogger(n) for n in dict.fromkeys(names)]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, lv in zip(loggers, levels):
            lg.setLevel(lv)


def _slots(client, default: int = 1) -> int:
    """Worker threads the scheduler knows of now (at least 1; ``default`` if it cannot say)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # scheduler busy or gone: keep the last value
        return default


def run_campaign(out: str | Path, mission, manifest: dict, *, scheduler: str | None = None,
                 workers: int | None = None, chunk: int | None = None,
                 on_progress: Callable[[int, int], None] | None = None,
                 client=None, scheduler_timeout: float = 10.0, target_s: float = 0.5,
                 in_flight: int = 2) -> CampaignOutcome:
    """Run (or resume) the campaign described by ``manifest`` into ``out``.

    Trials already in the store are skipped. The rest go to the workers in batches of trial
    indices (:class:`BatchSizer`: ``chunk`` trials each if given, else about ``target_s`` seconds
    of measured work), ``in_flight`` batches per worker thread at a time so a worker never waits
    for the round trip; each finished batch is written at once as one Parquet part.
    ``on_progress(done, total)`` is called as batches finish. A batch that fails (its worker died
    more often than Dask allows, or it raised) is reported in the outcome; its trials stay
    unfinished for a later ``--resume``. ``client``: an existing Dask client to use instead of
    making one (tests, notebooks, benchmarks).
    """
    import uuid
    from collections import deque

    from dask.distributed import as_completed

    if chunk is not None and chunk < 1:
        raise UsageError(f"--chunk {chunk}: must be at least 1")
    store = ResultStore(out)
    if not store.exists():
        store.write_manifest(manifest)
    total = int(manifest["trials"])
    finished = store.finished_trials()
    todo = deque(k for k in range(total) if k not in finished)
    done_before = total - len(todo)
    if on_progress:
        on_progress(done_before, total)
    work = work_of(manifest, mission, uuid.uuid4().hex)
    if todo:
        warm_up(mission, work.engine)  # fills numba's cache before the workers load it
    t0 = time.perf_counter()
    done_now = failed = 0
    if todo:
        ctx = contextlib.nullcontext(client) if client is not None else dask_client(scheduler, workers, scheduler_timeout)
        quiet = contextlib.ExitStack()
        with quiet, ctx as client:
            sizer = BatchSizer(chunk, target_s)
            slots = _slots(client)
            checked = time.perf_counter()
            wfut = client.scatter(work, broadcast=True)
            # results come with the futures (no second round trip per batch); a failed batch
            # yields its exception instead of raising
            queue = as_completed(with_results=True, raise_errors=False)
            pending: set = set()

            def submit() -> None:
                n = sizer.size(len(todo), slots)
                batch = [todo.popleft() for _ in range(min(n, len(todo)))]
                fut = client.submit(run_batch, wfut, batch, pure=False)
                pending.add(fut)
                queue.add(fut)

            try:
                while todo and len(pending) < in_flight * slots:
                    submit()
                for fut, result in queue:
                    pending.discard(fut)
                    ok = fut.status == "finished"
                    fut.release()
                    if not ok:  # KilledWorker or a bug in one batch: keep going
                        failed += 1
                    else:
                        rows, busy = result
                        store.append(rows)
                        sizer.observe(len(rows), busy)
                        done_now += len(rows)
                        if on_progress:
                            on_progress(done_before + done_now, total)
                    if todo and time.perf_counter() - checked > 2.0:  # workers may join or leave
                        slots, checked = _slots(client, slots), time.perf_counter()
                    while todo and len(pending) < in_flight * slots:
                        submit()
            except BaseException:
                # Ctrl-C (or a failure of this process): every finished batch is on disk; the
                # running ones are dropped without Dask logging each as an error
                quiet.enter_context(_quiet_dask())
                with contextlib.suppress(Exception):
                    queue.clear()
                    client.cancel(list(pending), force=True)
                raise
    wall = time.perf_counter() - t0
    outcome = CampaignOutcome(Path(out), total, done_before, done_now, failed, wall)
    if outcome.complete:
        store.consolidate()
    return outcome


def new_manifest(spec: CampaignSpec, mission) -> dict:
    """Validate the grid against the mission and build the manifest of a new campaign."""
    if spec.trials < 1:
        raise UsageError("--trials must be at least 1")
    if spec.engine not in ("auto", "compiled", "reference"):
        raise UsageError(f"--engine {spec.engine!r}: expected auto, compiled or reference")
    if spec.engine == "compiled" and not compiled_engine().supports(mission):
        raise UsageError(f"--engine compiled covers law flocking with one sensing radius, no obstacles and no "
                         f"communication model; {spec.mission_path} has law {mission.model.law}"
                         + (" and a network section" if mission.model.law == "flocking" else ""))
    points = grid(spec.varies) if spec.varies else [{}]
    validate_grid(mission, points)
    if spec.engine == "compiled":
        for point in points:
            if not compiled_engine().supports(mission.with_overrides(point)):
                shown = ", ".join(f"{k}={v}" for k, v in point.items())
                raise UsageError(f"--vary {shown}: --engine compiled has no communication model (network "
                                 f"latency, loss, range, rate); use --engine auto or reference")
    return spec.to_manifest(mission)
