"""rsbench's own packages, in layers from the bottom: ``floor/`` (registries, errors, the run
context and run log, the FM gateway, the reward-program sandbox), then ``envs`` and
``methods`` (top-level packages), then ``harness/`` (profiles, runs, sweeps, executors,
results), ``studies/`` (measurements that are not runs) and ``cli/`` (the command line). The
layers are an import-linter contract in pyproject.toml."""

__version__ = "0.1.0"
