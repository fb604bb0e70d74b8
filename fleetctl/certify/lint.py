"""Mission lint: failure modes the theorems do not name but the ideal model (or the vehicle)
shows, each a :class:`Warning` with the number behind it.

``lint_mission(mission, state=None, position_error=0.5, ideal_run=False)`` returns a list of warnings (``kind``,
``detail``, ``value``, ``bound``); ``fleetctl check`` prints them and ``--json`` carries them as
``warnings: [{kind, detail, value, bound}]``. Warnings never change the exit code.

Kinds (all numbers from the law's own objects, ``build_controller(mission)``):

* ``informed_collapse`` (flocking with ≥ 2 informed agents): (4.22) pulls every informed agent
  to the leader's own point p_0. For each informed pair (i, j) the equilibrium in the leader's
  frame (all velocities v_0, so ϑ = ν = 0) on a line through p_0 balances the APF repulsion
  κ_i|φ(s)| against the pull h_i‖ξ(x_i u)‖ of each agent at distance x_i from p_0, with
  s = x_i + x_j: s* solves x_i(s) + x_j(s) = s, x_i(s) = ‖ξ(·u)‖⁻¹(κ_i|φ(s)|/h_i), bisected on
  (0, d) with the law's φ (4.18) and ξ_i0 = c_ξ tanh(·/ℓ_ξ) (u along an axis and along the
  diagonal, where the element-wise tanh pulls hardest; the smaller s* is reported). Warns when
  s* < ``flight.min_separation``: the ideal model brings the pair that close however it starts.
* ``close_start``: the closest initial pair (explicit positions, or the draw ``check`` uses)
  below ``flight.min_separation``.
* ``estimate_error``: with an absolute position error σ per vehicle (default 0.5 m, GPS grade;
  ``--position-error``), relative positions err by σ_rel = √2·σ. Warns when the desired distance
  d, or the hysteresis band ε (edges join at r − ε, leave at r), is below 2σ_rel (a 2σ band, about
  95 % of the relative error along a line): the estimate cannot hold the agents apart at d, and
  edges at the band chatter.
* ``link_margin`` (only when asked, ``ideal_run=True``: ``fleetctl check`` does; it simulates
  the mission): in the ideal run (:func:`fleetctl.sim.core.simulate` from the checked state),
  the longest link the agents need to stay connected (at each sample, the longest edge of the
  minimum spanning tree of their pairwise distances: no graph of shorter links connects them)
  comes within 2σ_rel of the sensing radius r. The APF (4.18) pulls a pair together hard only
  near r, so a flock towed or stretched holds its longest links close to r, and a flight on
  estimates that err by σ_rel can lose one and split the graph (the 1 m/s ``leader_flock_5``,
  r = 12 m, held agent 1's links at 11.67 m, 0.33 m inside r, and tuned PX4 SIH lost one of
  them in 1 of 7 flights).
* ``input_authority``: û_i/m_i above the horizontal acceleration the vehicle can be asked for,
  PX4's MPC_ACC_HOR_MAX for multicopters: the law's input condition assumes inputs up to û_i
  are delivered. The threshold is PX4's default, 5 m/s²: the firmware default and the value
  PX4 SITL (PX4-Autopilot a70a5583931d, airframe 10040 ``sihsim_quadx``) reported when its
  parameters were captured (``sitl_mock/data/px4_params_quad.json.xz``; the mock serves that
  set). fleetctl never imports the mock, so the number is written here and a test reads it
  back from the capture.
* ``leader_too_fast``: an agent starting at v_i(0) needs at least ‖v_0 − v_i(0)‖·m_i/û_i seconds
  to match the leader's velocity at its full input bound, and falls behind the leader by at least
  L_i = ‖v_0 − v_i(0)‖²·m_i/(2û_i) metres meanwhile (whatever the law). Warns when L_i ≥ r: it
  cannot keep within sensing range of the point it follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Warning", "lint_mission", "MPC_ACC_HOR_MAX", "DEFAULT_POSITION_ERROR", "informed_pair_equilibrium"]

#: PX4's default MPC_ACC_HOR_MAX [m/s²] (firmware default; PX4 SITL reports 5.0, see above)
MPC_ACC_HOR_MAX = 5.0
#: assumed absolute horizontal position error of a GPS-grade estimate [m]
DEFAULT_POSITION_ERROR = 0.5
#: how many relative-error sigmas d and ε must exceed
SIGMAS = 2.0


@dataclass(frozen=True)
class Warning:  # noqa: A001 - the domain's word; not the builtin
    """One lint finding: ``kind`` (e.g. ``informed_collapse``), one-line ``detail``, and the
    number behind it (``value``) with the threshold it was compared against (``bound``)."""

    kind: str
    detail: str
    value: float | None = None
    bound: float | None = None

    def to_dict(self) -> dict:
        from fleetctl.theory.report import _num

        return {"kind": self.kind, "detail": self.detail, "value": _num(self.value), "bound": _num(self.bound)}


def _pull_norm(x: float, u: np.ndarray, c: float, ell: float) -> float:
    return float(c * np.linalg.norm(np.tanh(x * u / ell)))


def _inv_pull(f: float, u: np.ndarray, c: float, ell: float) -> float:
    """x ≥ 0 with ‖c tanh(x u/ℓ)‖ = f (inf when f ≥ the supremum)."""
    sup = c * float(np.linalg.norm(np.sign(u)))
    if f >= sup:
        return math.inf
    if f <= 0:
        return 0.0
    lo, hi = 0.0, ell
    while _pull_norm(hi, u, c, ell) < f:
        hi *= 2
        if hi > 1e12:
            return math.inf
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if _pull_norm(mid, u, c, ell) < f:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def informed_pair_equilibrium(apf, kappa_i: float, kappa_j: float, h_i: float, h_j: float,
                              c_xi: float, ell: float, u: np.ndarray) -> float:
    """Equilibrium separation s* [m] of two informed agents under (4.22) on a line through p_0
    along unit ``u`` (leader frame, all velocities equal): root of x_i(s) + x_j(s) − s on (0, d)
    (see the module docstring). Returns d when no root is below d (the pull cannot squeeze)."""
    d = float(apf.d)

    def F(s):
        ph = abs(float(apf.phi(np.array([s]))[0]))
        return _inv_pull(kappa_i * ph / h_i, u, c_xi, ell) + _inv_pull(kappa_j * ph / h_j, u, c_xi, ell) - s

    lo, hi = 1e-9 * d, d * (1 - 1e-9)
    if F(lo) <= 0:
        return lo
    if F(hi) > 0:
        return d
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if F(mid) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _informed_collapse(mission, ctrl) -> list[Warning]:
    if mission.model.law != "flocking" or mission.model.leader is None:
        return []
    h = np.asarray(ctrl.h, float)
    inf = np.nonzero(h > 0)[0]
    if inf.size < 2:
        return []
    fp = ctrl.fparams
    kappa = np.asarray(fp.kappa, float)
    dim = ctrl.dim
    dirs = [np.eye(dim)[0], np.ones(dim) / math.sqrt(dim)]
    best = (math.inf, None, None)
    # heterogeneous κ_i, h_i: every informed pair (N ≤ a few hundred informed: fine)
    keys = {}
    for a in range(inf.size):
        for b in range(a + 1, inf.size):
            i, j = int(inf[a]), int(inf[b])
            key = tuple(sorted(((kappa[i], h[i]), (kappa[j], h[j]))))
            if key not in keys:
                keys[key] = min(informed_pair_equilibrium(fp.apf, kappa[i], kappa[j], h[i], h[j], fp.xi_gain,
                                                          fp.xi_scale, u) for u in dirs)
            s = keys[key]
            if s < best[0]:
                best = (s, i, j)
    s, i, j = best
    ms = float(mission.model.flight.min_separation)
    if s >= ms:
        return []
    return [Warning(
        "informed_collapse",
        f"informed agents {i + 1} and {j + 1} are both pulled to the leader's point: their APF repulsion "
        f"κ|φ(s)| balances the leader pull h·c_ξ tanh(x/ℓ_ξ) at s* = {s:.3g} m (desired distance "
        f"d = {float(fp.apf.d):g} m), below flight.min_separation = {ms:g} m; inform fewer agents, or lower "
        "leader.gain / gains.leader_position_gain",
        value=s, bound=ms)]


def _close_start(mission, state, source: str) -> list[Warning]:
    p = np.asarray(state.p, float)
    n = p.shape[0]
    if n < 2:
        return []
    dd = np.linalg.norm(p[:, None] - p[None], axis=2)
    iu = np.triu_indices(n, 1)
    k = int(np.argmin(dd[iu]))
    s = float(dd[iu][k])
    ms = float(mission.model.flight.min_separation)
    if s >= ms:
        return []
    i, j = int(iu[0][k]), int(iu[1][k])
    where = "the drawn initial state" if source == "draw" else "the initial positions"
    return [Warning("close_start", f"agents {i + 1} and {j + 1} start {s:.3g} m apart in {where}, "
                                   f"below flight.min_separation = {ms:g} m", value=s, bound=ms)]


def _estimate_error(mission, ctrl, sigma: float) -> list[Warning]:
    law = mission.model.law
    if law not in ("flocking", "consensus-proximity") or sigma <= 0:
        return []
    rel = math.sqrt(2.0) * sigma
    lim = SIGMAS * rel
    out = []
    if law == "flocking":
        d = float(ctrl.fparams.apf.d)
        if d < lim:
            out.append(Warning(
                "estimate_error",
                f"desired distance d = {d:g} m is below {SIGMAS:g}σ_rel = {lim:.3g} m for a position error "
                f"σ = {sigma:g} m per vehicle (σ_rel = √2σ = {rel:.3g} m): the estimate cannot hold agents "
                "apart at d", value=d, bound=lim))
    eps = float(ctrl.epsilon)
    if eps < lim:
        r = float(np.min(mission.radius))
        out.append(Warning(
            "estimate_error",
            f"hysteresis band ε = {eps:g} m (edges join at r − ε = {r - eps:g} m, leave at r = {r:g} m) is below "
            f"{SIGMAS:g}σ_rel = {lim:.3g} m for σ = {sigma:g} m: edges at the band chatter with the estimate",
            value=eps, bound=lim))
    return out


def _kinds(mission) -> list[str]:
    k = mission.model.agents.kind
    return list(k) if isinstance(k, list) else [k] * mission.n_agents


def _input_authority(mission, ctrl) -> list[Warning]:
    ub = ctrl.input_bounds if ctrl.input_bounds is not None else mission.input_bound
    if ub is None:
        return []
    acc = np.asarray(ub, float) / np.asarray(mission.mass, float)
    quad = np.array([k == "quad" for k in _kinds(mission)])
    if not quad.any():
        return []
    a = np.where(quad, acc, -np.inf)
    i = int(np.argmax(a))
    if a[i] <= MPC_ACC_HOR_MAX * (1 + 1e-9):
        return []
    n_over = int(np.sum(a > MPC_ACC_HOR_MAX * (1 + 1e-9)))
    return [Warning(
        "input_authority",
        f"û_i/m_i = {a[i]:.3g} m/s² (agent {i + 1}; {n_over} multicopter(s) above) exceeds PX4's "
        f"default MPC_ACC_HOR_MAX = {MPC_ACC_HOR_MAX:g} m/s²: the vehicle cannot deliver the "
        "input bound the law's input condition assumes", value=float(a[i]), bound=MPC_ACC_HOR_MAX)]


def _leader_too_fast(mission, ctrl, state) -> list[Warning]:
    if mission.model.leader is None or ctrl.input_bounds is None and mission.input_bound is None:
        return []
    L = ctrl.leader(float(state.t))
    if L is None:
        return []
    ub = np.asarray(ctrl.input_bounds if ctrl.input_bounds is not None else mission.input_bound, float)
    a = ub / np.asarray(mission.mass, float)
    dv = np.linalg.norm(np.asarray(state.v, float) - np.asarray(L.v, float)[None, :], axis=1)
    lag = dv**2 / (2 * a)
    i = int(np.argmax(lag))
    r = float(np.min(mission.radius))
    if lag[i] < r:
        return []
    return [Warning(
        "leader_too_fast",
        f"agent {i + 1} starts {dv[i]:.3g} m/s from the leader's velocity: at its full input bound "
        f"(û/m = {a[i]:.3g} m/s²) it needs {dv[i] / a[i]:.3g} s to match it and falls {lag[i]:.3g} m behind "
        f"meanwhile, at least the sensing radius r = {r:g} m, whatever the law", value=float(lag[i]), bound=r)]


def _link_margin(mission, state, sigma: float) -> list[Warning]:
    law = mission.model.law
    if law not in ("flocking", "consensus-proximity") or sigma <= 0 or mission.n_agents < 2:
        return []
    from scipy.sparse.csgraph import minimum_spanning_tree

    from fleetctl.sim.core import simulate

    res = simulate(mission, state=state, check=False)
    stride = max(1, len(res.t) // 2000)
    worst = (-math.inf, 0.0, 0, 1)
    for k in range(0, len(res.t), stride):
        p = res.p[k]
        tree = minimum_spanning_tree(np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)).tocoo()
        if tree.nnz == 0:   # co-located agents: nothing to bridge
            continue
        e = int(np.argmax(tree.data))
        if tree.data[e] > worst[0]:
            worst = (float(tree.data[e]), float(res.t[k]), int(tree.row[e]), int(tree.col[e]))
    need, t, i, j = worst
    r = float(np.min(mission.radius))
    lim = SIGMAS * math.sqrt(2.0) * sigma
    if not math.isfinite(need) or r - need >= lim:
        return []
    i, j = sorted((i, j))
    return [Warning(
        "link_margin",
        f"the ideal run needs a {need:.3g} m link (agents {i + 1} and {j + 1}, t = {t:.3g} s) to stay connected, "
        f"{r - need:.3g} m inside r = {r:g} m, less than {SIGMAS:g}σ_rel = {lim:.3g} m for σ = {sigma:g} m: "
        "estimate errors can split the graph", value=r - need, bound=lim)]


def lint_mission(mission, state=None, *, position_error: float = DEFAULT_POSITION_ERROR,
                 source: str | None = None, ideal_run: bool = False) -> list[Warning]:
    """Warnings for ``mission`` (see the module docstring), evaluated on ``state`` (default: the
    state ``fleetctl check`` evaluates: explicit, or the seeded / accepted draw). ``ideal_run``:
    also the kinds that simulate the mission (``link_margin``; seconds, not milliseconds)."""
    from fleetctl.errors import MissionError
    from fleetctl.laws import build_controller

    if state is None:
        from fleetctl.mission.sampling import draw_initial_state, is_random
        from fleetctl.theory.check import check_mission

        state = draw_initial_state(mission, np.random.default_rng(mission.model.seed), check=check_mission).state
        source = "draw" if is_random(mission) else "explicit"
    out: list[Warning] = []
    out += _close_start(mission, state, source or "given")
    try:
        ctrl = build_controller(mission)
    except MissionError:
        return out  # the check reports why the law cannot be built
    if mission.model.law == "flocking-directed":
        return out
    out += _informed_collapse(mission, ctrl)
    out += _estimate_error(mission, ctrl, float(position_error))
    out += _input_authority(mission, ctrl)
    out += _leader_too_fast(mission, ctrl, state)
    if ideal_run:
        out += _link_margin(mission, state, float(position_error))
    return out
