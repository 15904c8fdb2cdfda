"""Fitting a deflection model to labelled inputs (paper section 3.3.2, Eqs. 14-16), generic on tensors.

The paper updates its parameters by gradient descent on an error E (Eqs. 14-16) that it never defines, so
the error is an option, ``loss`` (:data:`LOSSES`), with five readings:

* ``"normalised"`` (default): the mean squared error of the deflection scaled to the env's action,
  ``mean(((TG - TG*) / 80)^2)``; on this scale the paper's "allowable error 0.001" is an RMS error of
  about 2.5 deg.
* ``"degrees"``: the mean squared error in deg^2, ``mean((TG - TG*)^2)``, 6400 times the normalised one.
* ``"half_sse"``: ``1/2 sum((TG - TG*)^2)`` over the batch [deg^2], the textbook backpropagation error
  behind Eqs. 14-16; with ``batch_size=1`` it is the per-sample (online) update of classical
  backpropagation, full batch it grows with the number of samples.
* ``"rms"``: the root mean square error [deg], ``sqrt(mean((TG - TG*)^2))``, the usual sense of an
  "allowable error" in degrees; its gradient is that of ``degrees`` divided by ``2 * rms``.
* ``"mae"``: the mean absolute error [deg], ``mean(|TG - TG*|)``.

The loss of an epoch is reported in the loss's own units over all of the epoch's samples (the sum of the
batch losses for ``half_sse``, the root of the mean of their squares for ``rms``, the mean for the others);
``target_loss`` is compared with it.

Presets (YAML files in the shipped ``configs/fnn/training/``; :data:`PRESETS` holds them parsed):

* ``"paper"``: full-batch gradient descent, learning rate 0.001, stop when the training loss falls below
  0.001 or after 3000 epochs; no validation split; the final parameters are kept.
* ``"adam"`` (default, and the defaults of :class:`TrainingConfig`): full-batch Adam, learning rate 0.05
  (parameters are cm and deg, so that is a step of about 0.05 cm / deg), 20% validation split, early
  stopping after 200 epochs without a better validation loss, and the best-validation parameters restored
  at the end.

Any field of :class:`TrainingConfig` can be overridden by keyword; a training config of the CLIs holds one
as a nested mapping (``fit: {preset: paper, epochs: 500}``). Runs are deterministic for a given
seed (the split and each epoch's batch order come from generators seeded by ``(seed, epoch)``), and can
be stopped and resumed exactly: ``callback`` receives a :class:`FitState` (model and optimizer state,
epoch, history, best checkpoint) every ``callback_every`` epochs, and ``fit(..., resume=state)``
continues from it as if never interrupted.

For imitation with an anchor, ``anchor`` maps parameter names to target values and the loss gains
``anchor_weight * sum((p - anchor)^2)``; ``frozen`` names parameters that the optimiser leaves alone.

Cost-sensitive imitation (AggreVaTe's idea, with the teacher's costs of every choice): ``costs`` (n, K) gives,
per sample, what the teacher would pay for each of K candidate deflections ``candidates_deg`` (K,) (e.g. its
cost-to-go after each, in metres, plus penalties for motions that touch a sensed obstacle), and the loss gains
``cost_weight`` times the mean cost at the *predicted* deflection, interpolated linearly between the
candidates. Squared error alone averages two good answers (pass an obstacle on the left or on the right) into a
bad one (straight into it); the cost at the prediction is low at either answer and high between them, so
its gradient moves a prediction off the blocked middle to the nearer good side instead.

Threads: :func:`fit` leaves torch's thread settings alone. For this model one intra-op thread
(``torch.set_num_threads(1)``) is the fastest on the project's 2-core machines, and two threads are
dozens of times slower whenever another process holds the second core (scripts/bench_fnn.py measures it).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from fnn_torch.policy import MAX_DEFLECTION_DEG
from ugv_common.config import ConfigError, check_choice, check_count, check_keys, check_positive, check_range, from_dict, shown
from ugv_common.resources import preset_names

OPTIMIZERS = ("sgd", "adam")
STOP_REASONS = ("epochs", "target_loss", "early_stopping")
#: The readings of the paper's undefined error E: name -> what it is (see the module docstring).
LOSSES = {
    "normalised": "MSE of TG / 80 (deflection in action units)",
    "degrees": "MSE of TG [deg^2]",
    "half_sse": "1/2 sum of squared TG errors over the batch [deg^2]",
    "rms": "RMS error of TG [deg]",
    "mae": "mean absolute error of TG [deg]",
}
LOSS_DESCRIPTION = LOSSES["normalised"]
#: The readings that are a mean over the samples: the candidate-cost term (`cost_weight`) adds to these only.
MEAN_LOSSES = ("normalised", "degrees", "mae")


@dataclass(frozen=True)
class TrainingConfig:
    """How to fit; see the module docstring for the presets.

    Attributes:
        preset: the preset the other values started from (``configs/fnn/training/<preset>.yaml``).
        optimizer: ``"sgd"`` (plain gradient descent, Eqs. 14-16) or ``"adam"``.
        learning_rate: step size.
        epochs: most passes over the training data.
        batch_size: samples per step; None = full batch (one step per epoch).
        validation_fraction: share of the samples held out for validation, in [0, 1).
        patience: stop after this many epochs without a better validation loss; None = never.
        target_loss: stop once the training loss is below this; None = never.
        anchor_weight: weight of the anchor penalty (needs ``anchor`` in :func:`fit`); 0 = off.
        loss: the error E, a name of :data:`LOSSES`.
        cost_weight: weight of the candidate-cost term (needs ``costs`` in :func:`fit`; a mean reading of
            ``loss``: normalised, degrees or mae); 0 = off.
    """

    PRESET_FOLDER: ClassVar[str] = "fnn/training"
    PRESET_KIND: ClassVar[str] = "fit"

    preset: str = "adam"
    optimizer: str = "adam"
    learning_rate: float = 0.05
    epochs: int = 3000
    batch_size: int | None = None
    validation_fraction: float = 0.2
    patience: int | None = 200
    target_loss: float | None = None
    anchor_weight: float = 0.0
    loss: str = "normalised"
    cost_weight: float = 0.0

    def __post_init__(self) -> None:
        check_choice("optimizer", self.optimizer, OPTIMIZERS)
        check_choice("loss", self.loss, LOSSES)
        check_range("learning_rate", self.learning_rate, 1e-10, 10.0)
        for name in ("epochs", "batch_size", "patience"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ConfigError(f"{name}: must be an integer >= 1{'' if name == 'epochs' else ' or null'}, got {shown(value)}")
            if value is not None:  # ceilings far beyond any run: a count near 10^18 is a typo, not a budget
                check_count(name, value, 1, 10**6 if name == "epochs" else 10**8)
        check_range("validation_fraction", self.validation_fraction, 0.0, 1.0)
        if self.validation_fraction == 1.0:
            raise ConfigError(f"validation_fraction: must be in [0, 1), got {self.validation_fraction}")
        if self.target_loss is not None:
            check_positive("target_loss", self.target_loss)  # only compared with: any positive number will do
        check_range("anchor_weight", self.anchor_weight, 0.0, 1e6)
        check_range("cost_weight", self.cost_weight, 0.0, 1e6)
        if self.cost_weight > 0 and self.loss not in MEAN_LOSSES:
            raise ConfigError(f"cost_weight: the candidate-cost term is added to a mean loss ({', '.join(MEAN_LOSSES)}), "
                              f"got loss {self.loss!r}")


def training_config(preset: str = "adam", **overrides) -> TrainingConfig:
    """Preset `preset` (a name in ``configs/fnn/training/`` or a YAML path) with some fields overridden.

    Raises:
        ConfigError: an unknown preset or field name (with a suggestion), or a bad value.
    """
    return from_dict(TrainingConfig, {"preset": preset, **overrides})


#: The shipped presets, parsed: name -> TrainingConfig.
PRESETS = {name: training_config(name) for name in preset_names(TrainingConfig.PRESET_FOLDER)}


@dataclass
class FitState:
    """Everything needed to resume a fit exactly; plain tensors and numbers (``torch.save``-able).

    Attributes:
        epoch: epochs completed.
        config: the :class:`TrainingConfig` as a dict.
        seed: the run's seed.
        frozen: names of the frozen parameters.
        model_state: ``state_dict`` of the model after ``epoch`` epochs.
        optimizer_state: ``state_dict`` of the optimizer.
        history: ``{"train_loss": [...], "val_loss": [...]}`` per epoch (val_loss empty without validation).
        best_loss: best validation loss so far (training loss without validation).
        best_epoch: epoch (1-based) where it was reached.
        best_model_state: ``state_dict`` at that epoch.
        epochs_since_best: epochs since then, for early stopping.
    """

    epoch: int
    config: dict
    seed: int
    frozen: list[str]
    model_state: dict
    optimizer_state: dict
    history: dict = field(default_factory=lambda: {"train_loss": [], "val_loss": []})
    best_loss: float = float("inf")
    best_epoch: int = 0
    best_model_state: dict | None = None
    epochs_since_best: int = 0

    def to_dict(self) -> dict:
        """As a plain dict, for ``torch.save``."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping) -> FitState:
        """Inverse of :meth:`to_dict`."""
        check_keys("FitState", data, [f.name for f in dataclasses.fields(cls)])
        return cls(**data)


