"""Checks, monitors and run summaries for ``flocking-directed`` (Section 4.2, Theorem 4.5).

``fleetctl.theory.check_mission`` returns ``check_directed(mission, state, source)`` for law
``flocking-directed`` (``state`` a resolved :class:`~fleetctl.state.FleetState`, ``source`` one
of "given"/"explicit"/"draw"); ``fleetctl sim`` adds :func:`directed_summary` to its summary.
The randomised trials of docs/directed.md are :func:`fleetctl.campaign.directed.directed_campaign`.

Rows of the report (all evaluated at t0, on the state given or drawn):

* strong connectivity of the initial proximity digraph D(p(t0)) (4.37) (required);
* α(t0) > 0, the generalised algebraic connectivity of Lemma 2.9 (required);
* γ̃ = min γ_i > 0 (informational: how close D(p) is to losing strong connectivity);
* the gain bound (4.59) ``c ≥ b̄/(γ̃ α)(4N(N-1)²(φ̄ + χ̄) + v̄)`` with the mission's c
  (required). Theorem 4.5 asks for it *for all t ≥ t0*; only t0 can be checked before flying, so
  the row says "at t0". b̄ = max |a'_ij/a_ij| over the edges at t0 (it is unbounded for edges near
  r_i with any weight that vanishes continuously), v̄ = max_{i,k} ‖v_i - v_k‖ at t0.
* no two agents at the same position (the APF and u_ij need ‖p_ij‖ > 0) (required), and
  separation ≥ ``flight.min_separation`` (required; the collision threshold of the monitors).

The law's guarantees rest on Assumptions 4.2-4.3 (every agent knows γ and its gradients). Here
γ and ∇γ are computed centrally; see docs/directed.md.
"""

from __future__ import annotations

import math

import numpy as np

from fleetctl.graph.eigvec import NotRootedError, generalized_algebraic_connectivity, left_eigvec
from fleetctl.graph.neighbours import Neighbours, is_strongly_connected, proximity_neighbours
from fleetctl.laws.directed import (
    DirectedParams,
    directed_energy,
    evaluate,
    gain_bound,
    params_from_mission,
    weighted_digraph,
)
from fleetctl.metrics import min_pair_distance
from fleetctl.state import FleetState
from fleetctl.theory.report import CheckReport, Condition


def _fmt(x) -> str:
    if x is None:
        return "-"
    x = float(x)
    return "inf" if math.isinf(x) else f"{x:.4g}"


def check_directed(mission, state: FleetState, source: str = "given") -> CheckReport:
    """Theorem 4.5 preconditions for a ``flocking-directed`` mission at the initial state.

    Args:
        mission: validated mission with law ``flocking-directed``.
        state: initial state (p (N, n) [m], v (N, n) [m/s], ENU).
        source: where ``state`` came from (``given``, ``explicit`` or ``draw``).
    """
    prm = params_from_mission(mission)
    p = np.asarray(state.p, dtype=float)
    v = np.asarray(state.v, dtype=float)
    n = p.shape[0]
    nb = proximity_neighbours(p, prm.radius)
    g = weighted_digraph(p, nb, prm)
    keep = g.a > 0
    sc = bool(is_strongly_connected(Neighbours(n, nb.src[keep], nb.dst[keep], g.a[keep])))
    gb = gain_bound(p, v, nb, prm)
    alpha = gb["alpha"]
    c = prm.c
    thr = gb["threshold"]
    dmin = min_pair_distance(p)
    sep = float(mission.model.flight.min_separation)
    conds = [
        Condition("initial proximity digraph D(p(t0)) strongly connected (4.37)", "4.5", sc, None, sc,
                  f"Per-agent radii r_i; {int(keep.sum())} directed edges with a_ij > 0 (4.39). "
                  "γ > 0 iff strongly connected (Lemmas 2.6, 2.7).", source=source),
        Condition("generalised algebraic connectivity α(t0) > 0 (Lemma 2.9)", "4.5", alpha, 0.0, alpha > 0,
                  "α = min over γᵀx = 0 of xᵀ(ΓL + LᵀΓ)x / (2xᵀΓx) of the weighted Laplacian at t0.",
                  source=source),
        Condition("gain c meets bound (4.59) at t0", "4.5", c, thr, bool(c >= thr),
                  f"c ≥ b̄/(γ̃α)(4N(N-1)²(φ̄+χ̄) + v̄) with N={n}, b̄={_fmt(gb['b_bar'])} 1/m, "
                  f"γ̃={_fmt(gb['gamma_min'])}, α={_fmt(alpha)}, φ̄={_fmt(gb['phi_bar'])}, "
                  f"χ̄={_fmt(gb['chi_bar'])}, v̄={_fmt(gb['v_bar'])} m/s. Theorem 4.5 needs it for all "
                  "t ≥ t0 (α, b̄, γ̃ change as agents move); only t0 is checked.", source=source),
        Condition("distinct initial positions (‖p_ij‖ > 0)", "4.5", dmin, 0.0, bool(dmin > 0),
                  "Minimum pairwise distance at t0 [m].", source=source),
        Condition("initial separation ≥ flight.min_separation", "4.5", dmin, sep, bool(dmin >= sep),
                  "Not in the theorem: the separation below which fleetctl counts a collision "
                  "(runtime monitor threshold); a run cannot avoid collisions it starts in.",
                  source=source),
        Condition("smallest left-eigenvector entry γ̃(t0)", "4.5", gb["gamma_min"], 0.0,
                  bool(gb["gamma_min"] > 0), "min_i γ_i with 1ᵀγ = 1 (informational; 1/N when balanced).",
                  required=False, source=source),
    ]
    notes = [
        "Assumptions 4.2-4.3 (each agent knows γ and ∇γ) are replaced by a centralised computation "
        "of γ and its exact gradients (group inverse of L); the law is not distributed.",
        "The bound (4.59) is evaluated at t0 only; it grows without bound as an edge approaches "
        "its sensing radius (b̄ → ∞), so it is usually far above any practical c.",
        "Properties (i)-(v) of the APF make ψ bounded in ‖p_ij‖, so Theorem 4.5's collision "
        "argument does not follow from them; collisions are measured in simulation "
        "(docs/directed.md).",
    ]
    return CheckReport(mission=mission.model.name, law=mission.model.law, theorem="4.5",
                       variant="(4.53) directed proximity graph", conditions=conds,
                       state_source=source, notes=notes)


