"""Contact geometry of a sphere against the analytic and meshed walls (numba)."""
import math

import numpy as np

from numba import njit


# mesh contacts: a contact whose normal is within this cosine of its triangle's face normal
# is a face contact (its closest point inside the triangle; round-off leaves ~1e-16 of it),
# else an edge or vertex contact; one less than HIDDEN_TOL x radius in front of a deeper
# contact's tangent plane is hidden by it (_add_mesh_contact; STL vertices in single
# precision are coplanar to ~1e-8 m, 1e-3 x 1.5 mm is 1.5e-6 m)
FACE_COS = 1.0 - 1e-9
HIDDEN_TOL = 1e-3


@njit(cache=True, inline="always")
def closest_point_triangle(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Closest point of triangle abc to p (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return (ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w)


@njit(cache=True, inline="always")
def to_body(R, o, x, y, z):
    """World point -> wall body frame (R maps body to world)."""
    dx, dy, dz = x - o[0], y - o[1], z - o[2]
    return (R[0, 0] * dx + R[1, 0] * dy + R[2, 0] * dz,
            R[0, 1] * dx + R[1, 1] * dy + R[2, 1] * dz,
            R[0, 2] * dx + R[1, 2] * dy + R[2, 2] * dz)


@njit(cache=True, inline="always")
def to_world_vec(R, x, y, z):
    return (R[0, 0] * x + R[0, 1] * y + R[0, 2] * z,
            R[1, 0] * x + R[1, 1] * y + R[1, 2] * z,
            R[2, 0] * x + R[2, 1] * y + R[2, 2] * z)


@njit(cache=True, inline="always")
def sphere_wall_contacts(w, px, py, pz, r, wall_type, wall_origin, wall_R, wall_param,
                         tri, grid_lo, grid_cell, grid_dims, grid_off, cell_start, cell_tris,
                         buf):
    """Contacts of a sphere with wall w, written into buf[k] = (delta, nx, ny, nz, cx, cy, cz).

    n points from the wall to the sphere centre, c is the contact point on the wall (world).
    Returns the number of contacts (meshes: contacts whose normals differ, the deepest of
    each family of near-parallel normals, so a sphere on a triangle edge counts once).
    """
    t = wall_type[w]
    R = wall_R[w]
    o = wall_origin[w]
    if t == 0:  # plane through the origin with body normal param[0:3]; param[3] > 0.5:
        #          one way (contacts only on its normal side, and only while the sphere
        #          approaches: the gather loop drops separating ones)
        nx, ny, nz = to_world_vec(R, wall_param[w, 0], wall_param[w, 1], wall_param[w, 2])
        dist = (px - o[0]) * nx + (py - o[1]) * ny + (pz - o[2]) * nz
        lo = 0.0 if wall_param[w, 3] > 0.5 else -r
        if dist < r and dist > lo:
            buf[0, 0] = r - dist
            buf[0, 1] = nx
            buf[0, 2] = ny
            buf[0, 3] = nz
            buf[0, 4] = px - dist * nx
            buf[0, 5] = py - dist * ny
            buf[0, 6] = pz - dist * nz
            return 1
        return 0
    if t == 1:  # cylinder about body z: param = (radius, half_length, inside,
        #          opening half width (0: none), opening half length, opening offset); the
        #          opening is a window on the body +x side, |y - offset| < half width: no
        #          contact where the contact point is in it
        bx, by, bz = to_body(R, o, px, py, pz)
        rc = wall_param[w, 0]
        if abs(bz) > wall_param[w, 1]:
            return 0
        rho = math.sqrt(bx * bx + by * by)
        if rho == 0.0:
            return 0
        if wall_param[w, 2] > 0.5:
            delta = r - (rc - rho)
            sgn = -1.0
        else:
            delta = r - (rho - rc)
            sgn = 1.0
        if delta <= 0.0 or delta >= 2.0 * r:
            return 0
        ux, uy = bx / rho, by / rho
        if wall_param[w, 3] > 0.0 and ux > 0.0 and abs(rc * uy - wall_param[w, 5]) < wall_param[w, 3] \
                and abs(bz) < wall_param[w, 4]:
            return 0
        nx, ny, nz = to_world_vec(R, sgn * ux, sgn * uy, 0.0)
        qx, qy, qz = to_world_vec(R, rc * ux, rc * uy, bz)
        buf[0, 0] = delta
        buf[0, 1] = nx
        buf[0, 2] = ny
        buf[0, 3] = nz
        buf[0, 4] = o[0] + qx
        buf[0, 5] = o[1] + qy
        buf[0, 6] = o[2] + qz
        return 1
    if t == 2:  # triangle mesh with a static cell grid in the body frame
        bx, by, bz = to_body(R, o, px, py, pz)
        h = grid_cell[w]
        ix = int(math.floor((bx - grid_lo[w, 0]) / h))
        iy = int(math.floor((by - grid_lo[w, 1]) / h))
        iz = int(math.floor((bz - grid_lo[w, 2]) / h))
        if ix < 0 or iy < 0 or iz < 0:
            return 0
        if ix >= grid_dims[w, 0] or iy >= grid_dims[w, 1] or iz >= grid_dims[w, 2]:
            return 0
        c = grid_off[w] + (iz * grid_dims[w, 1] + iy) * grid_dims[w, 0] + ix
        m = 0
        feat = 0  # bit a set: buf[a] is an edge or vertex contact (see _add_mesh_contact)
        solid = wall_param[w, 0] > 0.5  # closed, outward normals: a solid (add_mesh)
        r2_plane = r * r * (1.0 + 1e-9)
        for s in range(cell_start[c], cell_start[c + 1]):
            k = cell_tris[s]
            # plane test first: the distance to the triangle is at least the distance to
            # its plane (tri[k, 3] is the unit face normal; the margin keeps it exact)
            dn = ((bx - tri[k, 0, 0]) * tri[k, 3, 0] + (by - tri[k, 0, 1]) * tri[k, 3, 1]
                  + (bz - tri[k, 0, 2]) * tri[k, 3, 2])
            if dn * dn > r2_plane:
                continue
            qx, qy, qz = closest_point_triangle(
                bx, by, bz, tri[k, 0, 0], tri[k, 0, 1], tri[k, 0, 2],
                tri[k, 1, 0], tri[k, 1, 1], tri[k, 1, 2], tri[k, 2, 0], tri[k, 2, 1], tri[k, 2, 2])
            dx, dy, dz = bx - qx, by - qy, bz - qz
            d2 = dx * dx + dy * dy + dz * dz
            if d2 >= r * r:
                continue
            d = math.sqrt(d2)
            delta = r - d
            if d > 1e-12 * r:
                ux, uy, uz = dx / d, dy / d, dz / d
                # a face contact has its normal along the face's (closest point inside the
                # triangle); else the closest point is on an edge or a vertex
                un = ux * tri[k, 3, 0] + uy * tri[k, 3, 1] + uz * tri[k, 3, 2]
                is_feat = abs(un) < FACE_COS
                if solid and not is_feat and un < 0.0:
                    # the centre has passed this face into the solid: pushed back out along
                    # the face normal, as deep as its radius and the distance passed
                    ux, uy, uz = tri[k, 3, 0], tri[k, 3, 1], tri[k, 3, 2]
                    delta = r + d
            else:  # centre on the triangle: use the face normal
                is_feat = False
                e1x, e1y, e1z = tri[k, 1, 0] - tri[k, 0, 0], tri[k, 1, 1] - tri[k, 0, 1], tri[k, 1, 2] - tri[k, 0, 2]
                e2x, e2y, e2z = tri[k, 2, 0] - tri[k, 0, 0], tri[k, 2, 1] - tri[k, 0, 1], tri[k, 2, 2] - tri[k, 0, 2]
                ux, uy, uz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
                l = math.sqrt(ux * ux + uy * uy + uz * uz)
                ux, uy, uz = ux / l, uy / l, uz / l
            m, feat = _add_mesh_contact(buf, m, feat, R, o, delta, ux, uy, uz, qx, qy, qz,
                                        is_feat, HIDDEN_TOL * r)
        _deepest_first(buf, m)
        return m
    if t == 3:  # analytic rotor (see rotor_contacts)
        m = rotor_contacts(px, py, pz, r, R, o, wall_param[w], buf)
        _deepest_first(buf, m)
        return m
    return 0


@njit(cache=True, inline="always")
def _set_contact(buf, a, R, o, delta, nx, ny, nz, qx, qy, qz):
    """buf[a] = (delta, world normal n, world contact point of body-frame q)."""
    wx, wy, wz = to_world_vec(R, qx, qy, qz)
    buf[a, 0] = delta
    buf[a, 1] = nx
    buf[a, 2] = ny
    buf[a, 3] = nz
    buf[a, 4] = o[0] + wx
    buf[a, 5] = o[1] + wy
    buf[a, 6] = o[2] + wz


@njit(cache=True, inline="always")
def _add_contact(buf, m, R, o, delta, ux, uy, uz, qx, qy, qz):
    """Add a contact (depth delta, body-frame normal u and contact point q) to buf[:m]:
    merged into one with a near-parallel normal (the deepest kept), so a sphere on an edge
    between two faces of one family counts once. Returns the new count."""
    m, _ = _add_mesh_contact(buf, m, 0, R, o, delta, ux, uy, uz, qx, qy, qz, False, 0.0)
    return m


@njit(cache=True, inline="always")
def _add_mesh_contact(buf, m, feat, R, o, delta, ux, uy, uz, qx, qy, qz, is_feat, tol):
    """``_add_contact`` for a mesh: ``feat`` is the bit mask of the rows of buf that are
    edge or vertex contacts, ``is_feat`` says whether the new one is. Returns (count, mask).

    An edge or vertex contact is *hidden* by a contact at least as deep when its point lies
    behind that contact's tangent plane (the plane through its point q_f, normal n_f, that
    the sphere touches), or less than ``tol`` in front of it. A convex surface lies wholly
    behind that plane, so such a point is no contact of its own: the boundary of a face seen
    from a neighbouring triangle (a flat surface cut into triangles, or one folded at a
    ridge or into a valley), or the points of a ridge or corner farther than its closest
    point, as the triangles along it give them. Kept, they added second, tilted contacts
    wherever a sphere reached over an edge between triangles (up to twice the force, README
    "Walls"). A hidden contact is not added, and the edge and vertex contacts the new one
    hides are removed, so buf never holds one; one in front of every deeper contact's plane
    (a step's edge beside the floor it rises from, a ridge the centre is beyond) stays, as
    face contacts always do. When buf is full, a face contact takes the place of the
    shallowest edge or vertex contact, else any contact that of a shallower one of its kind."""
    nx, ny, nz = to_world_vec(R, ux, uy, uz)
    if is_feat or feat != 0:
        wx, wy, wz = to_world_vec(R, qx, qy, qz)
        wx += o[0]
        wy += o[1]
        wz += o[2]
        if is_feat:
            for a in range(m):
                if buf[a, 0] >= delta and (buf[a, 1] * (wx - buf[a, 4]) + buf[a, 2] * (wy - buf[a, 5])
                                           + buf[a, 3] * (wz - buf[a, 6])) <= tol:
                    return m, feat
        a = 0
        while a < m:
            if (feat >> a) & 1 and buf[a, 0] <= delta and \
                    (nx * (buf[a, 4] - wx) + ny * (buf[a, 5] - wy) + nz * (buf[a, 6] - wz)) <= tol:
                last = m - 1      # hidden by the new one: the last row takes its place
                if a != last:
                    for q in range(7):
                        buf[a, q] = buf[last, q]
                    feat = (feat | (1 << a)) if (feat >> last) & 1 else (feat & ~(1 << a))
                feat &= ~(1 << last)
                m -= 1
            else:
                a += 1
    for a in range(m):
        if buf[a, 1] * nx + buf[a, 2] * ny + buf[a, 3] * nz > 0.999:
            if delta > buf[a, 0]:
                _set_contact(buf, a, R, o, delta, nx, ny, nz, qx, qy, qz)
                feat = (feat | (1 << a)) if is_feat else (feat & ~(1 << a))
            return m, feat
    if m < buf.shape[0]:
        _set_contact(buf, m, R, o, delta, nx, ny, nz, qx, qy, qz)
        if is_feat:
            feat |= 1 << m
        m += 1
        return m, feat
    v = -1                # full: the shallowest edge or vertex contact, else (for a face
    for b in range(m):    # contact) the shallowest contact
        if (feat >> b) & 1 and (v < 0 or buf[b, 0] < buf[v, 0]):
            v = b
    if v < 0 and not is_feat:
        v = 0
        for b in range(1, m):
            if buf[b, 0] < buf[v, 0]:
                v = b
    if v >= 0 and (delta > buf[v, 0] or (not is_feat and (feat >> v) & 1)):
        _set_contact(buf, v, R, o, delta, nx, ny, nz, qx, qy, qz)
        feat = (feat | (1 << v)) if is_feat else (feat & ~(1 << v))
    return m, feat


@njit(cache=True, inline="always")
def _deepest_first(buf, m):
    """The deepest contact first: it owns the tangential history slot."""
    for a in range(1, m):
        if buf[a, 0] > buf[0, 0]:
            for q in range(7):
                tmp = buf[0, q]
                buf[0, q] = buf[a, q]
                buf[a, q] = tmp


@njit(cache=True, inline="always")
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True, inline="always")
def solid_box_contact(x, y, z, x0, x1, hy, hz, r):
    """Sphere (centre x, y, z, radius r) against the solid box [x0, x1] x [-hy, hy] x
    [-hz, hz] in the box's frame: (delta, normal from the box to the centre, contact point
    on the box's surface); delta <= 0: no contact. A centre inside the box is pushed out
    through the nearest face (delta = r + its depth)."""
    qx, qy, qz = _clamp(x, x0, x1), _clamp(y, -hy, hy), _clamp(z, -hz, hz)
    dx, dy, dz = x - qx, y - qy, z - qz
    d2 = dx * dx + dy * dy + dz * dz
    if d2 > 0.0:
        if d2 >= r * r:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        d = math.sqrt(d2)
        return r - d, dx / d, dy / d, dz / d, qx, qy, qz
    e, k = x - x0, 0       # inside: the nearest face
    if x1 - x < e:
        e, k = x1 - x, 1
    if y + hy < e:
        e, k = y + hy, 2
    if hy - y < e:
        e, k = hy - y, 3
    if z + hz < e:
        e, k = z + hz, 4
    if hz - z < e:
        e, k = hz - z, 5
    if k == 0:
        return r + e, -1.0, 0.0, 0.0, x0, y, z
    if k == 1:
        return r + e, 1.0, 0.0, 0.0, x1, y, z
    if k == 2:
        return r + e, 0.0, -1.0, 0.0, x, -hy, z
    if k == 3:
        return r + e, 0.0, 1.0, 0.0, x, hy, z
    if k == 4:
        return r + e, 0.0, 0.0, -1.0, x, y, -hz
    return r + e, 0.0, 0.0, 1.0, x, y, hz


@njit(cache=True, inline="always")
def solid_cylinder_y_contact(x, y, z, rc, hw, r):
    """Sphere against the solid cylinder rho = sqrt(x^2 + z^2) <= rc, |y| <= hw (flat caps):
    as solid_box_contact."""
    rho = math.sqrt(x * x + z * z)
    if rho > rc or abs(y) > hw:
        f = rc / rho if rho > rc else 1.0
        qx, qy, qz = x * f, _clamp(y, -hw, hw), z * f
        dx, dy, dz = x - qx, y - qy, z - qz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 >= r * r:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        d = math.sqrt(d2)
        return r - d, dx / d, dy / d, dz / d, qx, qy, qz
    side, cap = rc - rho, hw - abs(y)
    if side < cap and rho > 0.0:
        return r + side, x / rho, 0.0, z / rho, x * rc / rho, y, z * rc / rho
    sg = 1.0 if y >= 0.0 else -1.0
    return r + cap, 0.0, sg, 0.0, x, sg * hw, z


def rotor_reach_of(p):
    """(radius from the shaft, half width) within which a rotor wall (param p[:12]) has
    surface: what ``Simulation.add_rotor`` stores in p[12], p[13]."""
    return max(p[0], math.sqrt(p[5] * p[5] + p[7] * p[7])), max(p[1], p[6])


@njit(cache=True, inline="always")
def rotor_reach(p):
    """(radius from the shaft, half width) within which a rotor wall (param p) has surface
    (stored, ``rotor_reach_of``: no square root per particle)."""
    return p[12], p[13]


@njit(cache=True, inline="always")
def rotor_contacts(px, py, pz, r, R, o, p, buf):
    """Contacts of a sphere with an analytic rotor: a hub (solid cylinder about the body y
    axis, radius p[0], half width p[1]) and p[2] hammers, solid boxes: hammer k's radial
    axis at the angle p[3] + 2 pi k / p[2] from body x towards body z, from radius p[4] to
    p[5], |y| <= p[6], tangential half thickness p[7]; p[8], p[9]: cos and sin of p[3],
    p[10], p[11]: of 2 pi / p[2] (the hammers' frames by rotation, no trigonometry per
    particle); p[12], p[13]: its reach (``rotor_reach``). Each solid contacts on its own (as the parts of a merged mesh do),
    near-parallel normals merged. Returns the count."""
    bx, by, bz = to_body(R, o, px, py, pz)
    rr, hh = rotor_reach(p)
    if abs(by) >= hh + r or bx * bx + bz * bz >= (rr + r) * (rr + r):
        return 0
    m = 0
    # the hub only within its radius + r and half width + r (a margin of 1e-9 keeps every
    # centre the exact test could find in contact)
    if abs(by) < (p[1] + r) * (1.0 + 1e-9) and bx * bx + bz * bz < (p[0] + r) * (p[0] + r) * (1.0 + 1e-9):
        delta, ux, uy, uz, qx, qy, qz = solid_cylinder_y_contact(bx, by, bz, p[0], p[1], r)
        if delta > 0.0:
            m = _add_contact(buf, m, R, o, delta, ux, uy, uz, qx, qy, qz)
    nh = int(p[2])
    c, s = p[8], p[9]
    for k in range(nh):
        if k > 0:
            c, s = c * p[10] - s * p[11], s * p[10] + c * p[11]
        lx, lz = c * bx + s * bz, -s * bx + c * bz
        if lx + r <= p[4] or lx - r >= p[5] or abs(lz) - r >= p[7]:
            continue
        delta, ux, uy, uz, qx, qy, qz = solid_box_contact(lx, by, lz, p[4], p[5], p[6], p[7], r)
        if delta > 0.0:    # hammer frame -> body frame
            m = _add_contact(buf, m, R, o, delta, c * ux - s * uz, uy, s * ux + c * uz,
                             c * qx - s * qz, qy, s * qx + c * qz)
    return m


@njit(cache=True)
def bin_triangles(t, lo, h, dims, reach):
    """Cell lists of a mesh grid: triangle k goes into cell c when c overlaps k's bounding
    box grown by ``reach`` and the distance from c's centre to the triangle is below
    ``reach`` + c's half diagonal: both hold wherever a sphere of radius <= reach centred
    in c touches k, so the contact search finds every contact in its cell's list (a cell's
    list is in ascending triangle order). Returns (starts (ncell + 1,), triangle indices)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    ncell = nx * ny * nz
    lim = reach + 0.5 * math.sqrt(3.0) * h
    lim = lim * (1.0 + 1e-9)
    lim2 = lim * lim
    count = np.zeros(ncell + 1, np.int64)
    out = np.empty(0, np.int64)
    for sweep in range(2):
        fill = count[:ncell].copy() if sweep == 1 else count  # sweep 1: write positions
        if sweep == 1:
            out = np.empty(count[ncell], np.int64)
        for k in range(t.shape[0]):
            i0 = np.empty(3, np.int64)
            i1 = np.empty(3, np.int64)
            for a in range(3):
                mn = min(t[k, 0, a], t[k, 1, a], t[k, 2, a])
                mx = max(t[k, 0, a], t[k, 1, a], t[k, 2, a])
                i0[a] = max(0, min(dims[a] - 1, int(math.floor((mn - reach - lo[a]) / h))))
                i1[a] = max(0, min(dims[a] - 1, int(math.floor((mx + reach - lo[a]) / h))))
            for z in range(i0[2], i1[2] + 1):
                for y in range(i0[1], i1[1] + 1):
                    for x in range(i0[0], i1[0] + 1):
                        px = lo[0] + (x + 0.5) * h
                        py = lo[1] + (y + 0.5) * h
                        pz = lo[2] + (z + 0.5) * h
                        qx, qy, qz = closest_point_triangle(
                            px, py, pz, t[k, 0, 0], t[k, 0, 1], t[k, 0, 2], t[k, 1, 0],
                            t[k, 1, 1], t[k, 1, 2], t[k, 2, 0], t[k, 2, 1], t[k, 2, 2])
                        if (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2 >= lim2:
                            continue
                        c = (z * ny + y) * nx + x
                        if sweep == 0:
                            count[c + 1] += 1
                        else:
                            out[fill[c]] = k
                            fill[c] += 1
        if sweep == 0:
            for c in range(ncell):
                count[c + 1] += count[c]
    return count, out
