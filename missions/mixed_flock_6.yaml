# Flight: meant for flight on the bundled mock (4 quadrotors, 2 rovers) and `fleetctl sim`; the
# PX4 SITL used here has no rover airframe, so it is not flown on PX4.
# Realistic mixed fleet for `fleetctl run`: 4 quadrotors and 2 ground rovers flocking together
# (leaderless flocking (4.4), Theorem 4.1) in the plane, cruising east at 0.4 m/s. The law is
# planar (dim 2, ENU, m): every agent is a point in the plane; the quadrotors fly above at
# flight.altitude, the rovers drive on the ground under the same law (their point of interest,
# thesis (2.13)-(2.17)). Spacing d = 3 m on a triangular lattice, sensing radius r = 6 m,
# ε = r − d = 3 m (new edges add no energy). Input bound 1 m/s² (unit mass) suits both kinds.
# `fleetctl run` arms the rovers but does not take them off; they form up on the ground (it
# refuses if two rovers' straight paths would meet), and at the end they stop and disarm while
# the quadrotors land (moving aside first if one is above a rover).
name: mixed_flock_6
description: "4 quadrotors and 2 rovers flocking together at 3 m spacing, cruising east at 0.4 m/s"
law: flocking
dim: 2
duration: 40.0
dt: 0.02
seed: 6
agents:
  count: 6
  kind: [quad, rover, quad, quad, rover, quad]
  mass: 1.0
  input_bound: 1.0
  sensing_radius: 6.0
  initial:
    position: [[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [1.5, 2.598], [4.5, 2.598], [7.5, 2.598]]
    velocity: [[0.4, 0.0], [0.4, 0.0], [0.4, 0.0], [0.4, 0.0], [0.4, 0.0], [0.4, 0.0]]
hysteresis: 3.0
potential: {kind: flocking, desired_distance: 3.0, psi_max: 1.0}
gains: {velocity_gain: 1.0}
goal: {velocity_spread: 0.05, hold_s: 5.0, after_s: 20.0}
flight:
  rate_hz: 20
  setpoint_mode: velocity
  altitude: 4.0
  end_action: land
  min_separation: 1.0
  geofence: {box: [[-20, 60], [-20, 25]], z_max: 20.0}
