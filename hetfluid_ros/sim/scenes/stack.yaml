# Five 0.1 m boxes stacked on a floor (the bottom one's spheres touch the floor plane; each box above
# sits in the hollows of the sphere lattice below it: alternate boxes offset by half a sphere
# spacing, 0.0945 m apart). Acceptance: tilt < 2 deg over 10 s.
name: stack
description: five 0.1 m boxes (0.5 kg) stacked on a static floor
duration: 10.0
parameters:
  spacing: 0.02
  contact_stiffness: 10000.0
fluid: []
static:
  - plane: {name: floor, point: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0], size: [1.0, 1.0]}
bodies:
  - {name: box0, shape: box, size: [0.1, 0.1, 0.1], position: [0.0, 0.0, 0.0500], density: 500.0, friction: 0.5}
  - {name: box1, shape: box, size: [0.1, 0.1, 0.1], position: [0.01, 0.01, 0.1445], density: 500.0, friction: 0.5}
  - {name: box2, shape: box, size: [0.1, 0.1, 0.1], position: [0.0, 0.0, 0.2390], density: 500.0, friction: 0.5}
  - {name: box3, shape: box, size: [0.1, 0.1, 0.1], position: [0.01, 0.01, 0.3335], density: 500.0, friction: 0.5}
  - {name: box4, shape: box, size: [0.1, 0.1, 0.1], position: [0.0, 0.0, 0.4280], density: 500.0, friction: 0.5}
