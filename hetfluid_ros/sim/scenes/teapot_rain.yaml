# The paper's benchmark scene: CF = 4096 fluid particles and RB = 200 teapots of ~76 spheres
# (Utah teapot, +y up in the file, turned z up) raining into a tank; two-way coupled.
name: teapot_rain
description: 4096 fluid particles and 200 teapots (~76 spheres each) raining into a 1.0 x 0.7 m tank
duration: 3.0
parameters:
  spacing: 0.02
  eos: tait
  viscosity: 0.5
fluid:
  - box: {lo: [0.0, 0.0, 0.0], hi: [0.32, 0.32, 0.32]}
static:
  - tank: {name: tank, lo: [0.0, 0.0, 0.0], hi: [1.0, 0.7, 1.0], open_top: true}
bodies:
  - name: teapot
    shape: mesh
    mesh: meshes/teapot.obj
    size: [0.0585, 0.0585, 0.0585]
    rotation_rpy_deg: [90.0, 0.0, 0.0]
    position: [0.1, 0.1, 0.6]
    density: 500.0
    grid: {count: [5, 4, 10], spacing: [0.2, 0.15, 0.13]}
