"""Rigid bodies: what each body is made of, their packed host state, and their integration.

A body is a set of equal-radius spheres (for contacts, :mod:`.discretize`) plus, for the
'boundary' fluid coupling, boundary samples at the fluid spacing (a lattice shell one kernel
radius deep, like the static lattice walls). Both are stored in the body frame: origin at the
centre of mass (COM), axes those of the source shape.

State per dynamic body (host, float64, packed in insertion order): COM position x [m],
orientation q (x, y, z, w) body->world, linear velocity v [m/s], angular velocity w [rad/s]
(world frame). The device keeps a compacted copy of the bodies that are active this frame.

Integration (symplectic Euler by default, explicit Euler selectable), per body with contact
force F and torque T (world frame, about the COM)::

    a     = F/m + g
    I_w   = R I_b R^T,  I_w^-1 = R I_b^-1 R^T
    alpha = I_w^-1 (T - w x (I_w w))          (Euler's equations with the gyroscopic term)
    v' = v + a dt;  w' = w + alpha dt
    x' = x + v' dt (explicit: v dt);  q' = normalise(q + dt/2 (w', 0) (x) q)  (explicit: w)

One device function, :func:`step_body`, does it for the active bodies (:func:`integrate_bodies`)
and for the free ones (:func:`integrate_free_bodies`, zero force, all of a window's substeps in one
launch), so a body's trajectory does not depend on whether it flew free. :func:`integrate_np` is
the same operations in numpy, the tests' reference (bit-identical on the CPU device; on CUDA the
compiler may fuse multiply-adds, so the two agree to float64 rounding, ~1e-16 relative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .boxes import oriented_boxes
from .discretize import SphereSet, spheres_from_shape
from .spec import BodySpec

INTEGRATOR_SYMPLECTIC = 0
INTEGRATOR_EXPLICIT = 1


# -- what a body is made of ---------------------------------------------------------------------
@dataclass(frozen=True)
class BodyShape:
    """Geometry and mass of one body, in its body frame (origin at the COM).

    spheres: contact spheres (:class:`SphereSet`); samples: (b, 3) float64 fluid boundary
    samples [m] (empty when not needed); sample_radius: dx/2 [m]; bound_radius: radius [m] of a
    ball about the COM that holds every sphere and sample (with their radii).
    """

    spheres: SphereSet
    samples: np.ndarray
    sample_radius: float
    bound_radius: float
    box_center: np.ndarray  # (3,) centre [m] of the body-frame box holding all spheres and samples
    box_half: np.ndarray  # (3,) its half extents [m]
    sample_psi: np.ndarray  # (b,) boundary volume of each sample as a mass [kg] per unit rest density

    @property
    def com_in_source(self) -> np.ndarray:
        return self.spheres.com_in_source


def _shape_params(spec: BodySpec) -> dict:
    if spec.shape == "box":
        return {"size": spec.size}
    if spec.shape == "sphere":
        return {"sphere_radius": spec.size[0]}
    if spec.shape == "cylinder":
        return {"cyl_radius": spec.size[0], "height": spec.size[1]}
    return {"source": spec.mesh_path, "scale": spec.size}


_SHAPE_CACHE: dict = {}
_SHAPE_CACHE_LIMIT = 256


def body_shape(spec: BodySpec, radius: float, spacing: float, kernel_radius: float,
               max_spheres: int, with_samples: bool) -> BodyShape:
    """Discretise ``spec`` into spheres of ``radius`` [m] (and fluid samples at ``spacing`` [m]).

    Raises ValueError (MeshError for a bad mesh) naming the problem; a body needing more than
    ``max_spheres`` spheres is refused. Results are cached by geometry (many equal bodies).
    """
    key = (spec.shape, spec.size, spec.mesh_path, float(radius), float(spec.density), float(spacing),
           float(kernel_radius), int(max_spheres), bool(with_samples))
    hit = _SHAPE_CACHE.get(key)
    if hit is not None:
        return hit
    params = _shape_params(spec)
    spheres = spheres_from_shape(spec.shape, radius, spec.density, max_spheres=max_spheres, **params)
    samples = np.zeros((0, 3))
    if with_samples:
        lattice = spheres_from_shape(spec.shape, 0.5 * spacing, spec.density, **params)
        src = np.asarray(lattice.centers) + lattice.com_in_source
        samples = shell_points(src, spacing, SAMPLE_SHELL_DEPTH * spacing) - spheres.com_in_source
    reach = np.linalg.norm(spheres.centers, axis=1).max() + radius
    lo, hi = np.asarray(spheres.centers).min(axis=0) - radius, np.asarray(spheres.centers).max(axis=0) + radius
    if len(samples):
        reach = max(reach, float(np.linalg.norm(samples, axis=1).max()) + 0.5 * spacing)
        lo = np.minimum(lo, samples.min(axis=0) - 0.5 * spacing)
        hi = np.maximum(hi, samples.max(axis=0) + 0.5 * spacing)
    psi = sample_psi(samples, spacing, kernel_radius) if len(samples) else np.zeros(0)
    shape = BodyShape(spheres, samples, 0.5 * spacing, float(reach), 0.5 * (lo + hi), 0.5 * (hi - lo), psi)
    if len(_SHAPE_CACHE) >= _SHAPE_CACHE_LIMIT:
        _SHAPE_CACHE.clear()
    _SHAPE_CACHE[key] = shape
    return shape


SAMPLE_SHELL_DEPTH = 2.0  # boundary sample shell thickness [fluid spacings] (= the kernel radius at h = 2 dx)


def sample_psi(samples: np.ndarray, spacing: float, h: float, akinci: bool = False) -> np.ndarray:
    """Boundary volume per sample per unit rest density [m^3] (psi = rho0 * this).

    Default: the lattice cell's volume dx^3 (psi = the fluid particle mass, the convention of
    the static lattice walls: the shell looks to the fluid like frozen fluid).
    ``akinci=True``: Akinci's 1/sum_k W_bk over the body's own samples (W the scaled density kernel) (for a single surface
    layer; on the thick shell it over-weights the outer layer). Measured on the floating box at
    dx = 0.02 m (draft vs s*H, SPH half-density surface): lattice shell -0.3 %; a one-layer shell
    with Akinci psi floats ~0.25 dx higher.
    """
    from ..kernels import density_scale, spiky_np

    if not akinci:
        return np.full(len(samples), spacing**3)
    out = np.empty(len(samples))
    for i0 in range(0, len(samples), 512):
        d = np.linalg.norm(samples[i0:i0 + 512, None, :] - samples[None, :, :], axis=2)
        out[i0:i0 + 512] = 1.0 / (density_scale(spacing, h) * spiky_np(d, h).sum(axis=1))
    return out


def shell_points(points: np.ndarray, spacing: float, depth: float) -> np.ndarray:
    """The points of a cubic lattice (``spacing`` [m]) that lie within ``depth`` [m] of its outside.

    A lattice point is dropped when every lattice site within ``depth + spacing/2`` of it is
    occupied: no fluid particle can then come within a kernel radius of it.
    """
    if len(points) == 0:
        return points
    idx = np.round((points - points.min(axis=0)) / spacing).astype(np.int64)
    reach = int(math.ceil(depth / spacing + 0.5))
    occ = np.zeros(tuple(idx.max(axis=0) + 1 + 2 * reach), dtype=bool)
    occ[tuple((idx + reach).T)] = True
    r = np.arange(-reach, reach + 1)
    offsets = np.stack(np.meshgrid(r, r, r, indexing="ij"), axis=-1).reshape(-1, 3)
    offsets = offsets[np.linalg.norm(offsets, axis=1) * spacing <= depth + 0.5 * spacing]
    deep = np.ones(len(points), dtype=bool)
    base = idx + reach
    for o in offsets:
        deep &= occ[tuple((base + o).T)]
    return points[~deep]


# -- packed host state of the dynamic bodies ----------------------------------------------------
class BodyArrays:
    """Packed host arrays of n dynamic bodies (insertion order), spheres and samples concatenated.

    Per body (shape (n, ...), float64 unless noted): x (COM [m]), q (xyzw), v [m/s], w [rad/s],
    mass [kg], inv_mass, inertia / inv_inertia (body frame, (n,3,3)), com_offset (COM in the
    source frame, (n,3)), radius (sphere radius [m]), sphere_mass [kg], bound_radius [m],
    restitution, friction, point_mass (the least effective mass of any body point [kg]),
    sphere_start / sphere_count / sample_start / sample_count (int64).
    Concatenated: sphere_local (S,3), sample_local (B,3) in body frames [m].
    """

    STATE = ("x", "q", "v", "w")
    BOOKKEEPING = ("rest_time", "asleep", "island", "separating", "stiffness", "stiffness_hold")  # kept on repack

    def __init__(self, names: list, specs: list, shapes: list, states: list):
        n = len(names)
        self.names = list(names)
        self.index = {name: k for k, name in enumerate(self.names)}
        self.specs = list(specs)
        self.n = n
        if n:
            self.x, self.q, self.v, self.w = (np.array([s[k] for s in states], dtype=np.float64).reshape(n, -1)
                                              for k in range(4))
        else:
            self.x, self.q, self.v, self.w = np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 3))
        self.mass = np.array([sh.spheres.mass for sh in shapes], dtype=np.float64)
        self.inv_mass = 1.0 / self.mass if n else np.zeros(0)
        self.inertia = np.array([sh.spheres.inertia for sh in shapes], dtype=np.float64).reshape(n, 3, 3)
        self.inv_inertia = np.linalg.inv(self.inertia) if n else np.zeros((0, 3, 3))
        self.com_offset = np.array([sh.com_in_source for sh in shapes], dtype=np.float64).reshape(n, 3)
        self.radius = np.array([sh.spheres.radius for sh in shapes], dtype=np.float64)
        self.sphere_count = np.array([sh.spheres.sphere_count for sh in shapes], dtype=np.int64)
        self.sphere_start = np.cumsum(self.sphere_count) - self.sphere_count
        self.sphere_mass = self.mass / np.maximum(self.sphere_count, 1)
        self.sample_count = np.array([len(sh.samples) for sh in shapes], dtype=np.int64)
        self.sample_start = np.cumsum(self.sample_count) - self.sample_count
        self.bound_radius = np.array([sh.bound_radius for sh in shapes], dtype=np.float64)
        # the smallest mass any point of the body shows to a push: 1 / (1/M + R^2 / I_min) [kg]
        i_min = np.linalg.eigvalsh(self.inertia).min(axis=1) if n else np.zeros(0)
        self.point_mass = 1.0 / (self.inv_mass + self.bound_radius**2 / i_min) if n else np.zeros(0)
        self.box_center = np.array([sh.box_center for sh in shapes], dtype=np.float64).reshape(n, 3)
        self.box_half = np.array([sh.box_half for sh in shapes], dtype=np.float64).reshape(n, 3)
        self.restitution = np.array([sp.restitution for sp in specs], dtype=np.float64)
        self.friction = np.array([sp.friction for sp in specs], dtype=np.float64)
        self.sphere_local = (np.concatenate([sh.spheres.centers for sh in shapes]) if n else np.zeros((0, 3)))
        self.sample_local = (np.concatenate([sh.samples for sh in shapes]) if n else np.zeros((0, 3)))
        self.sample_psi = (np.concatenate([sh.sample_psi for sh in shapes]) if n else np.zeros(0))
        self.sphere_local = np.ascontiguousarray(self.sphere_local, dtype=np.float64).reshape(-1, 3)
        self.sample_local = np.ascontiguousarray(self.sample_local, dtype=np.float64).reshape(-1, 3)
        self.rest_time = np.zeros(n)  # [s] resting on static geometry without interruption
        self.asleep = np.zeros(n, dtype=bool)
        self.island = np.full(n, -1, dtype=np.int64)  # label of the sleeping island (-1: awake)
        self.separating = np.zeros(n, dtype=bool)  # spawned overlapping a body, not yet apart
        self.stiffness = np.zeros(n)  # [N/m] contact k of the last window (0: none yet)
        self.stiffness_hold = np.zeros(n)  # [s] k may not drop before this runs out (an impact lasts)

    def world_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """World AABBs (lo, hi), (n, 3) [m], of each body's oriented body-frame box (:mod:`.boxes`)."""
        return oriented_boxes(self.x, self.q, self.box_center, self.box_half)

    def state_of(self, name: str) -> tuple:
        k = self.index[name]
        return self.x[k].copy(), self.q[k].copy(), self.v[k].copy(), self.w[k].copy()

    def snapshot(self) -> tuple:
        return tuple(getattr(self, a).copy() for a in self.STATE + self.BOOKKEEPING)

    def restore(self, snap: tuple) -> None:
        for a, value in zip(self.STATE + self.BOOKKEEPING, snap):
            getattr(self, a)[...] = value


