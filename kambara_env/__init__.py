"""kambara_env: the AUV Kambara as a Gymnasium environment (see README.md).

Importing the package registers the environments (Gymnasium 1.x has no plugin entry
points): ``gym.make("Kambara-DepthHeading-v0", observation="filtered")``, and points
numba's cache at a directory keyed by the sources (:mod:`kambara_env._numba_cache`).
"""

from kambara_env._numba_cache import use_keyed_cache

use_keyed_cache()  # before any kernel is defined: a cache that cannot go stale

from gymnasium.envs.registration import register, registry  # noqa: E402

from kambara_env.vehicle.params import VehicleParams  # noqa: E402

TASK_IDS = {
    "Kambara-StationKeeping-v0": ("StationKeeping", 600),
    "Kambara-DepthHeading-v0": ("DepthHeading", 600),
    "Kambara-Waypoint-v0": ("Waypoint", 1800),
}

for _env_id, (_task, _steps) in TASK_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="kambara_env.envs.env:KambaraEnv",
            vector_entry_point="kambara_env.envs.vector_env:KambaraVectorEnv",
            max_episode_steps=_steps,
            kwargs={"task": _task},
        )

__all__ = ["VehicleParams", "TASK_IDS"]
