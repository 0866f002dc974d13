"""make bench's command line (model/bench.py): the mill cases take a time-step share, checked
before any run starts. (The benchmarks themselves are timed by ``make bench``, not here.)"""
import pytest

from model import bench
from model.validation import ParameterError


@pytest.mark.parametrize("bad", ["0.9", "0", "-0.1"])
def test_a_share_outside_its_range_is_refused_by_name(bad):
    with pytest.raises(ParameterError, match=r"time_step_fraction = .* outside the allowed range \(0, 0.5\]"):
        bench.main(["--cases", "mill", "--threads", "1", "--time-step-fraction", bad])


def test_the_machine_probe_reports_both_costs_and_restores_the_thread_count():
    import math

    import numba
    if numba.config.NUMBA_NUM_THREADS < 2:
        assert bench.machine_state() == dict(fork_join_us=None, cross_core_us_per_96kB=None)
        return
    numba.set_num_threads(1)
    try:
        m = bench.machine_state(reps=1)
        assert numba.get_num_threads() == 1  # the caller's setting is back
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert set(m) == {"fork_join_us", "cross_core_us_per_96kB"}
    assert m["fork_join_us"] > 0 and math.isfinite(m["fork_join_us"])
    # reading what the other core wrote can cost nothing where the two share a cache: only
    # a number is asked of it
    assert math.isfinite(m["cross_core_us_per_96kB"])
