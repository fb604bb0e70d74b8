"""Fixed-step closed-loop integration of a mission on the ideal agent models.

Model: inertial agents (3.1) ``ṗ_i = v_i, m_i v̇_i = u_i`` (the double integrator (2.33)/(4.1)
when m_i = 1), with ``u = ctrl.inputs(state, topology, leader)`` from
:func:`fleetctl.laws.build_controller`.

Integration scheme (one step of length h = dt, the last step shortened to end at ``duration``):

1. the topology (neighbour sets with the hysteresis memory of Definition 3.2) is updated from
   the state at the start of the step and **held fixed within the step**; the topology in force
   over [t_k, t_k+1) is ``ctrl.update_topology(topo, state(t_k))``;
2. classical RK4 on (p, v); every stage evaluates the law at the stage state and the leader at
   the stage time ``ctrl.leader(t + c·h)`` (analytic); the accelerations of the agents that
   Assumption 3.1 lets the laws use (3.24)-(3.26), (3.47)-(3.49) are those applied at the
   start of the step (``FleetState.a``), i.e. the previous step's applied u_i/m_i. Where the
   law gives a bound on its fastest mode (``ctrl.step_rate``: consensus-proximity, whose APF
   (3.31) stiffens like 2ψ̂³/r⁴ near s = r), the step is taken in k equal RK4 sub-steps, still
   under the step's topology, with h/k·rate ≤ 1 at the start, at the stage states and at the end
   of every sub-step (a sub-step that reaches a stiffer state is taken again with more);
   ``SimResult.substeps`` counts the extra ones. Without them a dt that suits ψ̂ = 100 does not
   resolve a large ψ̂: Example 3.6's fleet with ψ̂ = 1710 at dt = 0.01 had its energy rise by
   40 and 64 within one topology in 10 s on two box draws (the exact flow has V̇ ≤ 0 there),
   and never with sub-steps (2-3 extra);
3. last guard: where the mission has input bounds û_i, every stage input is clamped to
   ‖u_i‖ ≤ û_i. A step in which any stage needed the clamp counts in ``clamp_engaged_steps``;
   for the flocking laws under their theorem conditions it must stay 0.

Recording: every ``record_every``-th step and the final state are kept (memory stays bounded
for large N and long durations; the summary metrics are computed at every step regardless).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np

from fleetctl import metrics
from fleetctl.errors import FleetctlError, UsageError
from fleetctl.goal import goal_reached_time
from fleetctl.laws import build_controller
from fleetctl.laws.obstacles import parse_obstacles
from fleetctl.mission.sampling import initial_state
from fleetctl.sim.network import CommModel, ideal_summary, network_active
from fleetctl.sim.stepping import MAX_SUBSTEPS, advance, rk4
from fleetctl.sim.summary import SummaryAccumulator, build_summary, graph_directed
from fleetctl.state import FleetState
from fleetctl.theory import check_mission
from fleetctl.theory.directed import directed_summary

__all__ = ["simulate", "SimResult", "auto_record_every", "SimulationDiverged"]


class SimulationDiverged(FleetctlError):
    """The state became non-finite (e.g. consensus gains below the (3.14) threshold over a long
    duration); nothing is written. Exit code 1."""

    exit_code = 1

# budget of recorded samples: (T, N, n) float64 arrays p, v, u together stay under this
_RECORD_BYTES = 256 * 2**20
_MAX_FRAMES = 20000
_CLAMP_TOL = 1e-9



@dataclass
class SimResult:
    """Output of :func:`simulate`. Agent axis 0-based (agent k of the mission is row k-1).

    Attributes:
        t: (T,) sample times [s] (every ``record_every``-th step and the final time).
        p: (T, N, n) positions [m; mission frame ENU].
        v: (T, N, n) velocities [m/s; ENU].
        u: (T, N, n) inputs u_i the law asked for at the sample (before the last-guard clamp)
            [N; force, acceleration = u_i / m_i].
        energy: (T,) collective energy of the law at the sample [J-like units of (3.36),
            (3.45), (3.50), (4.9), (4.25), (4.29)].
        sigma: (T, N) collision indicators σ_i (4.19) (NaN for laws without them).
        n_edges: (T,) number of directed edges of the topology in force at the sample.
        leader_p, leader_v: (T, n) virtual leader position/velocity, or None.
        switch_times: (S,) times [s] at which the topology changed.
        edges_initial, edges_final: (2, E) int arrays [src; dst] (0-based, dst receives from
            src) of the topology at t0 and at the end.
        initial_state: the FleetState at t0.
        n_draws: draws the initial state took.
        record_every: recording stride in steps.
        summary: dict, see :func:`simulate`.
        substeps: RK4 sub-steps taken beyond one per step where the law bounds its fastest mode
            (module docstring); not a summary key (run's summary has the same keys as sim's).
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    u: np.ndarray
    energy: np.ndarray
    sigma: np.ndarray | None
    n_edges: np.ndarray
    leader_p: np.ndarray | None
    leader_v: np.ndarray | None
    switch_times: np.ndarray
    edges_initial: np.ndarray
    edges_final: np.ndarray
    initial_state: FleetState
    n_draws: int
    record_every: int
    summary: dict = field(default_factory=dict)
    mission: Any = None
    substeps: int = 0


