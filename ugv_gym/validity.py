"""The range sensors' validity windows: the one rule for whether a reading is valid.

A reading is valid inside its sensor's window [min_range_cm, max_range_cm]; the top of the ultrasonic
window is excluded (a timeout reads exactly `max_range_cm`: nothing heard), the infrared's is included (the
datasheet's range ends there). A sample the driver did not deliver (negative, NaN) is never inside. The
sensor models flag their readings with it, the fault injector re-flags the readings it changes, and a
sensor log without validity columns is flagged with it (`ugv_gym.sensor_log.derive_validity`).

Arrays of readings put the sensor on the second-to-last axis: (..., 2, k), columns (ultrasonic, infrared).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

#: Per sensor column (ultrasonic, infrared): is the top of the window a valid reading?
TOP_INCLUSIVE = (False, True)


class Windows(NamedTuple):
    """The windows of the two sensor columns: `low`, `high` (2,) [cm] and `top_inclusive` (2,) bool."""

    low: np.ndarray
    high: np.ndarray
    top_inclusive: np.ndarray

    @classmethod
    def of(cls, sensors) -> "Windows":
        """The windows of a `SensorConfig` (its ultrasonic and infrared models)."""
        return cls(np.array([sensors.ultrasonic.min_range_cm, sensors.infrared.min_range_cm], dtype=float),
                   np.array([sensors.ultrasonic.max_range_cm, sensors.infrared.max_range_cm], dtype=float),
                   np.array(TOP_INCLUSIVE, dtype=bool))


@njit(cache=True)
def in_window(value, low, high, top_inclusive):
    """Whether one reading [cm] lies in the window [low, high] (or [low, high) without the top)."""
    return low <= value and (value <= high if top_inclusive else value < high)


@njit(cache=True)
def _flag(readings, low, high, top_inclusive, out):
    for i in range(readings.shape[0]):
        for s in range(readings.shape[1]):
            for k in range(readings.shape[2]):
                out[i, s, k] = in_window(readings[i, s, k], low[s], high[s], top_inclusive[s])


def valid_readings(readings: np.ndarray, windows: Windows) -> np.ndarray:
    """Validity flags of readings (..., 2, k) [cm] by their sensors' windows (a new bool array)."""
    values = np.asarray(readings, dtype=float)
    flat = values.reshape(-1, values.shape[-2], values.shape[-1])
    out = np.empty(flat.shape, dtype=bool)
    _flag(flat, windows.low, windows.high, windows.top_inclusive, out)
    return out.reshape(values.shape)
