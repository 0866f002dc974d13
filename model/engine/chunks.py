"""The fixed chunks that every parallel kernel splits the particles into, and the order in
which the threads take them (``spread``). A kernel that loops ``for it in prange(N_CHUNKS)``
over ``spread(it, N_CHUNKS)`` gives each thread the same particles in every kernel of a
step, and each chunk keeps its own partial sums, so results do not depend on the thread
count."""
import numpy as np
from numba import njit

N_CHUNKS = 128  # a power of two (see spread)
SPREAD_BLOCK = 8  # chunks a thread takes in a row (see spread)


@njit(cache=True, inline="always")
def spread(it, m):
    """The chunk that parallel iteration ``it`` of ``m`` works on: runs of SPREAD_BLOCK
    neighbouring chunks, the runs in bit-reversed order (m / SPREAD_BLOCK a power of two,
    else the natural order). numba splits a prange into one contiguous block of iterations
    per thread; reversed runs give every thread chunks from all over the particle (or bond)
    range, so a thread is not left with the inactive particles of parked or discharged
    segments, which lie together, while within a run a thread walks memory forwards (one
    chunk at a time in bit-reversed order cost 1.3x in the gather on one thread). Each
    chunk keeps its own partial sums, so the results are those of any other order, bit for
    bit, for every thread count."""
    x = np.int64(it)  # a prange index can be unsigned: int64 + uint64 would unify to float
    mm = np.int64(m) // SPREAD_BLOCK
    if mm < 2 or (mm & (mm - 1)) != 0 or np.int64(m) % SPREAD_BLOCK != 0:
        return x
    k = x % SPREAD_BLOCK
    x = x // SPREAD_BLOCK
    r = np.int64(0)
    b = mm >> 1
    while b > 0:
        r = (r << 1) | (x & 1)
        x >>= 1
        b >>= 1
    return r * SPREAD_BLOCK + k
