"""The PPO model folder: written by train-ppo, read back without unpickling anything.

A model folder (`best/`, `final/`, the shipped `models/ppo/`) holds three data files; none of them is code:

| file | content | read with |
|---|---|---|
| `controller.json` | format, observation variant, action size, hidden layers, activation, whether observations are normalised, the policy kind (`mlp` or `lstm`, with its LSTM units) and frame stack, the env settings it was trained with | `json` |
| `policy.pth` | the policy network's `state_dict` (tensors only) | `torch.load(weights_only=True)` |
| `vecnormalize.npz` | VecNormalize's observation statistics: `mean`, `var`, `count`, `clip_obs`, `epsilon` | `np.load(allow_pickle=False)` |

The policy is rebuilt from `controller.json` (stable-baselines3's `ActorCriticPolicy` with the saved layers,
or sb3-contrib's `RecurrentActorCriticPolicy` for an LSTM policy; a frame-stacked policy reads `frame_stack`
observations at once) and given the saved weights. SB3's own `model.zip` is not used: `PPO.load` unpickles the `data` entry
(learning-rate schedule, spaces), which can run any code. A training checkpoint (`checkpoints/latest/`)
adds `optimizer.pth` (the optimizer's `state_dict`) and `state.json`. Every file is checked as it is read:
its size, its fields, the shapes, dtypes and finiteness of its arrays, and that they fit each other; a
mismatch is a `ValueError` naming the file and the field.
"""

from __future__ import annotations

import math
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ugv_avoid.io import atomic_path, write_json
from ugv_common.config import ConfigError, check_range, checked_file_size, read_json_file, shown
from ugv_gym.env_config import LIMITS as ENV_LIMITS
from ugv_gym.env_config import EnvConfig

FORMAT = "ugv_avoid.PPOModel/1"
META_FILE = "controller.json"
POLICY_FILE = "policy.pth"
OPTIMIZER_FILE = "optimizer.pth"
NORMALIZER_FILE = "vecnormalize.npz"
LEGACY_FILES = ("model.zip", "vecnormalize.pkl", "vecnormalize_full.pkl")
OBSERVATION_SIZES = {"standard": 6, "extended": 7}
ACTIVATIONS = ("tanh",)  # SB3's MlpPolicy default, the only one train-ppo uses
MAX_META_BYTES = 1 << 20
MAX_NORMALIZER_BYTES = 1 << 20
MAX_LEGACY_ZIP_BYTES = 256 << 20  # an older folder's SB3 model.zip
_META_KEYS = ("format", "observation", "action_size", "policy_layers", "activation", "normalize_observations", "env",
              "policy", "frame_stack", "lstm_hidden_size")
#: The policy kinds: SB3's PPO with a feed-forward policy, or sb3-contrib's RecurrentPPO (an LSTM policy).
POLICIES = ("mlp", "lstm")
MAX_FRAME_STACK = 64
MAX_LSTM_UNITS = 4096


@dataclass(frozen=True)
class PolicyMeta:
    """What `controller.json` says about the policy; enough to rebuild it without SB3's pickles."""

    observation: str
    action_size: int
    policy_layers: tuple[int, ...]
    normalize_observations: bool
    env: dict[str, Any]
    activation: str = "tanh"
    policy: str = "mlp"  # one of POLICIES
    frame_stack: int = 1  # the policy reads the last `frame_stack` normalised observations, oldest first
    lstm_hidden_size: int = 64  # units of the LSTM (policy "lstm")

    @property
    def observation_size(self) -> int:
        """Values in one observation (what the normaliser sees); the policy reads `frame_stack` of them."""
        return OBSERVATION_SIZES[self.observation]

    @property
    def max_turn_deg(self) -> float:
        """The max_turn_deg of the env the policy was trained in (the default if unset): actions are its fractions."""
        return float(self.env.get("max_turn_deg", EnvConfig.max_turn_deg))

    def to_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "observation": self.observation, "action_size": self.action_size,
                "policy_layers": list(self.policy_layers), "activation": self.activation,
                "normalize_observations": self.normalize_observations, "env": self.env, "policy": self.policy,
                "frame_stack": self.frame_stack, "lstm_hidden_size": self.lstm_hidden_size}


