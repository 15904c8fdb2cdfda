"""Compile export-fnn's C with the machine's compiler and call it through ctypes (for the export tests).

The generated pair and a small test harness (batch loops, so one ctypes call covers thousands of inputs)
are compiled together into a shared library with the strict flags of `fnn_torch.export.STRICT_C_FLAGS`.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np
import pytest

from fnn_torch.export import CExport, compile_c, find_c_compiler

requires_cc = pytest.mark.skipif(find_c_compiler() is None, reason="no C compiler (cc, gcc or clang) on PATH")


def write_pair(directory: Path, pair: CExport) -> Path:
    """Write the pair into `directory`; returns the source's path."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / f"{pair.stem}.h").write_text(pair.header)
    source = directory / f"{pair.stem}.c"
    source.write_text(pair.source)
    return source


def load_library(directory: Path, pair: CExport, harness: str, name: str = "harness", defines=()) -> ctypes.CDLL:
    """Compile the pair with `harness` (C text that includes "<stem>.h") into a shared library and load it."""
    source = write_pair(directory, pair)
    harness_path = directory / f"{name}.c"
    harness_path.write_text(harness.replace("STEM_H", f'"{pair.stem}.h"'))
    library = compile_c([source, harness_path], directory / f"lib{name}.so", shared=True, extra=list(defines))
    return ctypes.CDLL(str(library))


def pointer(array: np.ndarray) -> ctypes.c_void_p:
    """A C pointer to a contiguous numpy array's data."""
    assert array.flags["C_CONTIGUOUS"]
    return array.ctypes.data_as(ctypes.c_void_p)
