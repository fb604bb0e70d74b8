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
flocking-directed      any                         Theorem 4.5, controller (4.53) (fleetctl.theory.directed)
=====================  ==========================  =========================================

Conditions that depend on the initial state are evaluated on ``state`` when given; otherwise
on the mission's explicit initial state, or, for box-drawn initial conditions, on one draw from
the boxes with ``numpy.random.default_rng(mission.seed)`` (rows marked ``source="draw"``; the
draw is the mission's own, :meth:`fleetctl.mission.Mission.draw_state`, so this module never
imports the mission package, which sits above it).

Where a condition *as stated in the thesis* is far more conservative than its proof needs, the
stated form is the required row and the sharper bound that the proof supports is added as an
informational row (``required=False``), so users see both. See ``docs/theory.md``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from fleetctl.errors import MissionError
from fleetctl.laws import build_controller
from fleetctl.laws.obstacles import virtual_agents
from fleetctl.state import FleetState
from fleetctl.theory import spectra
from fleetctl.theory.directed import check_directed
from fleetctl.theory.monitors import fast_connected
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
    # the same single draw the simulator makes, without resampling
    st = mission.draw_state(np.random.default_rng(int(mission.model.seed)))
    return st, ("draw" if mission.initial_is_random else "explicit")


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
        h = _leader_info(mission)[0]
        # which law runs: (3.24)-(3.26) with acceleration feed-forward, else (3.17)
        # (``leader.feedforward`` may override the automatic choice, cf. Example 3.3)
        accelerating = _controller(mission).variant == "(3.24)-(3.26)"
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
            lrow = _leader_row(theorem, mission)
            if not lrow.holds:
                conds.append(lrow)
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
# the law's own controller (same APFs, ε, gains and energies as sim / run)

_CTRL_CACHE: dict[int, tuple] = {}


def _controller(mission):
    """``build_controller(mission)``, cached per mission object (resampling calls the check
    once per draw)."""
    hit = _CTRL_CACHE.get(id(mission))
    if hit is not None and hit[0] is mission:
        return hit[1]
    ctrl = build_controller(mission)
    if len(_CTRL_CACHE) > 32:
        _CTRL_CACHE.clear()
    _CTRL_CACHE[id(mission)] = (mission, ctrl)
    return ctrl


def _leader_row(theorem: str, mission) -> Condition:
    """Row 'constant-velocity leader' (Theorems 3.2, 3.5, 4.2, 4.4 assume f ≡ 0)."""
    kind = mission.model.leader.acceleration.kind
    return Condition(
        "constant-velocity leader f ≡ 0", theorem, kind, "none", kind == "none",
        "The theorem covers a leader at constant velocity only; Example 3.3 shows the law "
        "without acceleration feed-forward does not track an accelerating one." if kind != "none"
        else "Leader acceleration kind is 'none'.")


# ----------------------------------------------------------------------------------------
# Theorems 3.4-3.6: proximity graph consensus


