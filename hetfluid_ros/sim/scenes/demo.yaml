# The demo: a dam break in a wide tank that runs into a block.
name: demo
description: water column collapsing against a block in a 0.8 x 0.3 m tank
duration: 2.0
parameters:
  spacing: 0.02
  eos: tait
  viscosity: 0.5
fluid:
  - box: {lo: [0.0, 0.0, 0.0], hi: [0.25, 0.3, 0.4]}
static:
  - tank: {name: tank, lo: [0.0, 0.0, 0.0], hi: [0.8, 0.3, 0.6], open_top: true}
  - box: {name: block, lo: [0.5, 0.1, 0.0], hi: [0.6, 0.2, 0.12]}
