# Flight: meant for flight (`fleetctl run` on the bundled mock and real 12-vehicle fleets) and
# `fleetctl sim`; not flown on PX4 SIH: the bundled PX4 SITL starts at most 10 instances (its
# startup script maps instance ports up to 9), so this mission is checked on the mock only.
# Realistic flight mission: 12 quadrotors in a 3 × 4 grid at 3 m spacing flocking behind a
# virtual leader that cruises east at 1 m/s (leader-followers flocking (4.22), Theorem 4.2),
# for `fleetctl run` (PX4 / bundled sitl_mock) and `fleetctl sim`.
# Horizontal (dim 2, ENU metres); vehicle k flies at flight.altitude + (k−1)·altitude_stagger.
# d = 3 m, r = 6 m, ε = r − d = 3 m (ψ(r − ε) = 0: new edges add no energy). Heterogeneous input
# bounds û_i (m/s², unit mass): four faster airframes in the front row.
# fleetctl check: the energy bound (4.14) fails for a hover start, because the initial velocity
# mismatch with the cruising leader (1 m/s) alone exceeds V̂; it is a sufficient condition and
# the simulated fleet keeps every initial edge (see README).
# Every vehicle knows the virtual leader (informed, h_i = 0.5) and follows mainly its VELOCITY
# (leader_velocity_gain 1, leader_position_gain 0.02): spacing comes from the APF, so the fleet
# cruises as a block instead of being dragged by a few informed vehicles (which, with the weak
# per-edge forces the input bounds allow, loses edges and nearly collides).
name: flock_12
description: "12 quadrotors: leader-followers flocking on a 3 x 4 grid at 3 m, cruising east at 1 m/s"
law: flocking
dim: 2
duration: 60.0
dt: 0.02
seed: 12
agents:
  count: 12
  kind: quad
  input_bound: [2.5, 2.5, 2.5, 2.5, 2.0, 2.0, 2.0, 2.0, 1.5, 1.5, 1.5, 1.5]
  sensing_radius: 6.0
  initial:
    position: [[9, 0], [9, 3], [9, 6], [9, 9],
               [6, 0], [6, 3], [6, 6], [6, 9],
               [3, 0], [3, 3], [3, 6], [3, 9]]
    velocity: [[0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]]
hysteresis: 3.0
potential: {kind: flocking, desired_distance: 3.0, psi_max: 1.0}
gains: {velocity_gain: 1.0, leader_position_gain: 0.02, leader_velocity_gain: 1.0}
leader:
  position: [10.0, 4.5]
  velocity: [1.0, 0.0]
  acceleration: {kind: none}
  informed: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]
  gain: 0.5
flight:
  rate_hz: 20
  setpoint_mode: velocity
  altitude: 5.0
  altitude_stagger: 0.5
  end_action: land
  lost_timeout_s: 1.5
  on_lost: hold-all
  on_breach: hold-all
  min_separation: 1.0
  geofence: {box: [[-20, 100], [-20, 30]], z_max: 25.0}
