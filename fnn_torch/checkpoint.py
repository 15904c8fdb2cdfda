"""Reading a model checkpoint as data: `torch.load(weights_only=True)`, its format checked, one clear error."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch


def read_checkpoint(path: str | os.PathLike, expected_format: str) -> Mapping[str, Any]:
    """The checkpoint dict at `path`, whose "format" must be `expected_format`.

    Raises:
        ValueError: naming the file: unreadable (missing, corrupt, or holding anything but tensors and plain
            data), or of another format.
    """
    path = Path(path)
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for a corrupt file
        raise ValueError(f"{path}: not a readable checkpoint ({type(error).__name__}: {error})") from None
    if not isinstance(checkpoint, Mapping) or checkpoint.get("format") != expected_format:
        raise ValueError(f"{path}: not a {expected_format} checkpoint")
    return checkpoint
