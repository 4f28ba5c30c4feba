# Conservation check: zero gravity, no walls; a fluid blob and three bodies collide. Every force
# is an equal-and-opposite pair, so the total momentum stays at its initial value.
name: momentum
description: zero gravity; two boxes and a ball collide with each other and a 1000-particle fluid blob
duration: 1.0
parameters:
  spacing: 0.02
  eos: tait
  viscosity: 0.5
  gravity: [0.0, 0.0, 0.0]
  sleep_time: 0.0
fluid:
  - box: {lo: [0.0, 0.0, 0.0], hi: [0.2, 0.2, 0.2]}
bodies:
  - {name: box_a, shape: box, size: [0.1, 0.1, 0.1], position: [-0.18, 0.1, 0.1], linear_velocity: [2.0, 0.0, 0.0],
     angular_velocity: [0.0, 1.0, 2.0], density: 600.0}
  - {name: box_c, shape: box, size: [0.08, 0.08, 0.08], position: [-0.05, 0.12, 0.1], linear_velocity: [0.8, 0.0, 0.0],
     density: 400.0}
  - {name: ball, shape: sphere, size: [0.05], position: [0.27, 0.1, 0.12], linear_velocity: [-1.5, 0.1, 0.0],
     density: 700.0}
