"""``check_mission``: the preconditions of the theorem that covers a mission, evaluated honestly.

Which theorem (equation numbers of the thesis, ``../shared/seed/thesis.txt``):

=====================  ==========================  =========================================
law                    mission                     theorem / controller
=====================  ==========================  =========================================
consensus-digraph      no leader                   Theorem 3.1, controller (3.3)
consensus-digraph      constant-velocity leader    Theorem 3.2, controller (3.17)
consensus-digraph      accelerating leader         Theorem 3.3, controller (3.24)-(3.26)
consensus-proximity    no leader                   Theorem 3.4, controller (3.32), APF (3.31)
consensus-proximity    constant-velocity leader    Theorem 3.5, controller (3.43)
consensus-proximity    accelerating leader         Theorem 3.6, controller (3.49)
flocking               no leader, no obstacles     Theorem 4.1, controller (4.4), APF (4.18)
flocking               leader                      Theorem 4.2, controller (4.22)
flocking               obstacles                   Theorem 4.3, controller (4.28)+(4.4)
flocking               leader and obstacles        Theorem 4.4, controller (4.28)+(4.22)
flocking-directed      any                         Theorem 4.5 (only connectivity evaluated)
=====================  ==========================  =========================================

Conditions that depend on the initial state are evaluated on ``state`` when given; otherwise
on the mission's explicit initial state, or, for box-drawn initial conditions, on one draw from
the boxes with ``numpy.random.default_rng(mission.seed)`` (rows marked ``source="draw"``).

Where a condition *as stated in the thesis* is far more conservative than its proof needs, the
stated form is the required row and the sharper bound that the proof supports is added as an
informational row (``required=False``), so users see both. See ``docs/theory.md``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from fleetctl.graph import is_connected, is_strongly_connected, proximity_neighbours
from fleetctl.state import FleetState
from fleetctl.theory import spectra
from fleetctl.theory.params import FlockingModel, ProximityModel, flocking_model, proximity_model
from fleetctl.theory.report import CheckReport, Condition


# ----------------------------------------------------------------------------------------
# shared helpers


def _leader_info(mission):
    """(h (N,), p0 (n,), v0 (n,), accelerating: bool) of the mission's leader, or None."""
    L = mission.model.leader
    if L is None:
        return None
    n, dim = mission.n_agents, mission.model.dim
    h = np.zeros(n)
    g = np.broadcast_to(np.asarray(L.gain, dtype=float), (len(L.informed),))
    for k, a in enumerate(L.informed):
        h[a - 1] = g[k]
    p0 = np.asarray(L.position, dtype=float)
    v0 = np.zeros(dim) if L.velocity is None else np.asarray(L.velocity, dtype=float)
    accelerating = L.acceleration.kind != "none"
    return h, p0, v0, accelerating


def _resolve_state(mission, state: FleetState | None) -> tuple[FleetState, str]:
    """The initial state to evaluate and where it came from ("given"/"explicit"/"draw")."""
    if state is not None:
        return state, "given"
    from fleetctl.mission.schema import Box

    ini = mission.model.agents.initial
    random = isinstance(ini.position, Box) or isinstance(ini.velocity, Box)
    rng = np.random.default_rng(int(mission.model.seed))
    try:  # the same single draw the simulator makes (SIM's sampling), without resampling
        from fleetctl.mission.sampling import _one_draw

        st = _one_draw(mission, rng)
    except ImportError:  # pragma: no cover - sampling module always present once SIM lands
        st = _fallback_draw(mission, rng)
    return st, ("draw" if random else "explicit")


