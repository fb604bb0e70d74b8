"""Entry point of the compiled simulator: which missions it covers (:func:`supports`) and one
run (:func:`simulate_summary`).

The run takes every parameter from the mission's Controller (κ_i, ω_i, m_i, û_i, the APF
(4.18), c_v, σ_v, h_i, c_ξ, ℓ_ξ, c_ν, ε; no second design of gains), draws the initial state as
``fleetctl sim`` does (same seed, same draws), tabulates the virtual leader at the RK4 stage
times, runs :func:`fleetctl.sim.compiled.loop.run` and builds the summary
(:mod:`fleetctl.sim.compiled.summary`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from fleetctl.sim.compiled.loop import run, step_length
from fleetctl.sim.network import network_active
from fleetctl.sim.compiled.summary import build_summary


def supports(mission) -> bool:
    """True when :func:`simulate_summary` covers the mission (law flocking, common radius, no
    obstacles; a goal only on the velocity spread, the one series the loop keeps; no
    communication model: a ``network`` section that changes what the agents know
    (:func:`fleetctl.sim.network.network_active`) runs through ``simulate``)."""
    m = mission.model
    g = m.goal
    goal_ok = g is None or (g.position_spread is None and g.leader_velocity_error is None)
    return (m.law == "flocking" and not mission.directed_sensing and not m.obstacles and goal_ok
            and not network_active(mission))


def _leader_table(ctrl, steps: int, dt: float, T_end: float, n: int, has_leader: bool):
    """The leader's position LP and velocity LV (2·steps + 1, n) [m], [m/s] at the RK4 stage
    times: row 2k at t_k = k·dt, row 2k + 1 at t_k + h_k/2, the last row at T_end (zeros
    without a leader)."""
    LP = np.zeros((2 * steps + 1, n))
    LV = np.zeros((2 * steps + 1, n))
    if has_leader:
        for k in range(steps):
            t = k * dt
            hh = step_length(k, steps, dt, T_end)
            for j, tt in ((2 * k, t), (2 * k + 1, t + 0.5 * hh)):
                L = ctrl.leader(tt)
                LP[j], LV[j] = L.p, L.v
        L = ctrl.leader(T_end)
        LP[-1], LV[-1] = L.p, L.v
    return LP, LV


def simulate_summary(mission, *, seed: int | None = None, duration: float | None = None,
                     controller=None, state=None, check=None, skin: float | None = None) -> dict:
    """Run ``mission`` through the compiled loop and return ``simulate``'s summary keys (those a
    campaign row uses) plus ``velocity_spread`` (steps + 1,), ``final_p`` and ``final_v`` (N, n)
    (see :mod:`fleetctl.sim.compiled.summary`).

    seed, duration [s]: override the mission's; controller: a built Controller (default
    ``build_controller(mission)``); state: the initial FleetState (default drawn from the
    mission with ``seed``); check: the theorem check (default fleetctl.theory's); skin [m]: the
    Verlet-list margin (default 0.1 r).

    Raises ValueError for a mission :func:`supports` rejects.
    """
    if not supports(mission):
        raise ValueError(f"mission {mission.model.name}: not covered by the compiled path")
    wall0 = time.perf_counter()
    from fleetctl.laws import build_controller

    ctrl = controller or build_controller(mission)
    seed = int(mission.model.seed if seed is None else seed)
    T_end = float(mission.model.duration if duration is None else duration)
    dt = float(mission.model.dt)
    n_draws = 1
    if state is None:
        from fleetctl.mission.sampling import initial_state

        state, n_draws = initial_state(mission, np.random.default_rng(seed), check=check)
    p0 = np.array(state.p, dtype=np.float64, order="C")
    v0 = np.array(state.v, dtype=np.float64, order="C")
    N, n = p0.shape
    steps = max(1, int(math.ceil(T_end / dt - 1e-9)))
    fp = ctrl.fparams
    apf = fp.apf
    r = float(apf.r)
    eps = float(ctrl.epsilon)
    has_leader = ctrl.leader(0.0) is not None and fp.h is not None
    LP, LV = _leader_table(ctrl, steps, dt, T_end, n, has_leader)
    ub = ctrl.input_bounds
    has_ub = ub is not None
    ubv = np.asarray(ub if has_ub else np.ones(N), float).reshape(N).copy()
    h = np.zeros(N) if fp.h is None else np.asarray(fp.h, float).copy()
    spread = np.empty(steps + 1)
    out = run(p0.copy(), v0.copy(), np.asarray(fp.mass, float).copy(), np.asarray(fp.kappa, float).copy(),
              np.asarray(fp.omega, float).copy(), ubv, has_ub, r, eps, float(apf.d), float(apf.psi_max),
              float(fp.vel_gain), float(fp.vel_scale), h, has_leader, LP, LV, float(fp.xi_gain),
              float(fp.xi_scale), float(fp.nu_gain), dt, T_end, steps,
              0.1 * r if skin is None else float(skin), spread, (0,) * n)
    return build_summary(mission, ctrl, out, spread, p0=p0, v0=v0, seed=seed, T_end=T_end, dt=dt, steps=steps,
                         n_draws=n_draws, has_leader=has_leader, has_ub=has_ub, check=check, wall0=wall0)
