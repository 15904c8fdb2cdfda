"""Where fnn_torch's shipped files live: the rule table, Tables 2-3, the behaviour design and the fit presets.

Every reading of the paper that is a choice (docs/design.md 5) is a named string option,
checked with ``ugv_common.config.check_choice``: a misspelt option fails with a suggestion, never ignored.
"""

from __future__ import annotations

from ugv_common.resources import config_path

#: The shipped ``configs/fnn/``: the rule table, the Table 2 / Table 3 presets and the behaviour design.
CONFIG_DIR = config_path("fnn")
