"""rsbench's floor and harness.

The floor (this package's top-level modules, ``fm/`` and ``reward_code/``) is what tasks and
methods stand on: registries, errors, the run context and run log, the foundation-model gateway
and the reward-program sandbox; it imports neither ``envs`` nor ``methods``. ``harness/``
(profiles, runs, sweeps, executors, results, the CLI) sits above methods, and ``studies/``
above the harness. The layers are an import-linter contract (pyproject.toml).
"""

__version__ = "0.1.0"
