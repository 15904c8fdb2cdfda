"""Optional dependencies: imported on first use, and one install line when one is missing.

Each optional feature is an extra of the distribution (pyproject.toml): `video` (moviepy), `tensorboard`,
`onnx` and `extremity` (extremitypathfinder). A missing one is reported the same way everywhere, naming what
needs it and the command that installs it; the CLIs print it as one line and exit 2.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from ugv_common.config import ConfigError


class MissingDependency(ConfigError, ImportError):
    """An optional package is not installed. Both an ImportError (what it is) and a ConfigError (a usage
    error: the CLIs report it in one line, like a bad setting)."""


def install_hint(module: str, extra: str, purpose: str) -> str:
    """The one message: "<purpose> needs <module>: pip install 'ugv-avoid[<extra>]'"."""
    return f"{purpose} needs the {module} package: pip install 'ugv-avoid[{extra}]' (or pip install {module})"


def is_installed(module: str) -> bool:
    """Whether `module` can be imported (without importing it)."""
    return importlib.util.find_spec(module) is not None


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import the optional `module`, or raise MissingDependency with the install line.

    Args:
        module: the import name (``"moviepy"``).
        extra: the extra of ugv-avoid that installs it (``"video"``).
        purpose: what needs it, for the message (``"--record"``).
    """
    if not is_installed(module):
        raise MissingDependency(install_hint(module, extra, purpose))
    return importlib.import_module(module)
