"""Writing an export to files, each atomically: the one call export-fnn makes."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

from fnn_torch.atomic import atomic_write_bytes, atomic_write_text
from fnn_torch.export.c_code import CSection, export_c
from fnn_torch.export.onnx_graph import export_onnx
from fnn_torch.export.readable import export_yaml
from ugv_common.config import ConfigError, unknown

EXPORT_FORMATS = ("c", "onnx", "yaml")


def output_paths(fmt: str, out: str | os.PathLike) -> list[Path]:
    """Where :func:`write_export` puts a format: C: ``<out>.h`` and ``<out>.c`` (a ``.c`` or ``.h`` suffix of
    ``out`` is dropped); ONNX and YAML: ``out`` itself."""
    out = Path(out)
    if fmt == "c":
        stem = out.with_suffix("") if out.suffix in (".c", ".h") else out
        return [stem.with_name(stem.name + ".h"), stem.with_name(stem.name + ".c")]
    if fmt in ("onnx", "yaml"):
        return [out]
    raise ConfigError(f"export format: {unknown('value', fmt, EXPORT_FORMATS)}")


def write_export(model, fmt: str, out: str | os.PathLike, sections: Sequence[CSection] = ()) -> list[Path]:
    """Export ``model`` as ``fmt`` to ``out`` (see :func:`output_paths`), each file written atomically.

    Returns:
        The paths written.
    """
    paths = output_paths(fmt, out)
    if fmt == "c":
        if paths[0].stem == "" or not re.fullmatch(r"[A-Za-z_][0-9A-Za-z_\-]*", paths[0].stem):
            raise ValueError(f"--out {out}: the C file name must be a plain identifier (letters, digits, _ or -)")
        pair = export_c(model, paths[0].stem, sections)
        atomic_write_text(paths[0], pair.header)
        atomic_write_text(paths[1], pair.source)
    elif fmt == "onnx":
        atomic_write_bytes(paths[0], export_onnx(model))
    else:
        atomic_write_text(paths[0], export_yaml(model))
    return paths
