"""An output folder that one run owns: fresh or emptied first, and locked while the run writes into it.

Reusing a folder must not leave an earlier run's files beside the new ones, and two runs writing into one
folder must not interleave. `claim_output_folder` refuses a folder that holds anything (or, with `force`,
empties it, but only of files the command itself writes: a mistyped path is never wiped), and holds an
advisory lock (`fcntl.flock` on `.lock` in the folder, which stays there) until the run ends. The
operating system releases the lock when the process dies, so a run killed with `kill -9` leaves no folder
locked for ever.
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from ugv_avoid.cli import UsageError

LOCK_NAME = ".lock"


@contextmanager
def claim_output_folder(path: str | os.PathLike, force: bool, owned: Callable[[str], bool],
                        flag: str = "--out") -> Iterator[Path]:
    """Create or take over `path` for one run, locked until the block ends.

    Args:
        path: the folder (created with its parents if missing).
        force: empty a folder that holds an earlier run's outputs instead of refusing it.
        owned: whether a file name is one the command writes (only such files are removed by `force`).
        flag: the option that named the folder, for the messages.

    Raises:
        UsageError: `path` is a file, is locked by another run, is not empty (without `force`), or holds
            something the command does not write (with `force`).
        OSError: the folder cannot be created or written (the CLI reports it in one line, exit 1).
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{flag} {folder}: exists and is not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    lock_path = folder / LOCK_NAME
    lock = open(lock_path, "a+", encoding="utf-8")
    locked = False
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            locked = True
        except BlockingIOError:
            lock.seek(0)
            holder = lock.read().strip() or "?"
            raise UsageError(f"{flag} {folder}: another run (pid {holder}) is writing there; wait for it to end or "
                             "choose another folder") from None
        entries = sorted(entry for entry in folder.iterdir() if entry.name != LOCK_NAME)
        if entries and not force:
            raise UsageError(f"{flag} {folder}: not empty ({len(entries)} entries, e.g. {entries[0].name}); choose a new "
                             "folder, or pass --force to replace an earlier run's outputs")
        foreign = [entry for entry in entries if not owned(entry.name) or entry.is_symlink()]
        if foreign:
            raise UsageError(f"{flag} {folder}: --force clears only this command's own outputs, and "
                             f"{foreign[0].name} is not one; choose another folder")
        for entry in entries:
            if entry.is_dir():
                shutil.rmtree(entry)
            else:
                entry.unlink()
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        yield folder
    finally:
        # The lock file stays: deleting it would let a run that opened it just before lock a file no longer
        # in the folder while a third run locks a new one.
        if locked:
            lock.truncate(0)
        lock.close()  # releases the lock
