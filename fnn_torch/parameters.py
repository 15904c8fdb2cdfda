"""The 26 numbers of the fuzzy system in the paper's Table 2 / Table 3 layout, and their preset files.

Names follow the paper: ``c11`` .. ``c52`` are the N (``ci1``) and F (``ci2``) centres of distance d_i,
``c61`` .. ``c65`` the bearing centres, ``sigma1`` .. ``sigma5`` the distance widths (one per input, shared
by its N and F sets), ``sigma6`` the bearing width, ``w1`` .. ``w5`` the output centres / singletons of
TL, TLF, ST, TRF, TR. Presets: ``configs/fnn/table2.yaml`` (initial) and ``table3.yaml`` (paper-trained).
"""

from __future__ import annotations

import math
import os
from functools import cached_property
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from fnn_torch.settings import CONFIG_DIR
from ugv_common.config import check_keys, parse_yaml, read_text_file, shown

NEAR_CENTRE_NAMES = ("c11", "c21", "c31", "c41", "c51")
FAR_CENTRE_NAMES = ("c12", "c22", "c32", "c42", "c52")
BEARING_CENTRE_NAMES = ("c61", "c62", "c63", "c64", "c65")
DISTANCE_WIDTH_NAMES = ("sigma1", "sigma2", "sigma3", "sigma4", "sigma5")
BEARING_WIDTH_NAME = "sigma6"
OUTPUT_NAMES = ("w1", "w2", "w3", "w4", "w5")
WIDTH_NAMES = (*DISTANCE_WIDTH_NAMES, BEARING_WIDTH_NAME)
#: The N and F centre of each distance in turn (c11, c12, c21, ...): a (5, 2) array when reshaped.
SHOULDER_CENTRE_NAMES = tuple(name for pair in zip(NEAR_CENTRE_NAMES, FAR_CENTRE_NAMES) for name in pair)
#: The 26 names in the order the paper's tables list them.
PARAMETER_NAMES = (
    *SHOULDER_CENTRE_NAMES,
    *BEARING_CENTRE_NAMES,
    *WIDTH_NAMES,
    *OUTPUT_NAMES,
)
PRESETS = ("table2", "table3")


def format_parameter_table(values: Mapping[str, float], names=PARAMETER_NAMES, pairs_per_line: int = 5) -> str:
    """Lay out named values like the paper's Tables 2-3: ``weight value`` pairs, five per line, two decimals.

    Args:
        values: name -> value; every entry of ``names`` must be present.
        names: which values, in table order.
        pairs_per_line: how many ``weight value`` pairs per line (the paper has five).

    Returns:
        The table as text, with a header line.
    """
    header = "  ".join(f"{'weight':<7}{'value':>8}" for _ in range(min(pairs_per_line, len(names))))
    lines = [header.rstrip()]
    for start in range(0, len(names), pairs_per_line):
        chunk = names[start : start + pairs_per_line]
        lines.append("  ".join(f"{name:<7}{values[name]:>8.2f}" for name in chunk))
    return "\n".join(lines)


