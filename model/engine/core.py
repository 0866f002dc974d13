"""The time-step loop: velocity Verlet with rotations, contacts, bonds and walls (numba).

One call of ``run_steps`` advances the whole system by ``nsteps`` steps. Inside a step:
half kick + drift with the neighbour-list displacement check (one parallel region over
fixed chunks of particles), wall motion, neighbour-list check (rebuild with
history transfer when any particle moved more than half the skin), pair contacts (prange
over pairs), bonds (prange over blocks of bonds), then a gather over fixed chunks of
particles that sums pair and bond forces, adds walls, gravity and local damping, and
applies the second half kick. Work is split into a fixed number of chunks, never by thread, so the result does
not depend on the thread count: every sum is taken in the same order.

Energy ledger buckets (cumulative, J), see ``ENERGY_NAMES``.
"""
import math

import numpy as np
from numba import njit, prange

from model.engine.chunks import (N_CHUNKS, N_RUNS, SPREAD_BLOCK,  # noqa: F401 (re-exported)
                                 run_chunks, spread)
from model.engine.geometry_kernels import rotor_reach, sphere_wall_contacts, to_body
from model.engine.neighbour import build_pairs, build_reverse, transfer_history
from model.laws.hertz_mindlin import hertz_mindlin, rolling_torque
from model.laws.parallel_bond import (SPIN_SERIES_MAX, bond_energy, bond_stresses, carry_half,
                                     half_rotation, spin_series)

ENERGY_NAMES = ("contact_damping_J", "friction_J", "rolling_friction_J", "local_damping_J",
                "bond_breakage_J", "wall_work_J", "gravity_work_J", "external_work_J")
N_ENERGY = len(ENERGY_NAMES)
MAX_WALL_CONTACTS = 4

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_RUNAWAY = 2
STATUS_TOO_FAST = 3


@njit(cache=True, inline="always")
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True, inline="always")
def _kick_drift_one(i, dt, pos, vel, omega, quat, force, torque, mass, inertia, x_ref):
    """Half kick and drift of particle i (rotation by quaternion); returns its squared
    displacement since the last neighbour-list build. The orientations (quat) feed no force
    law: they are for output, so the small-angle series there (equal to sin/cos to
    round-off) leaves every trajectory bit for bit."""
    im = 0.5 * dt / mass[i]
    ii = 0.5 * dt / inertia[i]
    for k in range(3):
        vel[i, k] += im * force[i, k]
        omega[i, k] += ii * torque[i, k]
        pos[i, k] += dt * vel[i, k]
    wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
    w = math.sqrt(wx * wx + wy * wy + wz * wz)
    if w > 0.0:
        half = 0.5 * w * dt
        if half < 1e-2:  # series to round-off (next terms ~ half^8 / 8!: < 1e-20)
            h2 = half * half
            c0 = 1.0 - h2 * (0.5 - h2 * (1.0 / 24.0 - h2 * (1.0 / 720.0)))
            s = 0.5 * dt * (1.0 - h2 * (1.0 / 6.0 - h2 * (1.0 / 120.0 - h2 * (1.0 / 5040.0))))
        else:
            c0 = math.cos(half)
            s = math.sin(half) / w
        a0, a1, a2, a3 = c0, s * wx, s * wy, s * wz
        q0, q1, q2, q3 = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        quat[i, 0] = a0 * q0 - a1 * q1 - a2 * q2 - a3 * q3
        quat[i, 1] = a0 * q1 + a1 * q0 + a2 * q3 - a3 * q2
        quat[i, 2] = a0 * q2 - a1 * q3 + a2 * q0 + a3 * q1
        quat[i, 3] = a0 * q3 + a1 * q2 - a2 * q1 + a3 * q0
    return ((pos[i, 0] - x_ref[i, 0]) ** 2 + (pos[i, 1] - x_ref[i, 1]) ** 2
            + (pos[i, 2] - x_ref[i, 2]) ** 2)


@njit(cache=True, parallel=True)
def kick_drift_displacement(dt, pos, vel, omega, quat, force, torque, mass, inertia, active,
                            x_ref):
    """Half kick and drift of every active particle, and the largest squared displacement
    since the last neighbour-list build, in one parallel region over the fixed chunks (the
    first step of a ``run_steps`` call; later steps do this in the gather, see there)."""
    n = pos.shape[0]
    out = np.zeros(N_CHUNKS)
    for it in prange(N_CHUNKS):
        c = it  # natural order: neighbouring chunks on one thread (spread would share cache lines)
        a = c * n // N_CHUNKS
        b = (c + 1) * n // N_CHUNKS
        m = 0.0
        for i in range(a, b):
            if active[i] == 0:
                continue
            d = _kick_drift_one(i, dt, pos, vel, omega, quat, force, torque, mass, inertia,
                                x_ref)
            if d > m:
                m = d
        out[c] = m
    return out.max()


@njit(cache=True, inline="always")
def _health_one(i, vel, omega, mass, inertia, pos, radius, dt):
    """Particle i's kinetic energy (J), whether it and its position are finite, and its
    squared step displacement over its radius."""
    e = 0.5 * mass[i] * (vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2) \
        + 0.5 * inertia[i] * (omega[i, 0] ** 2 + omega[i, 1] ** 2 + omega[i, 2] ** 2)
    ok = math.isfinite(e) and math.isfinite(pos[i, 0]) and math.isfinite(pos[i, 1]) \
        and math.isfinite(pos[i, 2])
    q = (vel[i, 0] ** 2 + vel[i, 1] ** 2 + vel[i, 2] ** 2) * (dt / radius[i]) ** 2
    return e, ok, q


@njit(cache=True)
def move_walls(dt, wall_origin, wall_R, wall_vel, wall_omega):
    for w in range(wall_origin.shape[0]):
        for k in range(3):
            wall_origin[w, k] += dt * wall_vel[w, k]
        wx, wy, wz = wall_omega[w, 0], wall_omega[w, 1], wall_omega[w, 2]
        a = math.sqrt(wx * wx + wy * wy + wz * wz) * dt
        if a == 0.0:
            continue
        kx, ky, kz = wx * dt / a, wy * dt / a, wz * dt / a
        c, s = math.cos(a), math.sin(a)
        # Rodrigues matrix
        Q = np.empty((3, 3))
        Q[0, 0] = c + kx * kx * (1 - c)
        Q[0, 1] = kx * ky * (1 - c) - kz * s
        Q[0, 2] = kx * kz * (1 - c) + ky * s
        Q[1, 0] = ky * kx * (1 - c) + kz * s
        Q[1, 1] = c + ky * ky * (1 - c)
        Q[1, 2] = ky * kz * (1 - c) - kx * s
        Q[2, 0] = kz * kx * (1 - c) - ky * s
        Q[2, 1] = kz * ky * (1 - c) + kx * s
        Q[2, 2] = c + kz * kz * (1 - c)
        Rn = Q @ wall_R[w]
        # keep it orthonormal (Gram-Schmidt on the columns)
        for col in range(3):
            for prev in range(col):
                d = Rn[0, col] * Rn[0, prev] + Rn[1, col] * Rn[1, prev] + Rn[2, col] * Rn[2, prev]
                for k in range(3):
                    Rn[k, col] -= d * Rn[k, prev]
            l = math.sqrt(Rn[0, col] ** 2 + Rn[1, col] ** 2 + Rn[2, col] ** 2)
            for k in range(3):
                Rn[k, col] /= l
        wall_R[w] = Rn


