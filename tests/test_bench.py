"""make bench's command line (model/bench.py): the mill cases take a time-step share, checked
before any run starts. (The benchmarks themselves are timed by ``make bench``, not here.)"""
import pytest

from model import bench
from model.validation import ParameterError


@pytest.mark.parametrize("bad", ["0.9", "0", "-0.1"])
def test_a_share_outside_its_range_is_refused_by_name(bad):
    with pytest.raises(ParameterError, match=r"time_step_fraction = .* outside the allowed range \(0, 0.5\]"):
        bench.main(["--cases", "mill", "--threads", "1", "--time-step-fraction", bad])
