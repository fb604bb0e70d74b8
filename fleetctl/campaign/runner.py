"""Run a campaign on Dask (dask.distributed): a local cluster of worker processes by default, or
an existing scheduler. Results stream into a :class:`~fleetctl.campaign.store.ResultStore` as
trials finish; a resumed campaign skips finished trials.

Trial k of a campaign runs grid point ``k mod G`` (G = number of grid points) with seed
``trial_seed(campaign_seed, k)``, so results are identical whatever the number of workers, the
completion order, or interruptions.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from fleetctl.campaign.seeds import trial_seed
from fleetctl.campaign.store import ResultStore
from fleetctl.campaign.trial import run_chunk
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


def plan(manifest: dict) -> list[tuple[int, int, dict[str, Any], int]]:
    """All trials of a manifest as ``(trial, combo, params, seed)``."""
    varies = [Vary(v["path"], tuple(v["values"])) for v in manifest["varies"]]
    points = grid(varies) if varies else [{}]
    G = len(points)
    return [(k, k % G, points[k % G], trial_seed(manifest["seed"], k)) for k in range(manifest["trials"])]


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None, timeout_s: float = 10.0):
    """A Dask client: to ``scheduler`` if given, else to a new LocalCluster of ``workers``
    single-threaded worker processes (default: one per core)."""
    import os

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
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run_campaign(out: str | Path, mission, manifest: dict, *, scheduler: str | None = None,
                 workers: int | None = None, chunk: int | None = None,
                 on_progress: Callable[[int, int], None] | None = None,
                 flush_s: float = 2.0, client=None, scheduler_timeout: float = 10.0) -> CampaignOutcome:
    """Run (or resume) the campaign described by ``manifest`` into ``out``.

    Trials already in the store are skipped. Rows are flushed to a new Parquet part at least every
    ``flush_s`` seconds. ``on_progress(done, total)`` is called as trials finish. A chunk that
    fails (its worker died more often than Dask allows, or it raised) is reported in the outcome;
    its trials stay unfinished for a later ``--resume``. ``client``: an existing Dask client to
    use instead of making one (tests, notebooks).
    """
    from dask.distributed import as_completed

    store = ResultStore(out)
    if not store.exists():
        store.write_manifest(manifest)
    items = plan(manifest)
    finished = store.finished_trials()
    todo = [it for it in items if it[0] not in finished]
    total = len(items)
    done_before = total - len(todo)
    if on_progress:
        on_progress(done_before, total)
    thresholds = manifest["thresholds"]
    engine = manifest.get("engine", "auto")
    if todo:
        warm_up(mission, engine)
    t0 = time.perf_counter()
    done_now = failed = 0
    if todo:
        ctx = contextlib.nullcontext(client) if client is not None else dask_client(scheduler, workers, scheduler_timeout)
        with ctx as client:
            n_workers = max(1, len(client.scheduler_info().get("workers", {})) or (workers or 1))
            size = chunk or max(1, min(32, len(todo) // (n_workers * 8) or 1))
            mfut = client.scatter(mission, broadcast=True)
            futures = [client.submit(run_chunk, mfut, todo[k:k + size], thresholds, engine, pure=False)
                       for k in range(0, len(todo), size)]
            buffer: list[dict] = []
            last = time.perf_counter()
            try:
                for fut in as_completed(futures):
                    try:
                        rows = fut.result()
                    except Exception:  # KilledWorker or a bug in one chunk: keep going
                        failed += 1
                        continue
                    finally:
                        fut.release()
                    buffer.extend(rows)
                    done_now += len(rows)
                    if on_progress:
                        on_progress(done_before + done_now, total)
                    if time.perf_counter() - last >= flush_s:
                        store.append(buffer)
                        buffer = []
                        last = time.perf_counter()
            finally:
                store.append(buffer)  # never lose finished rows, even on Ctrl-C
    wall = time.perf_counter() - t0
    outcome = CampaignOutcome(Path(out), total, done_before, done_now, failed, wall)
    if outcome.complete:
        store.consolidate()
    return outcome


def warm_up(mission, engine: str) -> None:
    """Compile (or load from numba's on-disk cache) the compiled loop once in this process before
    the workers start, so they load it from the cache instead of each compiling it."""
    from fleetctl.sim import compiled

    if engine == "reference" or not compiled.supports(mission):
        return
    m = mission.with_overrides({"duration": 2 * float(mission.model.dt)})
    try:
        compiled.simulate_summary(m)
    except Exception:  # a mission that cannot even draw its start fails properly in the trials
        pass


def new_manifest(spec: CampaignSpec, mission) -> dict:
    """Validate the grid against the mission and build the manifest of a new campaign."""
    if spec.trials < 1:
        raise UsageError("--trials must be at least 1")
    if spec.engine not in ("auto", "compiled", "reference"):
        raise UsageError(f"--engine {spec.engine!r}: expected auto, compiled or reference")
    from fleetctl.sim import compiled

    if spec.engine == "compiled" and not compiled.supports(mission):
        raise UsageError(f"--engine compiled covers law flocking with one sensing radius and no obstacles; "
                         f"{spec.mission_path} has law {mission.model.law}")
    points = grid(spec.varies) if spec.varies else [{}]
    validate_grid(mission, points)
    return spec.to_manifest(mission)
