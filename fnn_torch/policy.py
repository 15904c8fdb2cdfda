"""The ``predict`` call every controller of the project offers (the stable-baselines3 shape).

Observation layout (docs/design.md 2): ``[d1, d2, d3, d4, d5, theta]``, distances in cm
(0..100 after the env's clipping; larger values read as 100), theta the goal bearing in degrees, negative =
goal to the left. Sensor order d1 = left (-90 deg) ... d5 = right (+90 deg). Action: the deflection TG scaled
to the env's [-1, 1] (``TG / 80``), negative = turn left.

The 80 is the controllers' output domain (``membership.DEFLECTION_DOMAIN_DEG``), which must equal the env's
``max_turn_deg``: fnn_torch cannot import the env, so every controller states its scale as ``max_turn_deg``
and ``ugv_avoid.evaluation.check_action_scale`` refuses an env whose ``max_turn_deg`` differs.
"""

from __future__ import annotations

import numpy as np

from fnn_torch.membership import DEFLECTION_DOMAIN_DEG

#: Deflection [deg] that the env's action 1.0 stands for: the largest deflection of the output sets.
MAX_DEFLECTION_DEG = DEFLECTION_DOMAIN_DEG[1]
OBSERVATION_SIZE = 6


def as_observation_batch(observation) -> tuple[np.ndarray, bool]:
    """Check an observation and return it as a float64 (n, 6) batch.

    Args:
        observation: array-like of shape (6,) or (n, 6).

    Returns:
        ``(batch, single)``: the (n, 6) float64 array, and whether the input was a single (6,) observation.

    Raises:
        ValueError: wrong shape, not numeric, or a NaN / infinite entry.
    """
    try:
        array = np.asarray(observation, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"observation must be numeric, shape (6,) or (n, 6): {error}") from None
    if array.ndim not in (1, 2) or array.shape[-1] != OBSERVATION_SIZE:
        raise ValueError(
            f"observation must have shape (6,) or (n, 6) = [d1..d5 cm, theta deg], got shape {array.shape}"
        )
    if not np.isfinite(array).all():
        raise ValueError(f"observation must be finite, got {array.tolist()}")
    return array.reshape(-1, OBSERVATION_SIZE), array.ndim == 1


def deflection_to_action(deflection_deg: np.ndarray, single: bool) -> np.ndarray:
    """(n,) deflection [deg] -> float32 action, TG / 80 clipped to [-1, 1], shape (1,) or (n, 1)."""
    if single:  # the control-loop case, in plain Python: a few array calls would cost more than the controller
        return np.array([min(max(float(deflection_deg[0]) / MAX_DEFLECTION_DEG, -1.0), 1.0)], dtype=np.float32)
    action = np.clip(np.asarray(deflection_deg, dtype=np.float64) / MAX_DEFLECTION_DEG, -1.0, 1.0)
    return action.astype(np.float32).reshape(-1, 1)


def steering_memory_state(state, episode_start, count: int) -> np.ndarray:
    """(count,) the steering memory m [deg] a memory controller's `predict` starts from: its `state`, 0 where
    there is none or an episode starts (the behaviour FNN's, and the GridFNN's with the memory input)."""
    memory = np.zeros(count) if state is None else np.asarray(state, dtype=float).reshape(-1)
    if episode_start is not None:
        memory = np.where(np.asarray(episode_start, dtype=bool).reshape(-1), 0.0, memory)
    return memory


class DeflectionPolicy:
    """Mixin giving a controller the stable-baselines3 ``predict`` from its ``deflection_deg``."""

    #: The env ``max_turn_deg`` [deg] that the actions of ``predict`` are scaled for.
    max_turn_deg: float = MAX_DEFLECTION_DEG

    def deflection_deg(self, observations: np.ndarray) -> np.ndarray:
        """(n, 6) float64 checked observations -> (n,) deflection TG [deg]; every controller defines it."""
        raise NotImplementedError(f"{type(self).__name__} must define deflection_deg()")

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """Act on one observation or a batch, like ``stable_baselines3.BasePolicy.predict``.

        Args:
            observation: (6,) or (n, 6) ``[d1..d5 cm, theta deg]``.
            state: recurrent state; these controllers have none, it is passed through.
            episode_start: ignored (no recurrent state).
            deterministic: ignored; the controllers are deterministic.

        Returns:
            ``(action, state)``: float32 action ``TG / 80`` in [-1, 1] of shape (1,) for a single
            observation or (n, 1) for a batch, and ``state`` unchanged.

        Raises:
            ValueError: wrong shape, or a NaN / infinite entry.
        """
        batch, single = as_observation_batch(observation)
        return deflection_to_action(self.deflection_deg(batch), single), state
