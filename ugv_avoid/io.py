"""Atomic file writes for the CLIs: a crash or Ctrl-C never leaves a half-written result or checkpoint.

Built on `fnn_torch.atomic`; `atomic_path` is for writers that want a path (matplotlib, torch.save, csv).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from fnn_torch.atomic import atomic_target as atomic_path
from fnn_torch.atomic import atomic_write_bytes as write_bytes
from fnn_torch.atomic import atomic_write_text as write_text

__all__ = ["atomic_path", "write_bytes", "write_text", "write_json", "write_yaml"]


def write_json(path: str | Path, data: Any) -> None:
    write_text(path, json.dumps(data, indent=2) + "\n")


def write_yaml(path: str | Path, data: Any) -> None:
    write_text(path, yaml.safe_dump(data, sort_keys=False))
