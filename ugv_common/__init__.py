"""ugv_common: what the three packages share and none of them owns.

Typed configuration with one error style (:mod:`ugv_common.config`) and the shipped files
(:mod:`ugv_common.resources`, with the data packages ``ugv_common.configs`` and ``ugv_common.models``). It
imports nothing beyond the standard library and PyYAML, so that both libraries may use it: ``ugv_gym``
(which must not import torch) and ``fnn_torch`` (which must not import the env stack).
"""

#: The toolkit's version: the one home of it (pyproject.toml reads it; every package re-exports it).
__version__ = "0.1.0"
