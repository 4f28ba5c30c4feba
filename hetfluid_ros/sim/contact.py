"""DEM narrow phase: sphere-sphere contact forces of active body spheres (paper §5.3-5.4).

Normal force: linear spring-dashpot on the overlap delta = r_i + r_j - |x_i - x_j| > 0,
``F_n = k delta - c v_n`` with ``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` (restitution e of the pair:
the smaller of the two) and the dashpot sized for the share of the bodies' mass the contact
carries (:func:`damping_mass`, from the per-body sums of :func:`spring_normal_sums`), so that a
body of many spheres rebounds with e; the force is divided by ``1 + zeta omega dt``
(trapezoidal dashpot, :func:`dem_pair_force_sticky`). It is not clamped at zero, so a free
contact has the analytic restitution and duration ``t_c = pi / omega_d`` (separation at zero
overlap). k is per body (the solver raises it for fast bodies so that a face impact stops within
a fraction of a sphere radius, see :mod:`.rigid.solver`); a pair uses the larger of its two
bodies' k, or more when the contact began fast on a single sphere, and keeps the k it began with
(:func:`pair_stiffness`). Neither changes e (c grows with sqrt(k)).

Separation cap: a pair of bodies that was spawned overlapping (either body flagged
"separating") is pushed apart no faster than ``max_separation_speed``: the push is limited to
``m_cap (v_max - v_n) / dt`` with ``m_cap = P_i P_j / (P_i + P_j) / max(n_i, n_j)`` (P: the least
effective mass of any point of the body, 1 / (1/M + R^2 / I_min); n: overlapping sphere pairs of
each body), so the pairs of one body together can at most bring the normal separation speed of
any of its points up to v_max, never past it, even through the spin they cause; such a pair
never pulls, and its friction is bounded the same way (``m_cap |v_t| / dt``): deep overlaps
make tens of pairs per sphere, whose summed explicit damping would otherwise overshoot and feed
energy in; capped pairs push along the bodies' centre line (:func:`centre_line`). Other contacts
(impacts, rebounds, resting) are not capped. Fluid particles in 'dem' coupling use the cap with
the pair's own reduced mass.

Tangential force (Cundall-Strack): a tangential spring ``k_t = TANGENT_STIFFNESS k`` on the
stretch xi accumulated from the slip velocity over the contact's life (kept per sphere in
``FRICTION_SLOTS`` history slots, keyed by the partner; turned into the current contact plane
each substep) plus the viscous term ``c_t = 2 sqrt(k m_eff)``, limited to ``mu F_n+`` (on slip the
stretch is cut back to the limit). So a body on a slope below the friction angle, or a box
leaning in a pile, sticks instead of creeping. Without a free slot (or for capped spawn pairs)
friction is viscous only, ``F_t = -min(mu F_n+, c_t |v_t|) t``. Both spheres of a pair keep
mirrored stretches (same update with negated inputs), so the pair forces stay exact opposites.

m_eff (tangential viscous term, capped and fluid pairs) uses the masses of the two spheres (body
mass / sphere count; a static partner is infinitely heavy). Every pair force is computed from
both sides with the same function and arguments in mirrored order, so the two results are exact
negatives (no float atomics). Kinds of partner: other bodies' spheres (dynamic hash, cell =
sphere diameter), static solids (planes, tanks, boxes as oriented boxes, exact:
:func:`solid_partner`), static contact points (mesh samples and static bodies' spheres; static
hash, built once), fluid particles ('dem' coupling only).
"""

from __future__ import annotations

import warp as wp

TANGENT_STIFFNESS = 2.0 / 7.0  # k_t / k_n: tangential and normal contact oscillations of a sphere alike
FRICTION_SLOTS = 8  # contact histories per sphere (a lattice sphere has <= 4 floor partners)
PAIR_STIFFNESS_LIMIT = 16.0  # a contact may stiffen to this times its bodies' k (>= 5 substeps per contact)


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
def contact_velocity(n: wp.vec3, delta: float, ri: float, rj: float, vi: wp.vec3, wi: wp.vec3, vj: wp.vec3,
                     wj: wp.vec3):
    """Velocity [m/s] of sphere i's surface relative to sphere j's at the middle of their overlap."""
    vci = vi + wp.cross(wi, (-(ri - 0.5 * delta)) * n)
    vcj = vj + wp.cross(wj, (rj - 0.5 * delta) * n)
    return vci - vcj


