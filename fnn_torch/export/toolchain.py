"""The machine's C toolchain, for checking the generated C (the tests and scripts/bench_export.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

#: What the tests and scripts/bench_export.py compile the C with: strict C99, float32 only (a double
#: promotion would be a slow software routine on a single-precision FPU), every warning an error.
STRICT_C_FLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Wdouble-promotion",
                  "-Werror", "-O2")


def find_c_compiler() -> str | None:
    """The machine's C compiler (``$CC``, else cc, gcc or clang on PATH), or None."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else []
    candidates += ["cc", "gcc", "clang"]
    return next((path for path in map(shutil.which, candidates) if path), None)


def compile_c(sources: Sequence[str | os.PathLike], output: str | os.PathLike, *, flags: Sequence[str] = STRICT_C_FLAGS,
              object_only: bool = False, shared: bool = False, extra: Sequence[str] = ()) -> Path:
    """Compile C sources with the machine's compiler (for the tests and scripts/bench_export.py).

    Args:
        sources: the .c files.
        output: the object file, shared library or executable to write.
        flags: compiler flags (default :data:`STRICT_C_FLAGS`).
        object_only: compile only (``-c``, one source).
        shared: link a shared library (``-shared -fPIC``).
        extra: more arguments (defines, include paths, libraries).

    Raises:
        RuntimeError: no compiler, or the compiler failed (its messages included).
    """
    compiler = find_c_compiler()
    if compiler is None:
        raise RuntimeError("no C compiler found (set CC, or install gcc or clang)")
    command = [compiler, *flags, *(["-c"] if object_only else []), *(["-shared", "-fPIC"] if shared else []),
               *map(str, sources), "-o", str(output), *extra]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed:\n{result.stdout}{result.stderr}")
    return Path(output)


def undefined_symbols(object_file: str | os.PathLike) -> list[str]:
    """Symbols an object file needs from elsewhere (``nm -u``): none means no libm and no libc."""
    nm = shutil.which("nm")
    if nm is None:
        raise RuntimeError("nm not found (binutils)")
    result = subprocess.run([nm, "-u", str(object_file)], capture_output=True, text=True, check=True)
    return [line.split()[-1] for line in result.stdout.splitlines() if line.strip()]