def directed_monitor(mission_or_params, p: np.ndarray, v: np.ndarray) -> dict:
    """Per-tick monitor values for ``fleetctl run``/replay: ``strongly_connected``, ``gamma_min``,
    ``alpha`` (Lemma 2.9), ``energy`` (4.57). O(N³) (dense eigen-solve); fine for N ≲ 200."""
    prm = mission_or_params if isinstance(mission_or_params, DirectedParams) else params_from_mission(mission_or_params)
    p = np.asarray(p, dtype=float)
    nb = proximity_neighbours(p, prm.radius)
    ev = evaluate(p, nb, prm)
    out = {"strongly_connected": not ev.degraded, "gamma_min": float(ev.gamma.min()) if not ev.degraded else 0.0}
    if ev.degraded:
        out.update(alpha=0.0, energy=float("inf"))
    else:
        out["alpha"] = generalized_algebraic_connectivity(ev.graph.laplacian(), ev.gamma)
        out["energy"] = directed_energy(p, v, nb, prm, ev)
    return out


def directed_summary(result, mission=None, max_points: int = 60, max_samples: int = 200) -> dict:
    """Extra summary keys for a ``flocking-directed`` :class:`~fleetctl.sim.SimResult` (or any
    object with ``t`` (T,), ``p``/``v`` (T, N, n), ``energy`` (T,)).

    Evaluated on up to ``max_samples`` evenly spaced recorded samples:
    ``strongly_connected_samples`` (fraction of samples at
    which D(p) was strongly connected), ``gamma_min_min`` (smallest γ_i seen), ``alpha_min``
    (smallest α(t), Lemma 2.9), ``energy_series`` (``[[t, V], ...]`` of (4.57), at most
    ``max_points`` points), ``centroid_speed_initial``/``_final`` [m/s] (non-reciprocal edges
    make (4.53) drift the γ-weighted mean velocity; see docs/directed.md).
    """
    mission = mission if mission is not None else result.mission
    prm = params_from_mission(mission)
    T = result.t.shape[0]
    sc = 0
    gmin = math.inf
    amin = math.inf
    ks = np.unique(np.linspace(0, T - 1, min(T, max_samples)).round().astype(int))
    for k in ks:
        p = result.p[k]
        nb = proximity_neighbours(p, prm.radius)
        g = weighted_digraph(p, nb, prm)
        try:
            gam = left_eigvec(g.laplacian()) if p.shape[0] > 1 else np.ones(1)
        except NotRootedError:
            gam = np.zeros(p.shape[0])
        if gam.min() > 0:
            sc += 1
            amin = min(amin, generalized_algebraic_connectivity(g.laplacian(), gam))
        else:
            amin = 0.0
        gmin = min(gmin, float(gam.min()))
    idx = np.unique(np.linspace(0, T - 1, min(T, max_points)).round().astype(int))
    energy = [[float(result.t[k]), (float(result.energy[k]) if np.isfinite(result.energy[k]) else None)]
              for k in idx]
    vbar = result.v.mean(axis=1)
    return {
        "strongly_connected_samples": sc / len(ks),
        "gamma_min_min": gmin,
        "alpha_min": amin,
        "energy_series": energy,
        "centroid_speed_initial": float(np.linalg.norm(vbar[0])),
        "centroid_speed_final": float(np.linalg.norm(vbar[-1])),
    }
