"""Per-law table of allowed gains (with defaults) and other requirements.

The mission schema accepts ``gains`` as a mapping; this table says, for each law, which gain
names exist and their defaults, so unknown gain names are rejected with the field path. The laws
package (``fleetctl.laws``) owns the meaning of each gain; keep the two in step. A default of
``None`` means "derived by the law" (documented per gain below and in docs/laws.md).
"""

from __future__ import annotations

# gain name -> default (None = derived by the law, see the comments)
LAW_GAINS: dict[str, dict[str, float | None]] = {
    # (3.3), (3.17), (3.24)-(3.26): u_i = -κ1 Σ a_ij (p_ij - δ_ij) - κ2 Σ a_ij v_ij
    #   - h_i (κ1 (p_i0 - δ_i0) + κ2 v_i0)  [force; m_i v̇_i = u_i]; (3.24) divides by η_i.
    "consensus-digraph": {"kappa1": 1.0, "kappa2": 2.0},
    # (3.32), (3.43), (3.49): velocity_gain = the constant edge weight a_ij of -Σ a_ij v_ij;
    #   kappa1, kappa2 scale the leader terms -h_i (κ1 p_i0 + κ2 v_i0) (thesis: 1, 1).
    "consensus-proximity": {"velocity_gain": 1.0, "kappa1": 1.0, "kappa2": 1.0},
    # (4.4), (4.22), (4.28):
    #   velocity_gain c_v, tanh_scale σ_v [m/s]: ϑ(x) = c_v tanh(x/σ_v) element-wise;
    #   leader_position_gain c_ξ [N], leader_position_scale ℓ_ξ [m]: ξ_i0(x) = c_ξ tanh(x/ℓ_ξ);
    #   leader_velocity_gain c_ν [N]: ν_i0(x) = c_ν tanh(x/σ_v);
    #   obstacle_gain c_o [N]: obstacle alignment ϑ_o(x) = c_o tanh(‖x‖/σ_v) x/‖x‖;
    #   degree_bound K: the largest neighbourhood the input bound is budgeted for
    #     (None = N - 1, which makes (4.15)/(4.26)/(4.32)/(4.35) hold in every state).
    "flocking": {"velocity_gain": 1.0, "tanh_scale": 1.0, "leader_position_gain": 0.25,
                 "leader_position_scale": 1.0, "leader_velocity_gain": 0.25,
                 "obstacle_gain": 1.0, "degree_bound": None},
    # (4.53): velocity-consensus gain c; APF connectivity barrier κ (ψ = ... + κ ln μ_ij);
    # weights (4.39) start decaying at ρ_i = rho_ratio · r_i (must be < 1). docs/directed.md.
    "flocking-directed": {"c": 1.0, "connectivity_gain": 1.0, "rho_ratio": 0.6},
}

LAWS_NEED_FIXED_GRAPH = {"consensus-digraph"}
LAWS_WITH_HYSTERESIS = {"consensus-proximity", "flocking"}  # flocking-directed: none (Sec. 4.2.2)