def _fallback_draw(mission, rng) -> FleetState:  # pragma: no cover - see _resolve_state
    from fleetctl.mission.schema import Box

    n, dim = mission.n_agents, mission.model.dim
    ini = mission.model.agents.initial
    out = []
    for key in ("position", "velocity"):
        val = getattr(ini, key)
        if isinstance(val, Box):
            lo, hi = np.asarray(val.box, dtype=float).T
            out.append(rng.uniform(lo, hi, size=(n, dim)))
        elif val is not None:
            out.append(np.asarray(val, dtype=float).reshape(n, dim))
        else:
            arr = np.zeros((n, dim))
            if key == "position":
                d = mission.model.potential.desired_distance or float(np.min(mission.radius)) / 2
                arr[:, 0] = 0.8 * d * np.arange(n)
            out.append(arr)
    return FleetState(t=0.0, p=out[0], v=out[1], a=np.zeros((n, dim)))


def _fmt(x: float) -> str:
    if isinstance(x, (bool, np.bool_)):
        return str(bool(x)).lower()
    if x is None:
        return "-"
    if math.isinf(x):
        return "inf"
    return f"{x:.4g}"


def _undirected_pairs(nb) -> np.ndarray:
    """(E, 2) array of undirected pairs i < j present (in either direction) in ``nb``."""
    a = np.minimum(nb.src, nb.dst)
    b = np.maximum(nb.src, nb.dst)
    if a.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    return np.unique(np.stack([a, b], axis=1), axis=0)


# ----------------------------------------------------------------------------------------
# Theorems 3.1-3.3: fixed digraph


def _check_digraph(mission, state, source) -> CheckReport:
    n = mission.n_agents
    g = mission.model.graph
    A = spectra.digraph_adjacency(n, g.edges, g.weights)
    k1, k2 = float(mission.gain("kappa1")), float(mission.gain("kappa2"))
    ratio = k2**2 / k1
    leader = _leader_info(mission)
    conds: list[Condition] = []
    notes: list[str] = []
    if leader is None:
        theorem, variant = "3.1", "(3.3) leaderless"
        Xi = spectra.xi_matrix(A, mission.mass)
        eigs = np.linalg.eigvals(Xi)
        st = spectra.has_directed_spanning_tree(A)
        conds.append(Condition(
            "digraph has a directed spanning tree (D ∈ D_ST)", theorem, bool(st), None, bool(st),
            "Breadth-first search from every node along edges j -> i (Prop. 2.1); without a "
            "spanning tree Ξ has a repeated zero eigenvalue and consensus is impossible."))
        thr = spectra.gain_threshold(eigs)
        holds = bool(ratio > thr) and st
        conds.append(Condition(
            "gain condition (3.14)", theorem, ratio, thr, bool(ratio > thr),
            f"κ2²/κ1 = {k2:g}²/{k1:g} = {ratio:.6g} against max Im(λ)²/(Re(λ)(Re(λ)²+Im(λ)²)) "
            f"= {_fmt(thr)} over the non-zero eigenvalues λ of Ξ = M⁻¹L. Necessary and "
            "sufficient (Theorem 3.1)."))
    else:
        h, _, _, accelerating = leader
        Xi = spectra.xi_matrix(A, mission.mass, h)
        eigs = np.linalg.eigvals(Xi)
        rooted = spectra.leader_rooted_spanning_tree(A, h)
        tree_row = Condition(
            "extended digraph has a spanning tree rooted at the leader (Lemma 3.2)", "",
            bool(rooted), None, bool(rooted),
            "Search from the leader along leader -> informed agents and edges j -> i; this is "
            "what makes L + H invertible with Re(λ) > 0.")
        if not accelerating:
            theorem, variant = "3.2", "(3.17) constant-velocity leader"
            thr = spectra.gain_threshold(eigs, include_zero=True)
            conds.append(replace(tree_row, theorem=theorem))
            holds = bool(ratio > thr) and rooted
            conds.append(Condition(
                "gain condition (3.23)", theorem, ratio, thr, bool(ratio > thr),
                f"κ2²/κ1 = {ratio:.6g} against max Im(λ)²/(Re(λ)(Re(λ)²+Im(λ)²)) = {_fmt(thr)} "
                "over all N eigenvalues of Ξ̂ = M⁻¹(L + H); with it Θ̂ is Hurwitz (Theorem 3.2)."))
        else:
            theorem, variant = "3.3", "(3.24)-(3.26) accelerating leader"
            thr = 0.0 if rooted else float("inf")
            conds.append(replace(tree_row, theorem=theorem))
            conds.append(Condition(
                "gains κ1, κ2 > 0", theorem, min(k1, k2), 0.0, bool(min(k1, k2) > 0),
                "With (3.24)-(3.26) the error dynamics reduce to p̃' = ṽ, ṽ' = -κ1 p̃ - κ2 ṽ "
                "(3.29)-(3.30), stable for any positive gains (Theorem 3.3)."))
            conds.append(Condition(
                "exponential convergence κ2 ≥ 2√κ1 (Theorem 3.3)", theorem, k2, 2 * math.sqrt(k1),
                bool(k2 >= 2 * math.sqrt(k1)),
                "Optional: real eigenvalues (no oscillation) of the error dynamics.", required=False))
            holds = rooted
            notes.append("Assumption 3.1: agents share their accelerations with neighbours.")
    report_gain = {"threshold": thr, "value": ratio, "holds": bool(holds)}
    return CheckReport(
        mission=mission.model.name, law=mission.model.law, theorem=theorem, variant=variant,
        conditions=conds, gain_condition=report_gain, spectrum=spectra.spectrum_list(eigs),
        state_source="none", notes=notes)


