"""`python -m ugv_avoid.benchmark`: the same as `ugv-benchmark`."""

import sys

from ugv_avoid.benchmark.cli import main

sys.exit(main())
