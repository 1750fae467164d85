"""The numba cache keyed by the kernel sources (kambara_env._numba_cache), which the suite
and every import of the package use."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba.core.config

from kambara_env._numba_cache import cache_root
from tests.conftest import NUMBA_CACHE_DIR, REPO, numba_source_key, prune_caches


def test_numba_reads_the_keyed_cache_directory():
    assert os.environ["NUMBA_CACHE_DIR"] == str(NUMBA_CACHE_DIR)
    assert numba.core.config.CACHE_DIR == str(NUMBA_CACHE_DIR)
    assert NUMBA_CACHE_DIR.parent == REPO / ".numba_cache"
    assert NUMBA_CACHE_DIR.name == numba_source_key()
    assert NUMBA_CACHE_DIR.is_dir()


def test_child_processes_inherit_the_cache_directory():
    code = "import numba.core.config as c; print(c.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == str(NUMBA_CACHE_DIR)


def _copy_sources(dst: Path) -> None:
    for package in ("kambara_env", "estimators"):
        shutil.copytree(REPO / package, dst / package,
                        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))


def test_key_changes_with_an_inlined_kernel_and_nothing_else(tmp_path):
    # estimators/kernels.py is inlined into kambara_env/fusion/kernels.py: numba's own
    # cache does not see an edit there, the key must.
    _copy_sources(tmp_path)
    key = numba_source_key(tmp_path)
    assert key == numba_source_key(REPO)          # a copy of the same sources
    (tmp_path / "agents").mkdir()
    (tmp_path / "agents" / "x.py").write_text("y = 1\n")
    (tmp_path / "estimators" / "notes.txt").write_text("not a source\n")
    assert numba_source_key(tmp_path) == key      # no kernel source changed
    kernels = tmp_path / "estimators" / "kernels.py"
    kernels.write_text(kernels.read_text() + "\n# edited\n")
    edited = numba_source_key(tmp_path)
    assert edited != key
    (tmp_path / "kambara_env" / "new_module.py").write_text("z = 2\n")
    assert numba_source_key(tmp_path) not in (key, edited)


_CALLEE = """
import numba

@numba.njit(cache=True)
def value():
    return {}
"""
_CALLER = """
import numba
from estimators.callee import value

@numba.njit(cache=True)
def read():
    return value()
"""


def _read(root: Path, cache_dir: Path) -> float:
    env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(cache_dir)}
    code = "from kambara_env.caller import read; print(read())"
    return float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                check=True, env=env, cwd=root).stdout)


def test_the_keyed_directory_sees_an_edit_that_numbas_own_cache_misses(tmp_path):
    # The premise, on two tiny modules: a cached kernel compiled with another module's
    # kernel inside keeps the old machine code after that other module changes (numba
    # checks only the caller's file); a directory keyed by the sources compiles anew.
    for package, name, text in (("estimators", "callee", _CALLEE.format("1.0")),
                                ("kambara_env", "caller", _CALLER)):
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
        (tmp_path / package / f"{name}.py").write_text(text)
    first = tmp_path / "cache" / numba_source_key(tmp_path)
    assert _read(tmp_path, first) == 1.0
    (tmp_path / "estimators" / "callee.py").write_text(_CALLEE.format("2.0"))
    assert _read(tmp_path, first) == 1.0                  # stale: numba's own check
    second = tmp_path / "cache" / numba_source_key(tmp_path)
    assert second != first
    assert _read(tmp_path, second) == 2.0


def test_only_the_most_recently_used_caches_are_kept(tmp_path):
    dirs = [tmp_path / f"key{i}" for i in range(6)]
    for age, d in enumerate(dirs):                 # key0 the newest, key5 the oldest
        d.mkdir()
        os.utime(d, (1_000_000 - age, 1_000_000 - age))
    prune_caches(tmp_path, dirs[5], keep=3)       # the oldest is in use again
    assert sorted(p.name for p in tmp_path.iterdir()) == ["key0", "key1", "key5"]


def _cache_dir_after_import(env: dict) -> str:
    code = "import kambara_env, numba.core.config as c; print(c.CACHE_DIR)"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, env=env, cwd=REPO).stdout.strip()


def test_importing_the_package_keys_the_cache_unless_the_user_chose_one(tmp_path):
    # Users get the suite's protection too: numba's own __pycache__ can go stale.
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    assert _cache_dir_after_import(env) == str(REPO / ".numba_cache" / numba_source_key())
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    assert _cache_dir_after_import(env) == str(tmp_path / "mine")


def test_an_installed_package_caches_in_the_users_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_root(tmp_path) == tmp_path / "xdg" / "kambara-env" / "numba"
    (tmp_path / "pyproject.toml").write_text("")  # a source checkout
    assert cache_root(tmp_path) == tmp_path / ".numba_cache"
