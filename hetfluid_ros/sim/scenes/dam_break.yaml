# Koshizuka & Oka 1996 dam break as a thin 3D slab: column width a = 0.146 m, height 2a,
# slab depth 0.0487 m between free-slip side walls (friction 0: a 2D comparison), tank 4a long.
# End walls are free-slip too: water's boundary layer on the draining back wall (sqrt(nu t) ~ 0.5 mm)
# is far below a spacing, while the SPH viscosity (500x water's) held a no-slip layer a spacing thick
# up the wall, and more so the finer the lattice (docs/dam_break.md). The floor keeps the fluid's
# viscous drag (the surge front's figure is measured with it). The walls are 4a high: the run-up on the far
# wall after T ~ 3.3 climbs past 3a, and a splash would otherwise cross the side walls' top.
name: dam_break
description: dam break, column a x 2a (a = 0.146 m), 3D slab 0.0487 m deep
duration: 0.35
parameters:
  spacing: 0.008111  # a/18, the peer's resolution (3888 particles)
  eos: tait
  viscosity: 0.5
fluid:
  - box: {lo: [0.0, 0.0, 0.0], hi: [0.146, 0.0487, 0.292]}
static:
  - tank: {name: tank, lo: [0.0, 0.0, 0.0], hi: [0.584, 0.0487, 0.584], open_top: true,
           friction: {floor: 1.0, walls_x: 0.0, walls_y: 0.0}}
