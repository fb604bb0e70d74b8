# Example 3.2 (Section 3.1.2): leader-followers consensus (3.17) with a virtual leader at
# constant velocity; N = 6, M = diag(1..6), h_1 = 1, h_i = 0 otherwise (only robot 1 informed).
#
# Documented choice: the digraph of Fig. 3.3a is a picture; we use this 6-node digraph in which
# the leader (node 0) → 1 roots the only spanning tree of the extended digraph:
#   1→2, 1→3, 2→4, 3→4, 4→5, 5→6, 6→3.
#   Ξ̂ = M⁻¹(L + H) spectrum here:  0.077, 0.372 ± 0.120i, 0.5, 0.713, 1.0
#   thesis (Ex. 3.2):               0.027, 0.263 ± 0.077i, 0.5, 0.667, 4.062
#   gain threshold (3.23): here 0.253 (thesis: κ2 > 0.299 for κ1 = 1).
# Gains κ1 = κ2 = 1 ("suitable gains", Example 3.3). Leader: p0 = (0, 0), v0 = (0.5, 0.25) m/s
# (the text does not give it). Initial conditions drawn from boxes (seeded).
name: ex3_2_digraph_leader
description: "Example 3.2: leader-followers consensus (3.17), constant-velocity leader, h_1 = 1"
law: consensus-digraph
dim: 2
duration: 80.0
dt: 0.01
seed: 2
agents:
  count: 6
  mass: [1, 2, 3, 4, 5, 6]
  initial:
    position: {box: [[0, 10], [0, 10]]}
    velocity: {box: [[0, 1], [0, 1]]}
graph:
  edges: [[1, 2], [1, 3], [2, 4], [3, 4], [4, 5], [5, 6], [6, 3]]
gains: {kappa1: 1.0, kappa2: 1.0}
leader:
  position: [0.0, 0.0]
  velocity: [0.5, 0.25]
  acceleration: {kind: none}
  informed: [1]
  gain: 1.0
