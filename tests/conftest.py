"""Session set-up shared by every test: the suite's own numba cache.

Numba's on-disk cache (``cache=True``) checks only the file that *defines* a kernel: a
kernel of ``kambara_env/fusion/kernels.py`` that inlines ``estimators/kernels.py`` is
loaded from the cache after ``estimators/kernels.py`` changed, so the tests would run
stale machine code. The suite therefore compiles into a cache directory of its own,
keyed by a hash of every ``.py`` under ``kambara_env/`` and ``estimators/`` (the modules
that define or are inlined into compiled kernels): any source change gives a fresh,
empty directory (the last few are kept). ``NUMBA_CACHE_DIR`` is set in ``os.environ``
while this module is imported, which pytest does before it imports any test module (so
before numba is imported), and child processes the tests spawn inherit it.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
NUMBA_SOURCE_PACKAGES = ("kambara_env", "estimators")
CACHE_ROOT_NAME = ".numba_cache"


def numba_source_key(root: Path = REPO) -> str:
    """A hex digest of the relative path and bytes of every ``.py`` under the packages
    of :data:`NUMBA_SOURCE_PACKAGES` below ``root`` (sorted, so the order of the file
    system does not matter)."""
    digest = hashlib.sha256()
    for package in NUMBA_SOURCE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:20]


KEEP_CACHES = 4
"""Directories of other keys kept (the most recently used): switching branches back and
forth does not recompile every time, and the folder does not grow without bound."""


def prune_caches(cache_root: Path, current: Path, keep: int = KEEP_CACHES) -> None:
    """Mark ``current`` as used now and remove all but the ``keep`` most recently used
    directories under ``cache_root`` (``current`` included)."""
    os.utime(current)
    others = sorted((d for d in cache_root.iterdir() if d.is_dir() and d != current),
                    key=lambda d: d.stat().st_mtime, reverse=True)
    for old in others[keep - 1:]:
        shutil.rmtree(old, ignore_errors=True)


def _use_keyed_numba_cache() -> Path:
    """Point numba at ``.numba_cache/<key>`` (see :func:`prune_caches`)."""
    cache_root = REPO / CACHE_ROOT_NAME
    cache_dir = cache_root / numba_source_key()
    cache_dir.mkdir(parents=True, exist_ok=True)
    prune_caches(cache_root, cache_dir)
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir)
    if "numba" in sys.modules:  # imported by a plugin: make it read the variable again
        from numba.core import config

        config.reload_config()
    return cache_dir


NUMBA_CACHE_DIR = _use_keyed_numba_cache()
