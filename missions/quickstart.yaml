# Flight: meant for flight (`fleetctl run` on the bundled mock, PX4 SITL, real vehicles) and
# `fleetctl sim`.
# Default mission of the README quick start: leaderless flocking (4.4) of 7 quadrotors with
# heterogeneous input bounds, chosen so that EVERY precondition of Theorem 4.1 holds
# (`fleetctl check` exits 0) and a GPS-grade fleet can hold it.
# The initial graph is a connected chain (x = 0, 4, ..., 24 m) at the desired distance d = 4 m,
# sensing radius r = 8 m, ε = r − d = 4 m (so ψ(r − ε) = ψ(d) = 0 and new edges add no energy),
# and the initial velocities are small, so the energy bound (4.14) V̄ < V̂ holds; the gains κ_ij,
# ω_i of the law satisfy detail balance (4.11) and the input condition (4.15) by construction.
# Scale: relative positions of two GPS-grade estimates err by ~0.7 m (PX4 SIH: 0.11 m tuned,
# 0.33 m with PX4's default EKF2); d and ε are 4 m, the input bounds (≤ 3 m/s²) are within
# PX4's MPC_ACC_HOR_MAX. The flock drifts east at about 0.35 m/s, 10 m in the 30 s.
# Expected (summary.json): edges_lost 0, connected_throughout true, clamp_engaged_steps 0,
# max_input_ratio ≤ 1, energy_increase_max ≈ 0, velocities aligned (spread 0.08 m/s at 30 s),
# min separation 2.9 m (the chain contracts while it aligns).
name: quickstart
description: "Quick start: leaderless flocking of 7 quadrotors under Theorem 4.1's conditions, 4 m spacing"
law: flocking
dim: 2
duration: 30.0
dt: 0.01
seed: 7
agents:
  count: 7
  kind: quad
  input_bound: [2.0, 2.0, 2.5, 2.5, 3.0, 3.0, 3.0]
  sensing_radius: 8.0
  initial:
    position: [[0.0, 0.0], [4.0, 0.0], [8.0, 0.0], [12.0, 0.0], [16.0, 0.0], [20.0, 0.0], [24.0, 0.0]]
    velocity: {box: [[0.2, 0.5], [-0.15, 0.15]]}
    resample_until_valid: true
hysteresis: 4.0
potential: {kind: flocking, desired_distance: 4.0, psi_max: 1.0}
gains: {velocity_gain: 1.0}
flight:
  altitude: 5.0
  min_separation: 1.0
  layer_gap: 0.5
  geofence: {box: [[-15, 55], [-20, 20]], z_max: 20.0}
