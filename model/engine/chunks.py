"""The fixed chunks that every parallel kernel splits the particles into, and the order in
which the threads take them (``spread``). A kernel that loops ``for it in prange(N_CHUNKS)``
over ``spread(it, N_CHUNKS)`` gives each thread the same particles in every kernel of a
step, and each chunk keeps its own partial sums, so results do not depend on the thread
count. The pair and bond kernels take their pairs and bonds by the same chunks (``run_chunks``
for the bonds' blocks), so a thread computes the contacts of the particles that it gathers
and drifts itself: a cache line that the other core wrote costs a transfer between the cores
(~7 us per 96 kB on this 2-vCPU VM, 35 us in its "far" state; before, ~40 % of
the mill's pairs and bonds were computed on one thread and gathered on the other, now 12 % and
7 %, README "speed, eighth round")."""
import numpy as np
from numba import njit

N_CHUNKS = 128  # a power of two (see spread)
SPREAD_BLOCK = 16  # chunks a thread takes in a row (see spread; 8 left the mill's bonds
                  # 449 / 641 between 2 threads once taken by chunks, 16 gives 519 / 571)
N_RUNS = N_CHUNKS // SPREAD_BLOCK  # runs of SPREAD_BLOCK chunks (see run_chunks)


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


@njit(cache=True, inline="always")
def run_chunks(u):
    """The first chunk of run ``u`` of N_RUNS: iteration u of ``prange(N_RUNS)`` takes the
    SPREAD_BLOCK chunks that iterations u * SPREAD_BLOCK ... of ``prange(N_CHUNKS)`` take
    (through ``spread``), so with a thread count that divides N_RUNS a kernel over runs
    gives each thread the particles that it has in the kernels over chunks."""
    return spread(np.int64(u) * SPREAD_BLOCK, N_CHUNKS)
