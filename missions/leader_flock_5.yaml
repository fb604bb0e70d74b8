# Flight: meant for flight (`fleetctl run` on the bundled mock, PX4 SITL; `run` needs --force,
# below) and `fleetctl sim`.
# Realistic flight mission: 5 quadrotors flock behind a virtual leader that only ONE of them
# knows (leader-followers flocking (4.22), Theorem 4.2). The followers start at rest on a
# pentagon of 6 m sides (the diagonals are 9.7 m, so every pair is within the sensing radius
# r = 12 m at the start); agent 1, the informed one, sits at its east corner, where the leader
# starts, and the leader cruises east at 1 m/s. The others learn the leader's velocity only
# through the flock: velocity alignment and the APF (4.18), d = 6 m, ε = r − d = 6 m.
# Horizontal (dim 2, ENU, m); every vehicle at flight.altitude.
# Scale: d and ε are 6 m against relative-position errors of 0.1-0.7 m; input bounds 3 m/s²
# (within PX4's MPC_ACC_HOR_MAX); a follower at rest needs ≥ 1/3 s and falls ≤ 0.17 m behind
# while it matches the leader's 1 m/s at full input, far inside r.
# fleetctl check: the energy bound (4.14) fails (the followers' 1 m/s mismatch with the leader
# alone exceeds V̂; it is sufficient, not necessary), so `fleetctl run` needs --force.
# Informed gain h_1 = 1 and leader_velocity_gain 1: agent 1 takes up the leader's velocity in a
# few seconds and tows the flock; with the default 0.25 gains the fleet is still 0.3 m/s slow
# after 40 s. Simulated (40 s): connected throughout, 2 of the 10 initial edges lost (diagonals
# stretching past r while the flock accelerates), min pair distance 5.2 m, leader velocity error
# 0.11 m/s at the end.
name: leader_flock_5
description: "5 quadrotors on a 6 m pentagon flock behind a 1 m/s virtual leader that only agent 1 knows"
law: flocking
dim: 2
duration: 40.0
dt: 0.02
seed: 5
agents:
  count: 5
  kind: quad
  mass: 1.0
  input_bound: 3.0
  sensing_radius: 12.0
  initial:
    position: [[5.1, 0.0], [1.58, 4.85], [-4.13, 3.0], [-4.13, -3.0], [1.58, -4.85]]
    velocity: [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
hysteresis: 6.0
potential: {kind: flocking, desired_distance: 6.0, psi_max: 1.0}
gains: {velocity_gain: 1.0, leader_position_gain: 0.25, leader_velocity_gain: 1.0}
leader:
  position: [5.1, 0.0]
  velocity: [1.0, 0.0]
  acceleration: {kind: none}
  informed: [1]
  gain: 1.0
flight:
  rate_hz: 20
  setpoint_mode: velocity
  altitude: 5.0
  layer_gap: 0.5
  end_action: land
  on_lost: hold-all
  on_breach: hold-all
  min_separation: 1.0
  geofence: {box: [[-20, 80], [-25, 25]], z_max: 20.0}
