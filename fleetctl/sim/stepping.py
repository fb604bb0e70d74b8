"""One step of ``sim``'s integrator: classical RK4 (:func:`rk4`) and, where the law bounds its
fastest mode (``ctrl.step_rate``), the same step in equal RK4 sub-steps that resolve it
(:func:`advance`). See :mod:`fleetctl.sim.core` for the scheme; ``accel(t, p, v, a_prev, topo)
-> (u, acceleration, clamped)`` is the stage evaluation the loop defines (the topology is held
fixed over a step). Shapes: p, v, accelerations (N, n) [m, m/s, m/s²]; t, h [s].
"""

from __future__ import annotations

import math

import numpy as np

from fleetctl.state import FleetState

#: a step h is sub-divided when h·ctrl.step_rate(...) exceeds this. RK4 is stable for |hλ| < 2.6
#: (its stability region holds that left half-disc) but not accurate there: on Example 3.6's
#: fleet with ψ̂ = 3000 a bound of 2.5 still let the energy rise by up to 17 within one topology;
#: with 1 it never rose (8 of 8 draws), for 3-14 extra sub-steps in 1000 steps.
RATE_STEP = 1.0
#: more sub-steps than this in one step: SimulationDiverged (the law is too stiff for any dt)
MAX_SUBSTEPS = 20000


def rk4(accel, t, h, p, v, a1, c1, a_prev, topo, stages=None):
    """One classical RK4 step of length h from (p, v) at t with stage-1 acceleration a1 (clamped
    flag c1); returns (p, v, any stage clamped). With a list ``stages``, the (p, v) of stages 2-4
    are appended to it (where the law's stiffness is probed)."""
    p2, v2 = p + 0.5 * h * v, v + 0.5 * h * a1
    _, a2, c2 = accel(t + 0.5 * h, p2, v2, a_prev, topo)
    p3, v3 = p + 0.5 * h * v2, v + 0.5 * h * a2
    _, a3, c3 = accel(t + 0.5 * h, p3, v3, a_prev, topo)
    p4, v4 = p + h * v3, v + h * a3
    _, a4, c4 = accel(t + h, p4, v4, a_prev, topo)
    if stages is not None:
        stages += [(t + 0.5 * h, p2, v2), (t + 0.5 * h, p3, v3), (t + h, p4, v4)]
    p = p + (h / 6.0) * (v + 2 * v2 + 2 * v3 + v4)
    v = v + (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
    return p, v, bool(c1 or c2 or c3 or c4)


def advance(ctrl, accel, t, h, p, v, a1, c1, a_prev, topo, rate):
    """RK4 over [t, t + h] in as many equal sub-steps as the law's fastest mode needs: h·rate ≤
    RATE_STEP at the start of every sub-step, at each of its stage states and at its end (a
    sub-step that reaches a stiffer state than it started from is taken again, split; a stage
    probe matters where a stage enters a stiff region that the end state has left again).
    Returns (p, v, clamped, sub-steps taken), or None when more than MAX_SUBSTEPS would be
    needed (the caller raises)."""
    n_sub = 1 if rate * h <= RATE_STEP else int(math.ceil(rate * h / RATE_STEP))
    while True:
        hs = h / n_sub
        pp, vv, clamped, aa, cc = p, v, False, a1, c1
        ok = True
        for j in range(n_sub):
            ts = t + j * hs
            if j:
                _, aa, cc = accel(ts, pp, vv, a_prev, topo)
            stages: list = []
            pp, vv, c = rk4(accel, ts, hs, pp, vv, aa, cc, a_prev, topo, stages)
            clamped = clamped or c
            stages.append((ts + hs, pp, vv))
            r_max = 0.0
            for tq, pq, vq in stages:
                if not np.isfinite(pq).all():
                    r_max = math.inf
                    break
                r_max = max(r_max, ctrl.step_rate(FleetState(t=tq, p=pq, v=vq, a=a_prev), topo) or 0.0)
            if r_max * hs > RATE_STEP * (1 + 1e-9):
                ok = False
                need = int(math.ceil(r_max * h / RATE_STEP)) if math.isfinite(r_max) else 2 * n_sub
                n_sub = max(2 * n_sub, need)
                break
        if ok:
            return pp, vv, clamped, n_sub
        if n_sub > MAX_SUBSTEPS:
            return None


__all__ = ["MAX_SUBSTEPS", "RATE_STEP", "advance", "rk4"]
