"""Any stable-baselines3 / sb3-contrib model zip as a benchmark controller (`sb3:PATH`), without unpickling it.

`BaseAlgorithm.load` unpickles the zip's `data` entry (cloudpickle: it can run any code), so a model
someone handed over is read here as data only:

- `data` is JSON. Of its pickled fields only the readable text SB3 writes beside each pickle is used: the
  policy class (its module, and its name read from the pickle's opcodes with `pickletools`, which decodes
  without executing), the spaces' dtype, shape and bounds, and `policy_kwargs` (JSON, or the text form of
  each entry: layer sizes, an activation or optimizer class by name).
- The policy class is rebuilt by name from an allow-list (`POLICIES`: PPO and A2C, SAC, TD3 and DDPG,
  RecurrentPPO); every class named in `policy_kwargs` comes from an allow-list too.
- `policy.pth` is loaded with `torch.load(weights_only=True)` (tensors only) and must fit the rebuilt policy
  exactly (names, shapes, finite values).
- VecNormalize statistics are read only from `vecnormalize.npz` (arrays; `np.load(allow_pickle=False)`),
  next to the zip as `<stem>.vecnormalize.npz` or `vecnormalize.npz`. SB3's own `vecnormalize.pkl` is a
  pickle and is refused with the command that converts it once (`ugv-convert-sb3`, `ugv_avoid.sb3_convert`).

A recurrent policy's state is carried between steps and reset at `episode_start`, as SB3's
`predict(obs, state, episode_start)` does.
"""

from __future__ import annotations

import ast
import base64
import io
import json
import pickletools
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ugv_avoid.ppo_files import NORMALIZER_FILE, read_normalizer
from ugv_common.config import checked_file_size
from ugv_common.optional import MissingDependency, install_hint

# The largest zip read, and the largest entry in it [bytes]: far above any policy for six inputs.
MAX_ZIP_BYTES = 256 * 2**20
MAX_ENTRY_BYTES = 128 * 2**20
NORMALIZER_SUFFIX = ".vecnormalize.npz"
PICKLED_NORMALIZERS = ("vecnormalize.pkl", "{stem}.vecnormalize.pkl", "{stem}_vecnormalize.pkl")
CONVERT_COMMAND = "ugv-convert-sb3"