@wp.func
def dem_pair_force(d: wp.vec3, dist: float, ri: float, rj: float, vi: wp.vec3, wi: wp.vec3,
                   vj: wp.vec3, wj: wp.vec3, m_eff: float, k: float, e: float, mu: float,
                   cap_mass: float, max_sep: float, inv_dt: float):
    """Force on sphere i [N] from sphere j, viscous friction only (no history).

    d = x_i - x_j, v/w centre and body angular velocities. cap_mass [kg] > 0 caps the push at
    ``cap_mass (max_sep - v_n) inv_dt`` (module docstring); 0 leaves it uncapped. Returns vec3
    zero when the spheres do not overlap.
    """
    f, xi = dem_pair_force_sticky(d, dist, ri, rj, vi, wi, vj, wj, m_eff, m_eff, k, e, mu, cap_mass, max_sep,
                                  inv_dt, wp.vec3(0.0), 0, 0)
    return f


@wp.func
def dem_pair_force_sticky(d: wp.vec3, dist: float, ri: float, rj: float, vi: wp.vec3, wi: wp.vec3,
                          vj: wp.vec3, wj: wp.vec3, m_eff: float, m_damp: float, k: float, e: float, mu: float,
                          cap_mass: float, max_sep: float, inv_dt: float, xi_old: wp.vec3, sticky: int,
                          trapezoid: int):
    """(force on sphere i [N], new tangential spring stretch [m]) of one pair (see dem_pair_force).

    m_damp [kg]: the mass the normal dashpot is sized for, ``c = 2 zeta sqrt(k m_damp)`` (the
    share of the bodies' effective mass this contact carries, :func:`damping_mass`); m_eff
    [kg]: the sphere pair's reduced mass, for the tangential viscous term. trapezoid = 1: the
    normal force is divided by ``1 + zeta omega dt`` (omega = sqrt(k / m_damp)), which turns the
    explicit dashpot of the symplectic Euler step into a trapezoidal one: e and t_c then hold to
    0.2 % at 12 substeps per contact (explicit: e 5.6 % low), as a face impact of a stiffened
    contact may get.

    sticky = 1: friction is a tangential spring (k_t = TANGENT_STIFFNESS k, stretch xi_old of the
    last substep turned into the contact plane, plus v_t dt) with the viscous term, limited to
    mu F_n (Cundall-Strack; on slip the stretch is cut back to the limit). sticky = 0: viscous
    Coulomb friction ``min(mu F_n, c_t |v_t|)`` (for pairs without history, and capped pairs).
    """
    delta = (ri + rj) - dist
    if delta <= 0.0 or dist <= 0.0:
        return wp.vec3(0.0), wp.vec3(0.0)
    n = d / dist
    v_rel = contact_velocity(n, delta, ri, rj, vi, wi, vj, wj)
    vn = wp.dot(v_rel, n)
    root = wp.sqrt(k * m_eff)
    zeta = restitution_zeta(e)
    c = 2.0 * zeta * wp.sqrt(k * m_damp)
    fn = k * delta - c * vn
    if trapezoid != 0:
        fn = fn / (1.0 + zeta * wp.sqrt(k / m_damp) / inv_dt)
    if cap_mass > 0.0:
        fn = wp.clamp(fn, 0.0, wp.max(cap_mass * (max_sep - vn) * inv_dt, 0.0))
    f = fn * n
    vt = v_rel - vn * n
    limit = mu * wp.max(fn, 0.0)
    xi = wp.vec3(0.0)
    if sticky != 0 and limit > 0.0:
        xi = (xi_old - wp.dot(xi_old, n) * n) + vt / inv_dt
        kt = TANGENT_STIFFNESS * k
        ft = -kt * xi - (2.0 * root) * vt
        ft_len = wp.length(ft)
        if ft_len > limit:
            ft = ft * (limit / ft_len)
            xi = -(ft + (2.0 * root) * vt) / kt  # slipping: the stretch that gives the limit next substep
        f = f + ft
    else:
        vt_len = wp.length(vt)
        if limit > 0.0 and vt_len > 0.0:
            ft_mag = wp.min(limit, 2.0 * root * vt_len)
            if cap_mass > 0.0:  # many deep pairs: their summed drag must not reverse the slip in one step
                ft_mag = wp.min(ft_mag, cap_mass * vt_len * inv_dt)
            f = f - (ft_mag / vt_len) * vt
    return f, xi


