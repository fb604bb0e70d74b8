# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (d = 1 m, r = 2 m: below what GPS-grade estimates hold); `fleetctl
# run` flies it on the bundled mock as a demonstration only.
# Example 4.4 (Section 4.1.3): leader-followers flocking with obstacle avoidance (4.28)+(4.22).
# Set-up of Example 4.1 (N = 7, r = 2, d = 1, ε = 0.1, û_i = 5·i, same initial positions),
# obstacle terms of Example 4.3 (two spheres of radius 3 at (8, 15) and (15, 5), range r,
# ψ̂_o = 1), informed agents I0 = {6, 7} as in the text.
# Documented choices: the virtual leader starts at (2, 2) and moves at constant velocity
# (0.25, 0.25) m/s, towards the gap between the two obstacles; h_i = 0.5; velocities from
# [0, 0.4]² as in Example 4.3.
name: ex4_4_leader_obstacles
description: "Example 4.4: leader-followers flocking with obstacle avoidance, informed 6 and 7"
law: flocking
dim: 2
duration: 80.0
dt: 0.01
seed: 44
agents:
  count: 7
  input_bound: [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0]
  sensing_radius: 2.0
  initial:
    position: [[0.0, 0.0], [1.5, 0.3], [0.6, 1.4], [2.6, 1.2], [1.8, 2.5], [3.6, 2.4], [3.0, 3.6]]
    velocity: {box: [[0.0, 0.4], [0.0, 0.4]]}
hysteresis: 0.1
potential: {kind: flocking, desired_distance: 1.0, psi_max: 1.0, obstacle_distance: 2.0, obstacle_psi_max: 1.0}
gains: {velocity_gain: 1.0, leader_position_gain: 1.0, leader_velocity_gain: 1.0, obstacle_gain: 1.0}
leader:
  position: [2.0, 2.0]
  velocity: [0.25, 0.25]
  acceleration: {kind: none}
  informed: [6, 7]
  gain: 0.5
obstacles:
  - sphere: {center: [8.0, 15.0], radius: 3.0}
  - sphere: {center: [15.0, 5.0], radius: 3.0}
