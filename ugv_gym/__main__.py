"""`python -m ugv_gym`: the demo (a controller driving the paper field); see `ugv_avoid.demo`.

The demo needs the controllers, which ugv_gym must not import (they bring torch): this entry point is the
one place in ugv_gym that calls the glue package, and no module of the library imports it.
"""

import sys

from ugv_avoid.demo import main

sys.exit(main())