def _check_proximity(mission, state, source) -> CheckReport:
    ctrl = _controller(mission)
    n = mission.n_agents
    r, eps, psi_hat = float(ctrl.apf.r), float(ctrl.epsilon), float(ctrl.apf.psi_max)
    theorem = {"(3.32)": "3.4", "(3.42)-(3.43)": "3.5", "(3.47)-(3.49)": "3.6"}[ctrl.variant]
    variant = ctrl.variant + {"3.4": " leaderless", "3.5": " constant-velocity leader",
                              "3.6": " accelerating leader"}[theorem]
    conds: list[Condition] = []
    notes: list[str] = []
    if theorem == "3.5":
        row = _leader_row(theorem, mission)
        if not row.holds:
            conds.append(row)
    topo = ctrl.init_topology(state)
    nb = topo.neighbours
    connected = fast_connected(nb)
    conds.append(Condition(
        "initial proximity graph connected", theorem, bool(connected), None, bool(connected),
        f"G(p(t0)) with r = {r:g} m has {nb.n_edges // 2} edges.", source=source))
    pairs = _undirected_pairs(nb)
    s = np.linalg.norm(state.p[pairs[:, 0]] - state.p[pairs[:, 1]], axis=1)
    pot0 = float(ctrl.apf.psi(s).sum())
    V0 = float(ctrl.energy(state, topo, ctrl.leader(state.t)))
    rest = V0 - pot0  # kinetic (and leader) part of the law's energy at t0
    psi_add = float(ctrl.apf.psi(r - eps))
    max_pairs = n * (n - 1) // 2
    q = max_pairs - pairs.shape[0]
    energy_eq = {"3.4": "(3.36)", "3.5": "(3.45)", "3.6": "(3.50)"}[theorem]
    Vbar = max_pairs * psi_add + rest
    conds.append(Condition(
        "V(x(t0)) ≤ V̄(x(t0)) (3.37)", theorem, V0, Vbar, bool(V0 <= Vbar),
        f"V(x(t0)) {energy_eq} = {V0:.4g}: {pairs.shape[0]} initial edges contribute "
        f"{pot0:.4g}; V̄ counts ψ(r − ε) = {psi_add:.4g} for all N(N−1)/2 = {max_pairs} pairs. "
        "Fails when initial edges are longer than r − ε.", source=source))
    empty = max_pairs * psi_add >= psi_hat
    conds.append(Condition(
        "x(t0) ∈ Ω: V̄(x(t0)) < ψ̂ (3.38)", theorem, Vbar, psi_hat, bool(Vbar < psi_hat),
        (f"V̄ = N(N−1)/2·ψ(r−ε) + {rest:.4g} with N(N−1)/2·ψ(r−ε) = {max_pairs * psi_add:.4g}"
         + (f" ≥ ψ̂ = {psi_hat:g}: Ω is empty for this mission whatever the initial state "
            f"(N = {n}, r = {r:g}, ε = {eps:g})." if empty else f", against ψ̂ = {psi_hat:g}.")),
        source=source))
    refined = V0 + q * psi_add
    conds.append(Condition(
        "refined energy bound V(x(t0)) + q·ψ(r−ε) < ψ̂ (proof of Thm " + theorem + ")", theorem,
        refined, psi_hat, bool(refined < psi_hat),
        f"Sharper sufficient bound the proof supports: only the q = {q} pairs that are not yet "
        "edges can still be added, each adding at most ψ(r − ε).", required=False, source=source))
    if empty:
        notes.append(f"Theorem {theorem}'s set Ω (3.38) is empty for these parameters: even with "
                     f"zero velocities V̄ ≥ N(N−1)/2·ψ(r−ε) = {max_pairs * psi_add:.4g} ≥ ψ̂ = {psi_hat:g}.")
    if theorem == "3.6":
        notes.append("Assumption 3.1: agents share their accelerations with neighbours.")
    return CheckReport(
        mission=mission.model.name, law=mission.model.law, theorem=theorem, variant=variant,
        conditions=conds, state_source=source, notes=notes)


# ----------------------------------------------------------------------------------------
# Theorems 4.1-4.4: flocking on bidirectional proximity graphs


