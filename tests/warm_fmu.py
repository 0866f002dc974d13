"""Build the FMU into OUT and step it once in a fresh process (started by conftest in the
background): the bundle's numba kernels compile into the FMU cache the tests use.

    python tests/warm_fmu.py OUT
"""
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


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