@wp.func
def centre_line(d: wp.vec3, dist: float, lever_i: wp.vec3d, lever_j: wp.vec3d):
    """d (= x_i - x_j, length dist) turned onto the line from body j's COM to body i's (levers: sphere
    minus COM [m]); d itself if the COMs coincide. Two sphere lattices spawned into each other
    interlock: their pair normals point every way and the capped pushes cancel (2 of 10 boxes spawned
    within 5 cm stayed 0.53 r deep, moving as one); along the centre line every pair pushes the
    same way, and the cap still bounds the push."""
    c = d - wp.vec3(wp.float32(lever_i[0] - lever_j[0]), wp.float32(lever_i[1] - lever_j[1]),
                    wp.float32(lever_i[2] - lever_j[2]))
    length = wp.length(c)
    if length <= 1e-6 * dist:
        return d
    return (dist / length) * c


@wp.func
def find_slot(keys: wp.array(dtype=int), stamps: wp.array(dtype=int), base: int, key: int, step: int):
    """(slot holding ``key`` from the previous substep or -1, a free slot or -1) among FRICTION_SLOTS
    slots from ``base``. Free: not written in this or the previous substep."""
    found = int(-1)
    free = int(-1)
    for m in range(FRICTION_SLOTS):
        stamp = stamps[base + m]
        if stamp == step - 1 and keys[base + m] == key:
            found = base + m
        if stamp < step - 1 and free < 0:
            free = base + m
    return found, free


SOLID_KEY = -(1 << 30)  # friction-history key of static solid s: SOLID_KEY - s (static points: -1 - j)


@wp.func
def contact_radius(ri: float, rj: float):
    """Radius [m] an overlap is measured against: the smaller sphere's, or ri against a solid's
    face (:func:`solid_partner`, rj = 0) or inside it (rj > ri)."""
    if rj <= 0.0 or rj > ri:
        return ri
    return rj


@wp.func
def solid_partner(x: wp.vec3, r: float, center: wp.vec3, axes: wp.mat33, half: wp.vec3):
    """(d, dist, rj): a virtual partner sphere that gives sphere (x, r) the exact overlap and
    normal of a static oriented box (centre [m], axes: rows = its local x, y, z; half extents
    [m]), for the pair functions: d = x - partner, overlap (r + rj) - dist.

    Outside the box: the partner is the closest surface point (rj = 0), normal from it to x, so
    faces are flat and edges rounded; a sphere slides along a face as along a true plane (a lattice
    of samples has hollows 0.3 dx deep between its spheres, which lock a resting box in place at
    any slope below 45 deg). Inside: the nearest face's outward normal, overlap r + its depth."""
    local = axes * (x - center)
    clamped = wp.vec3(wp.clamp(local[0], -half[0], half[0]), wp.clamp(local[1], -half[1], half[1]),
                      wp.clamp(local[2], -half[2], half[2]))
    diff = local - clamped
    out = wp.length(diff)
    if out > 0.0:
        return wp.transpose(axes) * diff, out, 0.0
    axis = int(0)
    depth = half[0] - wp.abs(local[0])
    for m in range(1, 3):
        dm = half[m] - wp.abs(local[m])
        if dm < depth:
            depth = dm
            axis = m
    side = float(1.0)
    if local[axis] < 0.0:
        side = -1.0
    n = side * wp.vec3(axes[axis, 0], axes[axis, 1], axes[axis, 2])
    return r * n, r, r + depth


