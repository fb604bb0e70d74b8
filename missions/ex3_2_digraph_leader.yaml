# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (consensus with Δ_ij = 0: the robots converge on one point);
# `fleetctl run` flies it on the bundled mock as a demonstration only.
# Example 3.2 (Section 3.1.2): leader-followers consensus (3.17) with a virtual leader at
# constant velocity; N = 6, M = diag(1..6), h_1 = 1, h_i = 0 otherwise (only robot 1 informed).
#
# Documented choice: Fig. 3.3a is a picture; we use the digraph of ex3_1 (Fig. 3.1) with the
# leader (node 0) informing agent 1: it reproduces the text's spectrum exactly and the leader
# roots the only spanning tree of the extended digraph.
#   Ξ̂ = M⁻¹(L + H) spectrum here:  0.027, 0.263 ± 0.077i, 0.5, 0.667, 4.062
#   thesis (Ex. 3.2):               0.027, 0.263 ± 0.077i, 0.5, 0.667, 4.062
#   gain threshold (3.23): 0.299 as in the text (κ1 = 1 needs κ2 > 0.547, i.e. κ2² > 0.299).
# Gains κ1 = κ2 = 1 ("suitable gains", Example 3.3). Duration 300 s: the slowest mode
# (λ = 0.027) decays at about 0.0135 /s. Leader: p0 = (0, 0), v0 = (0.5, 0.25) m/s
# (the text does not give it). Initial conditions drawn from boxes (seeded).
name: ex3_2_digraph_leader
description: "Example 3.2: leader-followers consensus (3.17), constant-velocity leader, h_1 = 1"
law: consensus-digraph
dim: 2
duration: 300.0
dt: 0.01
seed: 2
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
  position: [0.0, 0.0]
  velocity: [0.5, 0.25]
  acceleration: {kind: none}
  informed: [1]
  gain: 1.0