def auto_record_every(steps: int, n_agents: int, dim: int) -> int:
    """Recording stride so that the frames (every k-th step plus the final state) keep p, v, u
    under ~256 MiB and number at most 20,001 (at least the first and last frames are kept)."""
    per_frame = 3 * n_agents * dim * 8
    max_frames = int(min(_MAX_FRAMES + 1, max(2, _RECORD_BYTES // per_frame)))
    return max(1, math.ceil(steps / (max_frames - 1)))


_DENSE_MAX = 128


def _min_pair(p: np.ndarray) -> float:
    """Smallest pairwise distance [m]: dense for small fleets (a KD-tree costs more there)."""
    N = p.shape[0]
    if N < 2:
        return math.inf
    if N <= _DENSE_MAX:
        iu, ju = _triu(N)
        d = p[iu] - p[ju]
        return float(np.sqrt(np.einsum("ij,ij->i", d, d).min()))
    return metrics.min_pair_distance(p)


def _min_edge(p: np.ndarray, topo) -> float:
    """Smallest distance [m] over the edges of the topology in force."""
    nb = topo.neighbours
    if nb.n_edges == 0:
        return math.inf
    d = p[nb.dst] - p[nb.src]
    return float(np.sqrt(np.einsum("ij,ij->i", d, d).min()))


_TRIU: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _triu(N: int):
    if N not in _TRIU:
        _TRIU[N] = np.triu_indices(N, 1)
    return _TRIU[N]


def simulate(mission, *, seed: int | None = None, duration: float | None = None,
             progress: Callable[[int, int], None] | None = None,
             record_every: int | None = None, controller=None,
             state: FleetState | None = None, check: Callable | None = None) -> SimResult:
    """Integrate the closed loop of ``mission`` (see the module docstring for the scheme).

    Args:
        mission: validated :class:`~fleetctl.mission.Mission`.
        seed: seed of the initial-condition draw; default ``mission.seed``. Same seed, same
            result (bit for bit on one machine).
        duration: simulated time [s]; default ``mission.duration``.
        progress: ``progress(done_steps, total_steps)``, called about 200 times per run.
        record_every: keep every k-th step (default: automatic, see :func:`auto_record_every`).
        controller: an object satisfying :class:`fleetctl.laws.contract.ControllerProtocol`
            (default ``fleetctl.laws.build_controller(mission)``); sim uses its ``mass``,
            ``input_bounds``, topologies, ``inputs``, ``energy``, ``leader`` and ``sigma``.
        state: explicit initial FleetState (default: drawn by
            :func:`fleetctl.mission.sampling.initial_state`, resampled if the mission asks).
        check: ``check(mission, state) -> CheckReport`` (default
            ``fleetctl.theory.check_mission``), for resampling and ``theorem_conditions``;
            ``False`` skips ``theorem_conditions`` (null) to save time in campaigns (resampling
            still uses the default checker).

    Returns:
        :class:`SimResult`; ``summary`` is the dict of :class:`fleetctl.sim.summary.Summary`
        (keys :data:`~fleetctl.sim.summary.SIM_KEYS`; README "summary.json fields"), built by
        :func:`~fleetctl.sim.summary.build_summary` from the figures this loop feeds a
        :class:`~fleetctl.sim.summary.SummaryAccumulator` at every step (σ_i and
        ``goal_reached_t`` at the recording stride), plus, for ``flocking-directed``, the Section
        4.2 extras of :func:`fleetctl.theory.directed.directed_summary`.
        ``theorem_conditions`` is null with ``check=False``.
    """
    wall0 = time.perf_counter()
    ctrl = build_controller(mission) if controller is None else controller
    seed = int(mission.model.seed if seed is None else seed)
    T_end = float(mission.model.duration if duration is None else duration)
    if not T_end > 0 or not math.isfinite(T_end):
        raise UsageError(f"duration must be a positive number of seconds, got {T_end:g}")
    dt = float(mission.model.dt)
    n_draws = 1
    if state is None:
        state, n_draws = initial_state(mission, np.random.default_rng(seed),
                                       check=None if check is False else check)
    N, n = state.p.shape
    mass = np.asarray(ctrl.mass, float).reshape(N)
    bounds = ctrl.input_bounds
    bounds = None if bounds is None else np.asarray(bounds, float).reshape(N)
    steps = max(1, int(math.ceil(T_end / dt - 1e-9)))
    k_rec = int(record_every) if record_every else auto_record_every(steps, N, n)
    if k_rec < 1:
        raise UsageError(f"record-every must be >= 1, got {k_rec}")
    rec_idx = list(range(0, steps, k_rec)) + [steps]
    T = len(rec_idx)
    leader0 = ctrl.leader(0.0)
    has_leader = leader0 is not None

    t_rec = np.empty(T)
    p_rec = np.empty((T, N, n))
    v_rec = np.empty((T, N, n))
    u_rec = np.empty((T, N, n))
    e_rec = np.empty(T)
    ne_rec = np.empty(T, dtype=np.int64)
    s_rec = np.empty((T, N))
    lp_rec = np.empty((T, n)) if has_leader else None
    lv_rec = np.empty((T, n)) if has_leader else None

    substeps = 0

    def accel(t, p, v, a_prev, topo):
        """(u_raw, acceleration) at a stage: u from the law, clamped as last guard."""
        st = FleetState(t=t, p=p, v=v, a=a_prev)
        u = np.asarray(ctrl.inputs(st, topo, ctrl.leader(t)), float)
        ua = u
        clamped = False
        if bounds is not None:
            nrm = np.sqrt(np.einsum("ij,ij->i", u, u))
            over = nrm > bounds * (1 + _CLAMP_TOL)
            if over.any():
                clamped = True
                scale = np.where(over, bounds / np.where(nrm > 0, nrm, 1.0), 1.0)
                ua = u * scale[:, None]
        return u, ua / mass[:, None], clamped

    obstacles = parse_obstacles(mission.model.obstacles)
    proximity = mission.model.law != "consensus-digraph"
    k_full = max(k_rec, 20)  # all-pairs distance stride for large proximity fleets
    # the communication model (fleetctl.sim.network) when the mission's network section changes
    # what the agents know; its neighbour sets are per receiver, so edges count per direction
    comm = CommModel(mission, ctrl, seed) if network_active(mission) else None
    # the running summary figures (fleetctl.sim.summary: the definitions every engine shares)
    acc = SummaryAccumulator(directed=graph_directed(mission) or comm is not None)

    p = np.array(state.p, float)
    v = np.array(state.v, float)
    a_prev = np.zeros_like(p) if state.a is None else np.array(state.a, float)
    topo = ctrl.init_topology(FleetState(t=0.0, p=p, v=v, a=a_prev))
    if comm is not None:
        topo = comm.start(FleetState(t=0.0, p=p, v=v, a=a_prev),
                          fixed=topo.neighbours if mission.model.law == "consensus-digraph" else None)
    edges_initial = np.vstack([topo.neighbours.src, topo.neighbours.dst]).astype(np.int64)
    acc.graph(topo.neighbours)
    switch_times: list[float] = []
    acc.min_pair(_min_pair(p))
    if obstacles:
        acc.clearance(obstacles.min_clearance(p))
    u0, a_start, c_start = accel(0.0, p, v, a_prev, topo)
    acc.inputs(u0, bounds)
    E = float(ctrl.energy(FleetState(t=0.0, p=p, v=v, a=a_prev), topo, leader0))
    acc.energy(E)
    r = 0  # next record slot

    def record(k, t, p, v, u, E, topo):
        nonlocal r
        t_rec[r] = t
        p_rec[r] = p
        v_rec[r] = v
        u_rec[r] = u
        e_rec[r] = E
        ne_rec[r] = topo.neighbours.n_edges
        s = ctrl.sigma(FleetState(t=t, p=p, v=v), topo)
        s_rec[r] = np.nan if s is None else s
        acc.sigma(s)
        if has_leader:
            L = ctrl.leader(t)
            lp_rec[r] = L.p
            lv_rec[r] = L.v
        r += 1

    every = max(1, steps // 200)
    u_start = u0
    for k in range(steps):
        t = k * dt
        h = min(dt, T_end - t) if k == steps - 1 else dt
        if k % k_rec == 0:
            record(k, t, p, v, u_start, E, topo)
        # RK4 with the topology held fixed over the step, in sub-steps where the law is stiff
        a1, c1 = a_start, c_start  # stage 1 = the input at the start of the step
        rate = ctrl.step_rate(FleetState(t=t, p=p, v=v, a=a_prev), topo)
        if rate is None:
            p, v, clamped = rk4(accel, t, h, p, v, a1, c1, a_prev, topo)
        else:
            done = advance(ctrl, accel, t, h, p, v, a1, c1, a_prev, topo, rate)
            if done is None:
                raise SimulationDiverged(
                    f"{mission.source}: the law is too stiff to integrate at t = {t:.6g} s (its fastest mode "
                    f"needs more than {MAX_SUBSTEPS} sub-steps of dt = {dt:g} s)")
            p, v, clamped, n_here = done
            substeps += n_here - 1
        acc.clamp(clamped)
        if not (np.isfinite(p).all() and np.isfinite(v).all()):
            raise SimulationDiverged(
                f"{mission.source}: simulation diverged at t = {t + h:.6g} s (non-finite positions or "
                f"velocities); see fleetctl check for the theorem conditions")
        a_prev = a1
        t1 = t + h if k == steps - 1 else (k + 1) * dt
        st1 = FleetState(t=t1, p=p, v=v, a=a_prev)
        L1 = ctrl.leader(t1)
        # energy at the end of the step, still under the step's topology
        E_end = float(ctrl.energy(st1, topo, L1))
        new = ctrl.update_topology(topo, st1) if comm is None else comm.update(t1, st1, topo)
        if new is not topo and acc.topology(new.neighbours):  # the edge set changed: a switch
            switch_times.append(t1)
            topo = new
            E = float(ctrl.energy(st1, topo, L1))
            acc.energy(E, before=E_end)
        else:
            topo = new
            E = E_end
            acc.energy(E)
        if N <= _DENSE_MAX or not proximity or comm is not None or (k + 1) % k_full == 0 or k + 1 == steps:
            acc.min_pair(_min_pair(p))
        else:
            # large proximity-graph fleets: every pair closer than r − ε is an edge after the
            # hysteresis update (Definition 3.2), so the edge minimum is exact where it matters
            # (near collisions); all pairs are measured every k_full steps as well
            acc.min_pair(_min_edge(p, topo))
        if obstacles:
            acc.clearance(obstacles.min_clearance(p))
        u_start, a_start, c_start = accel(t1, p, v, a_prev, topo)
        acc.inputs(u_start, bounds)
        if progress is not None and ((k + 1) % every == 0 or k + 1 == steps):
            progress(k + 1, steps)
    record(steps, T_end, p, v, u_start, E, topo)
    assert r == T

    theorem = None
    if check is not False:
        theorem = (check_mission if check is None else check)(
            mission, FleetState(t=0.0, p=np.array(state.p), v=np.array(state.v), a=state.a)).to_dict()
    summary_args = dict(
        n_agents=N, dim=n, duration_s=T_end, dt=dt, steps=steps, seed=seed, n_draws=n_draws, record_every=k_rec,
        p=p, v=v, leader=ctrl.leader(T_end), theorem=theorem,
        # when the mission's goal (if any) would have ended a flight, at the recording stride
        goal_reached_t=_goal_time(mission, t_rec, p_rec, v_rec, lv_rec))
    extras = {}
    if mission.model.law == "flocking-directed":  # Section 4.2 extras: γ̃, α(t), energy series, drift
        extras.update(directed_summary(SimpleNamespace(t=t_rec, p=p_rec, v=v_rec, energy=e_rec), mission))
    summary = build_summary(mission, acc.totals(), wall_s=time.perf_counter() - wall0, **summary_args).to_dict()
    summary.update(extras)
    if mission.model.network is not None:  # the radio's settings and messages (absent without a section)
        summary["network"] = comm.summary() if comm is not None else ideal_summary(mission)
    return SimResult(
        t=t_rec, p=p_rec, v=v_rec, u=u_rec, energy=e_rec, sigma=s_rec, n_edges=ne_rec,
        leader_p=lp_rec, leader_v=lv_rec, switch_times=np.asarray(switch_times, float),
        edges_initial=edges_initial,
        edges_final=np.vstack([topo.neighbours.src, topo.neighbours.dst]).astype(np.int64),
        initial_state=state, n_draws=int(n_draws), record_every=k_rec, summary=summary,
        mission=mission, substeps=int(substeps))


def _goal_time(mission, t, p, v, leader_v):
    """:func:`fleetctl.goal.goal_reached_time` of the recorded samples; None without a goal."""
    goal = mission.model.goal
    if goal is None:
        return None
    return goal_reached_time(goal, t, p, v, offsets=mission.model.offsets, leader_v=leader_v)

