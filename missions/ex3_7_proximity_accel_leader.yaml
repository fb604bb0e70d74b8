# Flight: not meant for flight. A thesis example for the ideal model (`fleetctl sim`, `fleetctl
# check`) at the thesis' scale (consensus: the robots converge on one point); `fleetctl run` flies
# it on the bundled mock as a demonstration only.
# Example 3.7 (Section 3.2.2): leader-followers consensus (3.49) with an accelerating leader
# (Assumption 3.1), same fleet as Example 3.5 but ψ̂ = 1000, ε = 1, boxes [0,10]², [0,1]².
# Leader velocity field f(t, p0, v0) = [-5 sin t, -cos t] (the text calls the path a circle;
# with these numbers it is an ellipse): amplitude [-5, -1], frequency 1/(2π) Hz, phase [0, π/2];
# with p0(0) = (0, 1), v0(0) = (5, 0): p0 = (5 sin t, cos t).
# Documented choice: informed robots 1, 8 and 15 with h_i = 1 (not given in the text).
name: ex3_7_proximity_accel_leader
description: "Example 3.7: controller (3.49), leader with f = [-5 sin t, -cos t], N = 15, ψ̂ = 1000"
law: consensus-proximity
dim: 2
duration: 30.0
dt: 0.005
seed: 7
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
potential: {kind: bounded, psi_max: 1000.0}
leader:
  position: [0.0, 1.0]
  velocity: [5.0, 0.0]
  acceleration: {kind: sinusoid, amplitude: [-5.0, -1.0], frequency: 0.15915494309189535, phase: [0.0, 1.5707963267948966]}
  informed: [1, 8, 15]
  gain: 1.0
