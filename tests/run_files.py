"""Helpers for tests that compare run folders written in different places or times."""

import re
from pathlib import Path

_TIMING = re.compile(rb"\d+\.\d+ ms per batch")


def program_bytes(path: Path) -> bytes:
    """A saved reward program's bytes with its header's measured timing blanked: the probe's
    milliseconds per batch depend on the machine's load, not on the run."""
    return _TIMING.sub(b"<timing> ms per batch", path.read_bytes())