@dataclass
class FitResult:
    """What :func:`fit` returns.

    Attributes:
        history: ``{"train_loss": [...], "val_loss": [...]}``, one entry per epoch, in the units of
            the config's ``loss`` (see the module docstring; default the MSE of TG / 80).
        stop_reason: one of :data:`STOP_REASONS`.
        best_epoch: the epoch whose parameters the model holds at the end (with validation: the best one).
        state: the :class:`FitState` after the last epoch run (resumable with ``epochs`` raised).
    """

    history: dict
    stop_reason: str
    best_epoch: int
    state: FitState


def _snapshot(module_or_optimizer) -> dict:
    return copy.deepcopy(module_or_optimizer.state_dict())


def _epoch_generator(seed: int, epoch: int) -> torch.Generator:
    """A generator for one epoch's batch order, so a resumed run draws exactly the same batches."""
    state = np.random.SeedSequence([seed, epoch]).generate_state(1, dtype=np.uint64)[0]
    return torch.Generator().manual_seed(int(state))


def loss_fn(predicted_deg: torch.Tensor, target_deg: torch.Tensor, loss: str = "normalised",
            weights: torch.Tensor | None = None, costs: torch.Tensor | None = None,
            candidates_deg: torch.Tensor | None = None, cost_weight: float = 0.0) -> torch.Tensor:
    """The training loss of a batch under the reading ``loss`` of :data:`LOSSES` (see the module docstring).

    Args:
        predicted_deg, target_deg: (batch,) deflections [deg].
        loss: ``"normalised"`` (MSE of TG / 80), ``"degrees"`` (MSE [deg^2]), ``"half_sse"`` (1/2 sum of
            squared errors [deg^2]), ``"rms"`` (RMS error [deg]) or ``"mae"`` (mean absolute error [deg]).
        weights: (batch,) positive sample weights, or None (all 1): the means become weighted means
            (``sum(w e^2) / sum(w)``), the sum a weighted sum.
        costs, candidates_deg, cost_weight: with ``costs`` (batch, K) and ``cost_weight > 0`` (a mean reading
            only), the loss gains ``cost_weight`` times the (weighted) mean cost at the predicted deflection
            (:func:`cost_at`).
    """
    check_choice("loss", loss, LOSSES)
    error = predicted_deg - target_deg
    per_sample = torch.abs(error) if loss == "mae" else error**2
    if loss == "half_sse":
        return 0.5 * (per_sample.sum() if weights is None else (weights * per_sample).sum())
    if loss == "normalised":
        per_sample = per_sample / MAX_DEFLECTION_DEG**2
    if costs is not None and cost_weight > 0:
        if loss not in MEAN_LOSSES:
            raise ValueError(f"cost_weight: the candidate-cost term is added to a mean loss, got loss {loss!r}")
        per_sample = per_sample + cost_weight * cost_at(predicted_deg, costs, candidates_deg)
    mean = per_sample.mean() if weights is None else (weights * per_sample).sum() / weights.sum()
    if loss == "rms":
        return torch.sqrt(mean)
    return mean  # normalised, degrees, mae


