"""Where numba caches the compiled kernels: a directory keyed by the package's sources.

Numba's on-disk cache (``cache=True``, ``__pycache__`` beside each file) checks only the
file that *defines* a kernel, but a cached kernel carries the machine code of every
kernel it calls: a kernel of ``kambara_env/fusion/kernels.py`` that inlines
``estimators/kernels.py`` is loaded from the cache after ``estimators/kernels.py``
changed (a ``git pull``, an upgrade), and the env runs stale arithmetic without a word
(``tests/test_numba_cache.py`` shows it on two tiny modules; a checkout's ``__pycache__``
once gave the ``estimators_v1`` recording estimates 2e-15 off a fresh compile's).

So importing :mod:`kambara_env` points numba at ``<root>/<key>`` unless the user set
``NUMBA_CACHE_DIR``: ``<key>`` is a digest of every ``.py`` under ``kambara_env/`` and
``estimators/`` (the modules that define or are inlined into compiled kernels), so a
changed source compiles into a fresh directory and an unchanged one loads at once;
``<root>`` is ``.numba_cache/`` of a source checkout (a folder with ``pyproject.toml``)
or ``$XDG_CACHE_HOME/kambara-env/numba`` (default ``~/.cache``) for an installed package.
The :data:`KEEP_CACHES` most recently used directories are kept. Kernels of the
standalone :mod:`estimators` library imported *before* :mod:`kambara_env` keep numba's
own cache. The test suite uses the same directory (``tests/conftest.py``).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parent.parent
"""The folder holding the ``kambara_env`` and ``estimators`` packages."""
SOURCE_PACKAGES = ("kambara_env", "estimators")
KEEP_CACHES = 4
"""Directories of other keys kept (the most recently used): switching branches back and
forth does not recompile every time, and the folder does not grow without bound."""


def source_key(root: Path = SOURCE_ROOT) -> str:
    """A hex digest of the relative path and bytes of every ``.py`` under the packages
    of :data:`SOURCE_PACKAGES` below ``root`` (sorted, so the order of the file system
    does not matter)."""
    digest = hashlib.sha256()
    for package in SOURCE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(b"\0")
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()[:20]


def cache_root(root: Path = SOURCE_ROOT) -> Path:
    """``root/.numba_cache`` in a source checkout, else the user's cache folder."""
    if (root / "pyproject.toml").is_file():
        return root / ".numba_cache"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "kambara-env" / "numba"


def prune_caches(root: Path, current: Path, keep: int = KEEP_CACHES) -> None:
    """Mark ``current`` as used now and remove all but the ``keep`` most recently used
    directories under ``root`` (``current`` included)."""
    os.utime(current)
    others = sorted((d for d in root.iterdir() if d.is_dir() and d != current),
                    key=lambda d: d.stat().st_mtime, reverse=True)
    for old in others[keep - 1:]:
        shutil.rmtree(old, ignore_errors=True)


def use_keyed_cache(root: Path = SOURCE_ROOT) -> Path | None:
    """Point numba at ``cache_root(root) / source_key(root)`` (module docstring) and
    return it; None (nothing changed) if ``NUMBA_CACHE_DIR`` is already set. Child
    processes inherit the setting through ``os.environ``."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    base = cache_root(root)
    cache_dir = base / source_key(root)
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        prune_caches(base, cache_dir)
    except OSError:  # a read-only location: numba's own cache, as before
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir)
    if "numba" in sys.modules:  # numba read its configuration already: read it again
        from numba.core import config

        config.reload_config()
    return cache_dir