# ----------------------------------------------------------------------------------------
# Theorems 3.4-3.6: proximity graph consensus


def _check_proximity(mission, state, source) -> CheckReport:
    P: ProximityModel = proximity_model(mission)
    n = mission.n_agents
    leader = _leader_info(mission)
    conds: list[Condition] = []
    notes: list[str] = []
    if leader is None:
        theorem, variant = "3.4", "(3.32) leaderless"
    elif not leader[3]:
        theorem, variant = "3.5", "(3.43) constant-velocity leader"
    else:
        theorem, variant = "3.6", "(3.49) accelerating leader"
    if P.directed:
        conds.append(Condition(
            "common sensing radius r (bidirectional graph)", theorem, False, None, False,
            f"radii differ (min {P.r:g} m); Section 3.2 assumes one r for every agent, the "
            "check below uses the smallest."))
    nb = proximity_neighbours(state.p, P.r)
    connected = is_connected(nb)
    conds.append(Condition(
        "initial proximity graph connected", theorem, bool(connected), None, bool(connected),
        f"G(p(t0)) with r = {P.r:g} m has {nb.n_edges // 2} edges.", source=source))
    pairs = _undirected_pairs(nb)
    s = np.linalg.norm(state.p[pairs[:, 0]] - state.p[pairs[:, 1]], axis=1)
    pot0 = float(P.psi(s).sum())
    psi_add = float(P.psi(P.r - P.eps))
    max_pairs = n * (n - 1) // 2
    q = max_pairs - pairs.shape[0]
    m = mission.mass
    if leader is None:
        vbar = (m[:, None] * state.v).sum(0) / m.sum()  # COM velocity (3.33)
        vt = state.v - vbar
        rest = 0.5 * float((m * (vt**2).sum(1)).sum())
        energy_eq = "(3.36)"
    else:
        h, p0, v0, _ = leader
        pt = state.p - p0
        vt = state.v - v0
        if theorem == "3.5":
            rest = 0.5 * float((h * (pt**2).sum(1) + m * (vt**2).sum(1)).sum())
            energy_eq = "(3.45)"
        else:
            # (3.50): 1/2 Σ h_i |p̃_i|² + 1/2 ṽᵀ (L̂ ⊗ I_n) ṽ with L̂ = L(G(p(t0))) + H
            from fleetctl.graph import laplacian

            Lh = P.velocity_weight * laplacian(nb) + np.diag(h)
            rest = 0.5 * float((h * (pt**2).sum(1)).sum()) + 0.5 * float(np.einsum("ik,ij,jk->", vt, Lh, vt))
            energy_eq = "(3.50)"
    V0 = pot0 + rest
    Vbar = max_pairs * psi_add + rest
    conds.append(Condition(
        "V(x(t0)) ≤ V̄(x(t0)) (3.37)", theorem, V0, Vbar, bool(V0 <= Vbar),
        f"V(x(t0)) {energy_eq} = {V0:.4g}: {pairs.shape[0]} initial edges contribute "
        f"{pot0:.4g}; V̄ counts ψ(r − ε) = {psi_add:.4g} for all N(N−1)/2 = {max_pairs} pairs. "
        "Fails when initial edges are longer than r − ε.", source=source))
    empty = max_pairs * psi_add >= P.psi_hat
    conds.append(Condition(
        "x(t0) ∈ Ω: V̄(x(t0)) < ψ̂ (3.38)", theorem, Vbar, P.psi_hat, bool(Vbar < P.psi_hat),
        (f"V̄ = N(N−1)/2·ψ(r−ε) + {rest:.4g} with N(N−1)/2·ψ(r−ε) = {max_pairs * psi_add:.4g}"
         + (f" ≥ ψ̂ = {P.psi_hat:g}: Ω is empty for this mission whatever the initial state "
            f"(N = {n}, r = {P.r:g}, ε = {P.eps:g})." if empty else f" against ψ̂ = {P.psi_hat:g}.")),
        source=source))
    refined = V0 + q * psi_add
    conds.append(Condition(
        "refined energy bound V(x(t0)) + q·ψ(r−ε) < ψ̂ (proof of Thm " + theorem + ")", theorem,
        refined, P.psi_hat, bool(refined < P.psi_hat),
        f"Sharper sufficient bound used by the proof: only the q = {q} pairs that are not yet "
        "edges can still be added, each adding at most ψ(r − ε).", required=False, source=source))
    if empty:
        notes.append(f"Theorem {theorem}'s set Ω (3.38) is empty for these parameters: even with "
                     f"zero velocities V̄ = {max_pairs * psi_add:.4g} ≥ ψ̂ = {P.psi_hat:g}.")
    if theorem == "3.6":
        notes.append("Assumption 3.1: agents share their accelerations with neighbours.")
    return CheckReport(
        mission=mission.model.name, law=mission.model.law, theorem=theorem, variant=variant,
        conditions=conds, state_source=source, notes=notes)


