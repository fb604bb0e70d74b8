# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (d = 1 m, r = 2 m: below what GPS-grade estimates hold); `fleetctl
# run` flies it on the bundled mock as a demonstration only.
# Example 4.2 (Section 4.1.2): leader-followers flocking (4.22), same set-up as Example 4.1
# (N = 7, r = 2, d = 1, ε = 0.1, û_i = 5·i, same initial positions, velocities from
# [-1.5, 1.5]²), virtual leader at constant velocity (Theorem 4.2).
# Documented choices: leader p0 = (2, 2), v0 = (0.3, 0.15) m/s; informed robots 6 and 7 (the
# most capable, as in Example 4.4) with h_i = 0.5 inside (0, û_i/(ξ̂_i0 + ν̂_i0)); bounded
# ξ_i0, ν_i0 (4.20)-(4.21) are tanh terms with unit gains (ξ̂ = ν̂ = √n).
name: ex4_2_flocking_leader
description: "Example 4.2: leader-followers flocking (4.22), constant-velocity leader, informed 6 and 7"
law: flocking
dim: 2
duration: 50.0
dt: 0.01
seed: 42
agents:
  count: 7
  input_bound: [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0]
  sensing_radius: 2.0
  initial:
    position: [[0.0, 0.0], [1.5, 0.3], [0.6, 1.4], [2.6, 1.2], [1.8, 2.5], [3.6, 2.4], [3.0, 3.6]]
    velocity: {box: [[-1.5, 1.5], [-1.5, 1.5]]}
hysteresis: 0.1
potential: {kind: flocking, desired_distance: 1.0, psi_max: 1.0}
gains: {velocity_gain: 1.0, leader_position_gain: 1.0, leader_velocity_gain: 1.0}
leader:
  position: [2.0, 2.0]
  velocity: [0.3, 0.15]
  acceleration: {kind: none}
  informed: [6, 7]
  gain: 0.5
