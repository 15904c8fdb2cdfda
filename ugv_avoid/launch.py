"""How a console script starts and ends: the exit statuses, and an import that Ctrl-C cannot turn into a
traceback.

| status | meaning |
|---|---|
| 0 | done |
| 1 | the work failed: a file could not be written or read while running (disk full, no permission, `--out` under a file), or (ugv-benchmark) some episodes ended in `error`; what was finished is written |
| 2 | usage: a bad argument, config value or input file (missing, malformed, hostile); nothing was done |
| 130 | interrupted (Ctrl-C); resumable work was checkpointed first |

Every error is one line on stderr, `<prog>: error: <message>`, naming the file and the field.

This module imports nothing but the standard library, so that the seconds a CLI spends importing torch and
the env stack happen inside `launch`, where a Ctrl-C is caught.
"""

from __future__ import annotations

import gc
import importlib
import signal
import sys

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

# Set by the Ctrl-C handler. A KeyboardInterrupt raised inside a library's C callback is printed and dropped
# (measured: numba's compiler, llvmlite's object-cache callback, while a kernel compiles on its first call), so
# the work would go on as if nothing had been pressed; the flag keeps the request.
_interrupted = False


def _on_interrupt(signum, frame) -> None:
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if Ctrl-C was pressed and a library swallowed it; long loops call this between
    units of work."""
    if _interrupted:
        raise KeyboardInterrupt


def launch(module: str, prog: str) -> None:
    """Import the CLI module `module` and run its `main()`; exit with its status (130 on Ctrl-C meanwhile, also
    when a library swallowed the KeyboardInterrupt)."""
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not when embedded with a handler of its own
        signal.signal(signal.SIGINT, _on_interrupt)
    try:
        main = importlib.import_module(module).main
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        raise SystemExit(EXIT_INTERRUPTED) from None
    status = main()
    if _interrupted and status == EXIT_OK:  # pressed, but the KeyboardInterrupt never reached the CLI
        print(f"\n{prog}: interrupted", file=sys.stderr)
        status = EXIT_INTERRUPTED
    # The process ends here. The interpreter's final garbage collections would each traverse every object
    # that exists now (over 200,000 once torch is imported; measured: 0.6-1.0 s of the exit after importing
    # torch alone, 1.1-1.3 s after a small benchmark run); frozen, they skip them. Objects are still released,
    # files closed and atexit handlers run; only reference cycles among them are left for the OS to reclaim,
    # as Python never promises their finalizers at exit.
    gc.freeze()
    raise SystemExit(status)


def train_fnn() -> None:
    launch("ugv_avoid.train_fnn", "train-fnn")


def train_ppo() -> None:
    launch("ugv_avoid.train_ppo", "train-ppo")


def ugv_benchmark() -> None:
    launch("ugv_avoid.benchmark.cli", "ugv-benchmark")


def export_fnn() -> None:
    launch("ugv_avoid.export_cli", "export-fnn")


def ugv_replay() -> None:
    launch("ugv_avoid.replay", "ugv-replay")


def ugv_convert_sb3() -> None:
    launch("ugv_avoid.sb3_convert", "ugv-convert-sb3")


def tune_ppo() -> None:
    launch("ugv_avoid.tuning.ppo", "tune-ppo")


def tune_fnn() -> None:
    launch("ugv_avoid.tuning.fnn", "tune-fnn")