# ----------------------------------------------------------------------------------------
# Theorems 4.1-4.4: flocking on bidirectional proximity graphs


def _virtual_agents(p: np.ndarray, F: FlockingModel):
    """Distances (N, M) from each agent to its obstacle-induced virtual agent (Lemma 4.3)
    and whether the agent is outside every obstacle (N,)."""
    n = p.shape[0]
    dist = np.full((n, len(F.obstacles)), np.inf)
    outside = np.ones(n, bool)
    for k, ob in enumerate(F.obstacles):
        if ob[0] == "sphere":
            _, y, rad = ob
            c = np.linalg.norm(p - y, axis=1)
            dist[:, k] = c - rad  # |p_i - p̌_ik| with p̌ = μ p + (1 − μ) y, μ = rad/|p − y|
            outside &= c > rad
        else:
            _, y, a = ob
            sd = (p - y) @ a  # signed distance into free space
            dist[:, k] = np.abs(sd)
            outside &= sd > 0
    return dist, outside


def _check_flocking(mission, state, source) -> CheckReport:
    F: FlockingModel = flocking_model(mission)
    n = mission.n_agents
    has_leader = mission.model.leader is not None
    has_obs = len(F.obstacles) > 0
    theorem = {(False, False): "4.1", (True, False): "4.2", (False, True): "4.3", (True, True): "4.4"}[
        (has_leader, has_obs)]
    variant = {"4.1": "(4.4) leaderless", "4.2": "(4.22) leader-followers",
               "4.3": "(4.28)+(4.4) leaderless with obstacles",
               "4.4": "(4.28)+(4.22) leader-followers with obstacles"}[theorem]
    input_eq = {"4.1": "(4.15)", "4.2": "(4.26)", "4.3": "(4.32)", "4.4": "(4.35)"}[theorem]
    conds: list[Condition] = []
    notes: list[str] = []
    if F.directed:
        conds.append(Condition(
            "common sensing radius r (bidirectional graph)", theorem, False, None, False,
            f"radii differ; Section 4.1 needs one r (min {F.r:g} m used below); use law "
            "flocking-directed for per-agent radii."))
    if not np.allclose(mission.mass, 1.0):
        conds.append(Condition(
            "unit masses, model (4.1)", theorem, float(np.max(np.abs(mission.mass - 1))), 0.0, False,
            "Chapter 4 uses v̇_i = u_i; the energy argument does not cover m_i ≠ 1."))
    # --- structural conditions, by construction of the law
    wk = F.omega[:, None] * F.kappa
    asym = float(np.max(np.abs(wk - wk.T))) / float(np.max(np.abs(wk))) if n > 1 else 0.0
    conds.append(Condition(
        "detail balance ω_i κ_ij = ω_j κ_ji (4.11)", theorem, asym, 1e-9, bool(asym <= 1e-9),
        f"max relative asymmetry of ω_i κ_ij over all pairs; the law takes ψ_ij = κ_ij ψ and "
        f"ϑ_ij = κ_ij ϑ (4.10) with {F.kappa_rule}."))
    # --- leader
    xi_nu = F.xi_hat + F.nu_hat
    if has_leader:
        L = mission.model.leader
        acc = L.acceleration.kind
        conds.append(Condition(
            "constant-velocity leader f ≡ 0", theorem, acc, "none", acc == "none",
            "Theorems 4.2/4.4 assume a leader at constant velocity; an accelerating leader "
            "is not covered." if acc != "none" else "Leader acceleration kind is 'none'."))
        inf = np.asarray(L.informed) - 1
        if F.u_hat is not None:
            hr = float(np.max(F.h[inf] * xi_nu[inf] / F.u_hat[inf]))
            conds.append(Condition(
                "h_i ∈ (0, û_i/(ξ̂_i0 + ν̂_i0)) for informed agents", theorem, hr, 1.0,
                bool(hr < 1.0 and np.all(F.h[inf] > 0)),
                f"max over informed i of h_i (ξ̂ + ν̂)/û_i with ξ̂ = {_fmt(float(F.xi_hat.max()))}, "
                f"ν̂ = {_fmt(float(F.nu_hat.max()))}."))
    # --- input condition, worst case over every state (all N − 1 neighbours, all obstacles)
    if F.u_hat is not None:
        lhs = (F.kappa.sum(axis=1) - np.diag(F.kappa)) + F.kappa_ob * len(F.obstacles)
        budget = (F.u_hat - F.h * xi_nu) / (F.phi_hat + F.theta_hat)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(budget > 0, lhs / budget, np.inf)
        worst = float(np.max(ratio))
        i = int(np.argmax(ratio))
        conds.append(Condition(
            f"input condition {input_eq}", theorem, worst, 1.0, bool(worst <= 1.0 + 1e-12),
            f"max over agents of Σ_j κ_ij{' + Σ_k κ_ik^ob' if has_obs else ''} with every other "
            f"agent{' and every obstacle' if has_obs else ''} a neighbour, divided by "
            f"(û_i{' − h_i(ξ̂+ν̂)' if has_leader else ''})/(φ̂ + ϑ̂); φ̂ = {F.phi_hat:.4g}, "
            f"ϑ̂ = {F.theta_hat:.4g}; worst agent {i + 1}. ≤ 1 means ‖u_i‖ ≤ û_i in every state."))
    else:
        notes.append("No input bounds: the input condition is vacuous.")
    # --- state-dependent
    nb = proximity_neighbours(state.p, F.r)
    connected = is_connected(nb)
    conds.append(Condition(
        "initial proximity graph connected", theorem, bool(connected), None, bool(connected),
        f"G(p(t0)) with r = {F.r:g} m has {nb.n_edges // 2} edges.", source=source))
    pairs = _undirected_pairs(nb)
    i_, j_ = pairs[:, 0], pairs[:, 1]
    s = np.linalg.norm(state.p[i_] - state.p[j_], axis=1)
    psi_s = F.psi(s)
    # 1/2 Σ_i ω_i Σ_{j∈N_i} κ_ij ψ = Σ_{pairs} (ω_i κ_ij + ω_j κ_ji)/2 ψ
    pot = float((0.5 * (wk[i_, j_] + wk[j_, i_]) * psi_s).sum())
    if has_leader:
        p0, v0 = F.leader_p0, F.leader_v0
        vt = state.v - v0
        lead = 0.5 * float((F.omega * F.h * F.xi_integral(state.p - p0)).sum())
    else:
        vbar = (F.omega[:, None] * state.v).sum(0) / F.omega.sum()  # WCOM velocity (4.6)
        vt = state.v - vbar
        lead = 0.0
    kin = 0.5 * float((F.omega * (vt**2).sum(1)).sum())
    V0 = pot + kin + lead
    # pairs that may still become edges
    full = np.ones((n, n), bool)
    np.fill_diagonal(full, False)
    full[i_, j_] = False
    full[j_, i_] = False
    mi, mj = np.nonzero(np.triu(full, 1))
    psi_add = float(F.psi(F.r - F.eps))
    add = 0.5 * (wk[mi, mj] + wk[mj, mi]) * psi_add
    Vbar = V0 + float(add.sum())
    iu, ju = np.triu_indices(n, 1)
    Vhat = float(np.min(0.5 * (wk[iu, ju] + wk[ju, iu]) * F.psi_hat)) if n > 1 else float("inf")
    q = int(mi.size)
    why = ""
    if q >= 2 and add.size and float(np.sort(add)[:2].sum()) >= Vhat:
        why = (f" With ε = {F.eps:g}, ψ(r − ε) = {psi_add / F.psi_hat:.3g}·ψ̂, so any two of the "
               f"q = {q} possible new edges already exceed V̂: (4.14) cannot hold for this mission "
               "whatever the initial velocities. Choosing ε = r − d (ψ(r − ε) = 0) removes this term.")
    elif q >= 1 and psi_add > 0:
        why = f" Each of the q = {q} possible new edges adds ψ_ij(r − ε) = {psi_add:.4g}·κ_ij."
    energy_eq = "(4.25)" if has_leader else "(4.9)"
    if not has_obs:
        conds.append(Condition(
            "energy bound V̄ < V̂ (4.14)", theorem, Vbar, Vhat, bool(Vbar < Vhat),
            f"V̄ (4.13) = V(t0) {energy_eq} {V0:.4g} (potential {pot:.4g}, kinetic {kin:.4g}"
            + (f", leader {lead:.4g}" if has_leader else "") + f") + {float(add.sum()):.4g} for "
            f"the q = {q} pairs that may still become edges; V̂ = min (ω_iψ̂_ij + ω_jψ̂_ji)/2." + why,
            source=source))
    else:
        dist, outside = _virtual_agents(state.p, F)
        conds.append(Condition(
            "agents start outside the obstacles", theorem, bool(outside.all()), None,
            bool(outside.all()), "", source=source))
        near = dist <= F.obstacle_range
        ob_pot = float((F.omega[:, None] * F.kappa_ob[:, None] * np.where(
            near, F.psi_ob(np.minimum(dist, F.obstacle_range)), 0.0)).sum())
        Q0 = V0 + ob_pot
        ob_max = F.omega * F.kappa_ob * F.psi_ob_hat
        Qbar = Vbar + float(ob_max.sum()) * len(F.obstacles)
        bound = min(Vhat, float(ob_max.min()))
        m_ob = len(F.obstacles)
        conds.append(Condition(
            "energy bound Q̄ < min{V̂_ij, ψ̂_ik^ob} (Thm " + theorem + ")", theorem, Qbar, bound,
            bool(Qbar < bound),
            f"Q̄ = V̄ + Σ_i ω_i Σ_k ψ̄_ik^ob as stated: it counts the maximum obstacle potential "
            f"of all N·M = {n * m_ob} agent-obstacle pairs, so with N·M ≥ 2 it can never be below "
            f"min ω_i ψ̂_ik^ob. V̄ = {Vbar:.4g}; obstacle term {Qbar - Vbar:.4g}." + why,
            source=source))
        Qref = Q0 + float(add.sum())
        conds.append(Condition(
            "refined energy bound Q(t0) + new-edge potentials < min{V̂, ω_iψ̂^ob} (proof of Lemma 4.4)",
            theorem, Qref, bound, bool(Qref < bound),
            f"Q(t0) (4.29) = {Q0:.4g} (obstacle potential {ob_pot:.4g}) plus the possible new "
            "edges; obstacle potentials vanish at the detection range, so obstacle switches add "
            "no energy and only this bound is needed by the proof.", required=False, source=source))
    notes.append(f"APF (4.18): r = {F.r:g}, d = {F.d:g}, ψ̂ = {F.psi_hat:g}, ε = {F.eps:g}; "
                 f"ψ(r − ε)/ψ̂ = {psi_add / F.psi_hat:.3g}.")
    return CheckReport(
        mission=mission.model.name, law=mission.model.law, theorem=theorem, variant=variant,
        conditions=conds, state_source=source, notes=notes)