@wp.func
def pair_stiffness(d: wp.vec3, dist: float, ri: float, rj: float, vi: wp.vec3, wi: wp.vec3, vj: wp.vec3,
                   wj: wp.vec3, k: float, body_mass: float, impact_overlap: float, keys: wp.array(dtype=int),
                   stamps: wp.array(dtype=int), touch_k: wp.array(dtype=float), base: int, key: int, step: int):
    """(spring k of the pair [N/m], its history slot among sphere i's or -1, 1 if that slot held
    it in the previous substep) -- read only, so the damping pre-pass and the force kernel agree.

    A contact keeps the k it began with for its whole life (a k that changed while the springs
    are compressed would add or remove 1/2 dk delta^2 of energy: a corner hit, whose body spins
    up and so gets a stiffer k mid-contact, rebounded with more energy than it came in with).
    At first touch it takes ``body_mass (v_approach / (impact_overlap r))^2`` (one sphere
    stopping the whole body, or the pair's reduced body mass: an edge or corner hit) between k
    (the bodies' own, sized for a face hit) and ``PAIR_STIFFNESS_LIMIT`` k (at most 4x the
    contact frequency the substep was chosen for). Without a free slot: k."""
    found, free = find_slot(keys, stamps, base, key, step)
    if found >= 0:
        return touch_k[found], found, 1
    if free < 0:
        return k, -1, 0
    n = d / dist
    approach = wp.max(-wp.dot(contact_velocity(n, (ri + rj) - dist, ri, rj, vi, wi, vj, wj), n), 0.0)
    stop = approach / (impact_overlap * contact_radius(ri, rj))
    return wp.max(k, wp.min(body_mass * stop * stop, PAIR_STIFFNESS_LIMIT * k)), free, 0


@wp.func
def body_response(n: wp.vec3, lever: wp.vec3d, acc: wp.vec3d, alpha: wp.vec3d):
    """n . (acc + alpha x lever) [1/s^2]: how fast a body's springs together close one of its
    contacts per unit overlap, at the sphere of ``lever`` (from the COM [m]); n points into the
    body. (acc, alpha): the body's response to all its springs, :func:`..rigid.bodies.contact_modes`."""
    l = wp.vec3(wp.float32(lever[0]), wp.float32(lever[1]), wp.float32(lever[2]))
    a = wp.vec3(wp.float32(acc[0]), wp.float32(acc[1]), wp.float32(acc[2]))
    al = wp.vec3(wp.float32(alpha[0]), wp.float32(alpha[1]), wp.float32(alpha[2]))
    return wp.dot(n, a + wp.cross(al, l))


@wp.func
def damping_mass(k: float, mode: float, inv_mass: float):
    """Mass [kg] a contact's dashpot is sized for, so that the BODY rebounds with the pair's e.

    Springs acting on a body together make one mode: the body's response to all of them, seen
    at this contact, ``mode = n . (a + alpha x l)`` with (a, alpha) = M^-1 sum_j k_j (n_j, l_j x
    n_j) (both bodies summed, :func:`body_response`). A dashpot ``c = 2 zeta k / sqrt(mode)``
    gives that mode the damping ratio zeta of e: a flat face of N contacts on a body of mass M
    gets c = 2 zeta sqrt(k M / N), a corner hitting off the centre of mass c = 2 zeta sqrt(k
    m_point) (m_point = 1 / (1/M + (l x n) I^-1 (l x n))). The sphere-pair mass (M / sphere
    count) under-damped every body of many spheres (a 125-sphere box rebounded at e = 0.65 for
    0.5, on a corner 0.92). ``inv_mass`` (1/M of both bodies) bounds the mode from below: springs
    that push against each other (a body squeezed) make no mode, and a dashpot never acts on
    more than the bodies' mass."""
    w2 = wp.max(mode, k * inv_mass)
    return k / wp.max(w2, 1e-30)


