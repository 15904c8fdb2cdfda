"""Robot slots: the leading axis of every batch-native model (sensors, faults, fusion).

A model built for `count` robots keeps its per-robot state in arrays of that length; each call names the
robots it serves by their slots (`index`), its inputs and outputs having one row per named robot. The
single env is the batch of one (slot 0); the vector env serves all its robots, or those being reset.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def slots(index: Sequence[int] | np.ndarray | None, count: int) -> np.ndarray:
    """Robot slots as an int array (`None`: all `count` of them, 0 .. count - 1)."""
    return np.arange(count) if index is None else np.asarray(index, dtype=np.int64).reshape(-1)
