"""Build the FMU into OUT and step it once in a fresh process (started by conftest in the
background): the bundle's numba kernels compile into the FMU cache the tests use. Its exit
status goes into OUT/warm.rc, which the tests (in pytest-xdist's workers too) wait for.

    python tests/warm_fmu.py OUT
"""
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

STEP = f"""
import sys
sys.path.append({str(REPO)!r})
from cosim.fmu_driver import exit_after_fmu, run_fmpy
r = run_fmpy(sys.argv[1], {{"segment_pool": 1}},
             [(0.0, {{"rotor_speed_rpm": 2840.0, "feed_rate_kg_s": 1.0}}),
              (0.003, {{"feed_rate_kg_s": 0.0}})], stop_time_s=0.006, step_s=1e-3)
print("warm-up:", r["status"], f"{{r['wall_s']:.1f}} s", flush=True)
exit_after_fmu(0 if r["status"] == "ok" else 1)
"""


def main(out):
    out = Path(out)
    r = subprocess.run([sys.executable, "-m", "fmu.build", "--out", str(out)], cwd=REPO)
    if r.returncode:
        return r.returncode
    return subprocess.run([sys.executable, "-c", STEP, str(out / "AstragalusHammerMill.fmu")],
                          cwd=out).returncode


def run(out):
    """``main``, then its exit status into OUT/warm.rc (written whole: the tests' processes
    wait for that file)."""
    rc = 1
    try:
        rc = main(out)
    finally:
        tmp = Path(out) / "warm.rc.tmp"
        tmp.write_text(str(rc))
        os.replace(tmp, Path(out) / "warm.rc")
    return rc


if __name__ == "__main__":
    sys.exit(run(sys.argv[1]))
