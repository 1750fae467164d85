"""Worker processes die with a SIGKILLed `kambara evaluate` / `kambara sweep`.

The process tree is read from /proc (psutil is not a dependency). A zombie counts as
dead: it runs no code, and PID 1 of a container need not reap it.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
POLL_S = 0.1
MAX_POLLS_START = 3000     # for the workers to come up (numba, torch imports)
MAX_POLLS_EXIT = 100       # for them to go after the kill; a job runs far longer

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of ``pid``, or None if it no longer exists."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def _alive(pid: int) -> bool:
    st = _stat(pid)
    return st is not None and st[0] not in ("Z", "X")


def _descendants(root: int) -> set[int]:
    parent = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None:
                parent[int(entry.name)] = st[1]
    out, frontier = set(), {root}
    while frontier:
        frontier = {p for p, pp in parent.items() if pp in frontier} - out
        out |= frontier
    return out


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return b""


def _has_loaded(pid: int, marker: str) -> bool:
    try:
        return marker in Path(f"/proc/{pid}/maps").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return False


@pytest.mark.parametrize("command", [
    ["evaluate", "--controller", "pid", "zero", "--observation", "truth", "--seeds", "40",
     "--no-plots"],
    ["sweep", "--factor", "dropout", "--levels", "0", "--controller", "pid", "--seeds", "40"],
])
def test_sigkill_takes_the_workers_and_the_resource_tracker_along(tmp_path, command):
    pytest.importorskip("torch")          # the marker below: the initializer imports torch
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "agents.cli", *command, "--workers", "2",
                             "--out", str(tmp_path / "out")], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        kids: set[int] = set()
        for _ in range(MAX_POLLS_START):
            assert proc.poll() is None, "the command ended before its workers started"
            kids = _descendants(proc.pid)
            # 2 workers past their initializer (it imports torch after arming the death
            # signal) plus the resource tracker
            if sum(_has_loaded(k, "libtorch") for k in kids) >= 2 and len(kids) >= 3:
                break
            time.sleep(POLL_S)
        else:
            pytest.fail(f"the workers did not start; descendants {sorted(kids)}")
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        for _ in range(MAX_POLLS_EXIT):
            survivors = [k for k in kids if _alive(k)]
            if not survivors:
                break
            time.sleep(POLL_S)
        assert not survivors, f"still running after the parent was killed: {survivors}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for k in kids:                      # leave nothing behind, even on failure
            if _alive(k) and b"multiprocessing" in _cmdline(k):
                os.kill(k, signal.SIGKILL)
    assert not (tmp_path / "out").exists()
