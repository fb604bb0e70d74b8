# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (n = 1, consensus with Δ_ij = 0: the robots converge on one point);
# `fleetctl run` flies it on the bundled mock as a demonstration only.
# Example 3.4 (Section 3.1.2): the controller (3.24) with the terms (3.25)-(3.26) (Assumption
# 3.1: robots share their accelerations, informed robots know f), n = 1, same fleet and digraph
# as Example 3.2 (M = diag(1..6), h_1 = 1), leader velocity field f(t, p0, v0) = -sin t.
# Theorem 3.3: consensus for any κ1, κ2 > 0; κ2 ≥ 2√κ1 gives exponential convergence. We use
# κ1 = κ2 = 1 (the text gives no values).
# Leader: a0 = -sin t (amplitude -1, frequency 1/(2π) Hz), p0(0) = 0, v0(0) = 1, so p0 = sin t.
name: ex3_4_digraph_accel_leader
description: "Example 3.4: controller (3.24)-(3.26), 1-D, leader a0 = -sin t"
law: consensus-digraph
dim: 1
duration: 30.0
dt: 0.01
seed: 4
agents:
  count: 6
  mass: [1, 2, 3, 4, 5, 6]
  initial:
    position: {box: [[-5, 5]]}
    velocity: {box: [[-1, 1]]}
graph:
  edges: [[4, 1], [5, 1], [6, 1], [5, 2], [2, 3], [5, 3], [1, 4], [4, 5], [5, 6]]
gains: {kappa1: 1.0, kappa2: 1.0}
leader:
  position: [0.0]
  velocity: [1.0]
  acceleration: {kind: sinusoid, amplitude: [-1.0], frequency: 0.15915494309189535, phase: 0.0}
  informed: [1]
  gain: 1.0
