"""Fixtures for the fnn_torch tests (no __init__.py here: it would shadow the real fnn_torch package)."""

import numpy as np
import pytest
import torch

from fnn_torch import RuleBase


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Run each test on one intra-op thread: on a 2-core machine with other load, two threads make these
    small-tensor workloads dozens of times slower (see scripts/bench_fnn.py). Restored afterwards."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def rule_base() -> RuleBase:
    return RuleBase.load()


@pytest.fixture
def draw_observations():
    """draw(count, seed, distance_range=(0, 100), bearing_range=(-80, 80)) -> (count, 6) observations."""

    def draw(count: int, seed: int, distance_range=(0.0, 100.0), bearing_range=(-80.0, 80.0)) -> np.ndarray:
        rng = np.random.default_rng(seed)
        distances = rng.uniform(*distance_range, size=(count, 5))
        bearings = rng.uniform(*bearing_range, size=count)
        return np.column_stack([distances, bearings])

    return draw
