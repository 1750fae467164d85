"""A plain install works (issue 9, item 5): the wheel, installed, used from elsewhere.

The wheel is built (``pip wheel --no-deps``) from a clean copy of the checkout. By
default it is installed with ``pip install --no-deps --target DIR`` and run by this
interpreter with ``PYTHONPATH=DIR`` (its dependencies are this venv's); with
``KAMBARA_TEST_FRESH_VENV=1`` it goes into a new venv with its ``rl`` extra instead
(torch==2.13.0 first: on this machine that is a local CPU wheel, and any other torch
request would pull a multi-GB CUDA build). The fresh venv cost 110 s idle and 359 s
under load on the 2-core machine, so it is not the default. Everything runs from a
directory outside the checkout, and checks that it imports the installed copy (not the
checkout, which this venv may hold as an editable install), that configs are found by
name, and that ``kambara compare --quick`` runs (with ``--seeds``/``--timesteps`` kept small: the
default profile is unchanged, the test only pays for fewer steps).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TORCH_PIN = "torch==2.13.0"
_NOT_SOURCE = (".git", ".venv", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache",
               ".ruff_cache", ".hypothesis", ".numba_cache", "results", "runs", "*.nbi", "*.nbc")

CHECK = """
import json, sys
import gymnasium as gym
import agents, estimators, kambara_env
from agents.config import load_train_config
from kambara_env._config import config_dir

env = gym.make("Kambara-DepthHeading-v0", config="depth_heading")
env.reset(seed=0)
obs, *_ = env.step(env.action_space.sample())
print(json.dumps({
    "files": [m.__file__ for m in (agents, estimators, kambara_env)],
    "config_dirs": [str(config_dir(k)) for k in ("vehicle", "sensors", "env", "train")],
    "randomize": env.unwrapped.settings["randomize"],
    "obs_len": len(obs),
    "inertia": gym.make("Kambara-DepthHeading-v0", vehicle="kambara").unwrapped.params.inertia,
    "positioning": gym.make("Kambara-StationKeeping-v0",
                            sensors="positioning").unwrapped.suite.names,
    "readme_path": str(gym.make("Kambara-DepthHeading-v0",
                                config="configs/env/depth_heading.yaml").unwrapped.settings),
    "name": str(gym.make("Kambara-DepthHeading-v0", config="depth_heading").unwrapped.settings),
    "train_n_steps": load_train_config("ppo_depth_heading")["n_steps"],
}))
"""


def _run(cmd, cwd, timeout=900, **env_over):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OPENBLAS_NUM_THREADS="1", **env_over)
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"          # a clean copy: no stale build/ folder can leak into the wheel
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(*_NOT_SOURCE))
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", str(src), "-w",
          str(tmp / "dist")], cwd=tmp)
    (whl,) = (tmp / "dist").glob("kambara_env-*.whl")
    return whl


@pytest.fixture(scope="module")
def installed(tmp_path_factory, wheel) -> tuple[Path, Path, Path, dict]:
    """The installed wheel: (python, the kambara script, site dir, extra environment)."""
    root = tmp_path_factory.mktemp("install")
    if os.environ.get("KAMBARA_TEST_FRESH_VENV") == "1":
        _run([sys.executable, "-m", "venv", str(root / "v")], cwd=root)
        py = root / "v" / "bin" / "python"
        _run([py, "-m", "pip", "install", "-q", TORCH_PIN], cwd=root)
        _run([py, "-m", "pip", "install", "-q", f"{wheel}[rl]"], cwd=root)
        site = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                    cwd=root).strip()
        return py, py.parent / "kambara", Path(site), {}
    target = root / "target"
    _run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target),
          str(wheel)], cwd=root)
    return Path(sys.executable), target / "bin" / "kambara", target, {"PYTHONPATH": str(target)}


def test_the_wheel_holds_every_package_and_every_config(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = {p.relative_to(REPO).as_posix() for top in ("kambara_env", "estimators", "agents")
                for p in (REPO / top).rglob("__init__.py")}
    assert packages <= names, f"missing from the wheel: {sorted(packages - names)}"
    configs = sorted((REPO / "configs").rglob("*.yaml"))
    assert len(configs) >= 12
    with zipfile.ZipFile(wheel) as z:
        for path in configs:
            member = "kambara_env/configs/" + path.relative_to(REPO / "configs").as_posix()
            assert member in names, f"{member} is not in the wheel"
            assert z.read(member) == path.read_bytes(), f"{member} differs from {path}"
    assert not any(n.startswith(("configs/", "tests/")) for n in names)


def test_installed_wheel_finds_configs_by_name_from_elsewhere(installed, tmp_path):
    python, _, site, env = installed
    out = json.loads(_run([python, "-c", CHECK], cwd=tmp_path,
                          **env).splitlines()[-1])
    # the installed copy, not the checkout
    for f in out["files"] + out["config_dirs"]:
        assert Path(f).is_relative_to(site), f"{f} is not from {site}"
        assert not Path(f).is_relative_to(REPO)
    # configs/env/depth_heading.yaml and configs/vehicle/kambara.yaml, read by eye
    assert out["randomize"] == {"noise_scale": [0.8, 1.2], "mass_scale": [0.95, 1.05],
                                "inertia_scale": [0.9, 1.1]}
    assert [round(v, 4) for v in out["inertia"]] == [9.9294, 10.4955, 26.1265]
    assert out["positioning"] == ["depth", "accelerometer", "compass", "dvl", "usbl"]
    assert out["readme_path"] == out["name"]
    assert out["obs_len"] == 14 and out["train_n_steps"] == 512


def test_installed_kambara_compare_quick_runs_from_elsewhere(installed, tmp_path):
    _, kambara, _, env = installed
    _run([kambara, "compare", "--quick", "--seeds", "2", "--timesteps", "2048",
          "--workers", "1", "--out", "out"], cwd=tmp_path, **env)
    text = (tmp_path / "out" / "compare.md").read_text()
    assert "ppo_compare.yaml" in text and "2 paired seeds" in text
    for row in ("| DepthHeading | thesis | ppo[truth] |", "| DepthHeading | thesis | lqg |",
                "| StationKeeping | positioning | pid |"):
        assert row in text, row
