#!/usr/bin/env python
"""The benchmark, as a script: `python scripts/benchmark.py [ugv-benchmark flags]` (same as `ugv-benchmark`)."""

import sys

from ugv_avoid.benchmark import main

# The guard matters: --workers starts processes by spawning, and each one imports this file again.
if __name__ == "__main__":
    sys.exit(main())
