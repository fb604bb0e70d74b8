# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (d = 0.375 m, radii 1.5-3 m: below what GPS-grade estimates hold);
# `fleetctl run` flies it on the bundled mock as a demonstration only.
name: directed_flock_12
description: >
  Twelve agents with sensing radii spread from 1.5 m to 3 m: leaderless flocking on the
  directed proximity graph with controller (4.53) (Section 4.2). Initial positions are redrawn
  until the digraph is strongly connected and agents are at least flight.min_separation apart.
law: flocking-directed
dim: 2
duration: 20.0
dt: 0.01
seed: 2
agents:
  count: 12
  sensing_radius: [1.5, 1.64, 1.77, 1.91, 2.05, 2.18, 2.32, 2.45, 2.59, 2.73, 2.86, 3.0]
  initial:
    position: {box: [[-2.2, 2.2], [-2.2, 2.2]]}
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
