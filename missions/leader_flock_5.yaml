# Flight: meant for flight (`fleetctl run` on the bundled mock, PX4 SITL; `run` needs --force,
# below) and `fleetctl sim`.
# Realistic flight mission: 5 quadrotors flock behind a virtual leader that only ONE of them
# knows (leader-followers flocking (4.22), Theorem 4.2). The followers start at rest on a
# pentagon of 6 m sides (diagonals 9.7 m, every pair within the sensing radius r = 16 m at the
# start); agent 1, the informed one, sits at its east corner, where the leader starts, and the
# leader cruises east at 0.4 m/s. The others learn the leader's velocity only through the
# flock: velocity alignment and the APF (4.18), d = 6 m, ε = r − d = 10 m.
# Horizontal (dim 2, ENU, m); every vehicle at flight.altitude.
# Scale: the margins are sized for PX4's estimates. The APF (4.18) pulls a pair together hard
# only close to r, so while agent 1 tows the flock its longest links stretch towards r and are
# held there. With r = 12 m and a 1 m/s leader (this mission until 24 Dec) the diagonals broke
# at once and agent 1's links to 2 and 5 peaked at 11.67 m, 0.33 m short of r: tuned PX4 SIH
# lost one of them in 1 of 7 flights (connectivity → hold-all). Here (simulated, 40 s) no edge
# is lost, the longest link (the diagonals from agent 1) peaks at 13.5 m (2.5 m inside r; 13.9
# m with 300 ms of neighbour latency) and the connectivity bottleneck (the longest edge the
# graph needs) at 9.0 m.
# Input bounds 3 m/s² (within PX4's MPC_ACC_HOR_MAX).
# fleetctl check: the energy bound (4.14) fails (the followers' 0.4 m/s mismatch with the
# leader alone exceeds V̂; it is sufficient, not necessary), so `fleetctl run` needs --force.
# Informed gain h_1 = 1 and leader_velocity_gain 1: agent 1 takes up the leader's velocity in a
# few seconds and tows the flock; with the default 0.25 gains the fleet lags the leader for
# tens of seconds.
name: leader_flock_5
description: "5 quadrotors on a 6 m pentagon flock behind a 0.4 m/s virtual leader that only agent 1 knows"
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
  sensing_radius: 16.0
  initial:
    position: [[5.1, 0.0], [1.58, 4.85], [-4.13, 3.0], [-4.13, -3.0], [1.58, -4.85]]
    velocity: [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
hysteresis: 10.0
potential: {kind: flocking, desired_distance: 6.0, psi_max: 1.0}
gains: {velocity_gain: 1.0, leader_position_gain: 0.25, leader_velocity_gain: 1.0}
leader:
  position: [5.1, 0.0]
  velocity: [0.4, 0.0]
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
