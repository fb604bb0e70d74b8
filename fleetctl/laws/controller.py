"""The Controller of the laws of Sections 3.1, 3.2 and 4.1: one object per mission that plugs a
thesis law into sim, run and replay.

``Controller(mission)`` (built through :func:`fleetctl.laws.build_controller`) resolves the
mission's law, gains, potential, leader, obstacles and hysteresis; it satisfies
:class:`fleetctl.laws.contract.ControllerProtocol` (docs/DESIGN.md "Core API"):

    topo = ctrl.init_topology(state)          # N_i(t0) = {j: ‖p_ij‖ < r} (or the fixed digraph)
    topo = ctrl.update_topology(topo, state)  # hysteresis process, Definition 3.2
    u    = ctrl.inputs(state, topo, leader)   # (N, n) forces, pure
    E    = ctrl.energy(state, topo, leader)   # (3.36)/(3.45)/(3.50)/(4.9)/(4.25)/(4.29)
    ctrl.leader(t) -> LeaderState | None      # analytic virtual leader
    ctrl.sigma(state, topo) -> (N,) | None    # σ_i (4.19) for the flocking laws
    ctrl.step_rate(state, topo) -> float | None  # fastest mode [1/s], for sim's sub-steps

Which equation runs (``ctrl.variant``):

=====================  ==========================  ==========================================
law                    leader                      law
=====================  ==========================  ==========================================
consensus-digraph      none                        (3.3)
consensus-digraph      acceleration kind none      (3.16)-(3.17)
consensus-digraph      accelerating                (3.24)-(3.26)
consensus-proximity    none                        (3.32) with APF (3.31)
consensus-proximity    acceleration kind none      (3.42)-(3.43)
consensus-proximity    accelerating                (3.47)-(3.49)
flocking               none / any                  (4.4) / (4.22), + (4.28) with obstacles
=====================  ==========================  ==========================================

``leader.feedforward`` (optional, bool) overrides the automatic choice of the consensus laws:
``false`` runs (3.17)/(3.43) even for an accelerating leader (Example 3.3 shows it does not
track), ``true`` runs (3.24)/(3.49) for a constant-velocity one.

Accelerations for (3.24)-(3.26), (3.47)-(3.49) (Assumption 3.1): with ``accel_mode="exact"``
(default, used by ``sim``) the implicit law is solved exactly for all agents at once
(L̂ v̇ = R, :func:`~fleetctl.laws.consensus.accel_law_exact`), which is the closed loop the
theorems analyse, and ``state.a`` is ignored. With ``accel_mode="shared"`` (for ``run`` over
MAVLink, where each vehicle only has what its neighbours broadcast) the neighbours'
accelerations are taken from ``state.a`` (N, n) [m/s²] — e.g. the ones applied at the previous
tick — and zeros when ``state.a`` is None.
"""

from __future__ import annotations

import numpy as np

from fleetctl.errors import MissionError
from fleetctl.graph.hysteresis import Topology, fixed_topology, initial_topology, update_topology
from fleetctl.graph.neighbours import Neighbours
from fleetctl.laws import consensus as C
from fleetctl.laws import flocking as F
from fleetctl.laws.contract import warm_up
from fleetctl.laws.leader import leader_from_mission
from fleetctl.laws.obstacles import Obstacles, parse_obstacles
from fleetctl.laws.potentials import BoundedAPF, FlockingAPF, ObstacleAPF
from fleetctl.state import FleetState, LeaderState

#: fleets at least this large evaluate the flocking law with the compiled kernels by default
KERNEL_MIN_AGENTS = 64


def _flocking_kernels():
    """fleetctl.laws._kernels, imported on first use (numba start-up is ~1-2 s)."""
    from fleetctl.laws import _kernels as K

    return K


def _err(mission, field: str, reason: str) -> MissionError:
    return MissionError(reason, file=getattr(mission, "source", None), field=field)


def _gain(mission, name: str) -> float:
    g = mission.gain(name)
    arr = np.asarray(g, dtype=float)
    if arr.ndim:
        raise _err(mission, f"gains.{name}", "must be a single number for this law")
    return float(arr)


def leader_gains(mission) -> np.ndarray:
    """(N,) h_i from ``leader.informed``/``leader.gain`` (0 for uninformed agents)."""
    n = mission.n_agents
    h = np.zeros(n)
    L = mission.model.leader
    if L is None:
        return h
    g = np.broadcast_to(np.asarray(L.gain, dtype=float), (len(L.informed),))
    for k, a in enumerate(L.informed):
        h[a - 1] = g[k]
    return h


