"""One campaign trial: a ``fleetctl sim`` of the mission with its seed and varied parameters,
reduced to one flat row of scalars, and the batches of trials a Dask task runs. Runs inside Dask
workers; imports nothing heavy at module level beyond numpy.

Trial k of a campaign is fully defined by the :class:`CampaignWork` (mission, grid points,
campaign seed, thresholds, engine) and k: grid point ``k mod G``, seed
``trial_seed(campaign_seed, k)``. A task receives only trial indices, so a row cannot depend on
how trials were batched, on the worker, or on the order of execution.
"""

from __future__ import annotations

import ctypes
import math
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fleetctl.campaign.seeds import trial_seed
from fleetctl.goal import goal_time_from_series


def compiled_engine():
    """The compiled whole-run loop module (``simulate_summary``, ``supports``): the one place the
    campaign imports it. Imported lazily so that a worker pays for numba only when it runs a
    trial."""
    from fleetctl.sim import compiled

    return compiled

# summary fields copied into each row (scalars); anything missing becomes null
SUMMARY_FIELDS = (
    "n_agents", "dim", "duration_s", "steps", "min_pair_distance", "min_obstacle_clearance",
    "edges_lost", "edges_added", "n_switches", "connected_throughout", "strongly_connected_throughout", "max_input_ratio",
    "clamp_engaged_steps", "final_velocity_spread", "final_position_spread",
    "energy_increase_max", "leader_tracking_error_final", "n_draws",
)

#: the communication model's counts copied into each row as ``network.<field>`` (missions with a
#: ``network`` section only; null where the ideal loop ran)
NETWORK_FIELDS = ("messages_sent", "messages_delivered", "messages_lost", "lost_fraction", "neighbour_timeouts",
                  "edges_dropped_by_distance", "mean_age_used_s", "max_age_used_s")


def _scalar(x):
    if isinstance(x, (np.generic,)):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else x
    if isinstance(x, (bool, int, float, str)) or x is None:
        return x
    return None


def convergence_time(t: np.ndarray, v: np.ndarray, tol: float) -> float | None:
    """First time after which the velocity spread stays below ``tol`` [m/s].

    The spread is 2·max_i ‖v_i − v̄‖ (v̄ the mean velocity), an upper bound of max_ij ‖v_i − v_j‖
    within a factor 2, cheap at every step. ``t`` (T,), ``v`` (T, N, n). None if it never
    settles within the run.
    """
    if v.shape[1] < 2:
        return float(t[0])
    spread = np.linalg.norm(v - v.mean(axis=1, keepdims=True), axis=2).max(axis=1) * 2.0
    return settle_time(t, spread, tol)


def settle_time(t: np.ndarray, spread: np.ndarray, tol: float) -> float | None:
    """First t[k] after which ``spread`` (T,) stays below ``tol``; None if it never does."""
    bad = np.nonzero(spread >= tol)[0]
    if bad.size == 0:
        return float(t[0])
    k = bad[-1] + 1
    return float(t[k]) if k < t.shape[0] else None


def run_trial(mission, trial: int, combo: int, params: dict[str, Any], seed: int,
              thresholds: dict[str, float], engine: str = "auto") -> dict:
    """Simulate one trial and return its row.

    ``engine``: ``reference`` runs :func:`fleetctl.sim.simulate`; ``compiled`` the numba loop of
    :func:`compiled_engine` (same law and summary, agreeing to round-off); ``auto`` the
    compiled loop where it covers the mission. The choice depends only on the mission, never on
    the worker, so a campaign is reproducible bit for bit.

    ``thresholds``: ``collision_distance`` [m], ``alignment_tol`` [m/s]. Guarantee columns:
    ``no_collision`` (min pair distance above collision_distance, and obstacle clearance > 0),
    ``no_edge_lost``, ``bounds_respected`` (max ‖u_i‖/û_i <= 1 and the clamp never engaged),
    ``alignment_reached`` (final velocity spread below alignment_tol), and, for a mission with a
    ``goal``, ``goal_reached`` and ``goal_time_s`` (null otherwise).
    """
    from fleetctl.errors import FleetctlError
    from fleetctl.sim import simulate

    row: dict[str, Any] = {"trial": int(trial), "combo": int(combo), "seed": int(seed)}
    for k, v in params.items():
        row[f"param.{k}"] = v
    t0 = time.perf_counter()
    try:
        m = mission.with_overrides(params) if params else mission
        compiled = compiled_engine()
        use_compiled = engine == "compiled" or (engine == "auto" and compiled.supports(m))
        row["engine"] = "compiled" if use_compiled else "reference"
        if use_compiled:
            s = compiled.simulate_summary(m, seed=seed)
            spread = s["velocity_spread"]
            t_axis = np.minimum(np.arange(spread.shape[0]) * float(m.model.dt), s["duration_s"])
        else:
            res = simulate(m, seed=seed)
            s = res.summary
    except FleetctlError as e:
        row["error"] = str(e)
        row["wall_s"] = time.perf_counter() - t0
        return row
    for f in SUMMARY_FIELDS:
        row[f] = _scalar(s.get(f))
    net = s.get("network")
    if m.model.network is not None:  # the radio's messages (fleetctl.sim.network), null on the ideal path
        net = net if isinstance(net, dict) else {}
        for f in NETWORK_FIELDS:
            row[f"network.{f}"] = _scalar(net.get(f))
    tc = s.get("theorem_conditions") or {}
    row["conditions_hold"] = _scalar(tc.get("all_hold")) if isinstance(tc, dict) else None
    cd = thresholds["collision_distance"]
    mpd = row.get("min_pair_distance")
    clear = row.get("min_obstacle_clearance")
    row["no_collision"] = bool((mpd is None or mpd > cd) and (clear is None or clear > 0))
    row["no_edge_lost"] = bool((row.get("edges_lost") or 0) == 0)
    ratio = row.get("max_input_ratio")
    row["bounds_respected"] = bool((ratio is None or ratio <= 1.0 + 1e-9) and not (row.get("clamp_engaged_steps") or 0))
    fvs = row.get("final_velocity_spread")
    row["alignment_reached"] = bool(fvs is not None and fvs < thresholds["alignment_tol"])
    if row["engine"] == "compiled":
        row["convergence_time_s"] = settle_time(t_axis, spread, thresholds["alignment_tol"])
    else:
        row["convergence_time_s"] = convergence_time(np.asarray(res.t), np.asarray(res.v), thresholds["alignment_tol"])
    # the mission's goal (fleetctl.goal): reached, and when (compiled: every step; reference:
    # its recording stride); None without a goal
    goal = m.model.goal
    if goal is None:
        row["goal_reached"] = row["goal_time_s"] = None
    else:
        if row["engine"] == "compiled":
            tg = goal_time_from_series(goal, t_axis, {"velocity_spread": spread})
        else:
            tg = s.get("goal_reached_t")
        row["goal_reached"] = tg is not None
        row["goal_time_s"] = tg
    row["error"] = None
    row["wall_s"] = time.perf_counter() - t0
    return row


