# DEM restitution: a one-sphere ball (m = 0.1 kg) dropped on a static floor of equal spheres,
# linear spring-dashpot k = 1e4 N/m, e = 0.5: t_c = 10.17 ms, apex heights h_n = e^(2n) h0.
name: bounce
description: ball R = 0.025 m, 0.1 kg, dropped from 0.3 m onto a static floor, restitution 0.5
duration: 1.5
parameters:
  spacing: 0.02
  contact_stiffness: 10000.0
  sleep_time: 0.0
bodies:
  - name: floor
    shape: box
    size: [0.4, 0.4, 0.05]
    position: [0.0, 0.0, -0.025]
    static: true
    sphere_radius: 0.025
    friction: 0.0
  - name: ball
    shape: sphere
    size: [0.025]
    sphere_radius: 0.025
    position: [0.025, 0.025, 0.3]
    density: 800.0
    restitution: 0.5
    friction: 0.0