@dataclass(frozen=True)
class ObservationNormalizer:
    """VecNormalize's observation transform, `clip((obs - mean) / sqrt(var + epsilon), +-clip_obs)`."""

    mean: np.ndarray
    var: np.ndarray
    count: float
    clip_obs: float
    epsilon: float

    @classmethod
    def of(cls, vec_normalize) -> ObservationNormalizer:
        rms = vec_normalize.obs_rms
        return cls(np.asarray(rms.mean, np.float64), np.asarray(rms.var, np.float64), float(rms.count),
                   float(vec_normalize.clip_obs), float(vec_normalize.epsilon))

    def apply_to(self, vec_normalize) -> None:
        """Put these statistics into a VecNormalize (resuming training)."""
        vec_normalize.obs_rms.mean, vec_normalize.obs_rms.var = self.mean.copy(), self.var.copy()
        vec_normalize.obs_rms.count = self.count
        vec_normalize.clip_obs, vec_normalize.epsilon = self.clip_obs, self.epsilon

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        scaled = (observation - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)


# --------------------------------------------------------------------------------------------- writing
def write_model(directory: Path, policy, meta: PolicyMeta, normalizer: ObservationNormalizer | None,
                optimizer=None) -> None:
    """Write a model folder (and, with `optimizer`, its state for resuming), atomically per file."""
    import torch

    if meta.normalize_observations != (normalizer is not None):
        raise ValueError("normalize_observations must say whether statistics are written")
    directory.mkdir(parents=True, exist_ok=True)
    with atomic_path(directory / POLICY_FILE) as tmp:
        torch.save(policy.state_dict(), tmp)
    if optimizer is not None:
        with atomic_path(directory / OPTIMIZER_FILE) as tmp:
            torch.save(optimizer.state_dict(), tmp)
    if normalizer is not None:
        write_normalizer(directory / NORMALIZER_FILE, normalizer)
    else:  # no stale statistics beside a policy that does not use them
        (directory / NORMALIZER_FILE).unlink(missing_ok=True)
    write_json(directory / META_FILE, meta.to_dict())


