"""What every console entry point shares: argument parsing that fails in one line, config files with
`--set key=value` overrides, env settings from `--env-config FILE`, and run directories."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable, Sequence, TypeVar

from ugv_common.config import ConfigError, apply_overrides, from_dict, load_yaml, merge
from ugv_common.resources import preset_file, preset_names

T = TypeVar("T")


class UsageError(Exception):
    """A bad command-line argument or config value; the CLI prints it as one line and exits 2."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument as a single line (`prog: error: ...`) and exits 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(message)


def training_parser(prog: str, description: str, default_config: Path, set_example: str, resume_help: str) -> OneLineParser:
    """The flags every training CLI shares: --config, --env-config, --set (repeatable), --out, --resume."""
    parser = OneLineParser(prog=prog, description=description)
    parser.add_argument("--config", default=str(default_config), help=f"YAML config (default: configs/{default_config.name})")
    parser.add_argument("--env-config", metavar="FILE", default=None,
                        help="env settings for training and evaluation, merged into the config's env: a YAML file of "
                             f"EnvConfig keys or a preset name ({', '.join(preset_names('env'))}); --set env.KEY=VALUE "
                             "applies after it")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help=f"override a config key, e.g. {set_example}; env settings as env.KEY=VALUE, nested keys "
                             "dotted (repeatable)")
    parser.add_argument("--out", default="runs", help="parent directory of the new run directory (default: runs/)")
    parser.add_argument("--resume", metavar="DIR", help=resume_help)
    return parser


def run_cli(prog: str, body: Callable[[], int]) -> int:
    """Run a CLI body; turn user errors (bad config, bad layout, bad arguments) into one line + exit 2."""
    try:
        return body()
    except (UsageError, ValueError, FileNotFoundError) as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return 130


def load_env_file(spec: str | Path) -> dict[str, Any]:
    """The env settings of an `--env-config` argument: a YAML file of EnvConfig keys, or a preset name from
    `configs/env/` (checked when the settings are built into an `EnvConfig`)."""
    return load_yaml(preset_file("--env-config", spec, "env", kind="env"))


def load_config(cls: type[T], path: str | Path | None, overrides: Sequence[str] = (), env_config: str | Path | None = None) -> T:
    """Build config dataclass `cls` from a YAML file (or its defaults), the `--env-config` settings merged into its
    `env` key, then `--set key=value` overrides."""
    data: dict[str, Any] = load_yaml(path) if path else {}
    try:
        if env_config is not None:
            data = merge(data, {"env": load_env_file(env_config)})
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
