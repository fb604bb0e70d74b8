name: sweep_small
description: small flocking mission for the campaign tests (5 agents, 3 s)
law: flocking
dim: 2
duration: 3.0
dt: 0.05
seed: 5
agents:
  count: 5
  input_bound: [1.0, 1.5, 2.0, 2.5, 3.0]
  sensing_radius: 2.0
  initial:
    position: {box: [[0, 2.5], [0, 2.5]]}
    velocity: {box: [[-0.3, 0.3], [-0.3, 0.3]]}
    resample_until_valid: ["connected"]
    max_draws: 500
hysteresis: 0.1
