"""The toolkit as a user gets it: a wheel built from this checkout, installed into a fresh venv outside it.

The wheel must carry every module, the configs, the rule table, Tables 2-3, the behaviour design and the
shipped models (they are package data: ugv_common.resources), and work from another directory: gym.make,
FuzzyController.from_table2() and a one-episode ugv-benchmark of fuzzy, fnn and ppo. The editable install
that ./run.sh makes must read the same files from any directory too.

The fresh venv gets no copy of the heavy dependencies (torch, stable-baselines3, ...): a .pth file, written
after the wheel is installed, appends this venv's site-packages to its path. Such a path entry is never
scanned for .pth files, so the editable install's finder stays off and only the wheel's copy of the
packages can be imported.
"""

from __future__ import annotations

import csv
import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("ugv_common", "ugv_gym", "fnn_torch", "ugv_avoid")
# Where a checkout's package data lands in the wheel (pyproject.toml: package-dir).
DATA = {"configs": "ugv_common/configs", "models": "ugv_common/models"}
SKIP = shutil.ignore_patterns(".venv", ".git", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", "runs", "out")


def run(command: list, cwd: Path, timeout: int = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(MPLBACKEND="Agg", SDL_VIDEODRIVER="dummy", PYTHONWARNINGS="error")
    result = subprocess.run([str(c) for c in command], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, f"{command} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result


def source_files() -> set[str]:
    """Every file the wheel must hold, by its path inside the wheel."""
    wanted = set()
    for package in PACKAGES:
        wanted |= {p.relative_to(REPO).as_posix() for p in (REPO / package).rglob("*")
                   if p.is_file() and "__pycache__" not in p.parts}
    for folder, target in DATA.items():
        wanted |= {f"{target}/{p.relative_to(REPO / folder).as_posix()}" for p in (REPO / folder).rglob("*")
                   if p.is_file() and "__pycache__" not in p.parts}
    return wanted


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # Built from a copy, so that setuptools' build/ and egg-info never land in (or leak stale files from) the checkout.
    work = tmp_path_factory.mktemp("wheel")
    shutil.copytree(REPO, work / "src", ignore=SKIP)
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
         "-w", work / "dist", work / "src"], cwd=work)
    (built,) = (work / "dist").glob("ugv_avoid-*.whl")
    return built


@pytest.fixture(scope="module")
def fresh(tmp_path_factory, wheel) -> Path:
    """A venv outside the checkout with the wheel installed; returns its bin/ folder."""
    root = tmp_path_factory.mktemp("fresh") / "venv"
    venv.create(root, with_pip=False)
    python = root / "bin" / "python"
    run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel], cwd=root)
    site = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=root).stdout.strip())
    outer = dict.fromkeys(sysconfig.get_paths()[key] for key in ("purelib", "platlib"))
    (site / "zz_dependencies.pth").write_text("".join(f"{path}\n" for path in outer))
    return root / "bin"


def test_the_wheel_holds_every_module_config_and_model(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = source_files() - names
    assert not missing, f"not in the wheel: {sorted(missing)}"
    assert {f"{package}/py.typed" for package in PACKAGES} <= names
    metadata = next(n for n in names if n.endswith(".dist-info/METADATA"))
    text = zipfile.ZipFile(wheel).read(metadata).decode()
    assert "License-Expression: MIT" in text and any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert "Provides-Extra: video" in text and "Provides-Extra: tensorboard" in text


def test_the_installed_wheel_runs_from_another_directory(fresh, tmp_path):
    probe = """
import json, sys
import gymnasium as gym
import ugv_gym, fnn_torch, ugv_avoid
from fnn_torch import FuzzyController
from ugv_common.resources import config_path, model_path
env = gym.make("UGVAvoid-v0")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
action, _ = FuzzyController.from_table2().predict(obs)
print(json.dumps({"files": [m.__file__ for m in (ugv_gym, fnn_torch, ugv_avoid)], "configs": str(config_path()),
                  "models": str(model_path()), "action": float(action[0]), "version": ugv_gym.__version__}))
"""
    report = json.loads(run([fresh / "python", "-c", probe], cwd=tmp_path).stdout.strip().splitlines()[-1])
    prefix = str(fresh.parent)
    assert all(path.startswith(prefix) for path in report["files"]), report
    assert report["configs"].startswith(prefix) and report["models"].startswith(prefix)
    assert -1.0 <= report["action"] <= 1.0 and report["version"] == __import__("ugv_common").__version__


def test_the_installed_benchmark_runs_fuzzy_fnn_and_ppo_from_another_directory(fresh, tmp_path):
    out = tmp_path / "bench"
    run([fresh / "ugv-benchmark", "--controllers", "fuzzy,fnn,ppo", "--scenarios", "random:1", "--out", out], cwd=tmp_path)
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["controller"] for r in rows] == ["fuzzy", "fnn", "ppo"]
    assert all(r["outcome"] in ("success", "collision", "timeout") for r in rows)


def test_this_install_reads_its_files_from_another_directory(tmp_path):
    # ./run.sh installs editable: the checkout's own files, found through the install from anywhere.
    # (The build leaves an egg-info in the checkout, which has no direct_url.json: ask every copy.)
    urls = [json.loads(d.read_text("direct_url.json") or "{}") for d in importlib.metadata.distributions(name="ugv-avoid")]
    editable = any(url.get("dir_info", {}).get("editable", False) for url in urls)
    probe = ("import json, ugv_gym; from ugv_common.resources import config_path; "
             "print(json.dumps([ugv_gym.__file__, str(config_path('env', 'default.yaml'))]))")
    module, default = map(Path, json.loads(run([sys.executable, "-c", probe], cwd=tmp_path).stdout))
    assert default.is_file() and default.parent.parent.name in ("configs",)
    if editable:
        assert module.is_relative_to(REPO) and default == REPO / "configs" / "env" / "default.yaml"
    else:
        assert not module.is_relative_to(REPO) and default.is_relative_to(module.parents[1])
