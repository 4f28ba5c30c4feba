"""The hydrodynamic wrench on each body: the fluid's force and torque (about the centre of mass).

A measurement, not part of the dynamics: the kernels here only read the coupling forces the step
already computed (or recompute the same float32 pair forces), and sum them into separate
accumulators, so no trajectory changes by a bit.

- ``boundary`` coupling: the fluid force on each body sample (``compute_sample_forces``) with the
  sample's lever arm from the body's COM.
- ``dem`` coupling: the fluid part of each sphere's contact force and its torque, from the
  same :func:`..contact.add_fluid_contacts` as :func:`..contact.compute_sphere_contacts`.

Per frame the World reports the mean over the frame: the impulse sum(F dt) over every substep
divided by the frame time [N, N m], world axes. Bodies that touch no fluid (free, asleep, static)
report zero.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..contact import add_fluid_contacts
from .bodies import cross_d


@wp.kernel
def sphere_fluid_forces(sx: wp.array(dtype=wp.vec3), sv: wp.array(dtype=wp.vec3), sphere_body: wp.array(dtype=int),
                        sphere_w: wp.array(dtype=wp.vec3), body_radius: wp.array(dtype=float),
                        body_sphere_mass: wp.array(dtype=float), body_restitution: wp.array(dtype=float),
                        fluid_grid: wp.uint64, fluid_x: wp.array(dtype=wp.vec3), fluid_v: wp.array(dtype=wp.vec3),
                        fluid_radius: float, fluid_mass: float, fluid_omega2: float, max_sep: float, inv_dt: float,
                        force_out: wp.array(dtype=wp.vec3d), torque_out: wp.array(dtype=wp.vec3d)):
    """'dem' coupling: the fluid's force [N] and torque about the sphere centre [N m] on each sphere
    (the same add_fluid_contacts as compute_sphere_contacts)."""
    s = wp.tid()
    b = sphere_body[s]
    xi = sx[s]
    vi = sv[s]
    wi = sphere_w[s]
    ri = body_radius[b]
    mi = body_sphere_mass[b]
    ei = body_restitution[b]
    f, t = add_fluid_contacts(wp.vec3d(wp.float64(0.0)), wp.vec3d(wp.float64(0.0)), xi, vi, wi, ri, mi, ei,
                              fluid_grid, fluid_x, fluid_v, fluid_radius, fluid_mass, fluid_omega2, max_sep, inv_dt)
    force_out[s] = f
    torque_out[s] = t


@wp.kernel
def accumulate_wrench(point_start: wp.array(dtype=int), point_count: wp.array(dtype=int),
                      point_force: wp.array(dtype=wp.vec3d), point_torque: wp.array(dtype=wp.vec3d),
                      has_torque: int, point_lever: wp.array(dtype=wp.vec3d), dt: wp.float64,
                      impulse_f: wp.array(dtype=wp.vec3d), impulse_t: wp.array(dtype=wp.vec3d)):
    """impulse += dt * (sum F, sum lever x F + T) over each body's points (one thread per body)."""
    k = wp.tid()
    f = wp.vec3d(wp.float64(0.0))
    t = wp.vec3d(wp.float64(0.0))
    p0 = point_start[k]
    for p in range(p0, p0 + point_count[k]):
        fp = point_force[p]
        f = f + fp
        t = t + cross_d(point_lever[p], fp)
        if has_torque:
            t = t + point_torque[p]
    impulse_f[k] = impulse_f[k] + dt * f
    impulse_t[k] = impulse_t[k] + dt * t


@wp.kernel
def scatter_add_wrench(rows: wp.array(dtype=int), window_f: wp.array(dtype=wp.vec3d),
                       window_t: wp.array(dtype=wp.vec3d), frame_f: wp.array(dtype=wp.vec3d),
                       frame_t: wp.array(dtype=wp.vec3d)):
    """Frame totals (per packed body) += the window's totals (per active body)."""
    k = wp.tid()
    frame_f[rows[k]] = frame_f[rows[k]] + window_f[k]
    frame_t[rows[k]] = frame_t[rows[k]] + window_t[k]


