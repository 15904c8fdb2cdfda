"""Reading a model checkpoint as data: tensors and plain data only, never code, checked before use.

``torch.load(..., weights_only=True)`` unpickles only tensors, numbers, strings and containers; anything else
(a class to import, a function to call) is refused before it runs. The size of the file, and of what its
archive expands to, is bounded before it is read, and every tensor that comes back is checked against what
the caller expects, so a corrupt or hostile file is a ``ValueError`` naming the file and the field.
"""

from __future__ import annotations

import os
import pickle
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from ugv_common.config import checked_file_size

#: The largest torch file read [bytes], before and after expansion: far above any model here (the PPO
#: policy is 150 kB, an FNN checkpoint 10 kB, a fit checkpoint of the behaviour FNN 60 kB).
MAX_TORCH_FILE_BYTES = 64 * 2**20
FLOAT_DTYPES = (torch.float32, torch.float64)


def first_line(error: BaseException, limit: int = 160) -> str:
    """The first line of an exception's message, at most `limit` characters (torch's are paragraphs)."""
    text = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def load_torch_file(path: str | os.PathLike, what: str = "checkpoint", max_bytes: int = MAX_TORCH_FILE_BYTES) -> Any:
    """``torch.load`` a file with ``weights_only=True`` on the CPU, within a size bound.

    Args:
        path: the file.
        what: what the file should be, for the error message ("FNN checkpoint", "PPO policy", ...).
        max_bytes: the largest file, and the largest total its zip archive may expand to.

    Raises:
        ValueError: the file is missing, too large, not a torch file, or holds anything but tensors and
            plain data (which could run code, so it is not loaded). The message names the file.
    """
    path = Path(path)
    checked_file_size(path, what, max_bytes)
    if zipfile.is_zipfile(path):  # torch's format is a zip archive; bound what it expands to
        try:
            with zipfile.ZipFile(path) as archive:
                expanded = sum(member.file_size for member in archive.infolist())
        except (zipfile.BadZipFile, OSError) as error:
            raise ValueError(f"{path}: not a readable {what} ({first_line(error)})") from None
        if expanded > max_bytes:
            raise ValueError(f"{path}: expands to {expanded:,} bytes, larger than any {what}; not loaded")
    try:
        with warnings.catch_warnings():  # torch warns about the pickle protocol of a foreign file: it is judged below
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        reason = _unpickler_reason(str(error))
        if "global" in reason.lower():
            raise ValueError(f"{path}: refused: it names code to run on loading ({reason}); only tensors and plain "
                             f"data are loaded") from None
        raise ValueError(f"{path}: not a readable {what} ({reason})") from None
    except Exception as error:  # torch raises RuntimeError, EOFError, KeyError, ... for a corrupt file
        raise ValueError(f"{path}: not a readable {what} ({type(error).__name__}: {first_line(error)})") from None


def read_checkpoint(path: str | os.PathLike, expected_format: str) -> Mapping[str, Any]:
    """The checkpoint dict at `path` (see `load_torch_file`), whose "format" must be `expected_format`.

    Raises:
        ValueError: naming the file: unreadable (missing, corrupt, too large, or holding anything but tensors
            and plain data), or of another format.
    """
    path = Path(path)
    checkpoint = load_torch_file(path)
    if not isinstance(checkpoint, Mapping) or checkpoint.get("format") != expected_format:
        raise ValueError(f"{path}: not a {expected_format} checkpoint")
    return checkpoint


def _unpickler_reason(message: str) -> str:
    """The one informative sentence of torch's weights-only refusal (the rest is advice to load it unsafely)."""
    _, _, reason = message.partition("WeightsUnpickler error:")
    reason = " ".join(reason.split()) or " ".join(message.split())
    for end in (" was not an allowed global", " Check the documentation", ". Please"):
        reason = reason.split(end)[0]
    return reason[:120]


def check_state_dict(source: str, state: Any, expected: Mapping[str, torch.Tensor], field: str = "state_dict",
                     dtypes: tuple[torch.dtype, ...] = FLOAT_DTYPES) -> dict[str, torch.Tensor]:
    """Check a loaded state dict against a model's own: the same names and shapes, float tensors, all finite.

    Args:
        source: the file, for the message.
        state: what was loaded.
        expected: the model's ``state_dict()``.
        field: where `state` sits in the file, for the message.
        dtypes: the accepted dtypes.

    Returns:
        `state` as a plain dict.

    Raises:
        ValueError: naming the file and the first entry that does not fit.
    """
    if not isinstance(state, Mapping):
        raise ValueError(f"{source}: {field}: expected a mapping of tensors, got {type(state).__name__}")
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or unexpected:
        raise ValueError(f"{source}: {field}: parameters do not fit the model (missing {missing[:5]}, unexpected "
                         f"{[str(name)[:40] for name in unexpected[:5]]})")
    for name, reference in expected.items():
        tensor = state[name]
        where = f"{field}.{name}"
        if not isinstance(tensor, torch.Tensor):
            raise ValueError(f"{source}: {where}: expected a tensor, got {type(tensor).__name__}")
        if tensor.dtype not in dtypes:
            raise ValueError(f"{source}: {where}: dtype {tensor.dtype}, expected one of {[str(d) for d in dtypes]}")
        if tuple(tensor.shape) != tuple(reference.shape):
            raise ValueError(f"{source}: {where}: shape {tuple(tensor.shape)}, expected {tuple(reference.shape)}")
        if not bool(torch.isfinite(tensor).all()):
            raise ValueError(f"{source}: {where}: holds NaN or infinite values")
    return dict(state)


def check_finite(source: str, field: str, value: Any) -> None:
    """Raise ValueError naming `source` and the entry of `value` (nested mappings and lists of tensors and
    numbers, e.g. an optimizer state) that holds a NaN or an infinity."""
    pending, seen = [(field, value)], set()
    while pending:  # a loop, not recursion: a crafted file may nest deeply, or share one part many times
        where, item = pending.pop()
        if id(item) in seen:
            continue
        seen.add(id(item))
        if isinstance(item, torch.Tensor):
            if item.is_floating_point() and not bool(torch.isfinite(item).all()):
                raise ValueError(f"{source}: {where}: holds NaN or infinite values")
        elif isinstance(item, float):
            if item != item or item in (float("inf"), float("-inf")):
                raise ValueError(f"{source}: {where}: must be finite, got {item!r}")
        elif isinstance(item, Mapping):
            pending.extend((f"{where}.{key}", entry) for key, entry in item.items())
        elif isinstance(item, (list, tuple)):
            pending.extend((f"{where}[{index}]", entry) for index, entry in enumerate(item))
