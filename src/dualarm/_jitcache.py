"""Keep numba's on-disk cache honest across modules.

numba keys a cached function on its own source file only, but a compiled
function carries the code of every compiled function it calls: after an
edit of a kernel in another file, the cached caller would keep running the
old copy.  :func:`drop_stale` (called at the end of such a module's import,
before any of its kernels loads) keeps a digest of the sources it depends on
beside the module's cache files and deletes those files when the digest
changes.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def drop_stale(dispatcher, module_file: str, deps: list[str]) -> None:
    """Delete the cache of ``module_file``'s kernels when one of ``deps`` (sources, relative to the package) changed.

    ``dispatcher``: any ``@njit(cache=True)`` function of the module (it
    knows the cache directory: ``NUMBA_CACHE_DIR`` or ``__pycache__``).
    """
    here = Path(module_file).resolve()
    package = Path(__file__).resolve().parent
    try:
        digest = hashlib.sha256(b"".join((package / d).read_bytes() for d in deps)).hexdigest()
        cache_dir = getattr(getattr(dispatcher, "_cache", None), "cache_path", None)
        cache = Path(cache_dir) if cache_dir else here.parent / "__pycache__"
        stamp = cache / f"{here.stem}.deps"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for f in cache.glob(f"{here.stem}.*.nb[ic]"):
            f.unlink(missing_ok=True)
        cache.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:  # pragma: no cover - a read-only install: numba caches elsewhere
        pass


__all__ = ["drop_stale"]