@njit(cache=True, parallel=True)
def pair_forces(dt, pos, vel, omega, force, torque, radius, mass, inertia, mat, active,
                pair_start, pair_i, pair_j, pair_hist, pf, pti, ptj, pe,
                Estar_t, Gstar_t, cdamp_t, mu_t, mur_t, track, rec, ponset):
    """Pair contact forces. pair_hist[p, 3] is 1 while pair p touches: a contact that
    starts this step with the surfaces approaching is an impact, and with ``rec`` its
    approach speed (m/s) goes into ponset[p] (0 otherwise) for gather_kick's impact log.

    The pairs are taken by the particle chunks of the gather (chunk c: the pairs of its
    particles i, pair_start[a] .. pair_start[b]), so a thread computes the pairs of the
    particles that it gathers and drifts itself (see ``model.engine.chunks``)."""
    n = pair_start.shape[0] - 1
    for it in prange(N_CHUNKS):
        c = spread(it, N_CHUNKS)
        # unsigned: no negative-index wraparound select on every row access
        for p in range(np.uint64(pair_start[c * n // N_CHUNKS]),
                       np.uint64(pair_start[(c + 1) * n // N_CHUNKS])):
            i = pair_i[p]
            j = pair_j[p]
            dx = pos[i, 0] - pos[j, 0]
            dy = pos[i, 1] - pos[j, 1]
            dz = pos[i, 2] - pos[j, 2]
            d2 = dx * dx + dy * dy + dz * dz
            ri = radius[i]
            rj = radius[j]
            rs = ri + rj
            if active[j] == 0 or active[i] == 0 or d2 >= rs * rs or d2 == 0.0:
                for k in range(3):
                    pf[p, k] = 0.0
                    pti[p, k] = 0.0
                    ptj[p, k] = 0.0
                    pair_hist[p, k] = 0.0
                    pe[p, k] = 0.0
                pair_hist[p, 3] = 0.0
                if rec:
                    ponset[p] = 0.0
                continue
            d = math.sqrt(d2)
            nx, ny, nz = dx / d, dy / d, dz / d
            delta = rs - d
            li = ri - 0.5 * delta
            lj = rj - 0.5 * delta
            # lever arms: contact point minus centres
            cix, ciy, ciz = -nx * li, -ny * li, -nz * li
            cjx, cjy, cjz = nx * lj, ny * lj, nz * lj
            a1, a2, a3 = _cross(omega[i, 0], omega[i, 1], omega[i, 2], cix, ciy, ciz)
            b1, b2, b3 = _cross(omega[j, 0], omega[j, 1], omega[j, 2], cjx, cjy, cjz)
            vx = vel[i, 0] + a1 - vel[j, 0] - b1
            vy = vel[i, 1] + a2 - vel[j, 1] - b2
            vz = vel[i, 2] + a3 - vel[j, 2] - b3
            # Energy ledger (with track): this step's force acts half before and half after the
            # end of the step (two half kicks), so the power it dissipates is force x the
            # end-of-step velocity, not the half-step one (a first-order error: +3 % of the
            # energy lost in a default-dt impact). Estimated with last step's force (error
            # O(dt^2)). Without track none of it is computed (the forces do not use it).
            wei = wej = wek = wfi = wfj = wfk = ex = ey = ez = 0.0
            if track:
                wei = omega[i, 0] + 0.5 * dt * torque[i, 0] / inertia[i]
                wej = omega[i, 1] + 0.5 * dt * torque[i, 1] / inertia[i]
                wek = omega[i, 2] + 0.5 * dt * torque[i, 2] / inertia[i]
                wfi = omega[j, 0] + 0.5 * dt * torque[j, 0] / inertia[j]
                wfj = omega[j, 1] + 0.5 * dt * torque[j, 1] / inertia[j]
                wfk = omega[j, 2] + 0.5 * dt * torque[j, 2] / inertia[j]
                a1, a2, a3 = _cross(wei, wej, wek, cix, ciy, ciz)
                b1, b2, b3 = _cross(wfi, wfj, wfk, cjx, cjy, cjz)
                hi = 0.5 * dt / mass[i]
                hj = 0.5 * dt / mass[j]
                ex = vel[i, 0] + hi * force[i, 0] + a1 - vel[j, 0] - hj * force[j, 0] - b1
                ey = vel[i, 1] + hi * force[i, 1] + a2 - vel[j, 1] - hj * force[j, 1] - b2
                ez = vel[i, 2] + hi * force[i, 2] + a3 - vel[j, 2] - hj * force[j, 2] - b3
            mi = mat[i]
            mj = mat[j]
            Rstar = ri * rj / rs
            mstar = mass[i] * mass[j] / (mass[i] + mass[j])
            fn, ftx, fty, ftz, hx, hy, hz, e_d, e_f = hertz_mindlin(
                delta, nx, ny, nz, vx, vy, vz, ex, ey, ez,
                pair_hist[p, 0], pair_hist[p, 1], pair_hist[p, 2],
                Estar_t[mi, mj], Gstar_t[mi, mj], Rstar, mstar, cdamp_t[mi, mj], mu_t[mi, mj], dt,
                track)
            pair_hist[p, 0] = hx
            pair_hist[p, 1] = hy
            pair_hist[p, 2] = hz
            if rec:
                vn = -(vx * nx + vy * ny + vz * nz)  # n points from j to i: approach > 0
                ponset[p] = vn if (pair_hist[p, 3] == 0.0 and vn > 0.0) else 0.0
            pair_hist[p, 3] = 1.0
            pf[p, 0] = fn * nx + ftx
            pf[p, 1] = fn * ny + fty
            pf[p, 2] = fn * nz + ftz
            t1, t2, t3 = _cross(cix, ciy, ciz, ftx, fty, ftz)
            s1, s2, s3 = _cross(cjx, cjy, cjz, -ftx, -fty, -ftz)
            wx = omega[i, 0] - omega[j, 0]
            wy = omega[i, 1] - omega[j, 1]
            wz = omega[i, 2] - omega[j, 2]
            wmag = math.sqrt(wx * wx + wy * wy + wz * wz)
            # the torque is mu_r F_n r_i on i and (r_j / r_i) times it on j
            cap = wmag / (dt * (1.0 / inertia[i] + rj / (ri * inertia[j]))) if dt > 0.0 else 1e300
            rx, ry, rz = rolling_torque(fn, mur_t[mi, mj], ri, wx, wy, wz, cap)
            sj = rj / ri
            pti[p, 0] = t1 + rx
            pti[p, 1] = t2 + ry
            pti[p, 2] = t3 + rz
            ptj[p, 0] = s1 - sj * rx
            ptj[p, 1] = s2 - sj * ry
            ptj[p, 2] = s3 - sj * rz
            if track:
                e_r = -(rx * wei + ry * wej + rz * wek - sj * (rx * wfi + ry * wfj + rz * wfk)) * dt
                pe[p, 0] = e_d
                pe[p, 1] = e_f
                pe[p, 2] = e_r


# Bond arithmetic may be contracted into fused multiply-adds and divide by reciprocals
# (results change at round-off only). No reassociation: the kernel has no reductions, so
# the result does not depend on the thread count.
BOND_FASTMATH = {"contract", "arcp", "nsz"}

# Bonds are processed in blocks of BOND_BLOCK bonds, prange over the runs of particle
# chunks (each run: the blocks of its particles' bonds); every bond writes only its own slots.
BOND_BLOCK = 64
# Rows of a block's scratch array (one column per bond of the block). Read: relative
# position and velocity, spins, radii (-> lever arms), the bond's stored state and
# parameters (suffix 0: state at the start of the step). Geometry: stretch, normal n, mid
# normal m, half rotation (K, c, 1 / (1 + c)), spin angle and its cos, sin. Results: new
# state, stresses, force and torques, break flag.
(_DX, _DY, _DZ, _VX, _VY, _VZ, _WIX, _WIY, _WIZ, _WJX, _WJY, _WJZ, _LI, _LJ,
 _FN0, _MN0, _FSX0, _FSY0, _FSZ0, _MBX0, _MBY0, _MBZ0, _OX, _OY, _OZ, _RB, _KN, _KS, _SC, _TC,
 _STRETCH, _NX, _NY, _NZ, _MX, _MY, _MZ, _KX, _KY, _KZ, _C, _IC, _SPIN, _CS, _SS,
 _FN, _MN, _FSX, _FSY, _FSZ, _MBX, _MBY, _MBZ, _SIGMA, _TAU,
 _BFX, _BFY, _BFZ, _TIX, _TIY, _TIZ, _TJX, _TJY, _TJZ, _BREAK) = range(65)
_N_ROWS = 65
# unsigned index arithmetic (see _bond_blocks)
_U1 = np.uint64(1)
_U2 = np.uint64(2)
_U3 = np.uint64(3)


@njit(cache=True)
def bond_forces(dt, time, pos, vel, omega, radius, bond_i, bond_j, bond_intact,
                bond_rb, bond_kn, bond_ks, bond_sc, bond_tc,
                bond_fn, bond_fs, bond_mn, bond_mb, bond_nrm, bond_sigma, bond_tau,
                bond_break_time, bond_break_mode, live, bond_start, bf, bti, btj, be):
    """Parallel-bond forces of the bonds ``live`` (ascending bond ids; ``bond_start``: their
    positions in it by particle i; both from ``live_bonds``) and their state update of one
    step; dt = 0 gives the forces of the current state.
    Row k of bf (force), bti (torque on i), btj (torque on j) and be (breakage energy)
    belongs to bond live[k]; a listed bond that is broken gets zeros. All (n, 3) arrays
    must be C-contiguous: ``_bond_blocks`` gets them as flat (3 n) views."""
    n3 = 3 * pos.shape[0]
    nb3 = 3 * bond_i.shape[0]
    nl3 = 3 * live.shape[0]
    _bond_blocks(dt, time, pos.reshape(n3), vel.reshape(n3), omega.reshape(n3), radius,
                 bond_i, bond_j, bond_intact, bond_rb, bond_kn, bond_ks, bond_sc, bond_tc,
                 bond_fn, bond_fs.reshape(nb3), bond_mn, bond_mb.reshape(nb3),
                 bond_nrm.reshape(nb3), bond_sigma, bond_tau, bond_break_time,
                 bond_break_mode, live, bond_start, bf.reshape(nl3), bti.reshape(nl3),
                 btj.reshape(nl3), be)


@njit(cache=True)
def live_bonds(n, bond_i, bond_j, bond_intact):
    """The intact bonds: their ids ``live`` (ascending) and CSR lists of their positions in
    ``live`` by particle, as i (``start``: positions start[i]..start[i+1], since bond_i is
    sorted) and as j (``rev_start``, ``rev``). The bond kernel and the gather run over these,
    so a broken bond costs nothing once the list is refreshed (at every neighbour rebuild);
    a bond that breaks in between stays listed, with zero force, until then."""
    nb = bond_i.shape[0]
    nl = 0
    for b in range(nb):
        if bond_intact[b] != 0:
            nl += 1
    live = np.empty(nl, np.int64)
    jl = np.empty(nl, np.int64)
    start = np.zeros(n + 1, np.int64)
    k = 0
    for b in range(nb):
        if bond_intact[b] != 0:
            live[k] = b
            jl[k] = bond_j[b]
            start[bond_i[b] + 1] += 1
            k += 1
    for i in range(n):
        start[i + 1] += start[i]
    rev_start, rev = build_reverse(n, jl)
    return live, start, rev_start, rev


@njit(cache=True)
def live_count(bond_intact):
    c = 0
    for b in range(bond_intact.shape[0]):
        if bond_intact[b] != 0:
            c += 1
    return c


@njit(cache=True, parallel=True, fastmath=BOND_FASTMATH, error_model="numpy")
def _bond_blocks(dt, time, pos, vel, omega, radius, bond_i, bond_j, bond_intact,
                 bond_rb, bond_kn, bond_ks, bond_sc, bond_tc,
                 bond_fn, fs, bond_mn, mb, nrm, bond_sigma, bond_tau,
                 bond_break_time, bond_break_mode, live, bond_start, bf, bti, btj, be):
    """Incremental parallel bonds in the mid-step frame (``model.laws.parallel_bond``).

    pos, vel, omega, fs, mb, nrm, bf, bti, btj: flat views of (n, 3) arrays; the blocks
    run over ``live`` (bond ids), bf, bti, btj and be are indexed by position in it.

    Physics: the shear force and the moments are incremented in the mid-step frame, where
    the half-step velocities live: normal m = (n_old + n) / |n_old + n|; the stored
    vectors are carried old -> mid, incremented, then carried mid -> new (both the same
    half rotation, each with half the mean spin about the bond axis). Incrementing in
    the end-of-step frame lags every increment by half the bond's rotation in the step:
    a circulatory (non-conservative) stiffness that pumps energy into the vibration of a
    spinning bonded pair (bending energy x1.8 in 0.1 s at 300 rad/s, default dt).

    Block structure (for SIMD): the listed bonds are taken BOND_BLOCK at a time. A block
    copies all it reads into the columns of a scratch array q (one column per intact bond),
    computes column by column, and writes the results back:
      0. the intact bonds of the block become its columns; the others (broken since the
         list was made) get zero force and keep their state (a block without any is done
         here),
      1. read: particle data of i and j (gathers) and the bonds' own state,
      2. geometry: stretch, normal, lever arms, mid normal and half rotation, spin
         angle with its cos and sin from their series,
      3. the rare spins of 0.01 rad or more: library cos and sin (scalar pass),
      4. increments, carrying, stresses, force and torques, and a flag for the bonds
         that break now,
      5. write back: the bonds' state vectorised (strided stores) when the block's bonds
         are intact and consecutive ids (all of them while no bond is broken), their
         forces (rows = positions in the list) whenever the block's bonds are intact; a
         few arrays a loop (more strided arrays in one loop need more run-time checks than
         LLVM's vectoriser makes); scattered stores otherwise,
      6. breakage of the flagged bonds (scalar pass).
    Loops 1, 2, 4 and 5 are straight-line code (selects for branches), which LLVM
    vectorises (AVX2: 4 bonds an instruction). Keeping the arithmetic apart from the
    memory traffic matters: loop 4 reading the bond arrays itself took ~1.7x as long.
    What keeps the loops vectorisable: numba gives the arrays `noalias` only if its
    parfor alias analysis finds no alias, and it counts a bool or tuple variable copied
    to another as one (so no ``a and b`` on bools, and 3. has cos/sin written out
    rather than a call of a helper that chooses between series and library); no load inside a branch; unsigned indices
    into the flat arrays (a signed index gets a negative-index wraparound select, which
    hides the stride); error_model="numpy" (no zero-division checks: a degenerate bond
    gives inf/nan, which the health check catches, instead of an exception).
    """
    n = bond_start.shape[0] - 1
    # prange over the runs of particle chunks (``run_chunks``): run u takes the bonds of
    # its particles i (bond_start[a] .. bond_start[b], one stretch of live) in blocks, with
    # its scratch allocated once (two allocations per block cost 9 % of the bonded_cylinder
    # step); so a thread computes the bonds of the particles that it gathers and drifts
    for u in prange(N_RUNS):
        c0 = run_chunks(u)
        k0 = bond_start[c0 * n // N_CHUNKS]
        k1 = bond_start[(c0 + SPREAD_BLOCK) * n // N_CHUNKS]
        idx = np.empty(BOND_BLOCK, np.int64)  # bond id of each column
        at = np.empty(BOND_BLOCK, np.int64)   # its position in live (row of bf, bti, btj, be)
        q = np.empty((_N_ROWS, BOND_BLOCK))
        for b0 in range(k0, k1, BOND_BLOCK):
            m_all = min(BOND_BLOCK, k1 - b0)
            # 0. the intact bonds of the block (the others get zero force and keep their
            # state); the block's columns are those bonds
            m = 0
            for p in range(b0, b0 + m_all):
                be[p] = 0.0
                b = live[p]
                if bond_intact[b] != 0:
                    idx[m] = b
                    at[m] = p
                    m += 1
                else:
                    for r in range(3 * p, 3 * p + 3):
                        bf[r] = 0.0
                        bti[r] = 0.0
                        btj[r] = 0.0
            if m == 0:
                continue
            bid0 = idx[0]  # with m == m_all and consecutive ids, column k is bond bid0 + k
            # 1. read
            for k in range(m):
                b = np.uint64(idx[k])
                i = np.uint64(bond_i[b])
                j = np.uint64(bond_j[b])
                i3 = i * _U3
                j3 = j * _U3
                q[_DX, k] = pos[i3] - pos[j3]
                q[_DY, k] = pos[i3 + _U1] - pos[j3 + _U1]
                q[_DZ, k] = pos[i3 + _U2] - pos[j3 + _U2]
                q[_VX, k] = vel[i3] - vel[j3]
                q[_VY, k] = vel[i3 + _U1] - vel[j3 + _U1]
                q[_VZ, k] = vel[i3 + _U2] - vel[j3 + _U2]
                q[_WIX, k] = omega[i3]
                q[_WIY, k] = omega[i3 + _U1]
                q[_WIZ, k] = omega[i3 + _U2]
                q[_WJX, k] = omega[j3]
                q[_WJY, k] = omega[j3 + _U1]
                q[_WJZ, k] = omega[j3 + _U2]
                q[_LI, k] = radius[i]
                q[_LJ, k] = radius[j]
                b3 = b * _U3
                q[_FN0, k] = bond_fn[b]
                q[_MN0, k] = bond_mn[b]
                q[_FSX0, k] = fs[b3]
                q[_FSY0, k] = fs[b3 + _U1]
                q[_FSZ0, k] = fs[b3 + _U2]
                q[_MBX0, k] = mb[b3]
                q[_MBY0, k] = mb[b3 + _U1]
                q[_MBZ0, k] = mb[b3 + _U2]
                q[_OX, k] = nrm[b3]
                q[_OY, k] = nrm[b3 + _U1]
                q[_OZ, k] = nrm[b3 + _U2]
                q[_RB, k] = bond_rb[b]
                q[_KN, k] = bond_kn[b]
                q[_KS, k] = bond_ks[b]
                q[_SC, k] = bond_sc[b]
                q[_TC, k] = bond_tc[b]
            # 2. geometry
            for k in range(m):
                dx, dy, dz = q[_DX, k], q[_DY, k], q[_DZ, k]
                # Normal increment: the exact change of the centre distance in this step. The
                # drift moved the centres by vel * dt, so the old separation is d - (v_i - v_j)
                # dt and d^2 - d_old^2 = 2 d.D - D.D with D = (v_i - v_j) dt. Projecting the
                # relative velocity on the end-of-step normal (vn dt) instead is wrong at first
                # order when the bond turns: a pair spinning at W creeps together by
                # ~ d (W dt)^2 / 2 a step while its force stays that of the unstretched bond,
                # and energy is not conserved.
                Dx, Dy, Dz = q[_VX, k] * dt, q[_VY, k] * dt, q[_VZ, k] * dt
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                d_old = math.sqrt((dx - Dx) ** 2 + (dy - Dy) ** 2 + (dz - Dz) ** 2)
                r = 1.0 / (d * (d + d_old))    # 1 / d = (d + d_old) r, 1 / (d + d_old) = d r
                q[_STRETCH, k] = ((2.0 * (dx * Dx + dy * Dy + dz * Dz) - (Dx * Dx + Dy * Dy + Dz * Dz))
                                  * d * r)
                inv_d = (d + d_old) * r
                nx, ny, nz = dx * inv_d, dy * inv_d, dz * inv_d
                # lever arms to the bond centre: c_i = -n li, c_j = n lj (li = r_i + gap / 2)
                half_gap = 0.5 * (d - q[_LI, k] - q[_LJ, k])
                q[_LI, k] += half_gap
                q[_LJ, k] += half_gap
                mx, my, mz, kx, ky, kz, c, ic = half_rotation(q[_OX, k], q[_OY, k], q[_OZ, k],
                                                              nx, ny, nz)
                # each frame change carries half the mean spin about the bond axis
                spin = 0.25 * ((q[_WIX, k] + q[_WJX, k]) * mx + (q[_WIY, k] + q[_WJY, k]) * my
                               + (q[_WIZ, k] + q[_WJZ, k]) * mz) * dt
                q[_CS, k], q[_SS, k] = spin_series(spin)
                q[_SPIN, k] = spin
                q[_NX, k], q[_NY, k], q[_NZ, k] = nx, ny, nz
                q[_MX, k], q[_MY, k], q[_MZ, k] = mx, my, mz
                q[_KX, k], q[_KY, k], q[_KZ, k] = kx, ky, kz
                q[_C, k], q[_IC, k] = c, ic
            # 3. large spins: library cos and sin (written out, see above)
            for k in range(m):
                spin = q[_SPIN, k]
                if abs(spin) >= SPIN_SERIES_MAX:
                    q[_CS, k] = math.cos(spin)
                    q[_SS, k] = math.sin(spin)
            # 4. increments, stresses, force and torques
            for k in range(m):
                nx, ny, nz = q[_NX, k], q[_NY, k], q[_NZ, k]
                mx, my, mz = q[_MX, k], q[_MY, k], q[_MZ, k]
                kx, ky, kz, c, ic = q[_KX, k], q[_KY, k], q[_KZ, k], q[_C, k], q[_IC, k]
                cs, ss = q[_CS, k], q[_SS, k]
                li, lj = q[_LI, k], q[_LJ, k]
                wix, wiy, wiz = q[_WIX, k], q[_WIY, k], q[_WIZ, k]
                wjx, wjy, wjz = q[_WJX, k], q[_WJY, k], q[_WJZ, k]
                # relative velocity at the bond centre: v_i - v_j + w_i x (-m li) - w_j x (m lj)
                sx = -(wix * li + wjx * lj)
                sy = -(wiy * li + wjy * lj)
                sz = -(wiz * li + wjz * lj)
                vx = q[_VX, k] + (sy * mz - sz * my)
                vy = q[_VY, k] + (sz * mx - sx * mz)
                vz = q[_VZ, k] + (sx * my - sy * mx)
                vm = vx * mx + vy * my + vz * mz
                wx = wix - wjx
                wy = wiy - wjy
                wz = wiz - wjz
                wn = wx * mx + wy * my + wz * mz
                fn0, mn0 = q[_FN0, k], q[_MN0, k]
                fsx0, fsy0, fsz0 = q[_FSX0, k], q[_FSY0, k], q[_FSZ0, k]
                mbx0, mby0, mbz0 = q[_MBX0, k], q[_MBY0, k], q[_MBZ0, k]
                fsx, fsy, fsz = carry_half(fsx0, fsy0, fsz0, kx, ky, kz, c, ic, mx, my, mz, cs, ss)
                mbx, mby, mbz = carry_half(mbx0, mby0, mbz0, kx, ky, kz, c, ic, mx, my, mz, cs, ss)
                rb = q[_RB, k]
                area = math.pi * rb * rb
                polar = 0.5 * area * rb * rb
                kn = q[_KN, k]
                ks = q[_KS, k]
                fn = fn0 - kn * area * q[_STRETCH, k]
                g = ks * area * dt
                fsx -= g * (vx - vm * mx)
                fsy -= g * (vy - vm * my)
                fsz -= g * (vz - vm * mz)
                mn = mn0 - ks * polar * wn * dt
                h = kn * 0.5 * polar * dt
                mbx -= h * (wx - wn * mx)
                mby -= h * (wy - wn * my)
                mbz -= h * (wz - wn * mz)
                fsx, fsy, fsz = carry_half(fsx, fsy, fsz, kx, ky, kz, c, ic, nx, ny, nz, cs, ss)
                mbx, mby, mbz = carry_half(mbx, mby, mbz, kx, ky, kz, c, ic, nx, ny, nz, cs, ss)
                sigma, tau = bond_stresses(fn, fsx, fsy, fsz, mn, mbx, mby, mbz, rb)
                # torques: lever c_i x F_s = -li n x F_s on i, c_j x (-F_s) = -lj n x F_s on j,
                # plus the twisting and bending moments (opposite on j)
                qx, qy, qz = _cross(nx, ny, nz, fsx, fsy, fsz)
                ex = mn * nx + mbx
                ey = mn * ny + mby
                ez = mn * nz + mbz
                bfx = fn * nx + fsx
                bfy = fn * ny + fsy
                bfz = fn * nz + fsz
                tix = ex - li * qx
                tiy = ey - li * qy
                tiz = ez - li * qz
                tjx = -ex - lj * qx
                tjy = -ey - lj * qy
                tjz = -ez - lj * qz
                # a bond that breaks now: its new state and stresses (the state zeroed in 6.,
                # after the energy), its old normal
                breaks = (sigma > q[_SC, k]) | (tau > q[_TC, k])
                q[_BREAK, k] = 1.0 if breaks else 0.0
                q[_SIGMA, k] = sigma
                q[_TAU, k] = tau
                q[_FN, k] = fn
                q[_MN, k] = mn
                q[_FSX, k] = fsx
                q[_FSY, k] = fsy
                q[_FSZ, k] = fsz
                q[_MBX, k] = mbx
                q[_MBY, k] = mby
                q[_MBZ, k] = mbz
                q[_NX, k] = q[_OX, k] if breaks else nx
                q[_NY, k] = q[_OY, k] if breaks else ny
                q[_NZ, k] = q[_OZ, k] if breaks else nz
                q[_BFX, k] = bfx
                q[_BFY, k] = bfy
                q[_BFZ, k] = bfz
                q[_TIX, k] = tix
                q[_TIY, k] = tiy
                q[_TIZ, k] = tiz
                q[_TJX, k] = tjx
                q[_TJY, k] = tjy
                q[_TJZ, k] = tjz
            # 5. write back: the bonds' state, then their forces
            if m == m_all and idx[m - 1] - bid0 == m - 1:
                # every listed bond of the block intact, consecutive ids: column k is bond
                # bid0 + k, vectorised
                for k in range(m):
                    b = np.uint64(bid0 + k)
                    bond_fn[b] = q[_FN, k]
                    bond_mn[b] = q[_MN, k]
                    bond_sigma[b] = q[_SIGMA, k]
                    bond_tau[b] = q[_TAU, k]
                for k in range(m):
                    b3 = np.uint64(bid0 + k) * _U3
                    fs[b3] = q[_FSX, k]
                    fs[b3 + _U1] = q[_FSY, k]
                    fs[b3 + _U2] = q[_FSZ, k]
                    mb[b3] = q[_MBX, k]
                    mb[b3 + _U1] = q[_MBY, k]
                    mb[b3 + _U2] = q[_MBZ, k]
                    nrm[b3] = q[_NX, k]
                    nrm[b3 + _U1] = q[_NY, k]
                    nrm[b3 + _U2] = q[_NZ, k]
            else:
                # scattered (scalar): ids with gaps (bonds broken before the list was made)
                for k in range(m):
                    b = idx[k]
                    bond_fn[b] = q[_FN, k]
                    bond_mn[b] = q[_MN, k]
                    bond_sigma[b] = q[_SIGMA, k]
                    bond_tau[b] = q[_TAU, k]
                    for r in range(3):
                        fs[3 * b + r] = q[_FSX + r, k]
                        mb[3 * b + r] = q[_MBX + r, k]
                        nrm[3 * b + r] = q[_NX + r, k]
            if m == m_all:
                # every listed bond of the block intact: column k is row b0 + k, vectorised
                # (whatever the ids: the rows are positions in live)
                for k in range(m):
                    p3 = np.uint64(b0 + k) * _U3
                    bf[p3] = q[_BFX, k]
                    bf[p3 + _U1] = q[_BFY, k]
                    bf[p3 + _U2] = q[_BFZ, k]
                    bti[p3] = q[_TIX, k]
                    bti[p3 + _U1] = q[_TIY, k]
                    bti[p3 + _U2] = q[_TIZ, k]
                    btj[p3] = q[_TJX, k]
                    btj[p3 + _U1] = q[_TJY, k]
                    btj[p3 + _U2] = q[_TJZ, k]
            else:
                for k in range(m):
                    p = at[k]
                    for r in range(3):
                        bf[3 * p + r] = q[_BFX + r, k]
                        bti[3 * p + r] = q[_TIX + r, k]
                        btj[3 * p + r] = q[_TJX + r, k]
            # 6. breakage
            for k in range(m):
                if q[_BREAK, k] != 0.0:
                    b = idx[k]
                    p = at[k]
                    b3 = 3 * b
                    be[p] = bond_energy(bond_fn[b], fs[b3], fs[b3 + 1], fs[b3 + 2], bond_mn[b],
                                        mb[b3], mb[b3 + 1], mb[b3 + 2], bond_rb[b], bond_kn[b],
                                        bond_ks[b])
                    bond_intact[b] = 0
                    bond_break_time[b] = time
                    # 1 tensile, 2 shear (the larger ratio to its limit)
                    sigma, tau = bond_sigma[b], bond_tau[b]
                    bond_break_mode[b] = 1 if sigma / bond_sc[b] >= tau / bond_tc[b] else 2
                    bond_fn[b] = 0.0
                    bond_mn[b] = 0.0
                    for r in range(3):
                        fs[b3 + r] = 0.0
                        mb[b3 + r] = 0.0
                        bf[3 * p + r] = 0.0
                        bti[3 * p + r] = 0.0
                        btj[3 * p + r] = 0.0


# Wall culling. At every neighbour-list rebuild each particle gets a bit mask of the walls
# it could touch before the next rebuild (it moves less than half the skin until then):
# every wall that is not culled, and a static wall only where the particle is within its
# radius + skin of it (planes and cylinders: their exact distance, openings ignored;
# meshes: the triangles' box, which their cell grid already holds). A wall that moved since
# that rebuild (its origin or rotation differ from ``wall_ref``) is tested for every
# particle. Culling only skips walls that cannot be touched, so results are bit for bit
# those of testing every wall.
MAX_CULLED_WALLS = 62


@njit(cache=True, parallel=True)
def wall_reach(pos, radius, active, margin, wall_type, wall_origin, wall_R, wall_param,
               grid_lo, grid_cell, grid_dims, grid_off, cell_start, cell_near, near, wall_ref):
    """near[i]: bit w set where particle i may touch wall w before the next neighbour-list
    rebuild (it moves less than half the skin until then; margin = the skin): planes and
    cylinders by distance, meshes where a cell of the wall's grid within the margin of i
    lists a triangle (the contact search looks only at the cell of i's centre, so a
    particle whose cells are all empty finds no contact there). -1: every wall. Where the
    margin is at most the grid's cell (always: the cell is >= 2 radii, the skin <= 2 radii),
    one look-up: cell_near[c] = 1 where c or a neighbour cell lists a triangle, which covers
    every cell within the margin (a superset, so only ever fewer walls skipped)."""
    n = pos.shape[0]
    nw = wall_type.shape[0]
    for w in range(nw):
        for k in range(3):
            wall_ref[w, k] = wall_origin[w, k]
            for c in range(3):
                wall_ref[w, 3 + 3 * k + c] = wall_R[w, k, c]
    for it in prange(N_CHUNKS):
        c = spread(it, N_CHUNKS)
        a = c * n // N_CHUNKS
        b = (c + 1) * n // N_CHUNKS
        for i in range(a, b):
            if active[i] == 0 or nw > MAX_CULLED_WALLS or margin < 0.0:
                near[i] = -1  # all walls (an inactive particle may be switched on in place)
                continue
            bits = 0
            rr = radius[i] + margin
            for w in range(nw):
                t = wall_type[w]
                if t < 0:
                    continue
                R = wall_R[w]
                o = wall_origin[w]
                bx, by, bz = to_body(R, o, pos[i, 0], pos[i, 1], pos[i, 2])
                hit = True
                if t == 0:
                    d = bx * wall_param[w, 0] + by * wall_param[w, 1] + bz * wall_param[w, 2]
                    hit = d < rr and d > -rr
                elif t == 1:
                    rho = math.sqrt(bx * bx + by * by)
                    rc = wall_param[w, 0]
                    hit = abs(bz) <= wall_param[w, 1] + rr and rho > rc - rr and rho < rc + rr
                elif t == 3:   # rotation-invariant about the rotor's axis (body y)
                    reach, half = rotor_reach(wall_param[w])
                    hit = abs(by) < half + rr and bx * bx + bz * bz < (reach + rr) * (reach + rr)
                elif t == 2:
                    if margin <= grid_cell[w]:
                        hit = _mesh_cell_near(w, bx, by, bz, grid_lo, grid_cell, grid_dims,
                                              grid_off, cell_near)
                    else:
                        hit = _mesh_cells_listed(w, bx, by, bz, margin, grid_lo, grid_cell,
                                                 grid_dims, grid_off, cell_start)
                if hit:
                    bits |= np.int64(1) << np.int64(w)
            near[i] = bits


@njit(cache=True, inline="always")
def _mesh_cells_listed(w, bx, by, bz, margin, grid_lo, grid_cell, grid_dims, grid_off,
                       cell_start):
    """True where a cell of mesh wall w's grid overlapping the box (bx, by, bz) +- margin
    (body frame) lists a triangle."""
    h = grid_cell[w]
    x0 = max(0, int(math.floor((bx - margin - grid_lo[w, 0]) / h)))
    x1 = min(grid_dims[w, 0] - 1, int(math.floor((bx + margin - grid_lo[w, 0]) / h)))
    y0 = max(0, int(math.floor((by - margin - grid_lo[w, 1]) / h)))
    y1 = min(grid_dims[w, 1] - 1, int(math.floor((by + margin - grid_lo[w, 1]) / h)))
    z0 = max(0, int(math.floor((bz - margin - grid_lo[w, 2]) / h)))
    z1 = min(grid_dims[w, 2] - 1, int(math.floor((bz + margin - grid_lo[w, 2]) / h)))
    for z in range(z0, z1 + 1):
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                c = grid_off[w] + (z * grid_dims[w, 1] + y) * grid_dims[w, 0] + x
                if cell_start[c + 1] > cell_start[c]:
                    return True
    return False


@njit(cache=True, inline="always")
def _mesh_cell_near(w, bx, by, bz, grid_lo, grid_cell, grid_dims, grid_off, cell_near):
    """cell_near of the cell of (bx, by, bz) (body frame), clamped into mesh wall w's grid;
    False where the point is more than one cell outside it."""
    h = grid_cell[w]
    fx = (bx - grid_lo[w, 0]) / h
    fy = (by - grid_lo[w, 1]) / h
    fz = (bz - grid_lo[w, 2]) / h
    nx, ny, nz = grid_dims[w, 0], grid_dims[w, 1], grid_dims[w, 2]
    if not (fx >= -1.0 and fx < nx + 1.0 and fy >= -1.0 and fy < ny + 1.0
            and fz >= -1.0 and fz < nz + 1.0):
        return False
    x = min(max(int(math.floor(fx)), 0), nx - 1)
    y = min(max(int(math.floor(fy)), 0), ny - 1)
    z = min(max(int(math.floor(fz)), 0), nz - 1)
    return cell_near[grid_off[w] + (z * ny + y) * nx + x] != 0


@njit(cache=True)
def mesh_cell_near(cell_start, grid_dims, grid_off, is_mesh):
    """Per cell of every mesh grid (indexed as cell_start): 1 where the cell or one of its
    26 neighbours lists a triangle (see wall_reach)."""
    near = np.zeros(cell_start.shape[0], np.uint8)
    for w in range(grid_dims.shape[0]):
        if is_mesh[w] == 0:
            continue
        nx, ny, nz = grid_dims[w, 0], grid_dims[w, 1], grid_dims[w, 2]
        o = grid_off[w]
        for z in range(nz):
            for y in range(ny):
                for x in range(nx):
                    c = o + (z * ny + y) * nx + x
                    if cell_start[c + 1] == cell_start[c]:
                        continue
                    for zz in range(max(z - 1, 0), min(z + 2, nz)):
                        for yy in range(max(y - 1, 0), min(y + 2, ny)):
                            for xx in range(max(x - 1, 0), min(x + 2, nx)):
                                near[o + (zz * ny + yy) * nx + xx] = 1
    return near


@njit(cache=True)
def walls_static(wall_type, wall_origin, wall_R, wall_ref, static):
    """static[w] = 1 where wall w has not moved since the last rebuild (culling applies);
    an analytic rotor (type 3) counts as static while it only turns about its own axis
    (its culling is by distance from that axis; the axis may drift by round-off as the
    turns are re-orthonormalised: 1e-9 rad tilts it by 1e-10 m at 0.1 m)."""
    for w in range(wall_origin.shape[0]):
        same = 1
        for k in range(3):
            if wall_origin[w, k] != wall_ref[w, k]:
                same = 0
            for c in range(3):
                d = wall_R[w, k, c] - wall_ref[w, 3 + 3 * k + c]
                if wall_type[w] == 3:
                    if c == 1 and abs(d) > 1e-9:
                        same = 0
                elif d != 0.0:
                    same = 0
        static[w] = same


@njit(cache=True, inline="always")
def _log_impact(ev_n, ev_int, ev_f, c, ev_cap, step_no, i, other, speed, energy):
    k = ev_n[c]
    if k < ev_cap:
        ev_int[c, k, 0] = step_no
        ev_int[c, k, 1] = i
        ev_int[c, k, 2] = other
        ev_f[c, k, 0] = speed
        ev_f[c, k, 1] = energy
    ev_n[c] = k + 1


@njit(cache=True, parallel=True)
def gather_kick(dt, pos, vel, omega, radius, mass, inertia, mat, active, force, torque,
                pair_start, rev_start, rev_pair, pf, pti, ptj, pe,
                bond_start, bond_rev_start, bond_rev, bf, bti, btj, be,
                wall_type, wall_mat, wall_origin, wall_R, wall_vel, wall_omega, wall_param,
                tri, grid_lo, grid_cell, grid_dims, grid_off, cell_start, cell_tris, wall_hist,
                Estar_t, Gstar_t, cdamp_t, mu_t, mur_t, gravity, ext_force, local_damping, track,
                wall_f_ch, wall_t_ch, energy_ch, kick, near, static,
                rec, ponset, pair_i, pair_j, ev_n, ev_int, ev_f, step_no,
                check, health_ch, drift, quat, x_ref, d2_ch):
    """Sum the pair, bond and wall forces per particle (fixed chunks, no write conflicts),
    add gravity, external forces and damping, and kick. Bond rows come from ``live_bonds``
    (bond_start, bond_rev_start / bond_rev: positions in its list, rows of bf, bti, btj, be). With ``rec``, every impact (a
    contact that starts with the surfaces approaching, see pair_forces; wall_hist[i, w, 3]
    is 1 while i touches wall w) is logged in its chunk's rows of ev_int (step_no,
    particle, partner: j, or -1 - wall) and ev_f (approach speed m/s, specific impact
    energy J/kg: 0.5 u^2 with u the particle's approach speed in the pair's centre of mass
    frame, m_j / (m_i + m_j) of the approach speed, all of it against a wall); ev_n counts
    them per chunk (past the buffer's end: counted, not written).

    Two jobs of the next kernels are done here, particle by particle, to save their
    parallel regions (each costs ~8 us of fork and join on 2 threads, about the work of one
    at ~1,000 particles): with ``check``, the health check of the end-of-step state
    (health_ch[c] = kinetic energy, 1 if anything is not finite, largest squared step
    displacement over radius, as ``kinetic_check``); with ``drift`` (and ``kick``), the next
    step's half kick and drift (``_kick_drift_one``, d2_ch[c] = the chunk's largest squared
    displacement since the last build). Each particle's arithmetic is that of the separate
    kernels, so trajectories are bit for bit the same."""
    n = pos.shape[0]
    nw = wall_type.shape[0]
    ev_cap = ev_int.shape[1]
    bufs = np.empty((N_CHUNKS, MAX_WALL_CONTACTS, 7))
    for it in prange(N_CHUNKS):
        c = spread(it, N_CHUNKS)
        a = c * n // N_CHUNKS
        b = (c + 1) * n // N_CHUNKS
        buf = bufs[c]
        # the chunk's wall loads cleared only where not already zero: most chunks touch no
        # wall or one (72 of 1,024 chunk-wall slots in the mill at 0.1 s), and a store dirties
        # the line, which the serial sum in run_steps then fetches from this core
        for w in range(nw):
            for k in range(3):
                if wall_f_ch[c, w, k] != 0.0:
                    wall_f_ch[c, w, k] = 0.0
                if wall_t_ch[c, w, k] != 0.0:
                    wall_t_ch[c, w, k] = 0.0
        for k in range(N_ENERGY):
            if energy_ch[c, k] != 0.0:
                energy_ch[c, k] = 0.0
        ke_c = 0.0
        bad_c = 0.0
        fast_c = 0.0
        d2_c = 0.0
        for i in range(a, b):
            if active[i] == 0:
                continue
            fx = 0.0
            fy = 0.0
            fz = 0.0
            tx = 0.0
            ty = 0.0
            tz = 0.0
            for p in range(pair_start[i], pair_start[i + 1]):
                fx += pf[p, 0]
                fy += pf[p, 1]
                fz += pf[p, 2]
                tx += pti[p, 0]
                ty += pti[p, 1]
                tz += pti[p, 2]
                if track:
                    energy_ch[c, 0] += pe[p, 0]
                    energy_ch[c, 1] += pe[p, 1]
                    energy_ch[c, 2] += pe[p, 2]
                if rec and ponset[p] > 0.0:
                    j = pair_j[p]
                    u = ponset[p] * mass[j] / (mass[i] + mass[j])
                    _log_impact(ev_n, ev_int, ev_f, c, ev_cap, step_no, i, j, ponset[p], 0.5 * u * u)
            for q in range(rev_start[i], rev_start[i + 1]):
                p = rev_pair[q]
                fx -= pf[p, 0]
                fy -= pf[p, 1]
                fz -= pf[p, 2]
                tx += ptj[p, 0]
                ty += ptj[p, 1]
                tz += ptj[p, 2]
                if rec and ponset[p] > 0.0:
                    j = pair_i[p]
                    u = ponset[p] * mass[j] / (mass[i] + mass[j])
                    _log_impact(ev_n, ev_int, ev_f, c, ev_cap, step_no, i, j, ponset[p], 0.5 * u * u)
            for q in range(bond_start[i], bond_start[i + 1]):
                fx += bf[q, 0]
                fy += bf[q, 1]
                fz += bf[q, 2]
                tx += bti[q, 0]
                ty += bti[q, 1]
                tz += bti[q, 2]
                if track:
                    energy_ch[c, 4] += be[q]
            for q in range(bond_rev_start[i], bond_rev_start[i + 1]):
                p = bond_rev[q]
                fx -= bf[p, 0]
                fy -= bf[p, 1]
                fz -= bf[p, 2]
                tx += btj[p, 0]
                ty += btj[p, 1]
                tz += btj[p, 2]
            ri = radius[i]
            ni = near[i]
            for w in range(nw):
                if wall_type[w] < 0:
                    continue
                if static[w] != 0 and ((ni >> np.int64(w)) & 1) == 0:
                    continue  # out of reach until the next rebuild (its history is zero)
                m = sphere_wall_contacts(w, pos[i, 0], pos[i, 1], pos[i, 2], ri, wall_type,
                                         wall_origin, wall_R, wall_param, tri, grid_lo,
                                         grid_cell, grid_dims, grid_off, cell_start,
                                         cell_tris, buf)
                if m == 0:
                    # its history cleared, written only where it is not already zero (a
                    # store dirties the line: ~1,000 particle-wall pairs within reach a step)
                    if (wall_hist[i, w, 3] != 0.0 or wall_hist[i, w, 0] != 0.0
                            or wall_hist[i, w, 1] != 0.0 or wall_hist[i, w, 2] != 0.0):
                        wall_hist[i, w, 0] = 0.0
                        wall_hist[i, w, 1] = 0.0
                        wall_hist[i, w, 2] = 0.0
                        wall_hist[i, w, 3] = 0.0
                    continue
                touching = wall_hist[i, w, 3] != 0.0
                mw = wall_mat[w]
                mi = mat[i]
                one_way = wall_type[w] == 0 and wall_param[w, 3] > 0.5
                ox, oy, oz = wall_origin[w, 0], wall_origin[w, 1], wall_origin[w, 2]
                # end-of-step velocities for the energy ledger (see pair_forces)
                hv = 0.5 * dt / mass[i]
                hw = 0.5 * dt / inertia[i]
                wex = omega[i, 0] + hw * torque[i, 0]
                wey = omega[i, 1] + hw * torque[i, 1]
                wez = omega[i, 2] + hw * torque[i, 2]
                for s in range(m):
                    delta = buf[s, 0]
                    nx, ny, nz = buf[s, 1], buf[s, 2], buf[s, 3]
                    cx, cy, cz = buf[s, 4], buf[s, 5], buf[s, 6]
                    cix, ciy, ciz = cx - pos[i, 0], cy - pos[i, 1], cz - pos[i, 2]
                    a1, a2, a3 = _cross(omega[i, 0], omega[i, 1], omega[i, 2], cix, ciy, ciz)
                    g1, g2, g3 = _cross(wall_omega[w, 0], wall_omega[w, 1], wall_omega[w, 2],
                                        cx - ox, cy - oy, cz - oz)
                    uwx = wall_vel[w, 0] + g1
                    uwy = wall_vel[w, 1] + g2
                    uwz = wall_vel[w, 2] + g3
                    vx = vel[i, 0] + a1 - uwx
                    vy = vel[i, 1] + a2 - uwy
                    vz = vel[i, 2] + a3 - uwz
                    if one_way and vx * nx + vy * ny + vz * nz >= 0.0:
                        # a one-way plane (a check valve) only stops what comes at it
                        wall_hist[i, w, 0] = 0.0
                        wall_hist[i, w, 1] = 0.0
                        wall_hist[i, w, 2] = 0.0
                        wall_hist[i, w, 3] = 0.0
                        continue
                    if s == 0:
                        wall_hist[i, w, 3] = 1.0
                        if rec and not touching:
                            vn = -(vx * nx + vy * ny + vz * nz)  # n: wall -> sphere
                            if vn > 0.0:
                                _log_impact(ev_n, ev_int, ev_f, c, ev_cap, step_no, i, -1 - w,
                                            vn, 0.5 * vn * vn)
                    ex = ey = ez = 0.0
                    if track:
                        e1, e2, e3 = _cross(wex, wey, wez, cix, ciy, ciz)
                        ex = vel[i, 0] + hv * force[i, 0] + e1 - uwx
                        ey = vel[i, 1] + hv * force[i, 1] + e2 - uwy
                        ez = vel[i, 2] + hv * force[i, 2] + e3 - uwz
                    if s == 0:
                        h0, h1, h2 = wall_hist[i, w, 0], wall_hist[i, w, 1], wall_hist[i, w, 2]
                    else:
                        h0, h1, h2 = 0.0, 0.0, 0.0
                    fn, ftx, fty, ftz, hx, hy, hz, e_d, e_f = hertz_mindlin(
                        delta, nx, ny, nz, vx, vy, vz, ex, ey, ez, h0, h1, h2, Estar_t[mi, mw],
                        Gstar_t[mi, mw], ri, mass[i], cdamp_t[mi, mw], mu_t[mi, mw], dt,
                        track)
                    if s == 0:
                        wall_hist[i, w, 0] = hx
                        wall_hist[i, w, 1] = hy
                        wall_hist[i, w, 2] = hz
                    Fx = fn * nx + ftx
                    Fy = fn * ny + fty
                    Fz = fn * nz + ftz
                    t1, t2, t3 = _cross(cix, ciy, ciz, ftx, fty, ftz)
                    rwx = omega[i, 0] - wall_omega[w, 0]
                    rwy = omega[i, 1] - wall_omega[w, 1]
                    rwz = omega[i, 2] - wall_omega[w, 2]
                    cap = math.sqrt(rwx * rwx + rwy * rwy + rwz * rwz) * inertia[i] / dt if dt > 0.0 else 1e300
                    rx, ry, rz = rolling_torque(fn, mur_t[mi, mw], ri, rwx, rwy, rwz, cap)
                    fx += Fx
                    fy += Fy
                    fz += Fz
                    tx += t1 + rx
                    ty += t2 + ry
                    tz += t3 + rz
                    q1, q2, q3 = _cross(cx - ox, cy - oy, cz - oz, -Fx, -Fy, -Fz)
                    wall_f_ch[c, w, 0] -= Fx
                    wall_f_ch[c, w, 1] -= Fy
                    wall_f_ch[c, w, 2] -= Fz
                    wall_t_ch[c, w, 0] += q1 - rx
                    wall_t_ch[c, w, 1] += q2 - ry
                    wall_t_ch[c, w, 2] += q3 - rz
                    if track:
                        energy_ch[c, 0] += e_d
                        energy_ch[c, 1] += e_f
                        energy_ch[c, 2] += -(rx * (wex - wall_omega[w, 0]) + ry * (wey - wall_omega[w, 1])
                                             + rz * (wez - wall_omega[w, 2])) * dt
                        energy_ch[c, 5] += ((Fx * uwx + Fy * uwy + Fz * uwz)
                                            + rx * wall_omega[w, 0] + ry * wall_omega[w, 1]
                                            + rz * wall_omega[w, 2]) * dt
            mg = mass[i]
            fx += mg * gravity[0]
            fy += mg * gravity[1]
            fz += mg * gravity[2]
            if track:
                energy_ch[c, 6] += mg * (gravity[0] * vel[i, 0] + gravity[1] * vel[i, 1]
                                         + gravity[2] * vel[i, 2]) * dt
            # optional per-particle external force (N), e.g. a load on a test specimen
            fx += ext_force[i, 0]
            fy += ext_force[i, 1]
            fz += ext_force[i, 2]
            if track:
                energy_ch[c, 7] += (ext_force[i, 0] * vel[i, 0] + ext_force[i, 1] * vel[i, 1]
                                    + ext_force[i, 2] * vel[i, 2]) * dt
            if local_damping > 0.0:
                al = local_damping
                dfx = -al * abs(fx) * np.sign(vel[i, 0])
                dfy = -al * abs(fy) * np.sign(vel[i, 1])
                dfz = -al * abs(fz) * np.sign(vel[i, 2])
                dtx = -al * abs(tx) * np.sign(omega[i, 0])
                dty = -al * abs(ty) * np.sign(omega[i, 1])
                dtz = -al * abs(tz) * np.sign(omega[i, 2])
                if track:  # power at the end-of-step velocity (see pair_forces)
                    hv = 0.5 * dt / mass[i]
                    hw = 0.5 * dt / inertia[i]
                    energy_ch[c, 3] -= (dfx * (vel[i, 0] + hv * (fx + dfx))
                                        + dfy * (vel[i, 1] + hv * (fy + dfy))
                                        + dfz * (vel[i, 2] + hv * (fz + dfz))
                                        + dtx * (omega[i, 0] + hw * (tx + dtx))
                                        + dty * (omega[i, 1] + hw * (ty + dty))
                                        + dtz * (omega[i, 2] + hw * (tz + dtz))) * dt
                fx += dfx
                fy += dfy
                fz += dfz
                tx += dtx
                ty += dty
                tz += dtz
            force[i, 0] = fx
            force[i, 1] = fy
            force[i, 2] = fz
            torque[i, 0] = tx
            torque[i, 1] = ty
            torque[i, 2] = tz
            if kick:
                im = 0.5 * dt / mg
                ii = 0.5 * dt / inertia[i]
                vel[i, 0] += im * fx
                vel[i, 1] += im * fy
                vel[i, 2] += im * fz
                omega[i, 0] += ii * tx
                omega[i, 1] += ii * ty
                omega[i, 2] += ii * tz
            if check:
                e, ok, qf = _health_one(i, vel, omega, mass, inertia, pos, radius, dt)
                if not ok:
                    bad_c = 1.0
                ke_c += e
                if qf > fast_c:
                    fast_c = qf
            if drift:
                d = _kick_drift_one(i, dt, pos, vel, omega, quat, force, torque, mass,
                                    inertia, x_ref)
                if d > d2_c:
                    d2_c = d
        if check:
            health_ch[c, 0] = ke_c
            health_ch[c, 1] = bad_c
            health_ch[c, 2] = fast_c
        if drift:
            d2_ch[c] = d2_c


def no_fused_jobs():
    """gather_kick's last six arguments for a call that does neither the health check nor
    the next kick and drift (check, health_ch, drift, quat, x_ref, d2_ch)."""
    return (False, np.zeros((N_CHUNKS, 3)), False, np.zeros((0, 4)), np.zeros((0, 3)),
            np.zeros(N_CHUNKS))


@njit(cache=True, parallel=True)
def kinetic_check(vel, omega, mass, inertia, active, pos, radius, dt):
    """(kinetic energy J, all finite?, largest step displacement / radius) over active
    particles, in fixed chunks."""
    n = vel.shape[0]
    ke = np.zeros(N_CHUNKS)
    bad = np.zeros(N_CHUNKS)
    fast = np.zeros(N_CHUNKS)
    for c in prange(N_CHUNKS):
        a = c * n // N_CHUNKS
        b = (c + 1) * n // N_CHUNKS
        s = 0.0
        for i in range(a, b):
            if active[i] == 0:
                continue
            e, ok, q = _health_one(i, vel, omega, mass, inertia, pos, radius, dt)
            if not ok:
                bad[c] = 1.0
            s += e
            if q > fast[c]:
                fast[c] = q
        ke[c] = s
    return ke.sum(), bad.sum() == 0.0, math.sqrt(fast.max())


#: capture zone parameters (``capture_free``): origin (3), in-plane unit axes e1, e2 (3 + 3),
#: cylinder radius R (m), centre angle and half span of the arc (rad, from e1 towards e2),
#: band ratio k, half length along e1 x e2 (m, inf: unbounded), mode (CAPTURE_TAKE_FREE or
#: CAPTURE_MARK)
CAPTURE_PARAMS = 15
CAPTURE_TAKE_FREE = 0   # particles free of intact bonds are taken out in the band
CAPTURE_MARK = 1        # every active particle in the band is marked (its step noted), not taken out


@njit(cache=True, inline="always")
def in_capture_band(px, py, pz, r, zone):
    """Whether a sphere at (px, py, pz) of radius r has its surface within k r of the
    inside of the zone's cylinder arc: R - rho - r <= k r, the angle within the span, the
    axial coordinate within the half length (``CAPTURE_PARAMS``)."""
    dx = px - zone[0]
    dy = py - zone[1]
    dz = pz - zone[2]
    u = dx * zone[3] + dy * zone[4] + dz * zone[5]
    v = dx * zone[6] + dy * zone[7] + dz * zone[8]
    inner = zone[9] - (1.0 + zone[12]) * r  # the band's inner radius for this sphere
    if inner > 0.0 and u * u + v * v < inner * inner * (1.0 - 1e-9):
        return False  # well inside the band (the test below, without its square root)
    if zone[9] - math.sqrt(u * u + v * v) - r > zone[12] * r:
        return False
    ax = zone[4] * zone[8] - zone[5] * zone[7]
    ay = zone[5] * zone[6] - zone[3] * zone[8]
    az = zone[3] * zone[7] - zone[4] * zone[6]
    if abs(dx * ax + dy * ay + dz * az) > zone[13]:
        return False
    d = math.atan2(v, u) - zone[10]
    d = (d + math.pi) % (2.0 * math.pi) - math.pi
    return abs(d) <= zone[11]


@njit(cache=True)
def capture_free(pos, vel, omega, force, torque, radius, active, zone, live, bond_intact,
                 bond_start, bond_rev_start, bond_rev, captured_step, step_no):
    """Take out, at step ``step_no``, every active particle with no intact bond that is in
    the zone's band (``in_capture_band``): active = 0, velocities and loads zeroed (as
    ``Simulation.deactivate``), ``captured_step[i] = step_no``. Bonds are read from the
    ``live_bonds`` lists (a bond broken since their refresh is listed with intact = 0).
    In the CAPTURE_MARK mode every active particle in the band, bonded or not, only gets
    ``captured_step[i] = step_no`` (a visit, for a screen that takes part of a particle's
    material: the mill's sub-grid fines) and stays.
    Serial and position-only, so the result does not depend on the thread count."""
    mark = zone[14] == CAPTURE_MARK
    for i in range(pos.shape[0]):
        if active[i] == 0 or not in_capture_band(pos[i, 0], pos[i, 1], pos[i, 2], radius[i], zone):
            continue
        if mark:
            captured_step[i] = step_no
            continue
        bonded = False
        for q in range(bond_start[i], bond_start[i + 1]):
            if bond_intact[live[q]] != 0:
                bonded = True
                break
        for q in range(bond_rev_start[i], bond_rev_start[i + 1]):
            if bond_intact[live[bond_rev[q]]] != 0:
                bonded = True
                break
        if bonded:
            continue
        active[i] = 0
        for k in range(3):
            vel[i, k] = 0.0
            omega[i, k] = 0.0
            force[i, k] = 0.0
            torque[i, k] = 0.0
        captured_step[i] = step_no


@njit(cache=True)
def run_steps(nsteps, dt, time, skin, check_every, ke_limit,
              pos, vel, omega, quat, force, torque, radius, mass, inertia, mat, active, x_ref,
              pair_start, pair_j, pair_i, pair_hist, rev_start, rev_pair,
              bond_i, bond_j, bond_intact, bond_rb, bond_kn, bond_ks, bond_sc, bond_tc,
              bond_fn, bond_fs, bond_mn, bond_mb, bond_nrm, bond_sigma, bond_tau,
              bond_break_time, bond_break_mode,
              wall_type, wall_mat, wall_origin, wall_R, wall_vel, wall_omega, wall_param,
              tri, grid_lo, grid_cell, grid_dims, grid_off, cell_start, cell_tris, cell_near,
              wall_hist, wall_force, wall_torque, wall_impulse, wall_angular_impulse,
              Estar_t, Gstar_t, cdamp_t, mu_t, mur_t, gravity, ext_force, local_damping, track,
              energy, wall_near, wall_ref, cull_walls, rec, ev_n, ev_int, ev_f, ev_room, step0,
              capture_zone, captured_step):
    """Advance nsteps. Returns (status, steps_done, rebuilds, pair arrays...).

    With ``rec`` the impacts are logged into ev_n / ev_int / ev_f (gather_kick; step
    numbers from step0 + 1), and the call ends early, after a whole step, once a chunk's
    log has fewer than ev_room free rows (the caller empties it and goes on).

    With a ``capture_zone`` (CAPTURE_PARAMS values; none: an empty array) particles free of
    intact bonds that reach it are taken out after each step's drift (``capture_free``)."""
    n = pos.shape[0]
    capture = capture_zone.shape[0] == CAPTURE_PARAMS
    nw = wall_type.shape[0]
    nb = bond_i.shape[0]
    npair = pair_j.shape[0]
    pf = np.zeros((npair, 3))
    pti = np.zeros((npair, 3))
    ptj = np.zeros((npair, 3))
    pe = np.zeros((npair, 3))
    ponset = np.zeros(npair if rec else 0)
    ev_cap = ev_int.shape[1]
    # the intact bonds, refreshed at every rebuild (see live_bonds)
    live, bond_start, bond_rev_start, bond_rev = live_bonds(n, bond_i, bond_j, bond_intact)
    nl = live.shape[0]
    bf = np.zeros((nl, 3))
    bti = np.zeros((nl, 3))
    btj = np.zeros((nl, 3))
    be = np.zeros(nl)
    wall_f_ch = np.zeros((N_CHUNKS, nw, 3))
    wall_t_ch = np.zeros((N_CHUNKS, nw, 3))
    energy_ch = np.zeros((N_CHUNKS, N_ENERGY))
    rebuilds = 0
    status = STATUS_OK
    done = 0
    half_skin_sq = (0.5 * skin) ** 2
    static = np.zeros(nw, np.uint8)
    health_ch = np.zeros((N_CHUNKS, 3))
    d2_ch = np.zeros(N_CHUNKS)
    drifted = False  # the previous step's gather did this step's kick and drift
    for step in range(nsteps):
        if drifted:
            d2 = d2_ch.max()
        else:
            d2 = kick_drift_displacement(dt, pos, vel, omega, quat, force, torque, mass,
                                         inertia, active, x_ref)
        if capture:
            capture_free(pos, vel, omega, force, torque, radius, active, capture_zone, live,
                         bond_intact, bond_start, bond_rev_start, bond_rev, captured_step,
                         step0 + step + 1)
        move_walls(dt, wall_origin, wall_R, wall_vel, wall_omega)
        time += dt
        if d2 > half_skin_sq:
            new_start, new_j, new_i = build_pairs(pos, radius, active, skin)
            pair_hist = transfer_history(pair_start, pair_j, pair_hist, new_start, new_j, new_i)
            pair_start, pair_j, pair_i = new_start, new_j, new_i
            rev_start, rev_pair = build_reverse(n, pair_j)
            npair = pair_j.shape[0]
            # not zeroed: pair_forces writes every row before the gather reads it (pe only
            # read, and written, with track)
            pf = np.empty((npair, 3))
            pti = np.empty((npair, 3))
            ptj = np.empty((npair, 3))
            pe = np.empty((npair, 3))
            ponset = np.empty(npair if rec else 0)
            x_ref[:, :] = pos
            rebuilds += 1
            wall_reach(pos, radius, active, skin if cull_walls else -1.0, wall_type, wall_origin,
                       wall_R, wall_param, grid_lo, grid_cell, grid_dims, grid_off, cell_start,
                       cell_near, wall_near, wall_ref)
            if nl > 0 and nl != live_count(bond_intact):
                live, bond_start, bond_rev_start, bond_rev = live_bonds(n, bond_i, bond_j,
                                                                        bond_intact)
                nl = live.shape[0]
                bf = np.empty((nl, 3))  # every row written by bond_forces (see pf above)
                bti = np.empty((nl, 3))
                btj = np.empty((nl, 3))
                be = np.empty(nl)
        walls_static(wall_type, wall_origin, wall_R, wall_ref, static)
        # health check every check_every steps and at the end of every call: a chunk
        # shorter than check_every (or its tail) was never checked, so a blown-up state
        # could pass as the next chunk's "last good" snapshot
        check = check_every > 0 and ((step + 1) % check_every == 0 or step + 1 == nsteps)
        # the next step's kick and drift in this gather, except after the last step and
        # with the impact log (which may end the call after any step)
        drifted = step + 1 < nsteps and not rec
        pair_forces(dt, pos, vel, omega, force, torque, radius, mass, inertia, mat, active,
                    pair_start, pair_i, pair_j, pair_hist, pf, pti, ptj, pe,
                    Estar_t, Gstar_t, cdamp_t, mu_t, mur_t, track, rec, ponset)
        bond_forces(dt, time, pos, vel, omega, radius, bond_i, bond_j, bond_intact,
                    bond_rb, bond_kn, bond_ks, bond_sc, bond_tc,
                    bond_fn, bond_fs, bond_mn, bond_mb, bond_nrm, bond_sigma, bond_tau,
                    bond_break_time, bond_break_mode, live, bond_start, bf, bti, btj, be)
        gather_kick(dt, pos, vel, omega, radius, mass, inertia, mat, active, force, torque,
                    pair_start, rev_start, rev_pair, pf, pti, ptj, pe,
                    bond_start, bond_rev_start, bond_rev, bf, bti, btj, be,
                    wall_type, wall_mat, wall_origin, wall_R, wall_vel, wall_omega, wall_param,
                    tri, grid_lo, grid_cell, grid_dims, grid_off, cell_start, cell_tris,
                    wall_hist, Estar_t, Gstar_t, cdamp_t, mu_t, mur_t, gravity, ext_force,
                    local_damping, track, wall_f_ch, wall_t_ch, energy_ch, True, wall_near, static,
                    rec, ponset, pair_i, pair_j, ev_n, ev_int, ev_f, step0 + step + 1,
                    check, health_ch, drifted, quat, x_ref, d2_ch)
        for w in range(nw):
            for k in range(3):
                sf = 0.0
                st = 0.0
                for c in range(N_CHUNKS):
                    sf += wall_f_ch[c, w, k]
                    st += wall_t_ch[c, w, k]
                wall_force[w, k] = sf
                wall_torque[w, k] = st
                wall_impulse[w, k] += sf * dt
                wall_angular_impulse[w, k] += st * dt
        if track:
            for k in range(N_ENERGY):
                s = 0.0
                for c in range(N_CHUNKS):
                    s += energy_ch[c, k]
                energy[k] += s
        done += 1
        full = False  # an impact log about to overflow: end the call here
        if rec:
            for c in range(N_CHUNKS):
                if ev_n[c] > ev_cap - ev_room:
                    full = True
        if check or (full and check_every > 0):
            if check:
                ke = health_ch[:, 0].sum()
                finite = health_ch[:, 1].sum() == 0.0
                step_over_r = math.sqrt(health_ch[:, 2].max())
            else:
                ke, finite, step_over_r = kinetic_check(vel, omega, mass, inertia, active, pos,
                                                        radius, dt)
            if not finite:
                status = STATUS_NONFINITE
                break
            if ke > ke_limit:
                status = STATUS_RUNAWAY
                break
            # a particle that moves more than its radius in one step has jumped past any
            # contact it could have had: the integration has blown up (with finite
            # numbers: an exploding run could otherwise reach 1e120 m unnoticed)
            if step_over_r > 1.0:
                status = STATUS_TOO_FAST
                break
        if full:
            break
    return status, done, rebuilds, time, pair_start, pair_j, pair_i, pair_hist, rev_start, rev_pair


@njit(cache=True)
def stored_energy(pos, radius, mass, active, pair_i, pair_j, pair_hist, mat, Estar_t, Gstar_t,
                  bond_intact, bond_rb, bond_kn, bond_ks, bond_fn, bond_fs, bond_mn, bond_mb):
    """(contact normal + tangential elastic energy, bond elastic energy) in J."""
    ec = 0.0
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        if active[i] == 0 or active[j] == 0:
            continue
        d = math.sqrt((pos[i, 0] - pos[j, 0]) ** 2 + (pos[i, 1] - pos[j, 1]) ** 2
                      + (pos[i, 2] - pos[j, 2]) ** 2)
        delta = radius[i] + radius[j] - d
        if delta <= 0.0:
            continue
        Rs = radius[i] * radius[j] / (radius[i] + radius[j])
        E = Estar_t[mat[i], mat[j]]
        G = Gstar_t[mat[i], mat[j]]
        ec += 8.0 / 15.0 * E * math.sqrt(Rs) * delta ** 2.5
        St = 8.0 * G * math.sqrt(Rs * delta)
        ec += 0.5 * St * (pair_hist[p, 0] ** 2 + pair_hist[p, 1] ** 2 + pair_hist[p, 2] ** 2)
    eb = 0.0
    for b in range(bond_intact.shape[0]):
        if bond_intact[b] == 0:
            continue
        eb += bond_energy(bond_fn[b], bond_fs[b, 0], bond_fs[b, 1], bond_fs[b, 2], bond_mn[b],
                          bond_mb[b, 0], bond_mb[b, 1], bond_mb[b, 2], bond_rb[b],
                          bond_kn[b], bond_ks[b])
    return ec, eb