def _check_flocking(mission, state, source) -> CheckReport:
    try:
        ctrl = _controller(mission)
    except MissionError as e:
        if e.field != "leader.gain":
            raise
        # the leader terms alone exceed an input bound: h_i outside the range of Theorem 4.2/4.4
        th = "4.4" if mission.model.obstacles else "4.2"
        return CheckReport(
            mission=mission.model.name, law=mission.model.law, theorem=th,
            variant="(4.22) leader-followers", state_source=source,
            conditions=[Condition("h_i ∈ (0, û_i/(ξ̂_i0 + ν̂_i0)) for informed agents", th, None, 1.0,
                                  False, e.reason)],
            notes=["The other conditions are not evaluated: the law cannot be built with these gains."])
    prm = ctrl.fparams
    des = ctrl.design
    n = mission.n_agents
    r, d, eps, psi_hat = float(prm.apf.r), float(prm.apf.d), float(ctrl.epsilon), float(prm.apf.psi_max)
    has_leader = mission.model.leader is not None
    m_ob = len(prm.spheres) + len(prm.walls)
    has_obs = m_ob > 0 and prm.obstacle_apf is not None
    theorem = {(False, False): "4.1", (True, False): "4.2", (False, True): "4.3", (True, True): "4.4"}[
        (has_leader, has_obs)]
    variant = ctrl.variant + {"4.1": " leaderless", "4.2": " leader-followers",
                              "4.3": " leaderless with obstacles",
                              "4.4": " leader-followers with obstacles"}[theorem]
    input_eq = {"4.1": "(4.15)", "4.2": "(4.26)", "4.3": "(4.32)", "4.4": "(4.35)"}[theorem]
    conds: list[Condition] = []
    notes: list[str] = []
    kappa, omega = np.asarray(prm.kappa, float), np.asarray(prm.omega, float)
    wk = omega * kappa  # ω_i κ_ij, with κ_ij = κ_i for every j
    asym = float((wk.max() - wk.min()) / wk.max()) if n > 1 else 0.0
    conds.append(Condition(
        "detail balance ω_i κ_ij = ω_j κ_ji (4.11)", theorem, asym, 1e-9, bool(asym <= 1e-9),
        "max relative asymmetry of ω_i κ_ij over all pairs; the law takes ψ_ij = κ_ij ψ and "
        "ϑ_ij = κ_ij ϑ (4.10) with κ_ij = κ_i = b_i/((K + M)(φ̂ + ϑ̂)), ω_i = 1/κ_i "
        "(fleetctl.laws.flocking.design_gains)."))
    u_hat = np.asarray(ctrl.input_bounds, float)
    lead_b = np.asarray(des["leader_bound"], float)  # h_i (ξ̂ + ν̂)
    if has_leader:
        conds.append(_leader_row(theorem, mission))
        inf = ctrl.h > 0
        hr = float(np.max(lead_b[inf] / u_hat[inf]))
        conds.append(Condition(
            "h_i ∈ (0, û_i/(ξ̂_i0 + ν̂_i0)) for informed agents", theorem, hr, 1.0,
            bool(hr < 1.0 and np.all(ctrl.h[inf] > 0)),
            f"max over informed i of h_i (ξ̂ + ν̂)/û_i with ξ̂ = {prm.xi_gain * np.sqrt(ctrl.dim):.4g}, "
            f"ν̂ = {prm.nu_gain * np.sqrt(ctrl.dim):.4g} (c·√n of the tanh terms)."))
    # input condition in the worst case over every state: all N − 1 agents and all M obstacles near
    ph, th = float(des["phi_hat"]), float(des["theta_hat"])
    ph_o, th_o = float(des["phi_hat_ob"]), float(des["theta_hat_ob"])
    kob = np.asarray(prm.kappa_ob, float) if has_obs else np.zeros(n)
    worst_u = (n - 1) * kappa * (ph + th) + m_ob * kob * (ph_o + th_o) + lead_b
    ratio = worst_u / u_hat
    worst = float(ratio.max())
    i = int(np.argmax(ratio))
    K = int(des["degree_bound"])
    conds.append(Condition(
        f"input condition {input_eq}", theorem, worst, 1.0, bool(worst <= 1.0 + 1e-9),
        f"max over agents of the input bound (4.5)/(4.23) with every other agent a neighbour"
        f"{' and every obstacle near' if has_obs else ''}, over û_i: "
        f"(N−1)κ_i(φ̂+ϑ̂){' + Mκ^ob_i(φ̂_o+ϑ̂_o)' if has_obs else ''}"
        f"{' + h_i(ξ̂+ν̂)' if has_leader else ''} ≤ û_i; φ̂ = {ph:.4g}, ϑ̂ = {th:.4g}; worst agent "
        f"{i + 1}. ≤ 1 means ‖u_i‖ ≤ û_i in every state"
        + (f" (gains.degree_bound K = {K} < N − 1: it then holds only while every agent has ≤ {K} "
           "neighbours)." if K < n - 1 else ".")))
    # state-dependent rows
    topo = ctrl.init_topology(state)
    nb = topo.neighbours
    connected = fast_connected(nb)
    conds.append(Condition(
        "initial proximity graph connected", theorem, bool(connected), None, bool(connected),
        f"G(p(t0)) with r = {r:g} m has {nb.n_edges // 2} edges.", source=source))
    if K < n - 1:
        deg = int(np.bincount(nb.dst, minlength=n).max()) if nb.n_edges else 0
        conds.append(Condition(
            "initial degrees ≤ gains.degree_bound", theorem, deg, K, bool(deg <= K),
            "the input condition is designed for at most K neighbours per agent.", source=source))
    pairs = _undirected_pairs(nb)
    i_, j_ = pairs[:, 0], pairs[:, 1]
    V0 = float(ctrl.energy(state, topo, ctrl.leader(state.t)))  # (4.9)/(4.25)/(4.29) of the law
    ob_pot = 0.0
    if has_obs:
        va = virtual_agents(state.p, state.v, prm.spheres, prm.walls, prm.obstacle_apf.r)
        if va.size:
            ob_pot = float((omega[va.agent] * kob[va.agent] * prm.obstacle_apf.psi(va.s)).sum())
        inside = bool(va.size and np.any(va.s <= 0))
        conds.append(Condition(
            "agents start outside the obstacles", theorem, not inside, None, not inside,
            "signed distance to every obstacle surface > 0 (Lemma 4.3).", source=source))
    Vinit = V0 - ob_pot
    full = np.ones((n, n), bool)
    np.fill_diagonal(full, False)
    full[i_, j_] = False
    full[j_, i_] = False
    mi, mj = np.nonzero(np.triu(full, 1))
    psi_add = float(prm.apf.psi(r - eps))
    add = 0.5 * (wk[mi] + wk[mj]) * psi_add
    Vbar = Vinit + float(add.sum())
    iu, ju = np.triu_indices(n, 1)
    Vhat = float(np.min(0.5 * (wk[iu] + wk[ju]) * psi_hat)) if n > 1 else float("inf")
    q = int(mi.size)
    why = ""
    if q >= 2 and float(np.sort(add)[:2].sum()) >= Vhat:
        why = (f" With ε = {eps:g}, ψ(r − ε) = {psi_add / psi_hat:.3g}·ψ̂, so any two of the "
               f"q = {q} possible new edges already exceed V̂: (4.14) cannot hold for this mission "
               "whatever the initial velocities. Choosing ε = r − d (ψ(r − ε) = 0) removes this term.")
    elif q >= 1 and psi_add > 0:
        why = f" Each of the q = {q} possible new edges adds up to {psi_add:.4g}·ω_iκ_ij."
    energy_eq = "(4.25)" if has_leader else "(4.9)"
    if not has_obs:
        conds.append(Condition(
            "energy bound V̄ < V̂ (4.14)", theorem, Vbar, Vhat, bool(Vbar < Vhat),
            f"V̄ (4.13) = V(t0) {energy_eq} = {Vinit:.4g} plus {float(add.sum()):.4g} for the q = {q} "
            f"pairs that may still become edges (ψ(r − ε) each); V̂ = min (ω_iψ̂_ij + ω_jψ̂_ji)/2 "
            f"= {Vhat:.4g}." + why, source=source))
    else:
        ob_max = omega * kob * float(prm.obstacle_apf.psi_max)
        Qbar = Vbar + float(ob_max.sum()) * m_ob
        bound = min(Vhat, float(ob_max.min()))
        conds.append(Condition(
            "energy bound Q̄ < min{V̂_ij, ψ̂_ik^ob} (Thm " + theorem + ")", theorem, Qbar, bound,
            bool(Qbar < bound),
            f"Q̄ = V̄ + Σ_i ω_i Σ_k ψ̄_ik^ob as stated counts the maximum obstacle potential of all "
            f"N·M = {n * m_ob} agent-obstacle pairs, each at least min ω_i ψ̂_ik^ob, so it can never "
            f"hold. V̄ = {Vbar:.4g}; obstacle term {Qbar - Vbar:.4g}." + why, source=source))
        Qref = V0 + float(add.sum())
        conds.append(Condition(
            "refined energy bound Q(t0) + new-edge potentials < min{V̂, ω_iψ̂^ob} (proof of Lemma 4.4)",
            theorem, Qref, bound, bool(Qref < bound),
            f"Q(t0) (4.29) = {V0:.4g} (obstacle potential {ob_pot:.4g}) plus the possible new "
            "edges: obstacle potentials vanish at the detection range, so obstacle switches add "
            "no energy and the proof needs only this bound.", required=False, source=source))
        L0 = ctrl.leader(state.t)
        if has_leader and L0 is not None and float(np.linalg.norm(L0.v)) > 0:
            notes.append("Theorem 4.4 with a moving leader: near obstacles the energy (4.29) can rise "
                         "(Lemma 4.4 treats the virtual agents as if they moved with the leader frame; "
                         "see fleetctl.laws.flocking), so its guarantees are not established here.")
    notes.append(f"APF (4.18): r = {r:g}, d = {d:g}, ψ̂ = {psi_hat:g}, ε = {eps:g}; "
                 f"ψ(r − ε)/ψ̂ = {psi_add / psi_hat:.3g}.")
    return CheckReport(
        mission=mission.model.name, law=mission.model.law, theorem=theorem, variant=variant,
        conditions=conds, state_source=source, notes=notes)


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
    return check_directed(mission, st, source)  # Section 4.2, Theorem 4.5