def write_normalizer(path: Path, normalizer: ObservationNormalizer) -> None:
    """Write `vecnormalize.npz` (arrays only, what `read_normalizer` reads), atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, mean=np.asarray(normalizer.mean, np.float64), var=np.asarray(normalizer.var, np.float64),
                 count=np.float64(normalizer.count), clip_obs=np.float64(normalizer.clip_obs),
                 epsilon=np.float64(normalizer.epsilon))


# --------------------------------------------------------------------------------------------- reading
def _fail(path: Path, field: str, message: str) -> ValueError:
    return ValueError(f"{path}: {field}: {message}")


def legacy_message(directory: Path) -> str:
    return (f"{directory}: a PPO folder from an older ugv-avoid (model.zip / vecnormalize.pkl are pickles, which can "
            f"run code, and are not loaded); convert it once with: python scripts/convert_ppo_model.py {directory}")


def read_meta(directory: Path) -> PolicyMeta:
    """Read and check `controller.json`."""
    path = directory / META_FILE
    document = read_json_file(path, "PPO controller description", MAX_META_BYTES)
    if not isinstance(document, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(document).__name__}")
    if "format" not in document and any((directory / name).exists() for name in LEGACY_FILES):
        raise ValueError(legacy_message(directory))
    return parse_meta(path, document)


def parse_meta(path: Path, document: dict[str, Any]) -> PolicyMeta:
    """Check the fields of a `controller.json` document read from `path` (named in every error)."""
    if document.get("format") != FORMAT:
        raise _fail(path, "format", f"expected {FORMAT!r}, got {shown(document.get('format'))}")
    unknown = sorted(set(document) - set(_META_KEYS))
    if unknown:
        raise _fail(path, shown(unknown[0]), f"unknown key; known keys: {list(_META_KEYS)}")
    observation = document.get("observation")
    if observation not in OBSERVATION_SIZES:
        raise _fail(path, "observation", f"expected one of {list(OBSERVATION_SIZES)}, got {shown(observation)}")
    action_size = document.get("action_size")
    if isinstance(action_size, bool) or action_size not in (1, 2):
        raise _fail(path, "action_size", f"expected 1 or 2, got {shown(action_size)}")
    layers = document.get("policy_layers")
    if (not isinstance(layers, list) or not 1 <= len(layers) <= 8
            or any(isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 4096 for n in layers)):
        raise _fail(path, "policy_layers", f"expected 1 to 8 layer sizes in [1, 4096], got {shown(layers)}")
    if document.get("activation") not in ACTIVATIONS:
        raise _fail(path, "activation", f"expected one of {list(ACTIVATIONS)}, got {shown(document.get('activation'))}")
    normalize = document.get("normalize_observations")
    if not isinstance(normalize, bool):
        raise _fail(path, "normalize_observations", f"expected true or false, got {shown(normalize)}")
    env = document.get("env", {})
    if not isinstance(env, dict):
        raise _fail(path, "env", f"expected a mapping of env settings, got {shown(env)}")
    try:
        check_range("max_turn_deg", env.get("max_turn_deg", EnvConfig.max_turn_deg), *ENV_LIMITS["max_turn_deg"])
    except ConfigError as error:
        raise _fail(path, "env", str(error)) from None
    # Absent in folders written before the recurrent and frame-stacked variants: a plain MLP on one observation.
    policy = document.get("policy", "mlp")
    if policy not in POLICIES:
        raise _fail(path, "policy", f"expected one of {list(POLICIES)}, got {shown(policy)}")
    counts = {}
    for name, high in (("frame_stack", MAX_FRAME_STACK), ("lstm_hidden_size", MAX_LSTM_UNITS)):
        value = document.get(name, getattr(PolicyMeta, name))
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
            raise _fail(path, name, f"expected an integer in [1, {high}], got {shown(value)}")
        counts[name] = value
    if policy == "lstm" and counts["frame_stack"] > 1:
        raise _fail(path, "frame_stack", f"an lstm policy reads one observation at a time, got {counts['frame_stack']}")
    return PolicyMeta(observation, action_size, tuple(layers), normalize, env, document["activation"], policy, **counts)


def policy_kwargs(meta: PolicyMeta) -> dict[str, Any]:
    """The SB3 `policy_kwargs` of the policy `meta` describes (train-ppo builds its model with the same)."""
    import torch

    layers = list(meta.policy_layers)
    kwargs: dict[str, Any] = {"net_arch": {"pi": layers, "vf": layers}, "activation_fn": torch.nn.Tanh}
    if meta.policy == "lstm":
        kwargs.update(lstm_hidden_size=meta.lstm_hidden_size, n_lstm_layers=1)
    return kwargs


def policy_class(policy: str):
    """SB3's `ActorCriticPolicy` ("mlp") or sb3-contrib's `RecurrentActorCriticPolicy` ("lstm")."""
    if policy == "lstm":
        from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy

        return RecurrentActorCriticPolicy
    from stable_baselines3.common.policies import ActorCriticPolicy

    return ActorCriticPolicy


class NoOptimizer:
    """The optimizer of a policy that only acts: SB3 builds one in every policy, and torch's Adam imports
    torch._dynamo on first use (about 2 s per process, in every benchmark worker), which acting never needs."""

    def __init__(self, params, **kwargs):
        del params, kwargs


def build_policy(meta: PolicyMeta):
    """A fresh policy of the shape `meta` describes, to act with (no optimizer; the global torch RNG is left
    as it was)."""
    import gymnasium as gym
    import torch

    observation_space = gym.spaces.Box(-np.inf, np.inf, (meta.observation_size * meta.frame_stack,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (meta.action_size,), np.float32)
    with torch.random.fork_rng(devices=[]):
        return policy_class(meta.policy)(observation_space, action_space, lambda _: 0.0, optimizer_class=NoOptimizer,
                                         **policy_kwargs(meta))


def load_policy(directory: Path, meta: PolicyMeta):
    """The policy of a model folder: rebuilt from `meta`, with `policy.pth`'s checked weights."""
    from fnn_torch.checkpoint import check_state_dict, load_torch_file
    import torch

    path = directory / POLICY_FILE
    policy = build_policy(meta)
    state = load_torch_file(path, "PPO policy")
    policy.load_state_dict(check_state_dict(str(path), state, policy.state_dict(), dtypes=(torch.float32,)))
    policy.set_training_mode(False)
    return policy


