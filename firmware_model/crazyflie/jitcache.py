"""Keep numba's on-disk cache of this package consistent with its sources.

numba (cache=True) re-validates a cached function only against its *own* file,
but the compiled loop (kernel.py) inlines the controllers, mixer and dynamics of
other files, so editing pid.py alone would leave a stale kernel in the cache.
``ensure_fresh()`` hashes the package's compiled sources and, when the hash
differs from the stamp left by the last run, deletes this package's numba
cache files before anything is compiled or loaded. A fresh checkout (CI) has no
cache and simply compiles (see bench/bench_sim.py for the cold-start time).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent
_STAMP = "kickflight-jit-sources.sha256"


def _sources_hash() -> str:
    # Only the compiled modules (and what they bake in as constants) matter: the files that use njit or the
    # compiled.py decorators, plus params.py whose index constants they read. Edits elsewhere (vehicle.py, ...)
    # keep the cache.
    h = hashlib.sha256()
    for path in sorted(_PKG.rglob("*.py")):
        data = path.read_bytes()
        if b"njit" in data or b"kernel" in data or path.name == "params.py":
            h.update(str(path.relative_to(_PKG)).encode())
            h.update(data)
    return h.hexdigest()


def ensure_fresh() -> None:
    """Delete stale numba cache files of the Crazyflie stack if any source changed since they were written."""
    cache_dir = _PKG / "__pycache__"
    digest = _sources_hash()
    stamp = cache_dir / _STAMP
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    try:
        cache_dir.mkdir(exist_ok=True)
        for f in _PKG.rglob("__pycache__/*"):
            if f.suffix in (".nbi", ".nbc"):
                f.unlink(missing_ok=True)
        tmp = cache_dir / f"{_STAMP}.{os.getpid()}.tmp"
        tmp.write_text(digest)
        os.replace(tmp, stamp)  # atomic: parallel starters see the old stamp or the new one
    except OSError:
        return  # read-only install: numba falls back to its user cache dir and recompiles there
