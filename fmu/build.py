"""Build the hammer-mill FMU: ``make fmu`` = ``python -m fmu.build --out build``.

Writes ``build/AstragalusHammerMill.fmu`` (FMI 2.0 co-simulation, pythonfmu): the slave script
``fmu/astramill_hammer_mill.py``, the ``model`` package (sources and parameter files, no
caches) and a manifest (``astramill_bundle.json``: the package's sha256, the git commit, the
date) under ``resources/``. The model description is written by the slave's ``to_xml`` (units,
ranges, ModelStructure with Outputs and InitialUnknowns). The build then checks the FMU with
``fmpy.validation.validate_fmu`` and fails on any problem.
"""
import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SCRIPT = HERE / "astramill_hammer_mill.py"
FMU_NAME = "AstragalusHammerMill.fmu"
_SKIP_DIRS = {"__pycache__", ".numba_cache", ".cache", ".pytest_cache"}
_SKIP_SUFFIXES = {".pyc", ".tmp", ".nbi", ".nbc"}


def _git_commit():
    try:
        out = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "model", "fmu"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return out.stdout.strip() + ("+changes" if dirty else "") if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def stage_model(dest: Path):
    """Copy model/ (sources and data, no caches) into dest/model."""
    src = REPO / "model"

    def ignore(folder, names):
        return [n for n in names if n in _SKIP_DIRS or Path(n).suffix in _SKIP_SUFFIXES]
    shutil.copytree(src, dest / "model", ignore=ignore)
    return dest / "model"


def build(out_dir=REPO / "build", validate=True, log=print):
    BUNDLE_MANIFEST, bundle_digest = _slave_tools()
    from pythonfmu import FmuBuilder
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = time.time()
    with tempfile.TemporaryDirectory(prefix="astramill_fmu_") as tmp:
        tmp = Path(tmp)
        model_dir = stage_model(tmp)
        manifest = dict(bundle_sha256=bundle_digest(model_dir), git_commit=_git_commit(),
                        built=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                        python=f"{sys.version_info.major}.{sys.version_info.minor}",
                        requirements=[ln.strip() for ln in (REPO / "requirements.txt").read_text()
                                      .splitlines() if ln.strip() and not ln.startswith("#")])
        man = tmp / BUNDLE_MANIFEST
        man.write_text(json.dumps(manifest, indent=2) + "\n")
        fmu = FmuBuilder.build_FMU(SCRIPT, dest=out_dir / FMU_NAME, project_files=[model_dir, man],
                                   canGetAndSetFMUstate=True, canSerializeFMUstate=True,
                                   needsExecutionTool=True)
    fmu = Path(fmu)
    log(f"built {fmu} ({fmu.stat().st_size / 1e6:.2f} MB, model package "
        f"{manifest['bundle_sha256'][:16]}, commit {manifest['git_commit']}) in {time.time() - t:.1f} s")
    if validate:
        from fmpy.validation import validate_fmu
        problems = validate_fmu(str(fmu))
        if problems:
            raise SystemExit(f"{fmu} fails fmpy's validation:\n" + "\n".join(problems))
        log("fmpy.validation.validate_fmu: no problems")
    return fmu


def _slave_tools():
    from fmu.astramill_hammer_mill import BUNDLE_MANIFEST, bundle_digest
    return BUNDLE_MANIFEST, bundle_digest


def is_current(fmu_path):
    """Was this FMU built from the sources as they are now (the model package's digest and
    the slave script)?"""
    import zipfile
    manifest_name, bundle_digest = _slave_tools()
    try:
        with zipfile.ZipFile(fmu_path) as z:
            man = json.loads(z.read(f"resources/{manifest_name}"))
            script = z.read(f"resources/{SCRIPT.name}")
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return False
    with tempfile.TemporaryDirectory(prefix="astramill_digest_") as tmp:
        digest = bundle_digest(stage_model(Path(tmp)))
    return man.get("bundle_sha256") == digest and script == SCRIPT.read_bytes()


def ensure_built(out_dir=REPO / "build", log=print):
    """The FMU in ``out_dir``, built (again) when it is missing or older than the sources."""
    fmu = Path(out_dir) / FMU_NAME
    if fmu.exists() and is_current(fmu):
        return fmu
    log(f"{'re' if fmu.exists() else ''}building {fmu} (the sources changed)" if fmu.exists()
        else f"building {fmu}")
    return build(out_dir, log=log)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m fmu.build", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(REPO / "build"), help="output folder")
    ap.add_argument("--no-validate", action="store_true")
    a = ap.parse_args(argv)
    build(a.out, validate=not a.no_validate)
    return 0


if __name__ == "__main__":
    sys.exit(main())