def cost_at(predicted_deg: torch.Tensor, costs: torch.Tensor, candidates_deg: torch.Tensor) -> torch.Tensor:
    """(n,) each sample's cost at its predicted deflection, linear between the evenly spaced candidates
    (K,) [deg] whose costs are `costs` (n, K); a prediction beyond the candidates takes the end one's cost."""
    step = candidates_deg[1] - candidates_deg[0]
    position = ((predicted_deg - candidates_deg[0]) / step).clamp(0.0, len(candidates_deg) - 1.0)
    low = position.detach().floor().clamp(max=len(candidates_deg) - 2).long()
    fraction = position - low
    below = costs.gather(1, low[:, None])[:, 0]
    above = costs.gather(1, (low + 1)[:, None])[:, 0]
    return below + fraction * (above - below)


def fit(model: nn.Module, inputs: torch.Tensor, targets_deg: torch.Tensor, *, preset: str = "adam", seed: int = 0,
        anchor: Mapping[str, torch.Tensor | float] | None = None, frozen: Iterable[str] = (),
        resume: FitState | None = None, callback: Callable[[FitState], None] | None = None,
        callback_every: int = 100, progress: bool = True, config: TrainingConfig | None = None,
        weights: torch.Tensor | None = None, costs: torch.Tensor | None = None,
        candidates_deg: torch.Tensor | None = None, **overrides) -> FitResult:
    """Fit ``model`` (inputs -> deflection [deg]) to ``targets_deg``; the model is updated in place.

    Args:
        model: any module mapping (batch, features) inputs to (batch,) deflection [deg], e.g.
            :class:`~fnn_torch.fnn.FuzzyNeuralNetwork`.
        inputs: (n, features), for the FNN (n, 6) ``[d1..d5 cm, theta deg]``.
        targets_deg: (n,) wanted deflection [deg].
        preset: ``"adam"`` or ``"paper"``; see the module docstring.
        seed: seeds the validation split and the batch order.
        anchor: parameter name -> value that the penalty ``anchor_weight * sum((p - anchor)^2)`` pulls
            toward (needs ``anchor_weight > 0``).
        frozen: names of parameters the optimiser must not change.
        resume: a :class:`FitState` from an earlier call's ``callback`` or result: loads the model and
            optimizer from it and continues. Seed, frozen names and config must match it, except
            ``epochs``, which may be raised to train longer.
        callback: called with the current :class:`FitState` every ``callback_every`` epochs and at the
            end (e.g. to write an atomic checkpoint).
        callback_every: epochs between callbacks.
        progress: show a tqdm progress bar.
        config: a complete :class:`TrainingConfig` instead of ``preset`` and ``overrides`` (e.g. the ``fit`` of a
            train-fnn config).
        weights: (n,) positive sample weights of the loss (training and validation); None = all 1.
        costs: (n, K) each sample's cost of every candidate deflection (see the module docstring); used
            with ``cost_weight > 0``.
        candidates_deg: (K,) the candidate deflections [deg], evenly spaced and increasing.
        **overrides: fields of :class:`TrainingConfig` replacing the preset's.

    Returns:
        A :class:`FitResult` with the loss history.

    Raises:
        ValueError: bad shapes, an unknown preset, override, parameter name, or a ``resume`` state that
            does not match.
    """
    if config is None:
        config = training_config(preset, **overrides)
    elif overrides:
        raise ValueError(f"fit: give either config or overrides of a preset, not both (got {sorted(overrides)})")
    if inputs.ndim != 2 or targets_deg.shape != (len(inputs),):
        raise ValueError(f"inputs must be (n, features) and targets_deg (n,), got {tuple(inputs.shape)} "
                         f"and {tuple(targets_deg.shape)}")
    named = dict(model.named_parameters())
    frozen = sorted(set(frozen))
    check_keys("frozen", frozen, named)
    anchor = dict(anchor or {})
    check_keys("anchor", anchor, named)
    if bool(anchor) != (config.anchor_weight > 0):
        raise ValueError("anchor and anchor_weight go together: give anchor={name: value} and anchor_weight > 0"
                         f" (got {len(anchor)} anchored parameters, anchor_weight={config.anchor_weight})")
    if not (isinstance(callback_every, int) and callback_every >= 1):
        raise ValueError(f"callback_every must be an int >= 1, got {callback_every!r}")

    dtype = next(iter(named.values())).dtype
    inputs, targets_deg = inputs.to(dtype), targets_deg.to(dtype)
    if weights is not None:
        if weights.shape != (len(inputs),) or not bool((weights > 0).all()):
            raise ValueError(f"weights must be (n,) = ({len(inputs)},) and positive, got shape {tuple(weights.shape)}")
        weights = weights.to(dtype)
    if (costs is not None) != (config.cost_weight > 0):
        raise ValueError("costs and cost_weight go together: give costs (n, K) and cost_weight > 0"
                         f" (got costs={'none' if costs is None else tuple(costs.shape)}, cost_weight={config.cost_weight})")
    if costs is not None:
        if candidates_deg is None or candidates_deg.ndim != 1 or len(candidates_deg) < 2 or costs.shape != (len(inputs), len(candidates_deg)):
            raise ValueError(f"costs must be (n, K) = ({len(inputs)}, len(candidates_deg)) with at least 2 candidates, got "
                             f"{tuple(costs.shape)} and candidates {None if candidates_deg is None else tuple(candidates_deg.shape)}")
        if not bool((candidates_deg[1:] > candidates_deg[:-1]).all()) or not bool(torch.isfinite(costs).all()):
            raise ValueError("candidates_deg must increase and costs must be finite")
        costs, candidates_deg = costs.to(dtype), candidates_deg.to(dtype)
    anchor = {name: torch.as_tensor(value, dtype=dtype).expand_as(named[name]) for name, value in anchor.items()}
    split = torch.randperm(len(inputs), generator=torch.Generator().manual_seed(seed))
    validation_size = int(round(config.validation_fraction * len(inputs)))
    train_index, validation_index = split[validation_size:], split[:validation_size]
    if len(train_index) == 0:
        raise ValueError(f"no training samples left after a validation_fraction of {config.validation_fraction}")
    # Every per-sample tensor, split alike: inputs, targets, then the optional weights and costs.
    columns = [inputs, targets_deg, weights, costs]
    train = [None if c is None else c[train_index] for c in columns]
    validation = [None if c is None else c[validation_index] for c in columns]
    train_inputs = train[0]

    def data_loss_of(batch: list) -> torch.Tensor:
        batch_inputs, batch_targets, batch_weights, batch_costs = batch
        return loss_fn(model(batch_inputs), batch_targets, config.loss, batch_weights, batch_costs, candidates_deg,
                       config.cost_weight)

    trainable = [parameter for name, parameter in named.items() if name not in frozen]
    # foreach: one fused call over the parameters instead of a Python loop (26 scalars: 3x faster steps).
    if config.optimizer == "sgd":
        optimizer = torch.optim.SGD(trainable, lr=config.learning_rate, foreach=True)
    else:
        optimizer = torch.optim.Adam(trainable, lr=config.learning_rate, foreach=True)

    if resume is None:
        state = FitState(epoch=0, config=dataclasses.asdict(config), seed=seed, frozen=frozen,
                         model_state=_snapshot(model), optimizer_state=_snapshot(optimizer))
    else:
        _check_resume(resume, config, seed, frozen)
        state = copy.deepcopy(resume)
        state.config = dataclasses.asdict(config)
        model.load_state_dict(state.model_state)
        optimizer.load_state_dict(state.optimizer_state)

    def anchor_penalty() -> torch.Tensor | float:
        if not anchor:
            return 0.0
        return config.anchor_weight * sum(((named[name] - value) ** 2).sum() for name, value in anchor.items())

    batch_size = config.batch_size or len(train_inputs)
    # An epoch's loss over all its samples: half_sse is the sum of its batch losses, rms the root of the
    # mean of their squares, the others the mean of the batch losses weighted by batch size.
    summed, rooted = config.loss == "half_sse", config.loss == "rms"
    stop_reason = "epochs"
    bar = tqdm(total=config.epochs, initial=state.epoch, disable=not progress, desc="fit", unit="epoch")
    try:
        while state.epoch < config.epochs:
            model.train()
            if batch_size >= len(train_inputs):
                batches = [train]  # full batch: no copy of the data per epoch
            else:
                order = torch.randperm(len(train_inputs), generator=_epoch_generator(seed, state.epoch))
                batches = [[None if c is None else c[index] for c in train] for index in order.split(batch_size)]
            epoch_loss = 0.0
            for batch in batches:
                optimizer.zero_grad(set_to_none=True)
                data_loss = data_loss_of(batch)
                (data_loss + anchor_penalty()).backward()
                optimizer.step()
                value = data_loss.item()
                epoch_loss += value if summed else (value**2 if rooted else value) * len(batch[0])
            state.epoch += 1
            train_loss = epoch_loss if summed else epoch_loss / len(train_inputs)
            if rooted:
                train_loss = train_loss**0.5
            state.history["train_loss"].append(train_loss)
            monitored = train_loss
            if validation_size:
                model.eval()
                with torch.no_grad():
                    monitored = data_loss_of(validation).item()
                state.history["val_loss"].append(monitored)
            if monitored < state.best_loss:
                state.best_loss, state.best_epoch, state.epochs_since_best = monitored, state.epoch, 0
                if validation_size:
                    state.best_model_state = _snapshot(model)
            else:
                state.epochs_since_best += 1
            bar.update(1)
            if state.epoch % 10 == 0:
                bar.set_postfix(train=f"{train_loss:.3g}", val=f"{monitored:.3g}" if validation_size else "-")
            if config.target_loss is not None and train_loss < config.target_loss:
                stop_reason = "target_loss"
            elif config.patience is not None and validation_size and state.epochs_since_best >= config.patience:
                stop_reason = "early_stopping"
            finished = stop_reason != "epochs" or state.epoch >= config.epochs
            if callback is not None and (state.epoch % callback_every == 0 or finished):
                state.model_state, state.optimizer_state = _snapshot(model), _snapshot(optimizer)
                callback(copy.deepcopy(state))
            if stop_reason != "epochs":
                break
    finally:
        bar.close()

    # The state stays that of the last epoch, so it can be resumed; the model gets the best parameters.
    state.model_state, state.optimizer_state = _snapshot(model), _snapshot(optimizer)
    final_epoch = state.epoch
    if validation_size and state.best_model_state is not None:
        model.load_state_dict(state.best_model_state)
        final_epoch = state.best_epoch
    return FitResult(history=state.history, stop_reason=stop_reason, best_epoch=final_epoch, state=state)


def _check_resume(resume: FitState, config: TrainingConfig, seed: int, frozen: list[str]) -> None:
    """A resumed run must be the same run: same seed, frozen set and config (epochs may grow)."""
    if resume.seed != seed:
        raise ValueError(f"resume: the state was trained with seed {resume.seed}, not {seed}")
    if sorted(resume.frozen) != frozen:
        raise ValueError(f"resume: the state froze {resume.frozen}, not {frozen}")
    defaults = dataclasses.asdict(TrainingConfig())
    for name, value in dataclasses.asdict(config).items():
        # epochs may grow; preset only says where the values came from, the values themselves are compared. A
        # key missing from the state predates its option, so the state ran with the option's default.
        stored = resume.config.get(name, defaults[name])
        if name not in ("epochs", "preset") and stored != value:
            raise ValueError(f"resume: the state used {name}={stored!r}, not {value!r}")
    if config.epochs < resume.epoch:
        raise ValueError(f"resume: the state has already run {resume.epoch} epochs, more than epochs={config.epochs}")
