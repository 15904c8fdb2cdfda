"""Disjoint scenario-seed ranges, so that no controller is ever trained or tuned on the fields it is judged on.

A random field is `env.reset(seed=s)` for one of these seeds (the seed also drives the sensor noise).
"""

TRAIN = range(0, 100_000)
"""Fields for imitation datasets and PPO rollouts."""

VALIDATION = range(100_000, 110_000)
"""Fields for model selection: early stopping, closed-loop checkpoint choice, PPO's best-model callback."""

TEST = range(1_000_000, 1_100_000)
"""Held-out fields: the benchmark (`random:N` takes the first N) and every reported result."""


def take(seed_range: range, count: int, offset: int = 0) -> list[int]:
    """The `count` seeds of `seed_range` starting at `offset`, or ValueError if the range is too short."""
    if count < 0 or offset < 0 or offset + count > len(seed_range):
        raise ValueError(f"seeds: cannot take {count} seeds at offset {offset} from a range of {len(seed_range)}")
    return list(seed_range[offset:offset + count])