# (module, class) of every policy class rebuilt, -> (the algorithms that use it, whether it is on-policy).
POLICIES = {
    ("stable_baselines3.common.policies", "ActorCriticPolicy"): ("PPO / A2C", True),
    ("stable_baselines3.sac.policies", "SACPolicy"): ("SAC", False),
    ("stable_baselines3.td3.policies", "TD3Policy"): ("TD3 / DDPG", False),
    ("sb3_contrib.common.recurrent.policies", "RecurrentActorCriticPolicy"): ("RecurrentPPO", True),
}
# Classes a policy_kwargs entry may name, by their full dotted name.
ACTIVATIONS = {f"torch.nn.modules.activation.{name}": name
               for name in ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU", "Sigmoid", "Softplus", "Mish", "SELU")}
OPTIMIZERS = {"torch.optim.adam.Adam": "Adam", "torch.optim.adamw.AdamW": "AdamW", "torch.optim.rmsprop.RMSprop": "RMSprop",
              "torch.optim.sgd.SGD": "SGD"}
FEATURE_EXTRACTORS = {"stable_baselines3.common.torch_layers.FlattenExtractor": "FlattenExtractor"}
# policy_kwargs entries that hold plain values (checked by type after parsing).
PLAIN_KWARGS = {
    "net_arch": (list, dict), "ortho_init": bool, "log_std_init": (int, float), "use_sde": bool, "full_std": bool,
    "use_expln": bool, "squash_output": bool, "share_features_extractor": bool, "normalize_images": bool,
    "n_critics": int, "clip_mean": (int, float), "optimizer_kwargs": dict, "features_extractor_kwargs": dict,
    "lstm_hidden_size": int, "n_lstm_layers": int, "shared_lstm": bool, "enable_critic_lstm": bool, "lstm_kwargs": dict,
}
CLASS_KWARGS = {"activation_fn": ACTIVATIONS, "optimizer_class": OPTIMIZERS, "features_extractor_class": FEATURE_EXTRACTORS}
_CLASS_TEXT = re.compile(r"<class '([A-Za-z_][\w.]*)'>")


def _fail(path: Path, field: str, message: str) -> ValueError:
    return ValueError(f"{path}: {field}: {message}")


# --------------------------------------------------------------------------------------------- the zip
@dataclass(frozen=True)
class BoxSpec:
    """A 1-D Box space as the zip describes it."""

    shape: tuple[int, ...]
    low: np.ndarray
    high: np.ndarray
    dtype: str

    def space(self):
        import gymnasium as gym

        return gym.spaces.Box(self.low.astype(self.dtype), self.high.astype(self.dtype), self.shape, self.dtype)


@dataclass(frozen=True)
class ModelDescription:
    """What the zip's `data` says about its policy (nothing unpickled)."""

    policy: tuple[str, str]
    observation_space: BoxSpec
    action_space: BoxSpec
    policy_kwargs: dict[str, Any]
    use_sde: bool

    @property
    def algorithms(self) -> str:
        return POLICIES[self.policy][0]

    @property
    def on_policy(self) -> bool:
        return POLICIES[self.policy][1]


def _read_entry(path: Path, archive: zipfile.ZipFile, name: str) -> bytes:
    try:
        info = archive.getinfo(name)
    except KeyError:
        raise ValueError(f"{path}: no {name!r} in the zip; not a stable-baselines3 model") from None
    if info.file_size > MAX_ENTRY_BYTES:
        raise _fail(path, name, f"{info.file_size:,} bytes, larger than any policy ({MAX_ENTRY_BYTES:,} at most); not loaded")
    return archive.read(name)


def pickled_global(blob: str) -> tuple[str, str] | None:
    """(module, name) when a base64 pickle is exactly one reference to an importable global, else None.

    Decoded with `pickletools.genops`, which lists the opcodes and never executes them.
    """
    try:
        ops = [(op.name, arg) for op, arg, _ in pickletools.genops(base64.b64decode(blob, validate=True))]
    except Exception:  # noqa: BLE001 - any decoding failure means "not a plain reference"
        return None
    strings = [arg for name, arg in ops if name in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE")]
    names = [name for name, _ in ops if name not in ("PROTO", "FRAME", "MEMOIZE", "STOP")]
    if names == ["SHORT_BINUNICODE", "SHORT_BINUNICODE", "STACK_GLOBAL"] and len(strings) == 2:
        return strings[0], strings[1]
    return None


def _parse_vector(path: Path, field: str, text: Any, size: int) -> np.ndarray:
    """A numpy array's printed form ("[  0.  0. -180.]") as float64, without eval."""
    if not isinstance(text, str) or not re.fullmatch(r"\[[\s\d.eE+\-infa]*\]", text) or "..." in text:
        raise _fail(path, field, f"expected the bounds of a 1-D Box, got {str(text)[:60]!r}")
    try:
        values = np.array([float(v) for v in text[1:-1].split()], dtype=np.float64)
    except ValueError:
        raise _fail(path, field, f"unreadable bounds {text[:60]!r}") from None
    if values.shape != (size,) or np.any(np.isnan(values)):
        raise _fail(path, field, f"expected {size} bounds, got {text[:60]!r}")
    return values


def _box(path: Path, field: str, entry: Any) -> BoxSpec:
    if not isinstance(entry, dict) or "gymnasium.spaces.box.Box" not in str(entry.get(":type:")):
        kind = entry.get(":type:") if isinstance(entry, dict) else type(entry).__name__
        raise _fail(path, field, f"expected a gymnasium Box (this env's spaces), got {str(kind)[:80]}")
    shape = entry.get("_shape")
    if not (isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int) and 1 <= shape[0] <= 64):
        raise _fail(path, field, f"expected a 1-D Box of at most 64 values, got shape {shape!r}")
    dtype = entry.get("dtype")
    if dtype not in ("float32", "float64"):
        raise _fail(path, field, f"expected dtype float32 or float64, got {dtype!r}")
    low = _parse_vector(path, f"{field}.low", entry.get("low"), shape[0])
    high = _parse_vector(path, f"{field}.high", entry.get("high"), shape[0])
    return BoxSpec((shape[0],), low, high, dtype)


def _kwarg_value(path: Path, name: str, value: Any, serialized: bool) -> Any:
    field = f"policy_kwargs.{name}"
    if name in CLASS_KWARGS:
        match = _CLASS_TEXT.fullmatch(value) if isinstance(value, str) else None
        allowed = CLASS_KWARGS[name]
        if not match or match.group(1) not in allowed:
            raise _fail(path, field, f"{str(value)[:80]!r} is not one of the classes rebuilt here ({sorted(allowed.values())})")
        return match.group(1)
    if name not in PLAIN_KWARGS:
        raise _fail(path, field, f"unknown policy setting; the settings rebuilt here are {sorted([*PLAIN_KWARGS, *CLASS_KWARGS])}")
    if serialized and isinstance(value, str):  # the text form of a value JSON could not hold (e.g. a tuple)
        try:
            value = ast.literal_eval(value)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            raise _fail(path, field, f"unreadable value {value[:80]!r}") from None
    if isinstance(value, tuple):
        value = list(value)
    kinds = PLAIN_KWARGS[name] if isinstance(PLAIN_KWARGS[name], tuple) else (PLAIN_KWARGS[name],)
    if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
        raise _fail(path, field, f"unexpected value {str(value)[:80]!r}")
    return value


def _policy_kwargs(path: Path, entry: Any) -> dict[str, Any]:
    if entry is None:
        return {}
    if not isinstance(entry, dict):
        raise _fail(path, "policy_kwargs", f"expected a mapping, got {type(entry).__name__}")
    serialized = ":serialized:" in entry
    if serialized and "dict" not in str(entry.get(":type:")):
        raise _fail(path, "policy_kwargs", f"expected a mapping, got {str(entry.get(':type:'))[:60]}")
    return {name: _kwarg_value(path, name, value, serialized) for name, value in entry.items() if not name.startswith(":")}


def describe(path: str | Path) -> ModelDescription:
    """Read what the zip says about its policy, as data only (see the module docstring).

    Raises:
        ValueError: not a zip, no `data`, a policy class or setting outside the allow-lists, naming the field.
    """
    path = Path(path)
    data = _load_data(path)
    policy_entry = data.get("policy_class")
    reference = pickled_global(policy_entry.get(":serialized:", "")) if isinstance(policy_entry, dict) else None
    if reference is None:
        raise _fail(path, "policy_class", "not a reference to a stable-baselines3 policy class (a custom class would run code "
                                          "to load; only the policies of PPO, A2C, SAC, TD3, DDPG and RecurrentPPO are rebuilt)")
    if reference not in POLICIES or policy_entry.get("__module__") != reference[0]:
        raise _fail(path, "policy_class", f"{'.'.join(reference)} is not one of the policies rebuilt here "
                                          f"({', '.join(f'{m}.{c}' for m, c in POLICIES)})")
    use_sde = data.get("use_sde", False)
    if not isinstance(use_sde, bool):
        raise _fail(path, "use_sde", f"expected true or false, got {use_sde!r}")
    return ModelDescription(reference, _box(path, "observation_space", data.get("observation_space")),
                            _box(path, "action_space", data.get("action_space")), _policy_kwargs(path, data.get("policy_kwargs")),
                            use_sde)


def _load_data(path: Path) -> dict[str, Any]:
    checked_file_size(path, "model", MAX_ZIP_BYTES)
    try:
        with zipfile.ZipFile(path) as archive:
            text = _read_entry(path, archive, "data")
    except zipfile.BadZipFile:
        raise ValueError(f"{path}: not a zip file; expected a stable-baselines3 model (model.save(...) writes a .zip)") from None
    try:
        data = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise _fail(path, "data", f"not JSON ({type(error).__name__})") from None
    if not isinstance(data, dict):
        raise _fail(path, "data", f"expected a JSON object, got {type(data).__name__}")
    return data


# --------------------------------------------------------------------------------------------- the policy
def _import_class(dotted: str):
    import importlib

    module, _, name = dotted.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError:
        package = module.split(".")[0]
        raise MissingDependency(install_hint(package.replace("_", "-"), "contrib", "this model")) from None


def build_policy(description: ModelDescription):
    """A fresh policy of the described class and shape (weights still random; the global torch RNG is left as it was)."""
    import torch

    policy_class = _import_class(".".join(description.policy))
    kwargs = dict(description.policy_kwargs)
    for name, allowed in CLASS_KWARGS.items():
        if name in kwargs:
            kwargs[name] = _import_class(kwargs[name]) if kwargs[name] in allowed else None
    if description.on_policy:
        kwargs.setdefault("use_sde", description.use_sde)
    with torch.random.fork_rng(devices=[]):
        return policy_class(description.observation_space.space(), description.action_space.space(), lambda _: 0.0, **kwargs)


def load_policy(path: str | Path, description: ModelDescription | None = None):
    """The zip's policy: rebuilt from its description, with `policy.pth`'s weights (tensors only), in eval mode."""
    import torch

    path = Path(path)
    description = description or describe(path)
    policy = build_policy(description)
    with zipfile.ZipFile(path) as archive:
        raw = _read_entry(path, archive, "policy.pth")
    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - torch raises many types; a refused global is an UnpicklingError
        first = str(error).strip().splitlines()[0][:160] if str(error).strip() else type(error).__name__
        raise _fail(path, "policy.pth", f"not loadable as weights only ({type(error).__name__}: {first})") from None
    from fnn_torch.checkpoint import check_state_dict

    # The one check of loaded weights (names, float dtypes, shapes, finiteness) that every loader uses.
    state = check_state_dict(str(path), state, policy.state_dict(), field="policy.pth")
    policy.load_state_dict(state)
    policy.set_training_mode(False)
    return policy


# --------------------------------------------------------------------------------------------- statistics
def statistics_path(model: Path) -> Path | None:
    """The model's `vecnormalize.npz` (`<stem>.vecnormalize.npz` first), None without one.

    Raises:
        ValueError: only SB3's pickled statistics are there (refused, with the command that converts them).
    """
    for candidate in (model.with_name(model.stem + NORMALIZER_SUFFIX), model.with_name(NORMALIZER_FILE)):
        if candidate.is_file():
            return candidate
    for pattern in PICKLED_NORMALIZERS:
        pickled = model.with_name(pattern.format(stem=model.stem))
        if pickled.is_file():
            raise ValueError(f"{pickled}: VecNormalize statistics as a pickle, which can run code when loaded, are not read; "
                             f"convert them once: {CONVERT_COMMAND} {pickled} --out {model.with_name(model.stem + NORMALIZER_SUFFIX)}")
    return None


# --------------------------------------------------------------------------------------------- the controller
class SB3Controller:
    """A stable-baselines3 / sb3-contrib model zip behind the common `predict()`.

    Args:
        path: the model zip (`model.save(...)`), with `vecnormalize.npz` beside it when it was trained on
            normalised observations.
        env: the env it will act in: its observation and action shapes must be the model's.

    Raises:
        ValueError: an unreadable or refused file, or spaces that do not fit the env, naming the file and field.
    """

    def __init__(self, path: str | Path, env=None):
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"{self.path}: no such model zip")
        self.description = describe(self.path)
        observation_size = self.description.observation_space.shape[0]
        action_size = self.description.action_space.shape[0]
        if env is not None:
            env_observation, env_action = env.observation_space.shape, env.action_space.shape
            if (observation_size,) != env_observation or (action_size,) != env_action:
                raise ValueError(f"{self.path}: the model takes {observation_size} observations and gives {action_size} "
                                 f"action(s); this env has {env_observation[0]} and {env_action[0]}")
        self.policy = load_policy(self.path, self.description)
        stats = statistics_path(self.path)
        self.statistics = read_normalizer(stats, observation_size) if stats is not None else None
        self.statistics_path = stats

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        observation = np.asarray(observation, dtype=np.float32)
        if not np.all(np.isfinite(observation)):
            raise ValueError("observation: must be finite")
        if self.statistics is not None:
            observation = self.statistics(observation)
        action, state = self.policy.predict(observation, state=state, episode_start=episode_start, deterministic=deterministic)
        return np.asarray(action, dtype=np.float32), state

    def __repr__(self) -> str:
        normalised = f", statistics {self.statistics_path.name}" if self.statistics is not None else ""
        return f"SB3Controller({self.path}, {self.description.algorithms} policy{normalised})"

