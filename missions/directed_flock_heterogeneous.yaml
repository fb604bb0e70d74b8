# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (d = 0.375 m, radii 1.5-3 m: below what GPS-grade estimates hold);
# `fleetctl run` flies it on the bundled mock as a demonstration only.
name: directed_flock_heterogeneous
description: >
  Seven agents with sensing radii from 1.5 m to 3 m (so "I see you" does not mean "you see
  me"): leaderless flocking on the directed proximity graph, controller (4.53) of Section 4.2
  with the left-eigenvector connectivity measure (4.38). Initial positions are redrawn until
  the digraph is strongly connected and agents are at least flight.min_separation apart.
law: flocking-directed
dim: 2
duration: 20.0
dt: 0.01
seed: 1
agents:
  count: 7
  sensing_radius: [1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0]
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