def _common_radius(mission, law: str) -> float:
    if mission.directed_sensing:
        raise _err(mission, "agents.sensing_radius",
                   f"law {law} needs one common sensing radius (Sections 3.2, 4.1); per-agent radii make a digraph")
    return float(mission.radius[0])


def default_epsilon(mission) -> float:
    """Hysteresis ε [m] used when the mission gives none.

    consensus-proximity: 0.2·r (Examples 3.5-3.7 have r = 5, ε = 1). flocking: r − d, so that
    new edges join at the APF's minimum ψ(r − ε) = ψ(d) = 0 and the energy condition (4.14) is
    attainable (with Example 4.1's ε = 0.1 it is not, see docs/laws.md). Other laws: 0.1·r.
    """
    if mission.model.hysteresis is not None:
        return float(mission.model.hysteresis)
    r = float(np.min(mission.radius))
    if mission.model.law == "flocking":
        return r - _desired_distance(mission, r)
    if mission.model.law == "consensus-proximity":
        return 0.2 * r
    return 0.1 * r


def _desired_distance(mission, r: float) -> float:
    d = mission.model.potential.desired_distance
    d = r / 2 if d is None else float(d)
    if not 0 < d < r:
        raise _err(mission, "potential.desired_distance", f"d = {d:g} must be in (0, r = {r:g})")
    return d


def _feedforward(mission) -> bool:
    L = mission.model.leader
    if L.feedforward is not None:
        return bool(L.feedforward)
    return L.acceleration.kind != "none"


