# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (consensus: the robots converge on one point); `fleetctl run` flies
# it on the bundled mock as a demonstration only.
# Example 3.6 (Section 3.2.2): leader-followers consensus (3.43) on the proximity graph, same
# fleet as Example 3.5 (N = 15, m_i = i, r = 5, ψ̂ = 100, ε = 1, boxes [0,10]², [0,1]²).
# Documented choices (the text does not give them): leader at p0 = (5, 5) moving at
# v0 = (0.3, 0.2) m/s (constant velocity, Theorem 3.5); informed robots 1, 8 and 15 with
# h_i = 1 (Fig. 3.10 shows a few informed robots).
name: ex3_6_proximity_leader
description: "Example 3.6: leader-followers consensus (3.43) on a proximity graph, N = 15"
law: consensus-proximity
dim: 2
duration: 40.0
dt: 0.01
seed: 6
agents:
  count: 15
  mass: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
  sensing_radius: 5.0
  initial:
    position: {box: [[0, 10], [0, 10]]}
    velocity: {box: [[0, 1], [0, 1]]}
    resample_until_valid: [connected, "(3.37)"]
hysteresis: 1.0
gains: {velocity_gain: 1.0}
potential: {kind: bounded, psi_max: 100.0}
leader:
  position: [5.0, 5.0]
  velocity: [0.3, 0.2]
  acceleration: {kind: none}
  informed: [1, 8, 15]
  gain: 1.0