@wp.func
def sticky_pair(d: wp.vec3, dist: float, ri: float, rj: float, vi: wp.vec3, wi: wp.vec3, vj: wp.vec3,
                wj: wp.vec3, m_eff: float, k: float, e: float, mu: float, max_sep: float, inv_dt: float,
                body_mass: float, impact_overlap: float, mode: float, inv_mass: float,
                keys: wp.array(dtype=int), stamps: wp.array(dtype=int), stretch: wp.array(dtype=wp.vec3),
                touch_k: wp.array(dtype=float), base: int, key: int, step: int):
    """Uncapped pair force [N] on sphere i with its contact history kept in sphere i's slots
    (``key`` names the partner): the tangential spring, and the contact's own k
    (:func:`pair_stiffness`); mode [1/s^2] and inv_mass [1/kg] of both bodies together
    size its dashpot (:func:`damping_mass`). Without a free slot the friction is viscous."""
    k_pair, slot, held = pair_stiffness(d, dist, ri, rj, vi, wi, vj, wj, k, body_mass, impact_overlap, keys, stamps,
                                        touch_k, base, key, step)
    xi_old = wp.vec3(0.0)
    if held != 0:
        xi_old = stretch[slot]
    sticky = int(0)
    if slot >= 0:
        sticky = 1
    m_damp = damping_mass(k_pair, mode, inv_mass)
    f, xi = dem_pair_force_sticky(d, dist, ri, rj, vi, wi, vj, wj, m_eff, m_damp, k_pair, e, mu, 0.0, max_sep,
                                  inv_dt, xi_old, sticky, 1)
    if slot >= 0:
        keys[slot] = key
        stamps[slot] = step
        stretch[slot] = xi
        touch_k[slot] = k_pair
    return f


@wp.func
def add_fluid_contacts(f: wp.vec3d, t: wp.vec3d, xi: wp.vec3, vi: wp.vec3, wi: wp.vec3, ri: float, mi: float,
                       ei: float, fluid_grid: wp.uint64, fluid_x: wp.array(dtype=wp.vec3),
                       fluid_v: wp.array(dtype=wp.vec3), fluid_radius: float, fluid_mass: float,
                       fluid_omega2: float, max_sep: float, inv_dt: float):
    """'dem' coupling: force [N] and torque about the sphere centre [N m] of the fluid particles
    touching sphere (xi, ri), added pair by pair to (f, t)."""
    zero = wp.vec3(0.0)
    qf = wp.hash_grid_query(fluid_grid, xi, ri + fluid_radius)
    j = int(0)
    while wp.hash_grid_query_next(qf, j):
        d = xi - fluid_x[j]
        dist = wp.length(d)
        if dist < ri + fluid_radius and dist > 0.0:
            m_eff = mi * fluid_mass / (mi + fluid_mass)
            fij = dem_pair_force(d, dist, ri, fluid_radius, vi, wi, fluid_v[j], zero, m_eff,
                                 m_eff * fluid_omega2, ei, 0.0, m_eff, max_sep, inv_dt)
            f += to_d(fij)
            t += contact_torque(d, dist, ri, fluid_radius, fij)
    return f, t


@wp.kernel
def spring_normal_sums(
        rigid_grid: wp.uint64, sx: wp.array(dtype=wp.vec3), sv: wp.array(dtype=wp.vec3),
        sphere_body: wp.array(dtype=int), sphere_w: wp.array(dtype=wp.vec3), body_radius: wp.array(dtype=float),
        body_stiffness: wp.array(dtype=float), body_mass: wp.array(dtype=float),
        body_separating: wp.array(dtype=int), rigid_reach: float,
        static_grid: wp.uint64, static_x: wp.array(dtype=wp.vec3), static_r: wp.array(dtype=float),
        has_static: int, static_reach: float, solid_center: wp.array(dtype=wp.vec3),
        solid_axes: wp.array(dtype=wp.mat33), solid_half: wp.array(dtype=wp.vec3),
        sphere_global: wp.array(dtype=int), slot_key: wp.array(dtype=int),
        slot_stamp: wp.array(dtype=int), slot_touch_k: wp.array(dtype=float), impact_overlap: float,
        contact_step: wp.array(dtype=int), sum_out: wp.array(dtype=wp.vec3d)):
    """Per active sphere: sum of k n [N/m] over the uncapped contacts :func:`compute_sphere_contacts`
    is about to evaluate (same k, :func:`pair_stiffness`; n points into this sphere). Reduced
    per body into the response that sizes the dashpots (:func:`damping_mass`)."""
    s = wp.tid()
    step = contact_step[0]
    b = sphere_body[s]
    xi = sx[s]
    vi = sv[s]
    wi = sphere_w[s]
    ri = body_radius[b]
    ki = body_stiffness[b]
    base = sphere_global[s] * FRICTION_SLOTS
    total = wp.vec3d(wp.float64(0.0))
    zero = wp.vec3(0.0)
    q = wp.hash_grid_query(rigid_grid, xi, ri + rigid_reach)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        bj = sphere_body[j]
        if bj != b and body_separating[b] == 0 and body_separating[bj] == 0:
            d = xi - sx[j]
            dist = wp.length(d)
            rj = body_radius[bj]
            if dist < ri + rj and dist > 0.0:
                big_i = body_mass[b]
                big_j = body_mass[bj]
                kp, slot, held = pair_stiffness(d, dist, ri, rj, vi, wi, sv[j], sphere_w[j],
                                                wp.max(ki, body_stiffness[bj]), big_i * big_j / (big_i + big_j),
                                                impact_overlap, slot_key, slot_stamp, slot_touch_k, base,
                                                sphere_global[j], step)
                total += to_d((kp / dist) * d)
    if has_static:
        qs = wp.hash_grid_query(static_grid, xi, ri + static_reach)
        while wp.hash_grid_query_next(qs, j):
            d = xi - static_x[j]
            dist = wp.length(d)
            if dist < ri + static_r[j] and dist > 0.0:
                kp, slot, held = pair_stiffness(d, dist, ri, static_r[j], vi, wi, zero, zero, ki, body_mass[b],
                                                impact_overlap, slot_key, slot_stamp, slot_touch_k, base, -1 - j,
                                                step)
                total += to_d((kp / dist) * d)
    for c in range(solid_center.shape[0]):
        d, dist, rj = solid_partner(xi, ri, solid_center[c], solid_axes[c], solid_half[c])
        if dist < ri + rj and dist > 0.0:
            kp, slot, held = pair_stiffness(d, dist, ri, rj, vi, wi, zero, zero, ki, body_mass[b], impact_overlap,
                                            slot_key, slot_stamp, slot_touch_k, base, SOLID_KEY - c, step)
            total += to_d((kp / dist) * d)
    sum_out[s] = total


