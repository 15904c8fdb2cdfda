"""Fixtures for the fnn_torch tests (no __init__.py here: it would shadow the real fnn_torch package)."""

import numpy as np
import pytest

from fnn_torch import RuleBase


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
