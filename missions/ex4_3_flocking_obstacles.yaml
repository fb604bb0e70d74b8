# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (d = 1 m, r = 2 m: below what GPS-grade estimates hold); `fleetctl
# run` flies it on the bundled mock as a demonstration only.
# Example 4.3 (Section 4.1.3): leaderless flocking with obstacle avoidance (4.28)+(4.4):
# obstacle-induced virtual agents (Lemma 4.3), obstacle APF (4.33)
# ψ^ob(s) = ψ̂_o (r − s)²/r², tanh alignment with the virtual agents.
# Set-up of Example 4.1 (N = 7, r = 2, d = 1, ε = 0.1, û_i = 5·i, same initial positions),
# velocities from [0, 0.4]²; two spherical obstacles of radius 3 at (8, 15) and (15, 5).
# Documented choices: obstacle APF range = r = 2 m (an agent sees an obstacle when its virtual
# agent is within r, (4.27)), ψ̂_o = 1; duration 80 s so that the flock reaches the obstacles.
name: ex4_3_flocking_obstacles
description: "Example 4.3: leaderless flocking with two spherical obstacles (4.28)"
law: flocking
dim: 2
duration: 80.0
dt: 0.01
seed: 43
agents:
  count: 7
  input_bound: [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0]
  sensing_radius: 2.0
  initial:
    position: [[0.0, 0.0], [1.5, 0.3], [0.6, 1.4], [2.6, 1.2], [1.8, 2.5], [3.6, 2.4], [3.0, 3.6]]
    velocity: {box: [[0.0, 0.4], [0.0, 0.4]]}
hysteresis: 0.1
potential: {kind: flocking, desired_distance: 1.0, psi_max: 1.0, obstacle_distance: 2.0, obstacle_psi_max: 1.0}
gains: {velocity_gain: 1.0, obstacle_gain: 1.0}
obstacles:
  - sphere: {center: [8.0, 15.0], radius: 3.0}
  - sphere: {center: [15.0, 5.0], radius: 3.0}
