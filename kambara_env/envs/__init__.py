"""The Gymnasium face: :class:`.env.KambaraEnv` (one vehicle), :mod:`.vector_env`
(N vehicles in one compiled call), the tasks and their rewards (:mod:`.tasks`), the
task-relative observation (:mod:`.observation`), the renderer and the env config
(:mod:`.config`). The top stage: it may import every stage below."""
