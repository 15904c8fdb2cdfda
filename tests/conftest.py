"""Shared test helpers."""

import os

# Rendering tests draw off-screen; never open a window or an audio device.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")


import sys  # noqa: E402  (the Ray fixture below; the settings above must come first)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def user_modules(tmp_path_factory):
    """A folder on the import path (of this process and of the Ray workers) for a user's controller modules."""
    folder = tmp_path_factory.mktemp("user_modules")
    sys.path.insert(0, str(folder))
    yield folder
    sys.path.remove(str(folder))


@pytest.fixture(scope="session")
def local_ray(user_modules):
    """One local Ray with 2 CPUs for the whole test session (it takes seconds to start)."""
    import ray  # the dev extra installs it: a missing Ray fails, it is never skipped
    from ugv_avoid.parallel import ray_session

    with ray_session(num_cpus=2):
        yield ray


@pytest.fixture
def load_script():
    """Import one of the repository's scripts/ by name (they are files, not a package)."""
    import importlib.util
    from pathlib import Path

    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        return module

    return load