def initial_state(spec: BodySpec, shape: BodyShape) -> tuple:
    """(x_com, q, v, w) of a new body: the spec's pose gives the source frame's origin."""
    q = np.asarray(spec.orientation, np.float64)
    com = np.asarray(spec.position, np.float64) + rotate_np(q[None], shape.com_in_source[None])[0]
    return com, q, np.asarray(spec.linear_velocity, np.float64), np.asarray(spec.angular_velocity, np.float64)


# -- numpy twins of the kernel maths (same operation order) -------------------------------------
def quat_to_matrix_np(q: np.ndarray) -> np.ndarray:
    """(n,4) xyzw -> (n,3,3) rotation matrices (body -> world)."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    m = np.empty((len(q), 3, 3))
    m[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    m[:, 0, 1] = 2.0 * (x * y - z * w)
    m[:, 0, 2] = 2.0 * (x * z + y * w)
    m[:, 1, 0] = 2.0 * (x * y + z * w)
    m[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    m[:, 1, 2] = 2.0 * (y * z - x * w)
    m[:, 2, 0] = 2.0 * (x * z - y * w)
    m[:, 2, 1] = 2.0 * (y * z + x * w)
    m[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return m


def _matvec(m, v):
    return np.stack([m[:, i, 0] * v[:, 0] + m[:, i, 1] * v[:, 1] + m[:, i, 2] * v[:, 2] for i in range(3)], axis=1)


def _cross(a, b):
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _sandwich(r, a):
    """R A R^T for (n,3,3) stacks, summed left to right like the kernel."""
    t = np.empty_like(a)
    out = np.empty_like(a)
    for i in range(3):
        for j in range(3):
            t[:, i, j] = r[:, i, 0] * a[:, 0, j] + r[:, i, 1] * a[:, 1, j] + r[:, i, 2] * a[:, 2, j]
    for i in range(3):
        for j in range(3):
            out[:, i, j] = t[:, i, 0] * r[:, j, 0] + t[:, i, 1] * r[:, j, 1] + t[:, i, 2] * r[:, j, 2]
    return out


def row_norms(a: np.ndarray) -> np.ndarray:
    """|a| of each row of an (n,3) array; equal to np.sqrt((a * a).sum(axis=1)) bit for bit (the
    same ((x^2 + y^2) + z^2)), 2-3x faster: a 3-long reduction axis is numpy's slow case."""
    return np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1] + a[:, 2] * a[:, 2])


