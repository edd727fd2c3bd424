"""``python -m benchmark.cli``: the same as the ``rsbench`` console script."""

import sys

from benchmark.cli.main import main

sys.exit(main())
