# Default mission of the README quick start: leaderless flocking (4.4) of 7 agents with
# heterogeneous input bounds, chosen so that EVERY precondition of Theorem 4.1 holds and the
# simulation shows every guarantee: the initial graph is a connected chain (x = 0, 1, ..., 6 m) at
# the desired distance d = 1 m, ε = r − d = 1 m (so ψ(r − ε) = ψ(d) = 0 and new edges add no energy), and the
# initial velocities are small, so the energy bound (4.14) V̄ < V̂ holds; the gains κ_ij, ω_i of
# the law satisfy detail balance (4.11) and the input condition (4.15) by construction.
# Expected (summary.json): edges_lost 0, connected_throughout true, clamp_engaged_steps 0,
# max_input_ratio ≤ 1, energy_increase_max ≈ 0, velocities aligned.
name: quickstart
description: "Quick start: leaderless flocking of 7 agents under Theorem 4.1's conditions"
law: flocking
dim: 2
duration: 30.0
dt: 0.01
seed: 7
agents:
  count: 7
  input_bound: [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
  sensing_radius: 2.0
  initial:
    position: [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0], [5.0, 0.0], [6.0, 0.0]]
    velocity: {box: [[0.1, 0.2], [-0.04, 0.04]]}
    resample_until_valid: true
hysteresis: 1.0
potential: {kind: flocking, desired_distance: 1.0, psi_max: 1.0}
gains: {velocity_gain: 1.0}
