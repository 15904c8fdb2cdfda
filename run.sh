#!/usr/bin/env bash
# One entry point for a fresh machine with only Python 3.11: creates (or reuses) .venv, installs
# torch==2.13.0 first (a CPU build; an unpinned torch would pull a multi-GB CUDA build), then this package
# with its dev extra, and runs a task.
#
#   ./run.sh benchmark [ugv-benchmark flags]   the main job: the benchmark on its quick defaults
#   ./run.sh test [pytest flags]               the test suite (add -m slow for the statistical checks)
#   ./run.sh <console script> [flags]          any entry point: train-fnn, train-ppo, export-fnn, ...
set -euo pipefail
cd "$(dirname "$0")"

PYTHON=${PYTHON:-}
if [ -z "$PYTHON" ]; then
  for candidate in python3.11 python3 python; do
    if command -v "$candidate" >/dev/null 2>&1; then PYTHON=$candidate; break; fi
  done
fi
[ -n "$PYTHON" ] || { echo "run.sh: no python3 found; install Python 3.11" >&2; exit 2; }

if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
# Reinstall only when the dependency list changed since the last install.
stamp=.venv/.install-stamp
want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q "torch==2.13.0"
  .venv/bin/python -m pip install -q -e ".[dev]"
  echo "$want" > "$stamp"
fi

task=${1:-}
[ -n "$task" ] || { sed -n '2,8p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
shift
case "$task" in
  test) exec .venv/bin/python -m pytest "$@" ;;
  benchmark) exec .venv/bin/ugv-benchmark "$@" ;;
  *) exec ".venv/bin/$task" "$@" ;;
esac
