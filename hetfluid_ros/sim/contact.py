"""DEM narrow phase: sphere-sphere contact forces of active body spheres (paper §5.3-5.4).

Normal force: linear spring-dashpot on the overlap delta = r_i + r_j - |x_i - x_j| > 0,
``F_n = k delta - c v_n`` with ``c = 2 zeta sqrt(k m_eff)`` and
``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` (restitution e of the pair: the smaller of the two).
The force is not clamped at zero, so a free contact has exactly the analytic restitution and
duration ``t_c = pi / omega_d`` (separation at zero overlap). The push is capped so that it
cannot raise the pair's normal separation speed above ``max_separation_speed`` within one
substep (``F_n <= m_eff (v_max - v_n) / dt``): bodies spawned deep inside each other come apart
at about that speed (a few times it for a body with many sphere pairs) instead of exploding;
impacts and rebounds slower than v_max are unaffected (the cap is ~6 k delta_max there).

Tangential force: viscously regularised Coulomb friction, ``F_t = -min(mu F_n+, c_t |v_t|) t``
with ``c_t = 2 sqrt(k m_eff)`` (critical damping of the pair) and t the slip direction at the
contact point; no tangential spring, so a body on a slope creeps slowly instead of sticking.

m_eff uses the masses of the two spheres (body mass / sphere count; a static partner is
infinitely heavy). Every pair force is computed from both sides with the same function and
arguments in mirrored order, so the two results are exact negatives (no float atomics).
Kinds of partner: other bodies' spheres (dynamic hash, cell = sphere diameter), static samples
and static bodies' spheres (static hash, built once), fluid particles ('dem' coupling only).
"""

from __future__ import annotations

import warp as wp


@wp.func
def to_d(v: wp.vec3):
    return wp.vec3d(wp.float64(v[0]), wp.float64(v[1]), wp.float64(v[2]))


@wp.func
def contact_torque(d: wp.vec3, dist: float, ri: float, rj: float, f: wp.vec3):
    """Torque (float64) about sphere i's centre of force f acting at the middle of the overlap; d = x_i - x_j."""
    lever = (-(ri - 0.5 * ((ri + rj) - dist)) / dist) * d
    return to_d(wp.cross(lever, f))


@wp.func
def restitution_zeta(e: float):
    """Damping ratio of a linear spring-dashpot with restitution e in (0, 1]."""
    le = wp.log(e)
    return -le / wp.sqrt(3.14159265358979 * 3.14159265358979 + le * le)


@wp.func
def dem_pair_force(d: wp.vec3, dist: float, ri: float, rj: float, vi: wp.vec3, wi: wp.vec3,
                   vj: wp.vec3, wj: wp.vec3, m_eff: float, k: float, e: float, mu: float,
                   max_sep: float, inv_dt: float):
    """Force on sphere i [N] from sphere j; d = x_i - x_j, v/w centre and body angular velocities.

    Returns vec3 zero when the spheres do not overlap.
    """
    delta = (ri + rj) - dist
    if delta <= 0.0 or dist <= 0.0:
        return wp.vec3(0.0)
    n = d / dist
    ai = ri - 0.5 * delta  # centre -> contact point distances
    aj = rj - 0.5 * delta
    vci = vi + wp.cross(wi, (-ai) * n)
    vcj = vj + wp.cross(wj, aj * n)
    v_rel = vci - vcj
    vn = wp.dot(v_rel, n)
    root = wp.sqrt(k * m_eff)
    c = 2.0 * restitution_zeta(e) * root
    fn = k * delta - c * vn
    if fn > 0.0:
        fn = wp.min(fn, wp.max(m_eff * (max_sep - vn) * inv_dt, 0.0))
    f = fn * n
    vt = v_rel - vn * n
    vt_len = wp.length(vt)
    if mu > 0.0 and vt_len > 0.0:
        ft = wp.min(mu * wp.max(fn, 0.0), 2.0 * root * vt_len)
        f = f - (ft / vt_len) * vt
    return f


@wp.kernel
def compute_sphere_contacts(
        rigid_grid: wp.uint64, sx: wp.array(dtype=wp.vec3), sv: wp.array(dtype=wp.vec3),
        sphere_body: wp.array(dtype=int), sphere_w: wp.array(dtype=wp.vec3), body_radius: wp.array(dtype=float),
        body_sphere_mass: wp.array(dtype=float), body_restitution: wp.array(dtype=float),
        body_friction: wp.array(dtype=float), rigid_reach: float, k: float, max_sep: float, inv_dt: float,
        static_grid: wp.uint64, static_x: wp.array(dtype=wp.vec3), static_r: wp.array(dtype=float),
        has_static: int, static_reach: float,
        fluid_grid: wp.uint64, fluid_x: wp.array(dtype=wp.vec3), fluid_v: wp.array(dtype=wp.vec3),
        has_fluid: int, fluid_radius: float, fluid_mass: float, fluid_omega2: float,
        force_out: wp.array(dtype=wp.vec3d), torque_out: wp.array(dtype=wp.vec3d)):
    """Contact force [N] and torque about the sphere centre [N m] on each active sphere.

    Pair forces are float32 and exact negatives of their mirror; they are summed in float64 so
    that the per-body totals cancel to float64 rounding (momentum conservation)."""
    s = wp.tid()
    b = sphere_body[s]
    xi = sx[s]
    vi = sv[s]
    wi = sphere_w[s]
    ri = body_radius[b]
    mi = body_sphere_mass[b]
    ei = body_restitution[b]
    mui = body_friction[b]
    f = wp.vec3d(wp.float64(0.0))
    t = wp.vec3d(wp.float64(0.0))
    zero = wp.vec3(0.0)
    q = wp.hash_grid_query(rigid_grid, xi, ri + rigid_reach)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        bj = sphere_body[j]
        if bj != b:
            d = xi - sx[j]
            dist = wp.length(d)
            rj = body_radius[bj]
            if dist < ri + rj and dist > 0.0:
                mj = body_sphere_mass[bj]
                fij = dem_pair_force(d, dist, ri, rj, vi, wi, sv[j], sphere_w[j], mi * mj / (mi + mj), k,
                                     wp.min(ei, body_restitution[bj]), wp.min(mui, body_friction[bj]), max_sep, inv_dt)
                f += to_d(fij)
                t += contact_torque(d, dist, ri, rj, fij)
    if has_static:
        qs = wp.hash_grid_query(static_grid, xi, ri + static_reach)
        while wp.hash_grid_query_next(qs, j):
            d = xi - static_x[j]
            dist = wp.length(d)
            rj = static_r[j]
            if dist < ri + rj and dist > 0.0:
                fij = dem_pair_force(d, dist, ri, rj, vi, wi, zero, zero, mi, k, ei, mui, max_sep, inv_dt)
                f += to_d(fij)
                t += contact_torque(d, dist, ri, rj, fij)
    if has_fluid:
        qf = wp.hash_grid_query(fluid_grid, xi, ri + fluid_radius)
        while wp.hash_grid_query_next(qf, j):
            d = xi - fluid_x[j]
            dist = wp.length(d)
            if dist < ri + fluid_radius and dist > 0.0:
                m_eff = mi * fluid_mass / (mi + fluid_mass)
                fij = dem_pair_force(d, dist, ri, fluid_radius, vi, wi, fluid_v[j], zero, m_eff,
                                     m_eff * fluid_omega2, ei, 0.0, max_sep, inv_dt)
                f += to_d(fij)
                t += contact_torque(d, dist, ri, fluid_radius, fij)
    force_out[s] = f
    torque_out[s] = t
