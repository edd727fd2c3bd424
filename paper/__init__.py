"""The figure scripts (one per figure), the top layer: they read stored results only."""
