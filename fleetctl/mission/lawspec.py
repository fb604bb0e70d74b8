"""Per-law table of allowed gains (with defaults) and other requirements.

The mission schema accepts ``gains`` as a mapping; this table says, for each law, which gain
names exist and their defaults, so unknown gain names are rejected with the field path. The laws
package (``fleetctl.laws``) owns the meaning of each gain; keep the two in step.
"""

from __future__ import annotations

# gain name -> default (None = required)
LAW_GAINS: dict[str, dict[str, float | None]] = {
    # (3.3), (3.17), (3.24): u_i = -m_i κ1 Σ a_ij (p_i - δ_i - p_j + δ_j) - m_i κ2 Σ a_ij (v_i - v_j) ...
    "consensus-digraph": {"kappa1": 1.0, "kappa2": 2.0},
    # (3.32), (3.43), (3.49): velocity-consensus weight a_ij and leader gains
    "consensus-proximity": {"velocity_gain": 1.0, "kappa1": 1.0, "kappa2": 1.0},
    # (4.4), (4.22), (4.28): velocity-consensus scale, leader terms, obstacle terms
    "flocking": {"velocity_gain": 1.0, "tanh_scale": 1.0, "leader_position_gain": 1.0,
                 "leader_velocity_gain": 1.0, "obstacle_gain": 1.0},
    # (4.53): velocity-consensus gain c; APF connectivity barrier κ (ψ = ... + κ ln μ_ij);
    # weights (4.39) start decaying at ρ_i = rho_ratio · r_i (must be < 1). See docs/directed.md.
    "flocking-directed": {"c": 1.0, "connectivity_gain": 1.0, "rho_ratio": 0.6},
}

LAWS_NEED_FIXED_GRAPH = {"consensus-digraph"}
LAWS_WITH_HYSTERESIS = {"consensus-proximity", "flocking"}  # flocking-directed: none (Sec. 4.2.2)
