# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (consensus with Δ_ij = 0: every robot converges on the same point);
# `fleetctl run` flies it on the bundled mock as a demonstration only.
# Example 3.1 (thesis Section 3.1.1): leaderless consensus (3.3) on a fixed digraph,
# N = 6 robots in the plane, masses m_i = i (M = diag(1..6)), a_ij = 1, Δ_ij = 0,
# gains κ1 = 4, κ2 = 3.
#
# Documented choice: the digraph of Fig. 3.1 is a picture; we use a 6-node digraph whose
# Ξ = M⁻¹L spectrum is exactly the one the text reports (found by enumerating digraphs with the
# in-degrees that the trace of Ξ allows): a cycle 1→4→5→6→1 plus 4→1, 5→1 (agent 1 has
# in-degree 3), 5→2 and 2→3, 5→3 (agents 2 and 3 listen only; the cycle roots the spanning tree).
#   Ξ spectrum here:   0, 0.267 ± 0.084i, 0.5, 0.667, 3.082
#   thesis (Fig. 3.1): 0, 0.267 ± 0.084i, 0.5, 0.666, 3.082
#   gain threshold (3.14) max Im²/(Re(Re²+Im²)) = 0.337 (text: 0.338); κ2²/κ1 = 9/4 = 2.25.
# Initial conditions are not given in the text: drawn from boxes (seeded).
name: ex3_1_digraph_consensus
description: "Example 3.1: leaderless consensus (3.3) on a fixed 6-node digraph, M = diag(1..6)"
law: consensus-digraph
dim: 2
duration: 30.0
dt: 0.01
seed: 1
agents:
  count: 6
  mass: [1, 2, 3, 4, 5, 6]
  initial:
    position: {box: [[0, 10], [0, 10]]}
    velocity: {box: [[-1, 1], [-1, 1]]}
graph:
  # [j, i]: agent i receives from agent j
  edges: [[4, 1], [5, 1], [6, 1], [5, 2], [2, 3], [5, 3], [1, 4], [4, 5], [5, 6]]
gains: {kappa1: 4.0, kappa2: 3.0}