@wp.kernel
def count_body_overlaps(rigid_grid: wp.uint64, sx: wp.array(dtype=wp.vec3), sphere_body: wp.array(dtype=int),
                        body_radius: wp.array(dtype=float), rigid_reach: float,
                        count_out: wp.array(dtype=int), depth_out: wp.array(dtype=float)):
    """Per active sphere: how many spheres of other bodies it overlaps, and the deepest overlap [m]."""
    s = wp.tid()
    b = sphere_body[s]
    xi = sx[s]
    ri = body_radius[b]
    count = int(0)
    depth = float(0.0)
    q = wp.hash_grid_query(rigid_grid, xi, ri + rigid_reach)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        bj = sphere_body[j]
        if bj != b:
            delta = ri + body_radius[bj] - wp.length(xi - sx[j])
            if delta > 0.0:
                count += 1
                depth = wp.max(depth, delta)
    count_out[s] = count
    depth_out[s] = depth


@wp.kernel
def reduce_body_overlaps(sphere_start: wp.array(dtype=int), sphere_count: wp.array(dtype=int),
                         sphere_pairs: wp.array(dtype=int), sphere_depth: wp.array(dtype=float),
                         pairs_out: wp.array(dtype=int), depth_out: wp.array(dtype=float)):
    """Per active body: its overlapping sphere pairs with other bodies and the deepest overlap [m]."""
    k = wp.tid()
    n = int(0)
    depth = float(0.0)
    s0 = sphere_start[k]
    for s in range(s0, s0 + sphere_count[k]):
        n += sphere_pairs[s]
        depth = wp.max(depth, sphere_depth[s])
    pairs_out[k] = n
    depth_out[k] = depth


@wp.kernel
def static_overlap_depth(static_grid: wp.uint64, static_x: wp.array(dtype=wp.vec3),
                         static_r: wp.array(dtype=float), static_reach: float, solid_center: wp.array(dtype=wp.vec3),
                         solid_axes: wp.array(dtype=wp.mat33), solid_half: wp.array(dtype=wp.vec3),
                         points: wp.array(dtype=wp.vec3), radius: float, depth_out: wp.array(dtype=float)):
    """Deepest overlap [m] of each sphere (centre ``points``, ``radius``) with static geometry: a
    static contact point, or a solid (r + its depth when the centre is inside, :func:`solid_partner`)."""
    s = wp.tid()
    xi = points[s]
    depth = float(0.0)
    q = wp.hash_grid_query(static_grid, xi, radius + static_reach)
    j = int(0)
    while wp.hash_grid_query_next(q, j):
        depth = wp.max(depth, radius + static_r[j] - wp.length(xi - static_x[j]))
    for c in range(solid_center.shape[0]):
        d, dist, rj = solid_partner(xi, radius, solid_center[c], solid_axes[c], solid_half[c])
        depth = wp.max(depth, radius + rj - dist)
    depth_out[s] = depth


