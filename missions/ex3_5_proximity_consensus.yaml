# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (consensus: the robots converge on one point); `fleetctl run` flies
# it on the bundled mock as a demonstration only.
# Example 3.5 (Section 3.2.1): leaderless consensus (3.32) on the proximity graph with the
# neighbourhood hysteresis process (Definition 3.2) and the bounded APF (3.31).
# N = 15 robots in the plane, m_i = i, common sensing radius r = 5, ψ̂ = 100, ε = 1,
# a_ij = 1 (velocity_gain). Initial conditions from the boxes [0, 10]² (positions) and
# [0, 1]² (velocities), redrawn until G(p) is connected and V(x(t0)) ≤ V̄(x(t0)), as in the text.
# Note (fleetctl check says so): x(t0) ∈ Ω (3.38) cannot hold here, because
# N(N-1)/2 · ψ(r - ε) = 105 · 13.8 > ψ̂ = 100 for every initial state; the thesis only verified
# connectivity and V ≤ V̄.
name: ex3_5_proximity_consensus
description: "Example 3.5: leaderless consensus (3.32) on a proximity graph with hysteresis, N = 15"
law: consensus-proximity
dim: 2
duration: 30.0
dt: 0.01
seed: 5
agents:
  count: 15
  mass: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
  sensing_radius: 5.0
  initial:
    position: {box: [[0, 10], [0, 10]]}
    velocity: {box: [[0, 1], [0, 1]]}
    resample_until_valid: [connected, "(3.37)"]
    max_draws: 2000
hysteresis: 1.0
gains: {velocity_gain: 1.0}
potential: {kind: bounded, psi_max: 100.0}
