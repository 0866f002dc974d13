"""Cell-grid neighbour search with a Verlet skin.

The pair list holds every active pair (i < j) whose surfaces are closer than ``skin``
when the list is built. Pairs are grouped by ``i`` (CSR offsets ``pair_start``) and sorted
by ``j`` inside a group, so a pair is found by binary search: that is how tangential contact
history is carried from an old list to a new one. A second CSR (``rev_start``/``rev_pair``)
lists, for every particle, the pairs where it is the ``j`` side; together they let each
particle gather its pair forces without write conflicts (deterministic for any thread count).

All functions are numba kernels: they are called from the time-step loop.
"""
import math

import numpy as np
from numba import njit, prange

from model.engine.chunks import N_CHUNKS, spread

MAX_CELLS = 4_000_000


@njit(cache=True, inline="always")
def _usable(pos, active, i):
    """Active and at a finite position. A particle at NaN/inf (a blown-up run) is left out
    of the search: binning it would index outside the grid (memory corruption); the run's
    health check reports it."""
    return active[i] != 0 and math.isfinite(pos[i, 0]) and math.isfinite(pos[i, 1]) \
        and math.isfinite(pos[i, 2])


@njit(cache=True)
def _grid_geometry(pos, radius, active, skin):
    n = pos.shape[0]
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    rmax = 0.0
    for i in range(n):
        if not _usable(pos, active, i):
            continue
        for k in range(3):
            if pos[i, k] < lo[k]:
                lo[k] = pos[i, k]
            if pos[i, k] > hi[k]:
                hi[k] = pos[i, k]
        if radius[i] > rmax:
            rmax = radius[i]
    cell = 2.0 * rmax + skin
    dims = np.ones(3, dtype=np.int64)
    if lo[0] > hi[0]:  # no active particle
        lo[:] = 0.0
        return lo, cell, dims
    while True:  # in floating point: a huge (finite) extent must not overflow an int
        total = 1.0
        for k in range(3):
            total *= math.floor((hi[k] - lo[k]) / cell) + 1.0
        if total <= MAX_CELLS:
            break
        cell *= 1.25
    for k in range(3):
        dims[k] = max(1, int((hi[k] - lo[k]) / cell) + 1)
    return lo, cell, dims


@njit(cache=True)
def _bin_particles(pos, active, lo, cell, dims):
    n = pos.shape[0]
    ncell = dims[0] * dims[1] * dims[2]
    cell_of = np.empty(n, dtype=np.int64)
    counts = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        if not _usable(pos, active, i):
            cell_of[i] = -1
            continue
        cx = min(dims[0] - 1, int((pos[i, 0] - lo[0]) / cell))
        cy = min(dims[1] - 1, int((pos[i, 1] - lo[1]) / cell))
        cz = min(dims[2] - 1, int((pos[i, 2] - lo[2]) / cell))
        c = (cz * dims[1] + cy) * dims[0] + cx
        cell_of[i] = c
        counts[c + 1] += 1
    for c in range(ncell):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell_of[i]
        if c >= 0:
            order[fill[c]] = i
            fill[c] += 1
    return cell_of, counts, order


@njit(cache=True)
def _scan_neighbours(i, pos, radius, skin, lo, cell, dims, cell_start, order, out, write):
    """Count (write=False) or store (write=True) the partners j > i of particle i. The
    particles are binned in cell order (x fastest), so the three cells x-1..x+1 of each of
    the nine rows around i are one run of ``order``: 9 lookups instead of 27."""
    cx = min(dims[0] - 1, int((pos[i, 0] - lo[0]) / cell))
    cy = min(dims[1] - 1, int((pos[i, 1] - lo[1]) / cell))
    cz = min(dims[2] - 1, int((pos[i, 2] - lo[2]) / cell))
    x0 = max(cx - 1, 0)
    x1 = min(cx + 1, dims[0] - 1)
    m = 0
    for dz in range(-1, 2):
        z = cz + dz
        if z < 0 or z >= dims[2]:
            continue
        for dy in range(-1, 2):
            y = cy + dy
            if y < 0 or y >= dims[1]:
                continue
            row = (z * dims[1] + y) * dims[0]
            for s in range(cell_start[row + x0], cell_start[row + x1 + 1]):
                j = order[s]
                if j <= i:
                    continue
                ddx = pos[j, 0] - pos[i, 0]
                ddy = pos[j, 1] - pos[i, 1]
                ddz = pos[j, 2] - pos[i, 2]
                cut = radius[i] + radius[j] + skin
                if ddx * ddx + ddy * ddy + ddz * ddz < cut * cut:
                    if write and m < out.shape[0]:
                        out[m] = j
                    m += 1
    return m


SCAN_WIDTH = 32  # partners stored per particle in the single scan; more: a second scan


