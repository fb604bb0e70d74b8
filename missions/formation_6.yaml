# Flight: meant for flight (`fleetctl run` on the bundled mock, PX4 SITL) and `fleetctl sim`.
# Realistic flight mission: 6 quadrotors take up a hexagon and stop there, then the flight ends
# on its goal instead of its duration. Consensus on a fixed digraph (3.3) with offsets δ_i (the
# hexagon's corners, 3 m from its centre, 3 m apart): the fleet agrees on p_i − δ_i, and on a
# common velocity, which is zero here (they start at rest). The graph is the ring both ways
# (each vehicle hears its two hexagon neighbours), strongly connected, so Theorem 3.1 applies
# for any κ1, κ2 > 0. Horizontal (dim 2, ENU, m); every vehicle at flight.altitude.
# Gains κ1 = 0.5, κ2 = 1: the theorem allows any, but a real velocity loop lags, and the ring's
# fastest mode (Laplacian eigenvalue 4) turns κ2 into a velocity feedback of 4·κ2 s⁻¹. With
# κ1 = 1, κ2 = 2 the fleet on tuned PX4 SIH kept oscillating (velocity spread 1.4 m/s after
# 90 s, 2 of 2 runs); with these it reached a 0.4 m/s goal at 8.0-8.6 s (ideal 7.8 s).
# goal: done once p_i − δ_i agree within 0.6 m and velocities within 0.5 m/s, for 3 s: what
# GPS-grade estimates can show (the loop's filtered velocities err by ~0.11 m/s RMS per vehicle,
# so 2·max_i ‖v_i − v̄‖ over six vehicles is ~0.35 m/s when they all agree and often above 0.4);
# `run` then lands the fleet; `sim` reports goal_reached_t and runs on to `duration`.
name: formation_6
description: "6 quadrotors form a hexagon by digraph consensus with offsets; the flight ends on its goal"
law: consensus-digraph
dim: 2
duration: 90.0
dt: 0.02
seed: 6
agents:
  count: 6
  kind: quad
  mass: 1.0
  sensing_radius: 6.0
  initial:
    # a loose, uneven ring about 5.5 m across; `fleetctl run` forms up here first
    position: [[7.4, 1.9], [4.0, 6.6], [-1.1, 5.5], [-2.7, 0.8], [-0.6, -4.6], [5.2, -3.6]]
    velocity: [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
offsets: [[3.0, 0.0], [1.5, 2.598], [-1.5, 2.598], [-3.0, 0.0], [-1.5, -2.598], [1.5, -2.598]]
graph:
  edges: [[1, 2], [2, 1], [2, 3], [3, 2], [3, 4], [4, 3], [4, 5], [5, 4], [5, 6], [6, 5], [6, 1], [1, 6]]
gains: {kappa1: 0.5, kappa2: 1.0}
goal: {position_spread: 0.6, velocity_spread: 0.5, hold_s: 3.0}
flight:
  rate_hz: 20
  setpoint_mode: velocity
  altitude: 5.0
  end_action: land
  min_separation: 1.0
  geofence: {box: [[-20, 25], [-20, 25]], z_max: 20.0}