def rotate_np(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Rotate (n,3) body-frame vectors by (n,4) quaternions."""
    return _matvec(quat_to_matrix_np(q), p)


def integrate_np(x, q, v, w, force, torque, inv_mass, inertia, inv_inertia, gravity, dt: float,
                 integrator: int) -> None:
    """One body step in place (see the module docstring); arrays (n, ...) float64."""
    if len(x) == 0:
        return
    g = np.asarray(gravity, np.float64)
    r = quat_to_matrix_np(q)
    iw = _sandwich(r, inertia)
    iw_inv = _sandwich(r, inv_inertia)
    a = force * inv_mass[:, None] + g
    gyro = _cross(w, _matvec(iw, w))
    alpha = _matvec(iw_inv, torque - gyro)
    v_new = v + a * dt
    w_new = w + alpha * dt
    if integrator == INTEGRATOR_SYMPLECTIC:
        x += v_new * dt
        wq = w_new
    else:
        x += v * dt
        wq = w
    qx, qy, qz, qw = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    h = 0.5 * dt
    # (w, 0) (x) q = (qw w + w x qv, -w . qv)
    dx = qw * wq[:, 0] + (wq[:, 1] * qz - wq[:, 2] * qy)
    dy = qw * wq[:, 1] + (wq[:, 2] * qx - wq[:, 0] * qz)
    dz = qw * wq[:, 2] + (wq[:, 0] * qy - wq[:, 1] * qx)
    dw = -(wq[:, 0] * qx + wq[:, 1] * qy + wq[:, 2] * qz)
    nx, ny, nz, nw = qx + h * dx, qy + h * dy, qz + h * dz, qw + h * dw
    norm = np.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
    q[:, 0], q[:, 1], q[:, 2], q[:, 3] = nx / norm, ny / norm, nz / norm, nw / norm
    v[...] = v_new
    w[...] = w_new


# -- Warp kernels -------------------------------------------------------------------------------
@wp.func
def quat_matrix_d(q: wp.quatd):
    x = q[0]
    y = q[1]
    z = q[2]
    w = q[3]
    one = wp.float64(1.0)
    two = wp.float64(2.0)
    return wp.mat33d(one - two * (y * y + z * z), two * (x * y - z * w), two * (x * z + y * w),
                     two * (x * y + z * w), one - two * (x * x + z * z), two * (y * z - x * w),
                     two * (x * z - y * w), two * (y * z + x * w), one - two * (x * x + y * y))


@wp.func
def matvec_d(m: wp.mat33d, v: wp.vec3d):
    return wp.vec3d(m[0, 0] * v[0] + m[0, 1] * v[1] + m[0, 2] * v[2],
                    m[1, 0] * v[0] + m[1, 1] * v[1] + m[1, 2] * v[2],
                    m[2, 0] * v[0] + m[2, 1] * v[1] + m[2, 2] * v[2])


@wp.func
def cross_d(a: wp.vec3d, b: wp.vec3d):
    return wp.vec3d(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@wp.func
def sandwich_d(r: wp.mat33d, a: wp.mat33d):
    t = wp.mat33d()
    for i in range(3):
        for j in range(3):
            t[i, j] = r[i, 0] * a[0, j] + r[i, 1] * a[1, j] + r[i, 2] * a[2, j]
    out = wp.mat33d()
    for i in range(3):
        for j in range(3):
            out[i, j] = t[i, 0] * r[j, 0] + t[i, 1] * r[j, 1] + t[i, 2] * r[j, 2]
    return out


@wp.kernel
def update_points(body_x: wp.array(dtype=wp.vec3d), body_q: wp.array(dtype=wp.quatd),
                  body_v: wp.array(dtype=wp.vec3d), body_w: wp.array(dtype=wp.vec3d),
                  point_body: wp.array(dtype=int), point_local: wp.array(dtype=wp.vec3d),
                  x_out: wp.array(dtype=wp.vec3), v_out: wp.array(dtype=wp.vec3),
                  w_out: wp.array(dtype=wp.vec3), lever_out: wp.array(dtype=wp.vec3d)):
    """World position [m], velocity [m/s], body angular velocity [rad/s] and lever arm from the
    COM [m] of each body point (float32 copies for the contact kernels)."""
    s = wp.tid()
    k = point_body[s]
    lever = matvec_d(quat_matrix_d(body_q[k]), point_local[s])
    lever_out[s] = lever
    xs = body_x[k] + lever
    wk = body_w[k]
    vs = body_v[k] + cross_d(wk, lever)
    x_out[s] = wp.vec3(wp.float32(xs[0]), wp.float32(xs[1]), wp.float32(xs[2]))
    v_out[s] = wp.vec3(wp.float32(vs[0]), wp.float32(vs[1]), wp.float32(vs[2]))
    w_out[s] = wp.vec3(wp.float32(wk[0]), wp.float32(wk[1]), wp.float32(wk[2]))


@wp.kernel
def reduce_wrench(sphere_start: wp.array(dtype=int), sphere_count: wp.array(dtype=int),
                  sphere_force: wp.array(dtype=wp.vec3d), sphere_torque: wp.array(dtype=wp.vec3d),
                  sphere_lever: wp.array(dtype=wp.vec3d),
                  sample_start: wp.array(dtype=int), sample_count: wp.array(dtype=int),
                  sample_force: wp.array(dtype=wp.vec3d), sample_lever: wp.array(dtype=wp.vec3d),
                  force_out: wp.array(dtype=wp.vec3d), torque_out: wp.array(dtype=wp.vec3d)):
    """Segmented reduction: one thread per body sums its contiguous spheres and samples in
    index order (float64, no atomics, so the sum is the same on every run)."""
    k = wp.tid()
    f = wp.vec3d(wp.float64(0.0))
    t = wp.vec3d(wp.float64(0.0))
    s0 = sphere_start[k]
    for s in range(s0, s0 + sphere_count[k]):
        fs = sphere_force[s]
        ts = sphere_torque[s]
        f = f + fs
        t = t + cross_d(sphere_lever[s], fs) + ts
    b0 = sample_start[k]
    for b in range(b0, b0 + sample_count[k]):
        fb = sample_force[b]
        f = f + fb
        t = t + cross_d(sample_lever[b], fb)
    force_out[k] = f
    torque_out[k] = t


@wp.kernel
def contact_modes(sphere_start: wp.array(dtype=int), sphere_count: wp.array(dtype=int),
                  spring_sum: wp.array(dtype=wp.vec3d), sphere_lever: wp.array(dtype=wp.vec3d),
                  q: wp.array(dtype=wp.quatd), inv_mass: wp.array(dtype=wp.float64),
                  inv_inertia: wp.array(dtype=wp.mat33d), acc_out: wp.array(dtype=wp.vec3d),
                  alpha_out: wp.array(dtype=wp.vec3d)):
    """Per body: its response to all its contact springs at unit overlap, a = sum(k n) / M
    [1/s^2] and alpha = I_w^-1 sum(l x k n) [1/(m s^2)] (spring_sum: per sphere sum of k n,
    :func:`..contact.spring_normal_sums`; l: sphere lever, the contact point's lever gives the same
    l x n; I_w^-1 in the world frame). Segmented like :func:`reduce_wrench`."""
    k = wp.tid()
    f = wp.vec3d(wp.float64(0.0))
    t = wp.vec3d(wp.float64(0.0))
    s0 = sphere_start[k]
    for s in range(s0, s0 + sphere_count[k]):
        fs = spring_sum[s]
        f = f + fs
        t = t + cross_d(sphere_lever[s], fs)
    iw_inv = sandwich_d(quat_matrix_d(q[k]), inv_inertia[k])
    acc_out[k] = f * inv_mass[k]
    alpha_out[k] = matvec_d(iw_inv, t)


@wp.func
def step_body(xk: wp.vec3d, qk: wp.quatd, vk: wp.vec3d, wk: wp.vec3d, fk: wp.vec3d, tk: wp.vec3d,
              inv_mass: wp.float64, inertia: wp.mat33d, inv_inertia: wp.mat33d, gravity: wp.vec3d,
              dt: wp.float64, integrator: int):
    """One body step (module docstring): (x, q, v, w, |q| before normalising) after dt."""
    r = quat_matrix_d(qk)
    iw = sandwich_d(r, inertia)
    iw_inv = sandwich_d(r, inv_inertia)
    a = fk * inv_mass + gravity
    gyro = cross_d(wk, matvec_d(iw, wk))
    alpha = matvec_d(iw_inv, tk - gyro)
    v_new = vk + a * dt
    w_new = wk + alpha * dt
    wq = w_new
    x_new = xk + v_new * dt
    if integrator != 0:
        x_new = xk + vk * dt
        wq = wk
    qx = qk[0]
    qy = qk[1]
    qz = qk[2]
    qw = qk[3]
    h = wp.float64(0.5) * dt
    dx = qw * wq[0] + (wq[1] * qz - wq[2] * qy)
    dy = qw * wq[1] + (wq[2] * qx - wq[0] * qz)
    dz = qw * wq[2] + (wq[0] * qy - wq[1] * qx)
    dw = -(wq[0] * qx + wq[1] * qy + wq[2] * qz)
    nx = qx + h * dx
    ny = qy + h * dy
    nz = qz + h * dz
    nw = qw + h * dw
    norm = wp.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
    return x_new, wp.quatd(nx / norm, ny / norm, nz / norm, nw / norm), v_new, w_new, norm


@wp.func
def body_diverged(xs: wp.vec3d, v: wp.vec3d, w: wp.vec3d, norm: wp.float64, speed_limit: wp.float64):
    check = xs[0] + xs[1] + xs[2] + v[0] + v[1] + v[2] + w[0] + w[1] + w[2] + norm
    return not wp.isfinite(check) or wp.length(v) > speed_limit


@wp.kernel
def integrate_bodies(x: wp.array(dtype=wp.vec3d), q: wp.array(dtype=wp.quatd), v: wp.array(dtype=wp.vec3d),
                     w: wp.array(dtype=wp.vec3d), force: wp.array(dtype=wp.vec3d), torque: wp.array(dtype=wp.vec3d),
                     inv_mass: wp.array(dtype=wp.float64), inertia: wp.array(dtype=wp.mat33d),
                     inv_inertia: wp.array(dtype=wp.mat33d), gravity: wp.vec3d, dt: wp.float64,
                     integrator: int, speed_limit: wp.float64, bad_count: wp.array(dtype=int)):
    """One body step (module docstring); the numpy twin is :func:`integrate_np`."""
    k = wp.tid()
    xn, qn, vn, wn, norm = step_body(x[k], q[k], v[k], w[k], force[k], torque[k], inv_mass[k], inertia[k],
                                     inv_inertia[k], gravity, dt, integrator)
    x[k] = xn
    q[k] = qn
    v[k] = vn
    w[k] = wn
    if body_diverged(xn, vn, wn, norm, speed_limit):
        wp.atomic_add(bad_count, 0, 1)


PACKED_STATE_COLUMNS = 14  # x (3), q (4), v (3), w (3), deepest body overlap [m] (1)


@wp.kernel
def pack_body_state(x: wp.array(dtype=wp.vec3d), q: wp.array(dtype=wp.quatd), v: wp.array(dtype=wp.vec3d),
                    w: wp.array(dtype=wp.vec3d), depth: wp.array(dtype=float), depth_count: int,
                    bad_count: wp.array(dtype=int), extra: wp.array(dtype=int), extra_count: int,
                    out: wp.array2d(dtype=wp.float64)):
    """Row i of ``out``: body i's x, q, v, w and (for i < depth_count) its deepest body overlap;
    the last row holds the diverged-body count, then ``extra_count`` ints of ``extra`` (the next
    window's fluid cell bounds). One host read then brings back everything the window's end needs
    (float64 holds each value exactly)."""
    i = wp.tid()
    n = x.shape[0]
    if i == n:
        out[n, 0] = wp.float64(bad_count[0])
        for j in range(extra_count):
            out[n, 1 + j] = wp.float64(extra[j])
        return
    for c in range(3):
        out[i, c] = x[i][c]
        out[i, 7 + c] = v[i][c]
        out[i, 10 + c] = w[i][c]
    for c in range(4):
        out[i, 3 + c] = q[i][c]
    if i < depth_count:
        out[i, 13] = wp.float64(depth[i])


@wp.kernel
def integrate_free_bodies(x: wp.array(dtype=wp.vec3d), q: wp.array(dtype=wp.quatd), v: wp.array(dtype=wp.vec3d),
                          w: wp.array(dtype=wp.vec3d), first: int, inv_mass: wp.array(dtype=wp.float64),
                          inertia: wp.array(dtype=wp.mat33d), inv_inertia: wp.array(dtype=wp.mat33d),
                          gravity: wp.vec3d, dt: wp.float64, substeps: int, integrator: int,
                          speed_limit: wp.float64, bad_count: wp.array(dtype=int)):
    """``substeps`` force-free steps of the bodies from index ``first`` on, in one launch: the same
    arithmetic as :func:`integrate_bodies` with zero force and torque (free flight)."""
    k = first + wp.tid()
    xk = x[k]
    qk = q[k]
    vk = v[k]
    wk = w[k]
    zero = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
    norm = wp.float64(1.0)
    for _s in range(substeps):
        xk, qk, vk, wk, norm = step_body(xk, qk, vk, wk, zero, zero, inv_mass[k], inertia[k], inv_inertia[k],
                                         gravity, dt, integrator)
    x[k] = xk
    q[k] = qk
    v[k] = vk
    w[k] = wk
    if body_diverged(xk, vk, wk, norm, speed_limit):
        wp.atomic_add(bad_count, 0, 1)


@wp.kernel
def cap_separating_bodies(v: wp.array(dtype=wp.vec3d), w: wp.array(dtype=wp.vec3d),
                          v_start: wp.array(dtype=wp.vec3d), w_start: wp.array(dtype=wp.vec3d),
                          separating: wp.array(dtype=int), spin_cap: wp.array(dtype=wp.float64),
                          speed_cap: wp.float64, gravity: wp.vec3d, dt: wp.float64):
    """After a step, bound a "separating" body's speed [m/s] by max(speed_cap, its free-flight
    speed) and its angular speed [rad/s] by max(spin_cap, its start value): pushes out of a spawn
    overlap never leave a body faster than the cap (the overlap energy stays in the springs)."""
    k = wp.tid()
    if separating[k] == 0:
        return
    limit = wp.max(speed_cap, wp.length(v_start[k] + gravity * dt))
    speed = wp.length(v[k])
    if speed > limit:  # scaled a rounding below the limit, so that |v| never reads above it
        v[k] = v[k] * (limit / speed * (wp.float64(1.0) - wp.float64(1.0e-12)))
    spin_limit = wp.max(spin_cap[k], wp.length(w_start[k]))
    spin = wp.length(w[k])
    if spin > spin_limit:
        w[k] = w[k] * (spin_limit / spin * (wp.float64(1.0) - wp.float64(1.0e-12)))
