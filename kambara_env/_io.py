"""Atomic writes: a results file is either the old one or the complete new one, and a
results folder is either absent or complete (built under a partial name, then renamed)."""

from __future__ import annotations

import errno
import io
import os
import tempfile
from pathlib import Path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_savefig(fig, path: str | Path, **kwargs) -> Path:
    """Render a matplotlib figure to memory, then write it atomically."""
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip(".") or "png", **kwargs)
    return atomic_write_bytes(path, buf.getvalue())


MAX_RUN_INDEX = 1000
_RENAME_NOREPLACE = 1  # <linux/fs.h>
_AT_FDCWD = -100


def run_names(root: str | Path, name: str):
    """``root/name``, ``root/name-2``, ``root/name-3``, ...: the candidate run folders."""
    root = Path(root)
    for k in range(1, MAX_RUN_INDEX):
        yield root / (name if k == 1 else f"{name}-{k}")


def _rename_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``; FileExistsError if ``dst`` exists (never replaces it).

    Linux ``renameat2(RENAME_NOREPLACE)`` makes the check and the rename one step; where
    it is missing, the check comes first (``os.rename`` still refuses a non-empty
    directory, so only an empty one could be replaced in the gap).
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        fn = None
    if fn is not None:
        if fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), _RENAME_NOREPLACE) == 0:
            return
        err = ctypes.get_errno()
        if err in (errno.EEXIST, errno.ENOTEMPTY):
            raise FileExistsError(err, os.strerror(err), str(dst))
        if err not in (errno.ENOSYS, errno.EINVAL):
            raise OSError(err, os.strerror(err), str(src), None, str(dst))
    if os.path.lexists(dst):
        raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), str(dst))
    os.rename(src, dst)


def partial_dir(out: str | Path) -> Path:
    """Create the folder a results run is built in: ``<out>.partial-<pid>`` beside
    ``out``. Its name says it is incomplete; :func:`publish_dir` renames it when the
    run is complete, so a killed run never leaves a complete-looking ``out``."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for path in run_names(out.parent, f"{out.name}.partial-{os.getpid()}"):
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f"{out.parent}: no free name for a partial folder of {out.name}")


def publish_dir(partial: str | Path, out: str | Path) -> Path:
    """Rename the complete ``partial`` folder to ``out`` (or ``out-2``, ``out-3``, ...
    if taken): an existing run is never overwritten. Returns the final path. ``out``'s
    parent is created if missing (a resumed partial folder may live elsewhere)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for path in run_names(out.parent, out.name):
        try:
            _rename_noreplace(Path(partial), path)
            return path
        except FileExistsError:
            continue
    raise FileExistsError(f"{out.parent}: could not find a free run directory name for "
                          f"{out.name}; {partial} keeps the results")
