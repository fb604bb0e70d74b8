# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (consensus with Δ_ij = 0: the robots converge on one point);
# `fleetctl run` flies it on the bundled mock as a demonstration only.
# Example 3.3 (Section 3.1.2): the constant-velocity controller (3.17) applied to an
# ACCELERATING leader, f(t, p0, v0) = [-cos t, -sin t] (unit circle), to show that the errors stay
# bounded but do not vanish. Same fleet and digraph as Example 3.2 (ex3_2_digraph_leader.yaml),
# κ1 = κ2 = 1, h_1 = 1.
# The leader: p0(0) = (1, 0), v0(0) = (0, 1) and a velocity turning at ω = 1 rad/s about +z:
# v0 = (-sin t, cos t), a0 = (-cos t, -sin t), p0 on the unit circle.
# leader.feedforward: false selects (3.17) instead of (3.24)-(3.26).
name: ex3_3_digraph_leader_circle
description: "Example 3.3: controller (3.17) with a leader on the unit circle: bounded, non-vanishing errors"
law: consensus-digraph
dim: 2
duration: 40.0
dt: 0.01
seed: 3
agents:
  count: 6
  mass: [1, 2, 3, 4, 5, 6]
  initial:
    position: {box: [[0, 10], [0, 10]]}
    velocity: {box: [[0, 1], [0, 1]]}
graph:
  edges: [[4, 1], [5, 1], [6, 1], [5, 2], [2, 3], [5, 3], [1, 4], [4, 5], [5, 6]]
gains: {kappa1: 1.0, kappa2: 1.0}
leader:
  position: [1.0, 0.0]
  velocity: [0.0, 1.0]
  acceleration: {kind: turn, angular_rate: 1.0}
  feedforward: false
  informed: [1]
  gain: 1.0
