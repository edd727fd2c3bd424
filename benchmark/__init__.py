"""rsbench harness: profiles, runs, sweeps, results and the command line."""

__version__ = "0.1.0"