def read_normalizer(path: Path, observation_size: int) -> ObservationNormalizer:
    """Read and check `vecnormalize.npz` for observations of `observation_size` values."""
    try:
        if path.stat().st_size > MAX_NORMALIZER_BYTES:
            raise ValueError(f"{path}: larger than {MAX_NORMALIZER_BYTES:,} bytes; not observation statistics")
        with zipfile.ZipFile(path) as archive:
            if sum(member.file_size for member in archive.infolist()) > MAX_NORMALIZER_BYTES:
                raise ValueError(f"{path}: expands to more than {MAX_NORMALIZER_BYTES:,} bytes; not observation statistics")
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except OSError as error:
        raise ValueError(f"{path}: cannot read the observation statistics ({error.strerror or error})") from None
    except (zipfile.BadZipFile, ValueError, EOFError, KeyError) as error:
        if str(error).startswith(str(path)):
            raise
        raise ValueError(f"{path}: not readable observation statistics ({type(error).__name__}: {str(error)[:120]})") from None
    expected = {"mean": (observation_size,), "var": (observation_size,), "count": (), "clip_obs": (), "epsilon": ()}
    if set(arrays) != set(expected):
        raise ValueError(f"{path}: expected the arrays {sorted(expected)}, found {sorted(arrays)[:8]}")
    for name, shape in expected.items():
        array = arrays[name]
        if array.dtype.kind != "f" or array.shape != shape:
            raise _fail(path, name, f"expected a float array of shape {shape}, got {array.dtype} {array.shape}")
        if not np.all(np.isfinite(array)):
            raise _fail(path, name, "holds NaN or infinite values")
    if np.any(arrays["var"] < 0):
        raise _fail(path, "var", f"variances must be >= 0, got {shown(arrays['var'].tolist())}")
    for name in ("count", "clip_obs", "epsilon"):
        if not float(arrays[name]) > 0:
            raise _fail(path, name, f"must be > 0, got {float(arrays[name])!r}")
    return ObservationNormalizer(arrays["mean"].astype(np.float64), arrays["var"].astype(np.float64),
                                 float(arrays["count"]), float(arrays["clip_obs"]), float(arrays["epsilon"]))


def read_model(directory: Path):
    """(meta, policy, normalizer or None) of a model folder, every file checked."""
    meta = read_meta(directory)
    policy = load_policy(directory, meta)
    normalizer = None
    if meta.normalize_observations:
        path = directory / NORMALIZER_FILE
        if not path.exists():
            raise ValueError(f"{path}: missing; {directory / META_FILE} says the policy was trained on normalised "
                             f"observations, and without the statistics it would act on the wrong inputs")
        normalizer = read_normalizer(path, meta.observation_size)
    return meta, policy, normalizer