class HydroWrench:
    """Accumulates the fluid's impulse on the active bodies of each window into per-body frame totals,
    on the device (no host read until the frame's mean is asked for). Launches go through the rigid
    solver's LaunchCache, like the substep's own."""

    def __init__(self, device):
        self.device = device
        self._time = 0.0
        self._frame_f = self._frame_t = None  # (n packed bodies,) impulse [N s], [N m s]
        self._dev_f = self._dev_t = None  # (k active bodies,) this window's

    def begin_frame(self, buffers, n_bodies: int) -> None:
        """Start a frame (also a retried one) for ``n_bodies`` packed dynamic bodies."""
        self._frame_f = buffers.get("hydro_frame_f", n_bodies, wp.vec3d)
        self._frame_t = buffers.get("hydro_frame_t", n_bodies, wp.vec3d)
        if n_bodies:
            self._frame_f.zero_()
            self._frame_t.zero_()
        self._time = 0.0

    def begin_window(self, buffers, k: int) -> None:
        """Zeroed device accumulators for the window's ``k`` active bodies."""
        self._dev_f = buffers.get("hydro_impulse_f", k, wp.vec3d)
        self._dev_t = buffers.get("hydro_impulse_t", k, wp.vec3d)
        if k:
            self._dev_f.zero_()
            self._dev_t.zero_()

    def add_samples(self, rigid, dt: float) -> None:
        """'boundary' coupling: the sample forces of this substep (already computed)."""
        rigid.launches.launch("hydro_samples", accumulate_wrench, rigid.body_count, [
            rigid.b_sample_start, rigid.b_sample_count, rigid.p_force, rigid.p_force, 0, rigid.p_lever,
            rigid._d(dt), self._dev_f, self._dev_t])

    def add_spheres(self, rigid, fluid, state, dt: float) -> None:
        """'dem' coupling: the fluid part of this substep's sphere forces."""
        S = rigid.sphere_total
        f = rigid.buffers.get("hydro_sphere_f", S, wp.vec3d)
        t = rigid.buffers.get("hydro_sphere_t", S, wp.vec3d)
        cfg = rigid.config
        rigid.launches.launch("hydro_sphere_forces", sphere_fluid_forces, S, [
            rigid.sx, rigid.sv, rigid.s_body, rigid.sw, rigid.b_radius, rigid.b_sphere_mass, rigid.b_restitution,
            fluid.fluid_hash.id, state.x, state.v, 0.5 * cfg.spacing, rigid.model.particle_mass,
            rigid.fluid_omega2, cfg.max_separation_speed, 1.0 / dt, f, t])
        rigid.launches.launch("hydro_spheres", accumulate_wrench, rigid.body_count, [
            rigid.b_sphere_start, rigid.b_sphere_count, f, t, 1, rigid.s_lever, rigid._d(dt), self._dev_f, self._dev_t])

    def end_window(self, buffers, active: np.ndarray, window_s: float) -> None:
        """Add the window's totals to the active bodies' frame totals (on the device)."""
        self._time += window_s
        if len(active) and self._dev_f is not None and len(self._dev_f) and self._frame_f is not None:
            rows = buffers.put("hydro_rows", np.asarray(active, np.int32), int)
            wp.launch(scatter_add_wrench, len(active), [rows, self._dev_f, self._dev_t, self._frame_f, self._frame_t],
                      device=self.device)

    def mean(self) -> np.ndarray:
        """(n, 6) mean force [N] and torque about the COM [N m] over the frame, world axes (one host read)."""
        if self._frame_f is None or not len(self._frame_f) or self._time <= 0:
            return np.zeros((0 if self._frame_f is None else len(self._frame_f), 6))
        return np.concatenate([self._frame_f.numpy(), self._frame_t.numpy()], axis=1) / self._time
