"""Session set-up shared by every test: the suite compiles into the numba cache that
importing :mod:`kambara_env` chooses (``.numba_cache/<key>``, keyed by the kernel
sources: :mod:`kambara_env._numba_cache` says why), whatever the caller's
``NUMBA_CACHE_DIR``. It is set in ``os.environ`` while this module is imported, which
pytest does before it imports any test module, and child processes the tests spawn
inherit it.

A suite started as a background job of a non-interactive shell inherits SIGINT ignored
(POSIX: such jobs ignore SIGINT and SIGQUIT), and Python then installs no handler, so the
tests of Ctrl-C (``test_agents_cli``, ``test_agents_train``) would send a SIGINT nobody
receives. Python's own handler is put back here, which the processes the tests spawn
then inherit as the default disposition.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

os.environ.pop("NUMBA_CACHE_DIR", None)  # the suite always compiles into the keyed one
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

from kambara_env import _numba_cache  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
numba_source_key = _numba_cache.source_key
prune_caches = _numba_cache.prune_caches
NUMBA_CACHE_DIR = _numba_cache.use_keyed_cache() or Path(os.environ["NUMBA_CACHE_DIR"])
