# Flight: meant for flight (`fleetctl run` on the bundled mock, PX4 SITL; `run` needs --force) and
# `fleetctl sim`.
# Realistic flight mission: 3 quadrotors flocking behind a virtual leader (leader-followers
# flocking (4.22), Theorem 4.2), for `fleetctl run` (PX4 / bundled sitl_mock) and `fleetctl sim`.
# Horizontal (dim 2, mission frame ENU, metres); every vehicle flies at flight.altitude plus its
# stagger. Spacing d = 3 m, sensing radius r = 6 m, hysteresis ε = r − d = 3 m (so new edges
# add no energy, ψ(r − ε) = ψ(d) = 0, and the energy bound (4.14) can hold). Input bounds
# û_i [m/s², unit mass] of a gentle multirotor.
# The virtual leader starts at the formation centre and cruises east at 1 m/s for 40 s.
# fleetctl check: the energy bound (4.14) fails for a hover start (the 1 m/s velocity mismatch
# with the leader alone exceeds V̂); it is sufficient, not necessary (see README).
# Every vehicle knows the virtual leader (informed, h_i = 0.5) and follows mainly its VELOCITY
# (leader_velocity_gain 1, leader_position_gain 0.02): spacing comes from the APF, so the fleet
# cruises as a block instead of being dragged by a few informed vehicles (which, with the weak
# per-edge forces the input bounds allow, loses edges and nearly collides).
name: flock_3
description: "3 quadrotors: leader-followers flocking at 3 m spacing, cruising east at 1 m/s"
law: flocking
dim: 2
duration: 40.0
dt: 0.02
seed: 3
agents:
  count: 3
  kind: quad
  mass: 1.0
  input_bound: [1.5, 1.5, 2.0]
  sensing_radius: 6.0
  initial:
    # triangle at the desired distance; in `fleetctl run` the vehicles' own positions are used
    position: [[0.0, 0.0], [3.0, 0.0], [1.5, 2.598]]
    velocity: [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
hysteresis: 3.0
potential: {kind: flocking, desired_distance: 3.0, psi_max: 1.0}
gains: {velocity_gain: 1.0, leader_position_gain: 0.02, leader_velocity_gain: 1.0}
leader:
  position: [1.5, 0.866]
  velocity: [1.0, 0.0]
  acceleration: {kind: none}
  informed: [1, 2, 3]
  gain: 0.5
flight:
  rate_hz: 20
  setpoint_mode: velocity
  altitude: 5.0
  altitude_stagger: 1.0
  end_action: land
  lost_timeout_s: 1.5
  on_lost: hold-all
  on_breach: hold-all
  min_separation: 1.0
  geofence: {box: [[-20, 80], [-30, 30]], z_max: 20.0}
