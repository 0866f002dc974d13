"""astramill physics library.

numba's on-disk cache is keyed by the file that holds a jitted function, not by the files of
the functions it inlines, so editing a law would silently keep the old compiled kernel. The
cache therefore lives in a folder named by a hash of all kernel sources (set before numba is
imported, or in numba's config when a script imported numba first; else numba would use the
``__pycache__`` folders beside the sources, with exactly that staleness):
``$NUMBA_CACHE_DIR/<hash>`` or ``<repo>/.numba_cache/<hash>``.
"""
import hashlib
import os
import sys
from pathlib import Path


def _kernel_cache_dir():
    here = Path(__file__).resolve().parent
    h = hashlib.sha1()
    for sub in ("engine", "laws", "effects"):
        for p in sorted((here / sub).glob("*.py")):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    base = os.environ.get("ASTRAMILL_NUMBA_CACHE_BASE") or os.environ.get("NUMBA_CACHE_DIR") \
        or str(here.parent / ".numba_cache")
    base = str(Path(base))
    if Path(base).name == h.hexdigest()[:12]:
        return base
    os.environ["ASTRAMILL_NUMBA_CACHE_BASE"] = base
    return str(Path(base) / h.hexdigest()[:12])


os.environ["NUMBA_CACHE_DIR"] = _kernel_cache_dir()
if "numba" in sys.modules:  # read at decoration time, so this still holds for our kernels
    from numba.core import config as _numba_config
    _numba_config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]
