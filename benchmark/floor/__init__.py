"""The floor that tasks and methods stand on: registries, errors, value ranges, the run context
and run log, the foundation-model gateway (``fm/``) and the reward-program sandbox
(``reward_code/``). It imports nothing of ``envs``, ``methods``, the harness or the studies
(the layers contract in pyproject.toml)."""