@njit(cache=True, parallel=True)
def build_pairs(pos, radius, active, skin):
    """Return (pair_start[n+1], pair_j[P], pair_i[P]) for all active pairs within skin.

    One scan stores up to SCAN_WIDTH partners of each particle in a scratch row; the few
    particles with more are scanned again into their place in the list. Each particle's
    partners are sorted by j, so the list does not depend on the scan order. Both scans
    take the particles by the chunks of ``model.engine.chunks`` in ``spread`` order, as the
    other kernels do: a plain split of the particle range in halves gives one thread most
    of the work where the dense bonded clusters and the sparse fragments lie apart in it
    (the mill's segments are numbered in feed order)."""
    n = pos.shape[0]
    lo, cell, dims = _grid_geometry(pos, radius, active, skin)
    cell_of, cell_start, order = _bin_particles(pos, active, lo, cell, dims)
    counts = np.zeros(n + 1, dtype=np.int64)
    scratch = np.empty((n, SCAN_WIDTH), dtype=np.int32)
    for it in prange(N_CHUNKS):
        c = spread(it, N_CHUNKS)
        for i in range(c * n // N_CHUNKS, (c + 1) * n // N_CHUNKS):
            if _usable(pos, active, i):
                counts[i + 1] = _scan_neighbours(i, pos, radius, skin, lo, cell, dims,
                                                 cell_start, order, scratch[i], True)
    for i in range(n):
        counts[i + 1] += counts[i]
    npair = counts[n]
    pair_j = np.empty(npair, dtype=np.int32)
    pair_i = np.empty(npair, dtype=np.int32)
    for it in prange(N_CHUNKS):
        c = spread(it, N_CHUNKS)
        for i in range(c * n // N_CHUNKS, (c + 1) * n // N_CHUNKS):
            a = counts[i]
            b = counts[i + 1]
            if b > a:
                seg = pair_j[a:b]
                if b - a <= SCAN_WIDTH:
                    for u in range(b - a):
                        seg[u] = scratch[i, u]
                else:
                    _scan_neighbours(i, pos, radius, skin, lo, cell, dims, cell_start, order,
                                     seg, True)
                # insertion sort: segments are short
                for u in range(1, b - a):
                    v = seg[u]
                    w = u - 1
                    while w >= 0 and seg[w] > v:
                        seg[w + 1] = seg[w]
                        w -= 1
                    seg[w + 1] = v
                for u in range(a, b):
                    pair_i[u] = i
    return counts, pair_j, pair_i


@njit(cache=True)
def build_reverse(n, pair_j):
    """CSR over j: rev_start[n+1], rev_pair[P] (pair indices where particle is j)."""
    npair = pair_j.shape[0]
    rev_start = np.zeros(n + 1, dtype=np.int64)
    for p in range(npair):
        rev_start[pair_j[p] + 1] += 1
    for k in range(n):
        rev_start[k + 1] += rev_start[k]
    fill = rev_start[:-1].copy()
    rev_pair = np.empty(npair, dtype=np.int64)
    for p in range(npair):
        j = pair_j[p]
        rev_pair[fill[j]] = p
        fill[j] += 1
    return rev_start, rev_pair


@njit(cache=True, parallel=True)
def transfer_history(old_start, old_j, old_hist, new_start, new_j, new_i):
    """Copy the per-pair history rows of pairs present in both lists; new pairs get zeros.
    The new pairs are taken by the particle chunks (new_start), as the pair kernel takes
    them, so each thread writes the rows that it works on next."""
    npair = new_j.shape[0]
    width = old_hist.shape[1]
    hist = np.zeros((npair, width))
    n = new_start.shape[0] - 1
    for it in prange(N_CHUNKS):
        c = spread(it, N_CHUNKS)
        for p in range(new_start[c * n // N_CHUNKS], new_start[(c + 1) * n // N_CHUNKS]):
            i = new_i[p]
            j = new_j[p]
            if i + 1 >= old_start.shape[0]:
                continue
            a = old_start[i]
            b = old_start[i + 1]
            while a < b:  # binary search for j in old_j[a:b]
                mid = (a + b) // 2
                if old_j[mid] < j:
                    a = mid + 1
                else:
                    b = mid
            if a < old_start[i + 1] and old_j[a] == j:
                for k in range(width):
                    hist[p, k] = old_hist[a, k]
    return hist


def brute_force_pairs(pos, radius, active, skin):
    """Reference O(n^2) search used by the tests: set of (i, j) with i < j."""
    idx = np.flatnonzero(active)
    out = set()
    for a, i in enumerate(idx):
        d = np.linalg.norm(pos[idx[a + 1:]] - pos[i], axis=1)
        cut = radius[i] + radius[idx[a + 1:]] + skin
        for j in idx[a + 1:][d < cut]:
            out.add((int(i), int(j)))
    return out


def _spread_bits3(x):
    """Spread the low 21 bits of x (uint64) to every third bit (Morton encoding)."""
    x = x & np.uint64(0x1FFFFF)
    x = (x | (x << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
    x = (x | (x << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
    x = (x | (x << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
    x = (x | (x << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
    x = (x | (x << np.uint64(2))) & np.uint64(0x1249249249249249)
    return x


def spatial_order(positions_m, cell_m):
    """Permutation that puts particles in Morton (Z-curve) order of cells of size ``cell_m``.

    Particles numbered this way have their neighbours at nearby indices, so the kernels'
    contiguous index ranges are compact regions of space: better cache use on one thread and
    little traffic between the threads' caches on several (bonded_cylinder: 1.1x on one
    thread, 1.5x on two, against the packer's random order). Stable: ties keep their order.
    """
    p = np.asarray(positions_m, float)
    if len(p) == 0:
        return np.zeros(0, np.int64)
    if not cell_m > 0:
        raise ValueError(f"cell_m = {cell_m!r} is outside the allowed range (0, inf)")
    q = np.floor((p - p.min(axis=0)) / cell_m).astype(np.int64)
    q = np.minimum(q, 0x1FFFFF).astype(np.uint64)
    key = (_spread_bits3(q[:, 0]) | (_spread_bits3(q[:, 1]) << np.uint64(1))
           | (_spread_bits3(q[:, 2]) << np.uint64(2)))
    return np.argsort(key, kind="stable")
