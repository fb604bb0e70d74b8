# Flight: meant for flight (`fleetctl run` on the bundled mock, PX4 SITL; `run` needs --force) and
# `fleetctl sim`.
# Realistic flight mission: 6 quadrotors follow a virtual leader round a 30 m x 16 m patrol
# rectangle without stopping at its corners (leader-followers flocking (4.22), Theorem 4.2 with
# an accelerating leader). The leader's waypoints use `corners: arc`: it ramps up once, cruises
# at 0.8 m/s and turns each corner on a tangent arc of radius V²/a_max = 0.8²/0.4 = 1.6 m
# (‖a_0‖ = 0.4 m/s² on the arcs), then ramps down onto the last point and holds there.
# fleetctl check: Theorem 4.2 is stated for a constant-velocity leader (f ≡ 0), and its energy
# bound (4.14) fails for a hover start (as for flock_3), so `fleetctl run` needs --force.
# Horizontal (dim 2, ENU, m); every vehicle at flight.altitude plus its stagger. A triangular
# lattice at d = 3 m with sensing radius r = 5 m < √3 d (second neighbours, 5.2 m apart, are
# out of range, so the lattice is an equilibrium of the APF and does not contract), ε = r − d.
# Everyone knows the leader (h_i = 0.5) and follows mainly its velocity (leader_velocity_gain 1,
# leader_position_gain 0.005: with every agent pulled to the leader's point, flock_3's 0.02
# squeezed this block to 1.4 m spacing in simulation; 0.005 keeps it at 2.5 m or more).
# Simulated: min pair 2.48 m, no edge lost; flown against the mock: min 2.50 m, no edge lost,
# 0.30 m RMS from the ideal run.
name: patrol_6
description: "6 quadrotors follow a virtual leader round a patrol rectangle, turning its corners on arcs"
law: flocking
dim: 2
duration: 130.0
dt: 0.02
seed: 6
agents:
  count: 6
  kind: quad
  input_bound: 2.0
  sensing_radius: 5.0
  initial:
    position: [[0, 0], [3, 0], [6, 0], [1.5, 2.598], [4.5, 2.598], [7.5, 2.598]]
    velocity: [[0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]]
hysteresis: 2.0
potential: {kind: flocking, desired_distance: 3.0, psi_max: 1.0}
gains: {velocity_gain: 1.0, leader_position_gain: 0.005, leader_velocity_gain: 1.0}
leader:
  position: [3.75, 1.3]
  acceleration:
    kind: waypoints
    points: [[33.75, 1.3], [33.75, 17.3], [3.75, 17.3], [3.75, 1.3]]
    speed: 0.8
    max_accel: 0.4
    corners: arc
  informed: [1, 2, 3, 4, 5, 6]
  gain: 0.5
flight:
  rate_hz: 20
  setpoint_mode: velocity
  altitude: 5.0
  altitude_stagger: 0.5
  end_action: land
  min_separation: 1.0
  geofence: {box: [[-15, 50], [-15, 35]], z_max: 25.0}