# ----------------------------------------------------------------------------------------
# Section 4.2: directed flocking (connectivity only)


def _check_directed(mission, state, source) -> CheckReport:
    nb = proximity_neighbours(state.p, mission.radius)
    sc = is_strongly_connected(nb)
    conds = [
        Condition("initial proximity digraph strongly connected", "4.5", bool(sc), None, bool(sc),
                  "Per-agent radii r_i (4.37); γ > 0 needs strong connectivity.", source=source),
        Condition("Theorem 4.5 energy and gain conditions ((4.57), (4.59))", "4.5", None, None, False,
                  "Not evaluated by this version of fleetctl check; the law runs without the "
                  "guarantee (Remark 4.12: the thesis did not simulate it either)."),
    ]
    return CheckReport(mission=mission.model.name, law=mission.model.law, theorem="4.5",
                       variant="(4.53) directed proximity graph", conditions=conds,
                       state_source=source, notes=["Theorem 4.5 is not checked beyond connectivity."])


def check_mission(mission, state: FleetState | None = None) -> CheckReport:
    """Evaluate the preconditions of the theorem that covers ``mission``'s law.

    Args:
        mission: a validated :class:`fleetctl.mission.Mission`.
        state: initial state (t0, p (N, n) [m], v (N, n) [m/s], ENU); default: the mission's
            explicit initial state, or one draw from its boxes (seed ``mission.seed``).

    Returns:
        :class:`CheckReport`; ``report.all_hold`` is True when every required condition holds.
    """
    law = mission.model.law
    if law == "consensus-digraph":
        return _check_digraph(mission, None, "none")
    st, source = _resolve_state(mission, state)
    p = np.asarray(st.p, dtype=float)
    v = np.asarray(st.v, dtype=float)
    st = FleetState(t=float(st.t), p=p, v=v, a=st.a)
    if law == "consensus-proximity":
        return _check_proximity(mission, st, source)
    if law == "flocking":
        return _check_flocking(mission, st, source)
    try:
        from fleetctl.theory.directed import check_directed  # Section 4.2 (issue 6)
    except ImportError:  # not landed yet: connectivity only
        return _check_directed(mission, st, source)
    return check_directed(mission, st, source)