class Controller:
    """A resolved law for one mission. Build with :func:`build_controller`.

    Attributes:
        law: mission law name. variant: the equation that runs, e.g. "(3.24)-(3.26)".
        mass: (N,) m_i [kg]. input_bounds: (N,) û_i [N] or None. radius: (N,) r_i [m].
        epsilon: hysteresis ε [m] (None for the fixed digraph). dim: n. n_agents: N.
        h: (N,) leader gains. informed: (N,) h_i > 0. needs_accelerations: the law uses
        neighbours' accelerations. obstacles: :class:`~fleetctl.laws.obstacles.Obstacles`
        (empty except for flocking with obstacles). accel_mode: "exact" or "shared" (see
        module docstring).
        params: dict of resolved parameters (gains, ψ̂, d, and for flocking the κ_i, ω_i design).
    """

    def __init__(self, mission, *, accel_mode: str = "exact"):
        if accel_mode not in ("exact", "shared"):
            raise ValueError(f"accel_mode must be 'exact' or 'shared', not {accel_mode!r}")
        m = mission.model
        self.mission = mission
        self.law = m.law
        self.dim = int(m.dim)
        self.n_agents = int(mission.n_agents)
        self.mass = np.asarray(mission.mass, float)
        self.radius = np.asarray(mission.radius, float)
        self.accel_mode = accel_mode
        #: evaluate the flocking per-edge sum with the compiled kernel (tested equal to numpy):
        #: None = automatically for N >= KERNEL_MIN_AGENTS, True = always, False = never
        self.use_kernels: bool | None = None
        self.h = leader_gains(mission)
        self._leader = leader_from_mission(mission)
        self.informed = self.h > 0
        self.params: dict = {}
        self.needs_accelerations = False
        self.epsilon = None
        self.obstacles = Obstacles()
        self._lhat_cache = None  # (topology, λ_min(L̂)) for step_rate of (3.49)
        self._input_bounds = None if mission.input_bound is None else np.asarray(mission.input_bound, float)
        if m.offsets is not None and self.law != "consensus-digraph":
            raise _err(mission, "offsets", f"offsets δ_i are used by law consensus-digraph only, not {self.law}")
        self.offsets = None if m.offsets is None else np.asarray(m.offsets, float)
        if self.law == "consensus-digraph":
            self._setup_digraph(mission)
        elif self.law == "consensus-proximity":
            self._setup_proximity(mission)
        elif self.law == "flocking":
            self._setup_flocking(mission)
        else:  # pragma: no cover - guarded by build_controller
            raise _err(mission, "law", f"no controller for law {self.law}")

    # ------------------------------------------------------------------ set-up per law
    def _setup_digraph(self, mission):
        m = mission.model
        n = self.n_agents
        pairs = np.asarray(m.graph.edges, dtype=np.int64) - 1
        w = np.ones(pairs.shape[0]) if m.graph.weights is None else np.asarray(m.graph.weights, float)
        self._nb = Neighbours.from_pairs(n, pairs[:, 0], pairs[:, 1], w)
        self.k1, self.k2 = _gain(mission, "kappa1"), _gain(mission, "kappa2")
        self.params.update(kappa1=self.k1, kappa2=self.k2)
        if m.leader is None:
            self.variant = "(3.3)"
        elif _feedforward(mission):
            self.variant = "(3.24)-(3.26)"
            self.needs_accelerations = True
        else:
            self.variant = "(3.16)-(3.17)"

    def _setup_proximity(self, mission):
        m = mission.model
        r = _common_radius(mission, self.law)
        pot = m.potential
        if pot.kind not in (None, "bounded"):
            raise _err(mission, "potential.kind", f"law consensus-proximity uses the bounded APF (3.31) 'bounded', not {pot.kind!r}")
        psi_max = 100.0 if pot.psi_max is None else float(pot.psi_max)
        self.apf = BoundedAPF(r=r, psi_max=psi_max)
        self.epsilon = default_epsilon(mission)
        self.a_ij = _gain(mission, "velocity_gain")
        self.k1, self.k2 = _gain(mission, "kappa1"), _gain(mission, "kappa2")
        self.params.update(r=r, psi_max=psi_max, epsilon=self.epsilon, velocity_gain=self.a_ij,
                           kappa1=self.k1, kappa2=self.k2)
        if m.leader is None:
            self.variant = "(3.32)"
        elif _feedforward(mission):
            self.variant = "(3.47)-(3.49)"
            self.needs_accelerations = True
        else:
            self.variant = "(3.42)-(3.43)"

    def _setup_flocking(self, mission):
        m = mission.model
        r = _common_radius(mission, self.law)
        pot = m.potential
        if pot.kind not in (None, "flocking"):
            raise _err(mission, "potential.kind", f"law flocking uses the APF (4.18) 'flocking', not {pot.kind!r}")
        d = _desired_distance(mission, r)
        psi_max = 1.0 if pot.psi_max is None else float(pot.psi_max)
        self.apf = FlockingAPF(r=r, d=d, psi_max=psi_max)
        self.epsilon = default_epsilon(mission)
        if self._input_bounds is None:
            self._input_bounds = np.ones(self.n_agents)  # documented default û_i = 1 N
        self.obstacles = obs = parse_obstacles(m.obstacles)
        M = len(obs)
        oapf = None
        if M:
            r_o = r if pot.obstacle_distance is None else float(pot.obstacle_distance)
            psi_o = psi_max if pot.obstacle_psi_max is None else float(pot.obstacle_psi_max)
            oapf = ObstacleAPF(r=r_o, psi_max=psi_o)
        K = m.gains.get("degree_bound") if "degree_bound" in m.gains else None
        K = self.n_agents - 1 if K is None else int(round(float(K)))
        if K < 1 and self.n_agents > 1:
            raise _err(mission, "gains.degree_bound", "must be >= 1")
        vg, vs = _gain(mission, "velocity_gain"), _gain(mission, "tanh_scale")
        og = _gain(mission, "obstacle_gain")
        xg, xs = _gain(mission, "leader_position_gain"), _gain(mission, "leader_position_scale")
        ng = _gain(mission, "leader_velocity_gain")
        has_leader = m.leader is not None
        try:
            des = flocking_design_values(self._input_bounds, self.dim, self.apf, vg, h=self.h if has_leader else None,
                                         xi_gain=xg, nu_gain=ng, degree_bound=K, n_obstacles=M,
                                         obstacle_apf=oapf, ob_gain=og)
        except ValueError as e:
            raise _err(mission, "leader.gain", str(e)) from None
        self.design = des
        self.fparams = F.FlockingParams(
            apf=self.apf, kappa=des["kappa"], omega=des["omega"], mass=self.mass, vel_gain=vg, vel_scale=vs,
            h=self.h if has_leader else None, xi_gain=xg, xi_scale=xs, nu_gain=ng, obstacle_apf=oapf,
            kappa_ob=des["kappa_ob"], ob_gain=og, spheres=obs.sphere_pairs, walls=obs.wall_pairs)
        self.params.update(r=r, d=d, psi_max=psi_max, epsilon=self.epsilon, velocity_gain=vg, tanh_scale=vs,
                           leader_position_gain=xg, leader_position_scale=xs, leader_velocity_gain=ng,
                           obstacle_gain=og, degree_bound=K, design=des)
        self.variant = "(4.22)" if has_leader else "(4.4)"
        if M:
            self.variant += "+(4.28)"

    # ------------------------------------------------------------------ contract
    @property
    def input_bounds(self):
        """(N,) û_i [N] or None (flocking always has bounds: default 1 N each)."""
        return self._input_bounds

    def leader(self, t: float) -> LeaderState | None:
        """Virtual leader state at time t [s] (analytic), or None for leaderless missions."""
        return None if self._leader is None else self._leader.state(t)

    def init_topology(self, state: FleetState) -> Topology:
        """Initial neighbour structure: the fixed digraph, or N_i(t0) = {j: ‖p_ij‖ < r}."""
        if self.law == "consensus-digraph":
            return fixed_topology(self._nb)
        return initial_topology(state.p, self.radius, self.epsilon)

    def update_topology(self, topo: Topology, state: FleetState) -> Topology:
        """Hysteresis process (Definition 3.2) at ``state.p``; returns ``topo`` if unchanged."""
        return update_topology(topo, state.p)

    def inputs(self, state: FleetState, topo: Topology, leader: LeaderState | None = None) -> np.ndarray:
        """Inputs u (N, n) [N] of the mission's law at ``state`` over ``topo`` (pure).

        With ``topo.received`` (a communication model: each receiver's last received copy of
        its neighbours' states, per edge) the per-edge terms use those copies instead of the
        true ``state`` rows of the senders (agent i's own state is always ``state``'s), and the
        implicit laws (3.24)-(3.26), (3.47)-(3.49) take the neighbours' accelerations from the
        received copies (the shared form, whatever ``accel_mode``)."""
        nb = topo.neighbours
        p, v = np.asarray(state.p), np.asarray(state.v)
        rec = topo.received
        pj, vj, aj = (None, None, None) if rec is None else rec
        if self._leader is not None and leader is None:
            leader = self.leader(state.t)
        if self.law == "consensus-digraph":
            if not self.needs_accelerations:
                return C.consensus_digraph(p, v, nb.src, nb.dst, nb.weight, self.k1, self.k2, self.offsets,
                                           self.h if leader is not None else None, leader, pj, vj)
            R, eta = C.consensus_digraph_accel_terms(p, v, nb.src, nb.dst, nb.weight, self.mass, self.k1, self.k2,
                                                     self.offsets, self.h, leader, pj, vj)
            return self._implicit(R, eta, nb, state, aj=aj, received=rec is not None)
        if self.law == "consensus-proximity":
            w = self.a_ij * nb.weight
            if not self.needs_accelerations:
                return C.consensus_proximity(p, v, nb.src, nb.dst, w, self.apf, self.h if leader is not None else None,
                                             leader, self.k1, self.k2, pj, vj)
            R, eta = C.consensus_proximity_accel_terms(p, v, nb.src, nb.dst, w, self.mass, self.apf, self.h, leader,
                                                       self.k1, self.k2, pj, vj)
            return self._implicit(R, eta, nb, state, w, aj=aj, received=rec is not None)
        if rec is not None:
            fp = self.fparams
            S = F.flocking_pair_sum(p, v, nb.src, nb.dst, fp.apf, fp.vel_gain, fp.vel_scale, None, pj=pj, vj=vj)
            return F.flocking_inputs(p, v, nb.src, nb.dst, fp, leader, pair_sum=S)
        S = None
        use = self.use_kernels if self.use_kernels is not None else self.n_agents >= KERNEL_MIN_AGENTS
        _K = _flocking_kernels() if use else None
        if _K is not None and p.flags.c_contiguous and v.flags.c_contiguous and p.dtype == np.float64 \
                and v.dtype == np.float64:
            S = _K.flocking_pair_sum_fast(p, v, nb.src, nb.dst, topo.n_pairs, self.apf,
                                          self.fparams.vel_gain, self.fparams.vel_scale)
        if S is None:
            fp = self.fparams
            S = F.flocking_pair_sum(p, v, nb.src, nb.dst, fp.apf, fp.vel_gain, fp.vel_scale,
                                    topo.n_pairs)
        return F.flocking_inputs(p, v, nb.src, nb.dst, self.fparams, leader, pair_sum=S)

    def _implicit(self, R, eta, nb, state, w=None, aj=None, received=False):
        w = nb.weight if w is None else w
        if received:
            return C.accel_law_shared(R, eta, nb.src, nb.dst, w, None, aj)
        if self.accel_mode == "exact":
            return C.accel_law_exact(R, eta, nb.src, nb.dst, w, self.mass)
        return C.accel_law_shared(R, eta, nb.src, nb.dst, w, state.a)

    def energy(self, state: FleetState, topo: Topology, leader: LeaderState | None = None) -> float:
        """Collective energy of the law: (3.36), (3.45), (3.50) (corrected), (4.9), (4.25)
        (corrected), (4.29). NaN for consensus-digraph (Section 3.1 uses no energy function)."""
        nb = topo.neighbours
        p, v = state.p, state.v
        if self._leader is not None and leader is None:
            leader = self.leader(state.t)
        if self.law == "consensus-digraph":
            return float("nan")
        if self.law == "consensus-proximity":
            if self.needs_accelerations:
                return C.energy_consensus_proximity_accel(p, v, nb.src, nb.dst, self.a_ij * nb.weight, self.apf,
                                                          self.h, leader, self.k1)
            return C.energy_consensus_proximity(p, v, nb.src, nb.dst, self.mass, self.apf,
                                                self.h if leader is not None else None, leader, self.k1)
        return F.flocking_energy(p, v, nb.src, nb.dst, self.fparams, leader)

    def step_rate(self, state: FleetState, topo: Topology) -> float | None:
        """Upper bound [1/s] on the fastest mode |λ| of the linearised closed loop at ``state``
        over ``topo`` (:func:`fleetctl.laws.consensus.proximity_rate`), for consensus-proximity,
        whose bounded APF (3.31) stiffens like 2ψ̂³/r⁴ towards s = r; ``sim`` sub-divides a step
        that would not resolve it. None for the other laws (their inputs are bounded by design
        (4.15), or the digraph is fixed and linear)."""
        if self.law != "consensus-proximity":
            return None
        nb = topo.neighbours
        w = self.a_ij * nb.weight
        h = self.h if self._leader is not None else None
        lmin = None
        if self.needs_accelerations:
            if self._lhat_cache is None or self._lhat_cache[0] is not topo:
                self._lhat_cache = (topo, C.lhat_min_eigenvalue(nb.src, nb.dst, w, self.h, self.n_agents))
            lmin = self._lhat_cache[1]
        if lmin is not None and not lmin > 1e-12:
            return None  # L̂ singular (a component without an informed agent): no bound
        pj = None if topo.received is None else topo.received[0]
        return C.proximity_rate(state.p, nb.src, nb.dst, w, self.mass, self.apf, h, self.k1, self.k2, lmin, pj)

    def sigma(self, state: FleetState, topo: Topology):
        """Collision indicators σ_i (4.19) (N,) for law flocking; None for the consensus laws."""
        if self.law != "flocking":
            return None
        nb = topo.neighbours
        return F.collision_indicator(state.p, nb.src, nb.dst)

    def warm_up(self, state: FleetState | None = None) -> "Controller":
        """Evaluate every per-tick member once (:func:`fleetctl.laws.contract.warm_up`) so that
        compiled kernels (numba, used from N >= KERNEL_MIN_AGENTS) are loaded now, not at the
        first control tick (their start-up takes seconds). Call before a real-time loop starts;
        returns self."""
        return warm_up(self, state)

    def __repr__(self) -> str:
        return f"Controller(law={self.law!r}, variant={self.variant!r}, N={self.n_agents}, n={self.dim})"


def flocking_design_values(u_hat, dim, apf, vel_gain, *, h, xi_gain, nu_gain, degree_bound, n_obstacles,
                           obstacle_apf, ob_gain):
    """κ_i, κ^ob_i, ω_i of the flocking laws: :func:`fleetctl.laws.flocking.design_gains`."""
    return F.design_gains(u_hat, dim, apf, vel_gain, h=h, xi_gain=xi_gain, nu_gain=nu_gain,
                          degree_bound=degree_bound, n_obstacles=n_obstacles, obstacle_apf=obstacle_apf,
                          ob_gain=ob_gain)