@dataclass(frozen=True)
class CampaignWork:
    """Everything a worker needs to run any trial of one campaign; scattered to the workers once.

    ``points``: the grid ({path: value} per point, at least one, ``[{}]`` without ``--vary``);
    ``seed``: the campaign seed; ``thresholds``: see :func:`run_trial`; ``token``: names this
    campaign run in a worker's per-process warm-up bookkeeping (any string; not part of a row).
    """

    mission: Any
    points: tuple
    seed: int
    thresholds: dict
    engine: str = "auto"
    token: str = ""

    def item(self, k: int) -> tuple[int, int, dict[str, Any], int]:
        """Trial ``k`` as ``(trial, combo, params, seed)``."""
        combo = k % len(self.points)
        return k, combo, self.points[combo], trial_seed(self.seed, k)

    def row(self, k: int) -> dict:
        """The row of trial ``k``."""
        t, c, p, s = self.item(k)
        return run_trial(self.mission, t, c, p, s, self.thresholds, self.engine)


_PREPARED: set[str] = set()


def run_batch(work: CampaignWork, trials: list[int]) -> tuple[list[dict], float]:
    """Run trials ``trials`` (indices) of ``work`` in one Dask task; returns their rows and the
    CPU seconds the trials took in this thread [s], from which the campaign sizes later batches
    (CPU, not wall clock: on a machine shared with other jobs a trial's wall time grows with the
    load while the campaign's per-batch overhead does not shrink, so batches sized by wall time
    got small exactly when the overhead mattered most).

    The first batch a process runs for a campaign first tunes the allocator
    (:func:`tune_allocator`) and warms the engine up (:func:`warm_up`: imports, numba's cache), both
    outside the returned time.
    """
    if work.token not in _PREPARED:
        tune_allocator()
        warm_up(work.mission, work.engine)
        _PREPARED.add(work.token)
    t0 = time.thread_time()
    rows = [work.row(int(k)) for k in trials]
    return rows, time.thread_time() - t0


def warm_up(mission, engine: str) -> None:
    """Compile (or load from numba's on-disk cache) the compiled loop and import what a trial
    imports, by running the mission for two steps; nothing when the mission does not use the
    compiled loop. A mission that cannot even draw its start is left to fail properly in the
    trials."""
    compiled = compiled_engine()
    if engine == "reference" or not compiled.supports(mission):
        return
    over = {"duration": 2 * float(mission.model.dt)}
    if mission.model.goal is not None:
        over["goal.after_s"] = 0.0  # a goal's after_s must lie inside the (two-step) duration
    try:
        m = mission.with_overrides(over)
        compiled.simulate_summary(m)
    except Exception:
        pass


# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD = 32 << 20  # glibc's own upper bound for its dynamic threshold (64-bit)


def tune_allocator() -> bool:
    """Let glibc keep freed memory for reuse in this process; returns whether it was set.

    Dask's nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (to hand memory back
    to the OS promptly). Setting any such variable also freezes glibc's mmap threshold at its
    initial 128 KiB, so every larger temporary array of a trial is a fresh ``mmap`` whose pages
    fault in again: about 340 k extra page faults per 380 trials of Example 4.1, +20 % CPU per
    trial (benchmarks/bench_sweep.py). This sets the thresholds glibc itself would reach
    (mmap 32 MiB, trim 64 MiB), so a worker process allocates like a plain Python process. Speed
    only: results do not depend on it. No-op off glibc.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None)
        libc.gnu_get_libc_version  # glibc only (musl has no mallopt thresholds)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    ok = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD) == 1
    ok = mallopt(_M_TRIM_THRESHOLD, 2 * _MMAP_THRESHOLD) == 1 and ok
    return ok
