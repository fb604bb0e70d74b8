# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (d = 0.375 m, r = 2.25 m: below what GPS-grade estimates hold);
# `fleetctl run` flies it on the bundled mock as a demonstration only.
name: directed_flock_equal_radii
description: >
  The special case of controller (4.53) with equal sensing radii (2.25 m): the proximity graph
  is undirected, the weighted Laplacian symmetric, so γ = 1/N and μ_ij = 2 identically and the
  connectivity barrier never acts; what is left is the repulsive APF and velocity consensus
  (compare the bidirectional law of Section 4.1, docs/directed.md).
law: flocking-directed
dim: 2
duration: 20.0
dt: 0.01
seed: 3
agents:
  count: 7
  sensing_radius: 2.25
  initial:
    position: {box: [[-1.5, 1.5], [-1.5, 1.5]]}
    velocity: {box: [[-1.0, 1.0], [-1.0, 1.0]]}
    resample_until_valid: ["strongly connected", "distinct", "separation"]
gains:
  c: 3.0
  connectivity_gain: 1.0
  rho_ratio: 0.6
potential:
  kind: directed
  psi_max: 1.0
  desired_distance: 0.375
