# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (d = 1 m, r = 2 m: below what GPS-grade estimates, 0.1-0.7 m apart
# in relative position, hold); `fleetctl run` flies it on the bundled mock as a demonstration
# only.
# Example 4.1 (Section 4.1.1): leaderless flocking (4.4) on the bidirectional proximity graph
# with heterogeneous input bounds û_1 ≤ ... ≤ û_7, APF (4.18) with d = r/2, tanh velocity
# consensus, hysteresis ε = 0.1. N = 7, n = 2, r = 2, double integrators (m_i = 1).
#
# Documented choices where the text is silent or garbled:
# * input bounds û_i = 5·i (5 ... 35), increasing as the text requires; with this seed's velocity
#   draw the flock then keeps every initial edge, as in Fig. 4.2 (with û_i = 0.5·i it fragments:
#   (4.14) fails, so nothing guarantees connectivity, and the per-edge force budget
#   û_i/((N − 1)(φ̂ + ϑ̂)) is too small to stop 1.5 m/s relative velocities);
# * initial positions: Fig. 4.2a is a picture; these 7 positions give a connected G(p) (10 edges,
#   closest pair 1.34 m); velocities drawn from the box [-1.5, 1.5]² as in the text;
# * ψ̂ = 1 and the gains κ_ij / influences ω_i are the laws' construction (see fleetctl.laws),
#   which satisfies detail balance (4.11) and the input condition (4.15) in every state.
# fleetctl check reports honestly that (4.14) fails: with ε = 0.1, ψ(r − ε) ≈ ψ̂ and any two
# possible new edges exceed V̂ (a conservative sufficient condition; the simulation still flocks).
name: ex4_1_flocking
description: "Example 4.1: leaderless flocking (4.4) with heterogeneous input bounds, N = 7"
law: flocking
dim: 2
duration: 50.0
dt: 0.01
seed: 41
agents:
  count: 7
  input_bound: [5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0]
  sensing_radius: 2.0
  initial:
    position: [[0.0, 0.0], [1.5, 0.3], [0.6, 1.4], [2.6, 1.2], [1.8, 2.5], [3.6, 2.4], [3.0, 3.6]]
    velocity: {box: [[-1.5, 1.5], [-1.5, 1.5]]}
hysteresis: 0.1
potential: {kind: flocking, desired_distance: 1.0, psi_max: 1.0}
gains: {velocity_gain: 1.0}
