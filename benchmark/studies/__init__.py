"""Standalone measurements that are not runs (speed, the SB3 comparison, the sandbox bench,
the VLA latency), quoted in docs/; the layer above the harness."""
