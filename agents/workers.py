"""Worker processes that die with their parent.

``kambara evaluate``, ``sweep`` and ``compare`` run their episodes and trainings in a
spawn process pool. If the parent is killed with SIGKILL it cannot shut the pool down,
and the workers would keep running (and keep multiprocessing's resource tracker alive,
since they hold its pipe). Each worker therefore asks the kernel for SIGKILL when its
parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``); where that is not available, a daemon
thread polls the parent pid. Once the workers are gone the resource tracker reads EOF on
its pipe and exits by itself.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
WATCHDOG_PERIOD_S = 0.5


def _set_parent_death_signal() -> bool:
    """Ask the kernel to SIGKILL this process when its parent exits (Linux only)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(WATCHDOG_PERIOD_S)
    os._exit(1)


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process end when ``parent_pid`` ends.

    The death signal is tied to the parent *thread* that forked us; the pool's
    processes are started from the thread that submits work, which lives as long as
    the pool. If the parent already died before the signal was armed (our parent pid
    changed), exit now.
    """
    if not _set_parent_death_signal():
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True,
                         name="parent-watchdog").start()
    if os.getppid() != parent_pid:
        os._exit(1)


def one_thread() -> None:
    """One BLAS/torch thread in this process (workers run side by side on few cores)."""
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def init_worker(parent_pid: int) -> None:
    """Pool initializer: die with the parent, one BLAS/torch thread per process."""
    die_with_parent(parent_pid)
    one_thread()


@contextlib.contextmanager
def process_pool(workers: int):
    """A spawn :class:`ProcessPoolExecutor` whose workers die with this process."""
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=init_worker, initargs=(os.getpid(),)) as pool:
        yield pool


def _ray_call(fn, arg):
    one_thread()
    return fn(arg)


def ray_map(fn, items, address: str | None = None, on_done=None) -> list:
    """``[fn(item) for item in items]`` on a Ray cluster (a local one without
    ``address``), one CPU each, one BLAS/torch thread; results in order. ``on_done()``
    is called as each one finishes (a progress bar)."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs the optional dependency 'ray' "
                           "(pip install 'ray[default]'); the local backend runs the same "
                           "jobs") from None
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False,
                 runtime_env={"env_vars": {"OPENBLAS_NUM_THREADS": "1"}})
    remote = ray.remote(num_cpus=1)(_ray_call)
    refs = [remote.remote(fn, item) for item in items]
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        if on_done is not None:
            on_done()
    try:
        return ray.get(refs)
    except ray.exceptions.RayTaskError as exc:  # the task's own error, not Ray's wrapper
        if isinstance(getattr(exc, "cause", None), Exception):
            raise exc.cause from None
        raise


class _NoBar:
    """The progress bar's stand-in when it is off or tqdm is missing."""

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, enabled: bool, desc: str, unit: str, leave: bool = True):
    """A tqdm bar of ``total`` items (``update()`` per item, ``close()`` at the end), or a
    stand-in with the same two methods when ``enabled`` is false or tqdm is missing."""
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc=desc, unit=unit, leave=leave)