def read_optimizer_state(directory: Path) -> dict:
    """The checked optimizer `state_dict` of a training checkpoint."""
    from fnn_torch.checkpoint import check_finite, load_torch_file

    path = directory / OPTIMIZER_FILE
    state = load_torch_file(path, "optimizer state")
    if not isinstance(state, dict) or set(state) != {"state", "param_groups"}:
        raise ValueError(f"{path}: not an optimizer state (expected the keys state and param_groups)")
    check_finite(str(path), "optimizer", state)
    return state


# --------------------------------------------------------------------------------------------- older folders
# numpy's own constructors for arrays, dtypes and scalars: they build data and call nothing else.
NUMPY_CONSTRUCTORS = frozenset({("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
                                ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "scalar"),
                                ("numpy._core.multiarray", "scalar")})


class _ArraysOnlyUnpickler(pickle.Unpickler):
    """Unpickles numpy arrays and plain containers, and refuses every other global: nothing can be called."""

    def find_class(self, module: str, name: str):
        if (module, name) not in NUMPY_CONSTRUCTORS:
            raise pickle.UnpicklingError(f"refused global {module}.{name}")
        return super().find_class(module, name)


def convert_legacy(directory: Path, normalized: bool = True) -> None:
    """Rewrite an older model folder (`model.zip`, `vecnormalize.pkl`, `controller.json`) in this format.

    Reads only `policy.pth` out of `model.zip` (weights only) and the arrays out of `vecnormalize.pkl` with an
    unpickler that refuses every global but numpy's array constructors, so the conversion runs no code either.
    Removes the two pickles when done.

    Args:
        directory: the folder.
        normalized: whether the policy was trained on normalised observations; then `vecnormalize.pkl` is
            required (train-ppo normalises by default; a folder without it cannot say).
    """
    import io

    import torch

    old_meta_path = directory / META_FILE
    old_meta = read_json_file(old_meta_path, "PPO controller description", MAX_META_BYTES)
    if not isinstance(old_meta, dict):
        raise ValueError(f"{old_meta_path}: expected a JSON object, got {type(old_meta).__name__}")
    env = old_meta.get("env", {})
    if not isinstance(env, dict):
        raise _fail(old_meta_path, "env", f"expected a mapping of env settings, got {shown(env)}")
    # The older format's fields, checked as the current format's are.
    meta = parse_meta(old_meta_path, {
        "format": FORMAT, "observation": old_meta.get("observation"),
        "action_size": 2 if env.get("step_length_action") else 1, "policy_layers": old_meta.get("policy_layers"),
        "activation": ACTIVATIONS[0], "normalize_observations": normalized, "env": env})
    from fnn_torch.checkpoint import check_state_dict

    archive_path = directory / "model.zip"
    checked_file_size(archive_path, "model", MAX_LEGACY_ZIP_BYTES)
    with zipfile.ZipFile(archive_path) as archive:
        state = torch.load(io.BytesIO(archive.read("policy.pth")), map_location="cpu", weights_only=True)
    policy = build_policy(meta)
    policy.load_state_dict(check_state_dict(str(archive_path), state, policy.state_dict(), field="policy.pth"))
    normalizer = None
    if normalized:
        checked_file_size(directory / "vecnormalize.pkl", "VecNormalize statistics", MAX_NORMALIZER_BYTES)
        with open(directory / "vecnormalize.pkl", "rb") as handle:
            stats = _ArraysOnlyUnpickler(handle).load()
        normalizer = ObservationNormalizer(np.asarray(stats["mean"], np.float64), np.asarray(stats["var"], np.float64),
                                           float(stats["count"]), float(stats["clip_obs"]), float(stats["epsilon"]))
        if not all(math.isfinite(v) for v in (normalizer.count, normalizer.clip_obs, normalizer.epsilon)):
            raise ValueError(f"{directory / 'vecnormalize.pkl'}: statistics are not finite")
    write_model(directory, policy, meta, normalizer)
    read_model(directory)  # what was written reads back
    for name in ("model.zip", "vecnormalize.pkl"):
        (directory / name).unlink(missing_ok=True)
