"""Standalone measurements quoted in the README that are not runs (the layer above the harness)."""