@dataclass(frozen=True)
class FuzzyParameters:
    """The 26 parameters of the fuzzy system, validated and read-only.

    Args:
        values: a mapping with exactly the names of :data:`PARAMETER_NAMES` to finite numbers; widths > 0.

    Raises:
        ValueError: a missing, unknown or non-finite entry, or a width <= 0.
    """

    values: Mapping[str, float]

    def __post_init__(self) -> None:
        check_keys("fuzzy parameters", self.values, PARAMETER_NAMES)
        missing = [name for name in PARAMETER_NAMES if name not in self.values]
        if missing:
            raise ValueError(f"fuzzy parameters: missing {', '.join(missing)}")
        clean = {}
        for name in PARAMETER_NAMES:
            value = self.values[name]
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"fuzzy parameters: {name} must be a number, got {shown(value)}")
            try:
                value = float(value)
            except OverflowError:
                raise ValueError(f"fuzzy parameters: {name} is too large for a number, got {shown(value)}") from None
            if not math.isfinite(value):
                raise ValueError(f"fuzzy parameters: {name} must be finite, got {value}")
            if name in WIDTH_NAMES and value <= 0:
                raise ValueError(f"fuzzy parameters: width {name} must be > 0, got {value}")
            clean[name] = value
        object.__setattr__(self, "values", MappingProxyType(clean))

    @classmethod
    def load(cls, preset_or_path: str | os.PathLike = "table2") -> FuzzyParameters:
        """Read a preset (``"table2"``, ``"table3"``) or a YAML file with the 26 names as keys.

        Raises:
            FileNotFoundError: no such preset (a name without a suffix that is not a file).
            ValueError: the file cannot be read, is not YAML within the bounds of ``parse_yaml``, is not a
                mapping, or see the class.
        """
        if isinstance(preset_or_path, str) and preset_or_path in PRESETS:
            path = CONFIG_DIR / f"{preset_or_path}.yaml"
        else:
            path = Path(preset_or_path)
            if not path.exists() and not path.suffix:
                raise FileNotFoundError(f"no parameter file {path}; presets are {', '.join(PRESETS)}")
        mapping = parse_yaml(read_text_file(path, "parameter file"), str(path))
        if not isinstance(mapping, Mapping):
            raise ValueError(f"{path}: expected a mapping of the 26 parameter names to numbers")
        try:
            return cls(mapping)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None

    @classmethod
    def table2(cls) -> FuzzyParameters:
        """The paper's initial values (Table 2)."""
        return cls.load("table2")

    @classmethod
    def table3(cls) -> FuzzyParameters:
        """The paper's trained values (Table 3, verbatim with its likely typos)."""
        return cls.load("table3")

    def _array(self, names) -> np.ndarray:
        array = np.array([self.values[name] for name in names])
        array.flags.writeable = False  # the parameters are read-only; the arrays are cached
        return array

    @cached_property
    def near_centres(self) -> np.ndarray:
        """(5,) c_i1, start of the fall of the N sets [distance unit]."""
        return self._array(NEAR_CENTRE_NAMES)

    @cached_property
    def far_centres(self) -> np.ndarray:
        """(5,) c_i2, end of the rise of the F sets [distance unit]."""
        return self._array(FAR_CENTRE_NAMES)

    @cached_property
    def shoulder_centres(self) -> np.ndarray:
        """(5, 2) the N and F centres of each distance [distance unit]."""
        return self._array(SHOULDER_CENTRE_NAMES).reshape(len(NEAR_CENTRE_NAMES), 2)

    @cached_property
    def shoulder_slopes(self) -> np.ndarray:
        """(5, 2) slopes of the N and F shoulders for :func:`fnn_torch.membership.shoulder`: 1/sigma, -1/sigma."""
        widths = self.distance_widths[:, None]
        slopes = np.concatenate([1 / widths, -1 / widths], axis=1)
        slopes.flags.writeable = False
        return slopes

    @cached_property
    def distance_widths(self) -> np.ndarray:
        """(5,) sigma_1 .. sigma_5 [distance unit]."""
        return self._array(DISTANCE_WIDTH_NAMES)

    @cached_property
    def bearing_centres(self) -> np.ndarray:
        """(5,) c_61 .. c_65 of L, LF, FR, RF, R [deg]."""
        return self._array(BEARING_CENTRE_NAMES)

    @property
    def bearing_width(self) -> float:
        """sigma_6 [deg]."""
        return self.values[BEARING_WIDTH_NAME]

    @cached_property
    def output_centres(self) -> np.ndarray:
        """(5,) w_1 .. w_5 of TL, TLF, ST, TRF, TR [deg]."""
        return self._array(OUTPUT_NAMES)

    def to_table(self) -> str:
        """The values laid out like the paper's Table 3, two decimals."""
        return format_parameter_table(self.values)

    def __str__(self) -> str:
        return self.to_table()