@wp.kernel
def compute_sphere_contacts(
        rigid_grid: wp.uint64, sx: wp.array(dtype=wp.vec3), sv: wp.array(dtype=wp.vec3),
        sphere_body: wp.array(dtype=int), sphere_w: wp.array(dtype=wp.vec3), body_radius: wp.array(dtype=float),
        body_sphere_mass: wp.array(dtype=float), body_restitution: wp.array(dtype=float),
        body_friction: wp.array(dtype=float), body_stiffness: wp.array(dtype=float),
        body_mass: wp.array(dtype=float), body_point_mass: wp.array(dtype=float),
        body_separating: wp.array(dtype=int),
        body_overlap_pairs: wp.array(dtype=int), body_inv_mass: wp.array(dtype=wp.float64),
        body_acc: wp.array(dtype=wp.vec3d), body_alpha: wp.array(dtype=wp.vec3d),
        sphere_lever: wp.array(dtype=wp.vec3d),
        rigid_reach: float, max_sep: float, inv_dt: float,
        static_grid: wp.uint64, static_x: wp.array(dtype=wp.vec3), static_r: wp.array(dtype=float),
        has_static: int, static_reach: float, solid_center: wp.array(dtype=wp.vec3),
        solid_axes: wp.array(dtype=wp.mat33), solid_half: wp.array(dtype=wp.vec3),
        fluid_grid: wp.uint64, fluid_x: wp.array(dtype=wp.vec3), fluid_v: wp.array(dtype=wp.vec3),
        has_fluid: int, fluid_radius: float, fluid_mass: float, fluid_omega2: float,
        sphere_global: wp.array(dtype=int), slot_key: wp.array(dtype=int), slot_stamp: wp.array(dtype=int),
        slot_stretch: wp.array(dtype=wp.vec3), slot_touch_k: wp.array(dtype=float), impact_overlap: float,
        contact_step: wp.array(dtype=int), fluid_force_out: wp.array(dtype=wp.vec3d),
        fluid_torque_out: wp.array(dtype=wp.vec3d), force_out: wp.array(dtype=wp.vec3d),
        torque_out: wp.array(dtype=wp.vec3d)):
    """Contact force [N] and torque about the sphere centre [N m] on each active sphere; with
    ``has_fluid`` ('dem' coupling) also the fluid particles' part of them (fluid_*_out).

    body_stiffness: k per body [N/m]; body_mass, body_point_mass [kg] (module docstring);
    body_separating: 1 for a body spawned overlapping another (its body-body pairs get the
    separation cap); body_overlap_pairs: n per body (read only for capped pairs).
    body_acc, body_alpha [1/s^2, 1/(m s^2)], body_inv_mass [1/kg], sphere_lever (sphere centre minus
    COM [m]): each body's response to its
    springs (:func:`spring_normal_sums`, :func:`..rigid.bodies.contact_modes`), which sizes the
    dashpots (:func:`damping_mass`).
    sphere_global: each sphere's index among all dynamic spheres, which keys its FRICTION_SLOTS
    contact history slots (slot_key: partner, global sphere index or -1 - static index;
    slot_stamp: contact substep (``contact_step[0]``, a device counter so that captured substeps
    replay correctly) of the last write; slot_stretch: tangential spring [m];
    slot_touch_k: stiffness asked for at first touch [N/m], for an overlap of
    ``impact_overlap`` sphere radii). Pair forces are float32 and exact negatives of their
    mirror; they are summed in float64 so that the per-body totals cancel to float64 rounding
    (momentum conservation)."""
    s = wp.tid()
    step = contact_step[0]
    b = sphere_body[s]
    xi = sx[s]
    vi = sv[s]
    wi = sphere_w[s]
    ri = body_radius[b]
    mi = body_sphere_mass[b]
    ei = body_restitution[b]
    mui = body_friction[b]
    ki = body_stiffness[b]
    base = sphere_global[s] * FRICTION_SLOTS
    lever_i = sphere_lever[s]
    inv_mi = wp.float32(body_inv_mass[b])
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
                cap_mass = float(0.0)
                if body_separating[b] != 0 or body_separating[bj] != 0:
                    big_i = body_point_mass[b]
                    big_j = body_point_mass[bj]
                    pairs = wp.max(wp.max(body_overlap_pairs[b], body_overlap_pairs[bj]), 1)
                    cap_mass = big_i * big_j / (big_i + big_j) / float(pairs)
                m_eff = mi * mj / (mi + mj)
                kij = wp.max(ki, body_stiffness[bj])
                eij = wp.min(ei, body_restitution[bj])
                muij = wp.min(mui, body_friction[bj])
                fij = wp.vec3(0.0)
                if cap_mass > 0.0:  # a spawn overlap: pushed apart along the bodies' centre line
                    fij = dem_pair_force(centre_line(d, dist, lever_i, sphere_lever[j]), dist, ri, rj, vi, wi,
                                         sv[j], sphere_w[j], m_eff, kij, eij, muij, cap_mass, max_sep, inv_dt)
                else:
                    big_i = body_mass[b]
                    big_j = body_mass[bj]
                    n = d / dist
                    mode = body_response(n, lever_i, body_acc[b], body_alpha[b]) + body_response(
                        -n, sphere_lever[j], body_acc[bj], body_alpha[bj])
                    fij = sticky_pair(d, dist, ri, rj, vi, wi, sv[j], sphere_w[j], m_eff, kij, eij, muij, max_sep,
                                      inv_dt, big_i * big_j / (big_i + big_j), impact_overlap, mode,
                                      inv_mi + wp.float32(body_inv_mass[bj]), slot_key, slot_stamp, slot_stretch,
                                      slot_touch_k, base, sphere_global[j], step)
                f += to_d(fij)
                t += contact_torque(d, dist, ri, rj, fij)
    if has_static:
        qs = wp.hash_grid_query(static_grid, xi, ri + static_reach)
        while wp.hash_grid_query_next(qs, j):
            d = xi - static_x[j]
            dist = wp.length(d)
            rj = static_r[j]
            if dist < ri + rj and dist > 0.0:
                mode = body_response(d / dist, lever_i, body_acc[b], body_alpha[b])
                fij = sticky_pair(d, dist, ri, rj, vi, wi, zero, zero, mi, ki, ei, mui, max_sep, inv_dt,
                                  body_mass[b], impact_overlap, mode, inv_mi, slot_key, slot_stamp, slot_stretch,
                                  slot_touch_k, base, -1 - j, step)
                f += to_d(fij)
                t += contact_torque(d, dist, ri, rj, fij)
    for c in range(solid_center.shape[0]):
        d, dist, rj = solid_partner(xi, ri, solid_center[c], solid_axes[c], solid_half[c])
        if dist < ri + rj and dist > 0.0:
            mode = body_response(d / dist, lever_i, body_acc[b], body_alpha[b])
            fij = sticky_pair(d, dist, ri, rj, vi, wi, zero, zero, mi, ki, ei, mui, max_sep, inv_dt, body_mass[b],
                              impact_overlap, mode, inv_mi, slot_key, slot_stamp, slot_stretch, slot_touch_k, base,
                              SOLID_KEY - c, step)
            f += to_d(fij)
            t += contact_torque(d, dist, ri, rj, fij)
    if has_fluid:
        f_solid = f
        t_solid = t
        f, t = add_fluid_contacts(f, t, xi, vi, wi, ri, mi, ei, fluid_grid, fluid_x, fluid_v, fluid_radius,
                                  fluid_mass, fluid_omega2, max_sep, inv_dt)
        fluid_force_out[s] = f - f_solid  # the fluid's part, for the wrench measurement (rigid/hydro.py)
        fluid_torque_out[s] = t - t_solid
    force_out[s] = f
    torque_out[s] = t


@wp.kernel
def advance_contact_step(contact_step: wp.array(dtype=int)):
    """One more contact substep: the friction slots' clock, kept on the device so a captured
    substep advances it on every replay."""
    contact_step[0] = contact_step[0] + 1
