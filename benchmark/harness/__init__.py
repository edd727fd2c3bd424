"""The harness: profiles, runs, sweeps, executors, results and the command line (above methods)."""
