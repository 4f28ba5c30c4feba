# Archimedes: a box of density ratio s = 0.5 (W = 2H, square footprint, stable upright) floats at
# draft s*H. Fluid <-> body through moving Akinci-style boundary samples (coupling: boundary).
name: floating_box
description: box W = 0.16 m, H = 0.08 m, s = 0.5 floating in a 0.48 x 0.48 m tank
duration: 2.0
parameters:
  spacing: 0.02
  eos: tait
  viscosity: 1.0
  coupling: boundary
fluid:
  - box: {lo: [0.0, 0.0, 0.0], hi: [0.48, 0.48, 0.12]}
static:
  - tank: {name: tank, lo: [0.0, 0.0, 0.0], hi: [0.48, 0.48, 0.36], open_top: true}
bodies:
  - name: box
    shape: box
    size: [0.16, 0.16, 0.08]
    position: [0.24, 0.24, 0.125]
    density: 500.0
    friction: 0.0
