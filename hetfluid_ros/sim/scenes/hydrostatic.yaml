# A resting water column in a closed-bottom tank: checks density, floor force and pressure.
name: hydrostatic
description: water column 0.1 x 0.1 x 0.2 m at rest in an open tank
duration: 1.5
parameters:
  spacing: 0.01
  eos: tait
  viscosity: 1.0
fluid:
  - box: {lo: [0.0, 0.0, 0.0], hi: [0.1, 0.1, 0.2]}
static:
  - tank: {name: tank, lo: [0.0, 0.0, 0.0], hi: [0.1, 0.1, 0.3], open_top: true}
