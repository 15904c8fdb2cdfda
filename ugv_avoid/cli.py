"""What every console entry point shares: argument parsing that fails in one line, config files with
`--set key=value` overrides, run directories, and the mapping of what ends a run to one line and an exit
status (the statuses: `ugv_avoid.launch`).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence, TypeVar

from ugv_avoid.launch import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE
from ugv_common.config import ConfigError, apply_overrides, from_dict, load_yaml

T = TypeVar("T")


class UsageError(Exception):
    """A bad command-line argument or config value; the CLI prints it as one line and exits 2."""


class WorkFailed(Exception):
    """The work ran but did not succeed (its outputs say how far it got); the CLI prints one line and exits 1."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument as a single line (`prog: error: ...`) and exits 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(message)


def training_parser(prog: str, description: str, default_config: Path, set_example: str, resume_help: str) -> OneLineParser:
    """The flags every training CLI shares: --config, --set (repeatable), --out, --resume."""
    parser = OneLineParser(prog=prog, description=description)
    parser.add_argument("--config", default=str(default_config), help=f"YAML config (default: configs/{default_config.name})")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help=f"override a config key, e.g. {set_example} (repeatable)")
    parser.add_argument("--out", default="runs", help="parent directory of the new run directory (default: runs/)")
    parser.add_argument("--resume", metavar="DIR", help=resume_help)
    return parser


def run_cli(prog: str, body: Callable[[], int]) -> int:
    """Run a CLI body and map what ends it to one line on stderr and an exit status (module table)."""
    try:
        return body()
    except (UsageError, ValueError, FileNotFoundError) as err:  # ConfigError, LayoutError, ... are ValueErrors
        status, message = EXIT_USAGE, os_error_text(err) if isinstance(err, OSError) else str(err)
    except OSError as err:
        status, message = EXIT_FAILED, os_error_text(err)
    except WorkFailed as err:
        status, message = EXIT_FAILED, str(err)
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"{prog}: error: {' '.join(message.split())}", file=sys.stderr)  # one line, whatever the message held
    return status


def os_error_text(err: OSError) -> str:
    """`path: reason` of an OSError (the path first, as every other error names its file)."""
    reason = err.strerror or str(err)
    if err.filename is None:
        return reason
    target = f" -> {err.filename2}" if err.filename2 is not None else ""
    return f"{err.filename}{target}: {reason}"


def load_config(cls: type[T], path: str | Path | None, overrides: Sequence[str] = ()) -> T:
    """Build config dataclass `cls` from a YAML file (or its defaults) plus `--set key=value` overrides."""
    data: dict[str, Any] = load_yaml(path) if path else {}
    try:
        return from_dict(cls, apply_overrides(data, overrides))
    except ConfigError as err:
        source = f"{path}: " if path else ""
        raise ConfigError(f"{source}{err}") from None


def new_run_dir(base: str | Path, prefix: str) -> Path:
    """A fresh directory `base/prefix-YYYYmmdd-HHMMSS[-n]`."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(base)
    for n in range(1000):
        candidate = base / (f"{prefix}-{stamp}" + (f"-{n}" if n else ""))
        try:
            candidate.mkdir(parents=True)
            return candidate
        except FileExistsError:
            continue
    raise UsageError(f"cannot create a run directory under {base}")
