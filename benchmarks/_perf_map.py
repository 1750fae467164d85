"""Names for ``perf`` of the numba code loaded from numba's on-disk cache.

``perf record`` shows compiled numba functions as bare addresses (``[JIT]``): the code
was loaded from object files that perf never sees. :func:`write_perf_map` writes
``/tmp/perf-<pid>.map`` (perf's map format for JIT code: ``start size name`` in hex),
which ``perf report`` reads by itself: for every numba dispatcher of this process with a
cached overload, the functions of its cache entries' object code (``nm``: the global and
weak symbols) at the addresses the process resolved them to. Call it after the code
ran once (so every overload is loaded) and before the loop to profile.
"""

from __future__ import annotations

import gc
import os
import subprocess
import tempfile


def _objects(data, out: list) -> None:
    """The ELF object files inside a cache entry (nested tuples, lists, dicts)."""
    if isinstance(data, (bytes, bytearray)) and data[:4] == b"\x7fELF":
        out.append(bytes(data))
    elif isinstance(data, (tuple, list)):
        for item in data:
            _objects(item, out)
    elif isinstance(data, dict):
        for item in data.values():
            _objects(item, out)


def _symbols(obj: bytes) -> list[tuple[int, str]]:
    """(size, name) of the object's defined code symbols (``nm``: T, W)."""
    with tempfile.NamedTemporaryFile(suffix=".o") as f:
        f.write(obj)
        f.flush()
        text = subprocess.run(["nm", "-S", "--defined-only", f.name], check=True,
                              capture_output=True, text=True).stdout
    rows = (line.split() for line in text.splitlines())
    return [(int(r[1], 16), r[3]) for r in rows if len(r) == 4 and r[2] in "TW"]


def write_perf_map(path: str | None = None) -> int:
    """Write the map (default ``/tmp/perf-<pid>.map``); returns the number of lines."""
    from numba.core.registry import CPUDispatcher

    lines = []
    for d in gc.get_objects():
        if not isinstance(d, CPUDispatcher) or not d.overloads:
            continue
        cache_file = getattr(getattr(d, "_cache", None), "_cache_file", None)
        if cache_file is None:
            continue
        libraries = [c.library for c in d.overloads.values()]
        objects: list[bytes] = []
        for name in cache_file._load_index().values():
            _objects(cache_file._load_data(name), objects)
        for obj in objects:
            for size, name in _symbols(obj):
                for lib in libraries:
                    try:
                        address = lib.get_pointer_to_function(name)
                    except Exception:  # not in this overload's library
                        address = 0
                    if address:
                        lines.append(f"{address:x} {size:x} {name}")
                        break
    with open(path or f"/tmp/perf-{os.getpid()}.map", "w") as f:
        f.write("\n".join(lines) + "\n")
    return len(lines)
