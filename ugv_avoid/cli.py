"""What every console entry point shares: argument parsing that fails in one line, `--version`, the
`--config` / `--set key=value` pair, run directories, and the mapping of what ends a run to one line and
an exit status (the statuses: `ugv_avoid.launch`).

Every CLI takes `--config` (the config it runs on: a training config for train-fnn / train-ppo, an env config
for ugv-benchmark, ugv-replay, export-fnn and the demo) and repeatable `--set KEY=VALUE` overrides of its
keys, parsed by the same `ugv_common.config.from_dict`. A bad key is reported where it was written: in the
file, or as a `--set` error.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, TypeVar

from ugv_avoid.launch import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE
from ugv_common import __version__
from ugv_common.config import ConfigError, apply_overrides, from_dict, load_yaml, merge, to_dict
from ugv_common.resources import preset_file

T = TypeVar("T")
#: The prefix of env keys in `--set env.KEY=VALUE`; an env config's own CLI takes the key with or without it.
ENV_PREFIX = "env."


class UsageError(Exception):
    """A bad command-line argument or config value; the CLI prints it as one line and exits 2."""


class WorkFailed(Exception):
    """The work ran but did not succeed (its outputs say how far it got); the CLI prints one line and exits 1."""


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports a bad argument as a single line (`prog: error: ...`) and exits 2; every CLI built
    on it answers `--version`."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.add_argument("--version", action="version", version=f"%(prog)s {__version__}",
                          help="print the version of ugv-avoid and exit")

    def error(self, message: str):  # noqa: D401 - argparse API
        raise UsageError(message)


def add_config_arguments(parser: argparse.ArgumentParser, what: str, default: str | None, set_example: str,
                         aliases: Sequence[str] = (), default_help: str | None = None) -> None:
    """--config and --set, the same on every CLI.

    Args:
        what: the config, for the help ("the training config", "the env config").
        default: the --config default (a preset name or a path).
        set_example: a KEY=VALUE for the help.
        aliases: older names of --config that still work (e.g. "--env-config").
        default_help: how the help describes the default, when not simply `default`.
    """
    parser.add_argument("--config", *aliases, dest="config", default=default, metavar="PRESET|YAML",
                        help=f"{what}: a preset of the shipped configs/ or a YAML file (default: {default_help or default})")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help=f"override one key of {what}, dotted for nested keys, e.g. {set_example} (repeatable)")


def training_parser(prog: str, description: str, default_config: str, set_example: str, resume_help: str) -> OneLineParser:
    """The flags every training CLI shares: --config, --env-config, --set (repeatable), --out, --resume."""
    parser = OneLineParser(prog=prog, description=description)
    add_config_arguments(parser, "the training config", default_config, set_example)
    parser.add_argument("--env-config", metavar="PRESET|YAML", default=None,
                        help="env settings for training and evaluation, merged into the training config's env before "
                             "--set: an env preset of the shipped configs/env/ (e.g. paper_conditions) or a YAML file of "
                             "EnvConfig keys; --set env.KEY=VALUE then overrides single keys")
    parser.add_argument("--out", default="runs", help="parent directory of the new run directory (default: runs/)")
    parser.add_argument("--resume", metavar="DIR", help=resume_help)
    return parser


def add_backend_flags(parser: argparse.ArgumentParser, what: str, local_workers: str = "1, this process") -> None:
    """--backend / --workers / --address: where `what` runs (`ugv_avoid.parallel`); results do not depend on it.
    `local_workers` describes the command's default number of local processes (its own default applies it)."""
    from ugv_avoid.parallel import BACKENDS

    parser.add_argument("--backend", choices=BACKENDS, default="local",
                        help=f"where {what} run: 'local' (this machine) or 'ray' (Ray tasks; needs the ray extra). The "
                             "results are the same on either. Default: local")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help=f"local: N parallel processes (default: {local_workers}); ray: at most N tasks at once "
                             "(default: every CPU of the cluster)")
    parser.add_argument("--address", metavar="ADDR", default=None,
                        help="with --backend ray: the cluster to join (host:port, or 'auto' for the one `ray start` "
                             "started on this machine); default: start a local Ray")


def backend_from_args(args: argparse.Namespace):
    """The `ugv_avoid.parallel.Backend` of add_backend_flags' flags (UsageError for a bad combination)."""
    return checked_backend(args.backend, args.workers, args.address)


def checked_backend(name: str, workers: int | None, address: str | None):
    """`ugv_avoid.parallel.make_backend`, its errors as a UsageError naming the flag."""
    from ugv_avoid.parallel import make_backend

    try:
        return make_backend(name, workers, address)
    except ValueError as err:
        raise UsageError(f"--{err}") from None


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


def with_overrides(cls: type[T], data: Mapping[str, Any], overrides: Sequence[str], source: str) -> T:
    """Config dataclass `cls` from plain `data` (read from `source`) with `--set key=value` overrides.

    Raises:
        ConfigError: naming where the bad key or value was written: `source`, or the first `--set` that
            makes the config invalid.
    """
    try:
        return from_dict(cls, apply_overrides(data, overrides))
    except ConfigError as error:
        combined = error
    try:
        from_dict(cls, data)
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from None
    for count, text in enumerate(overrides, start=1):
        patched = apply_overrides(data, overrides[:count])  # a malformed --set names itself
        try:
            from_dict(cls, patched)
        except ConfigError as error:
            raise ConfigError(f"--set {text}: {error}") from None
    raise combined


def load_config(cls: type[T], spec: str | Path, overrides: Sequence[str] = (), env_config: str | Path | None = None) -> T:
    """Config dataclass `cls` from `--config` (a YAML file, or the name of one at the top of the shipped
    configs/, e.g. ``train_fnn_shipped``), the `--env-config` settings merged into its `env` key, then `--set
    key=value` overrides (see :func:`with_overrides`)."""
    path = preset_file("--config", spec, "", "config")
    data, source = load_yaml(path), str(path)
    if env_config is not None:
        data = merge(data, {"env": load_yaml(preset_file("--env-config", env_config, "env", "env"))})
        source = f"{path} with --env-config {env_config}"
    return with_overrides(cls, data, overrides, source)


def load_env_settings(spec: str | Path | None, overrides: Sequence[str] = ()):
    """The `EnvConfig` of `--config` (an env preset name or a YAML file; None: the defaults) and `--set`.

    A `--set` key may carry an `env.` prefix (`env.sensors=ideal`), as the training configs' env keys do;
    EnvConfig has no key named env, so the two spellings cannot collide.
    """
    from ugv_gym.env_config import EnvConfig, load_env_config

    base = load_env_config(spec)
    overrides = [text.strip()[len(ENV_PREFIX):] if text.strip().startswith(ENV_PREFIX) else text for text in overrides]
    return with_overrides(EnvConfig, to_dict(base), overrides, f"--config {spec}" if spec is not None else "the defaults")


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
