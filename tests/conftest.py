"""Shared test fixtures. FMU tests: the FMU is built once per session in a subprocess (``python -m fmu.build``) and
every run happens in a fresh Python process, as an importer would load it (building and
loading in one process would run the source tree, not the FMU).

The FMU's per-user cache (bundled model package, numba kernels, packings) is pointed at
``<repo>/.cache/fmu`` so that test sessions on one machine pay numba's compile cost once.
When a session will use the FMU, it is built and stepped once in a background process as
soon as the tests are collected (``tests/warm_fmu.py``): on a fresh clone that compiles the
bundle's kernels (~3 min of one core) while the first tests run, instead of inside the first
FMU test; ``fmu_path`` waits for it and hands out the FMU it built."""
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FMU_CACHE = REPO / ".cache" / "fmu"


def fmu_env(**extra):
    env = dict(os.environ)
    env["ASTRAMILL_FMU_CACHE"] = str(FMU_CACHE)
    for k in ("PYTHONPATH", "NUMBA_CACHE_DIR", "ASTRAMILL_NUMBA_CACHE_BASE"):
        env.pop(k, None)  # set by this process's own import of the model package
    env.update(extra)
    return env


_WARM = {}


def pytest_collection_modifyitems(session, config, items):
    """Run the modules that use the FMU last (each module kept whole and in order, so its
    module fixtures are set up once): the other tests run while the background warm-up
    compiles the bundle's kernels, instead of the first FMU test waiting for it with one
    core idle (227 s of a 1,003 s run in session 17, when the FMU studies came third)."""
    uses = {item.module.__name__ for item in items
            if "fmu_path" in getattr(item, "fixturenames", ())}
    items.sort(key=lambda item: item.module.__name__ in uses)   # stable: order kept


def pytest_collection_finish(session):
    """Start the FMU's build and warm-up in the background if a collected test needs it."""
    if session.config.option.collectonly or not any(
            "fmu_path" in getattr(item, "fixturenames", ()) for item in session.items):
        return
    out = Path(tempfile.mkdtemp(prefix="astramill_fmu_"))
    log = open(out / "warm.log", "w")
    _WARM.update(out=out, log=log, proc=subprocess.Popen(
        [sys.executable, str(REPO / "tests" / "warm_fmu.py"), str(out)], cwd=REPO,
        env=fmu_env(), stdout=log, stderr=subprocess.STDOUT))


def pytest_sessionfinish(session):
    proc = _WARM.pop("proc", None)
    if proc is not None:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        _WARM["log"].close()
        shutil.rmtree(_WARM["out"], ignore_errors=True)


@pytest.fixture(scope="session")
def fmu_path(tmp_path_factory):
    proc = _WARM.get("proc")
    if proc is not None:
        try:
            rc = proc.wait(timeout=900)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = None
        built = _WARM["out"] / "AstragalusHammerMill.fmu"
        if rc == 0 and built.exists():
            return built
        # the warm-up failed: build here, so that a failing build reports itself
    out = tmp_path_factory.mktemp("fmu_build")
    r = subprocess.run([sys.executable, "-m", "fmu.build", "--out", str(out)], cwd=REPO,
                       env=fmu_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    p = out / "AstragalusHammerMill.fmu"
    assert p.exists()
    return p


# Known issue (README, "The mill as an FMU"): a process that ran the FMU can abort at exit
# with glibc's "corrupted double-linked list" (in libgfortran's exit handler; seen in about
# 1 of 20-30 FMU test processes, always after every result was written). The scripts flush
# and leave with os._exit(0), which skips the exit handlers; an abort before that point still
# fails the test.
EXIT_CLEANLY = "\nimport os as _os, sys as _sys\n_sys.stdout.flush(); _sys.stderr.flush(); _os._exit(0)\n"


def script_text(code):
    """A test script: the repository at the end of sys.path, ``code``, a clean exit."""
    return f"import sys\nsys.path.append({str(REPO)!r})\n" + textwrap.dedent(code) + EXIT_CLEANLY


def run_script(code, tmp_path, timeout=900, check=True, **env):
    """Run ``code`` in a fresh interpreter (cwd: tmp_path, the repository only at the end of
    sys.path for cosim.fmu_driver); the last stdout line is JSON. Returns (dict, completed)."""
    script = tmp_path / f"script_{abs(hash(code)) % 10 ** 8}.py"
    script.write_text(script_text(code))
    r = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=fmu_env(**env),
                       capture_output=True, text=True, timeout=timeout)
    if check:
        assert r.returncode == 0, f"rc {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    return (json.loads(lines[-1]) if lines else None), r
