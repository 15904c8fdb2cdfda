"""The files shipped with the toolkit, found the same way in a checkout and in an installed wheel.

The repository's `configs/` and `models/` folders are installed as the data packages `ugv_common.configs` and
`ugv_common.models` (pyproject.toml maps them with `package-dir`, so the folders a user sees stay at the top
of the checkout). Everything reads them through :func:`packaged`, with `importlib.resources`, never relative
to a source file: that is what makes `pip install ugv-avoid` work outside the checkout.

Which package reads which folder: `ugv_gym` reads `configs/env`, `configs/faults` and `configs/layouts`;
`fnn_torch` reads `configs/fnn`; `ugv_avoid` reads the training configs at the top of `configs/` and
`models/`. A user's own file is always accepted by its path instead (:func:`resolve_preset`).
"""

from __future__ import annotations

import atexit
import contextlib
import importlib.resources
from pathlib import Path

from ugv_common.config import ConfigError, suggest

CONFIGS = "ugv_common.configs"
MODELS = "ugv_common.models"
YAML_SUFFIXES = (".yaml", ".yml")

# A packaged file inside a zip import has no path of its own: `as_file` extracts it for the life of the
# process. Unpacked installs (pip's, editable ones) hand back the real path and extract nothing.
_extracted = contextlib.ExitStack()
atexit.register(_extracted.close)


def packaged(package: str, *parts: str) -> Path:
    """The path of a shipped file or folder, e.g. ``packaged(CONFIGS, "env", "default.yaml")``.

    Args:
        package: :data:`CONFIGS` or :data:`MODELS`.
        parts: the path inside it, one folder or file name per argument.
    """
    resource = importlib.resources.files(package).joinpath(*parts)
    return _extracted.enter_context(importlib.resources.as_file(resource))


def config_path(*parts: str) -> Path:
    """A path inside the shipped `configs/`, e.g. ``config_path("fnn", "table2.yaml")``."""
    return packaged(CONFIGS, *parts)


def model_path(*parts: str) -> Path:
    """A path inside the shipped `models/`, e.g. ``model_path("fnn", "model.pt")``."""
    return packaged(MODELS, *parts)


def preset_names(folder: str, suffixes: tuple[str, ...] = YAML_SUFFIXES) -> list[str]:
    """The preset names (file stems) in `configs/<folder>/`, sorted."""
    directory = config_path(folder)
    return sorted(p.stem for p in directory.iterdir() if p.is_file() and p.suffix in suffixes)


def is_path_spec(spec: str | Path, suffixes: tuple[str, ...] = YAML_SUFFIXES) -> bool:
    """Whether `spec` names a user's file by path (a Path, or a string ending in one of `suffixes`), not a preset."""
    return isinstance(spec, Path) or str(spec).lower().endswith(suffixes)


def preset_file(key: str, spec: str | Path, folder: str, kind: str, suffixes: tuple[str, ...] = YAML_SUFFIXES) -> Path:
    """The file a config option names: a user's file by its path, or a shipped preset by its name.

    Args:
        key: the option, for the message (e.g. ``"faults"``).
        spec: a path (see :func:`is_path_spec`), returned as it is (reading it reports a missing file), or the
            name of a file in `configs/<folder>/`.
        folder: the presets' folder inside `configs/`.
        kind: what the presets hold, for the message (``"env"``: "unknown env preset").
        suffixes: what makes a string a path, and the presets' file suffixes.

    Raises:
        ConfigError: an unknown preset name (with the nearest name and the list).
    """
    if is_path_spec(spec, suffixes):
        return Path(spec)
    names = preset_names(folder, suffixes)
    if spec in names:
        return next(path for suffix in suffixes if (path := config_path(folder, f"{spec}{suffix}")).is_file())
    raise ConfigError(f"{key}: unknown {kind} preset {str(spec)!r}{suggest(str(spec), names)}; presets: {names}")
