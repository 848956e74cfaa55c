"""Offline training of the stand-alone network: Adam on mini-batches, early stopping, DAgger.

The loss of a batch is L = Σ_i w_i ½‖(u_n,i - u_m,i) / u_max‖² / Σ_i w_i with
w_i = 1 / (‖u_m,i / u_max‖ + floor)² (eq. 11 per sample, weighted so small corrections count);
its gradient is back-propagated with eq. (10) (controllers/mlp.py `backward_shared`) through
both terms of the anchored output N(x) - N(x₀) (learning/model.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from nnpid.config import Config
from nnpid.controllers.mlp import Mlp
from nnpid.learning.dataset import DataSet, rollouts
from nnpid.learning.model import INPUTS, Model
from nnpid.learning.settings import TrainSettings
from nnpid.parallel import available_cores

Progress = Callable[[str, float, int], None]  # (what, done, total), as experiment.Progress


@dataclass
class History:
    """Per epoch: round, training loss, validation loss. Per round: the data set's size."""

    round: list[int] = field(default_factory=list)
    train_loss: list[float] = field(default_factory=list)
    validation_loss: list[float] = field(default_factory=list)
    samples: list[int] = field(default_factory=list)
    seconds: float = 0.0


def weights_of(u_m: np.ndarray, scale: np.ndarray, floor: float) -> np.ndarray:
    weights: np.ndarray = 1.0 / (np.linalg.norm(u_m / scale, axis=1) + floor) ** 2
    return weights


def loss_and_gradients(
    model: Model, raw: np.ndarray, u_m: np.ndarray, w: np.ndarray
) -> tuple[float, list[np.ndarray], list[np.ndarray]]:
    """The weighted loss of the module docstring and its gradient for every W_m and b_m."""
    x, x0 = model.anchored(raw)
    n = len(raw)
    acts = model.network.forward_shared(model.weights, model.biases, np.vstack([x, x0]))
    residual = acts[-1][:n] - acts[-1][n:] - u_m / model.output_scale
    w = w / w.sum()
    loss = float(0.5 * np.sum(w[:, None] * residual**2))
    grad = w[:, None] * residual
    grad_w, grad_b = model.network.backward_shared(model.weights, acts, np.vstack([grad, -grad]))
    return loss, grad_w, grad_b


def r_squared(model: Model, data: DataSet) -> list[float]:
    """R² of the network's output against the teacher's, per output."""
    u_n = model.predict(data.x)
    ss_res = np.sum((u_n - data.u_m) ** 2, axis=0)
    ss_tot = np.sum((data.u_m - data.u_m.mean(axis=0)) ** 2, axis=0)
    return [float(v) for v in 1.0 - ss_res / ss_tot]


class Adam:
    """Adam (Kingma & Ba, 2015) over a list of parameter arrays, updated in place."""

    def __init__(self, params: list[np.ndarray], lr: float, b1: float = 0.9, b2: float = 0.999):
        self.lr, self.b1, self.b2, self.eps = lr, b1, b2, 1e-8
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]
        self.t = 0

    def step(self, params: list[np.ndarray], grads: list[np.ndarray]) -> None:
        self.t += 1
        c1, c2 = 1 - self.b1**self.t, 1 - self.b2**self.t
        for p, g, m, v in zip(params, grads, self.m, self.v, strict=True):
            m *= self.b1
            m += (1 - self.b1) * g
            v *= self.b2
            v += (1 - self.b2) * g * g
            p -= self.lr * (m / c1) / (np.sqrt(v / c2) + self.eps)


def split(data: DataSet, fraction: float, rng: np.random.Generator) -> tuple[DataSet, DataSet]:
    """Whole robot trajectories held out for validation (neighbouring samples are alike)."""
    groups = np.unique(data.group)
    held = rng.permutation(groups)[: max(1, round(fraction * len(groups)))]
    mask = np.isin(data.group, held)
    pick = [DataSet(data.x[m], data.u_m[m], data.group[m]) for m in (~mask, mask)]
    return pick[0], pick[1]


def fit(
    model: Model, train: DataSet, valid: DataSet, settings: TrainSettings,
    rng: np.random.Generator, history: History, round_: int, progress: Progress | None = None,
) -> Model:  # fmt: skip
    """Mini-batch Adam from `model`'s weights with early stopping; returns the best model.
    progress: called after every epoch with (f"fit {round_}", epoch, settings.epochs)."""
    params = [w.copy() for w in model.weights] + [b.copy() for b in model.biases]
    n_layers = len(model.weights)
    current = replace(model, weights=tuple(params[:n_layers]), biases=tuple(params[n_layers:]))
    scale, floor = model.output_scale, settings.relative_floor
    w_train = weights_of(train.u_m, scale, floor)
    w_valid = weights_of(valid.u_m, scale, floor)
    adam = Adam(params, settings.learning_rate / 3**round_)  # later rounds refine
    best = loss_and_gradients(current, valid.x, valid.u_m, w_valid)[0]
    best_params = [p.copy() for p in params]
    stale = 0
    for epoch in range(settings.epochs):
        order = rng.permutation(len(train))
        total = 0.0
        for start in range(0, len(order), settings.batch_size):
            batch = order[start : start + settings.batch_size]
            loss, gw, gb = loss_and_gradients(current, train.x[batch], train.u_m[batch],
                                              w_train[batch])  # fmt: skip
            adam.step(params, gw + gb)
            total += loss * len(batch)
        val = loss_and_gradients(current, valid.x, valid.u_m, w_valid)[0]
        history.round.append(round_)
        history.train_loss.append(total / len(train))
        history.validation_loss.append(val)
        if progress is not None:
            progress(f"fit {round_}", epoch + 1, settings.epochs)
        if val < best:
            best = val
            best_params = [p.copy() for p in params]
            stale = 0
        else:
            stale += 1
            if stale >= settings.patience:
                break
    return replace(model, weights=tuple(best_params[:n_layers]),
                   biases=tuple(best_params[n_layers:]))  # fmt: skip


def initial_model(config: Config, settings: TrainSettings, data: DataSet, seed: int) -> Model:
    """Fresh Glorot weights; inputs normalised by the data set's mean and standard deviation."""
    network = Mlp((len(INPUTS), *settings.hidden, 2), settings.activations)
    weights, biases = network.init(np.random.default_rng(seed), 1)
    scale = data.x.std(axis=0)
    return Model(
        network=network,
        weights=tuple(w[0] for w in weights),
        biases=tuple(b[0] for b in biases),
        input_offset=data.x.mean(axis=0),
        input_scale=np.where(scale > 0, scale, 1.0),
        output_scale=np.asarray(config.pid_tv.u_max, dtype=float),
        teacher=config.pid_tv,
    )


def train(
    config: Config, seed: int | None = None, recorded: DataSet | None = None,
    progress: Progress | None = None, jobs: int | None = None,
) -> tuple[Model, History, DataSet]:  # fmt: skip
    """`nnpid train`: the data set, DAgger rounds and fits; returns (model, history, validation).

    recorded: a data set from recordings (recording/pairs.py) used instead of the simulated
    rollouts; then there are no DAgger rounds (a recording has no teacher to ask), and the fit
    runs recorded_epochs with recorded_patience. progress: called as each round's rollouts and
    each epoch end ("rollouts 0", rollout, rollouts; "fit 0", epoch, epochs; …). jobs: worker
    processes of the rollouts (default: every core); the model does not depend on it.
    Deterministic: the same config and seed give the same model to the bit. BLAS runs one
    thread: the fit's matrices are small, and more threads only spin (measured: 19 s of a
    2 min 26 s training on 2 cores, the same model).
    """
    with threadpool_limits(limits=1, user_api="blas"):
        return _train(config, seed, recorded, progress, jobs)


def _train(
    config: Config, seed: int | None, recorded: DataSet | None, progress: Progress | None,
    jobs: int | None,
) -> tuple[Model, History, DataSet]:  # fmt: skip
    settings = config.train
    seed = config.seed if seed is None else seed
    jobs = available_cores() if jobs is None else jobs
    seeds = np.random.SeedSequence(seed).spawn(settings.dagger_rounds + 2)
    rng = np.random.default_rng(seeds[-1])
    start = time.perf_counter()
    history = History()
    if recorded is None:
        data = rollouts(config, settings, int(seeds[0].generate_state(1)[0]), None, progress,
                        jobs=jobs)  # fmt: skip
    else:
        data = recorded
        settings = replace(
            settings, epochs=settings.recorded_epochs, patience=settings.recorded_patience
        )
    train_set, valid = split(data, settings.validation_fraction, rng)
    history.samples.append(len(data))
    model = initial_model(config, settings, train_set, int(seeds[0].generate_state(2)[1]))
    model = fit(model, train_set, valid, settings, rng, history, 0, progress)
    for round_ in range(1, (settings.dagger_rounds if recorded is None else 0) + 1):
        more = rollouts(config, settings, int(seeds[round_].generate_state(1)[0]), model,
                        progress, round_, jobs)  # fmt: skip
        more_train, more_valid = split(more, settings.validation_fraction, rng)
        train_set, valid = train_set.join(more_train), valid.join(more_valid)
        history.samples.append(len(more))
        model = fit(model, train_set, valid, settings, rng, history, round_, progress)
    history.seconds = time.perf_counter() - start
    info = summary(model, settings, seed, history, train_set, valid)
    info["dataset"]["source"] = "simulated rollouts" if recorded is None else "recordings"
    return (
        replace(model, info=info),
        history,
        valid,
    )


def summary(
    model: Model, settings: TrainSettings, seed: int, history: History, train_set: DataSet,
    valid: DataSet,
) -> dict[str, Any]:  # fmt: skip
    """The training, data-set and validation sections of model.json (no wall-clock time)."""
    w_valid = weights_of(valid.u_m, model.output_scale, settings.relative_floor)
    return {
        "training": {
            "seed": seed,
            "settings": asdict(settings),
            "optimiser": "adam",
            "epochs_run": len(history.train_loss),
        },  # fmt: skip
        "dataset": {
            "samples_per_round": history.samples,
            "train_samples": len(train_set),
            "validation_samples": len(valid),
            "input_min": train_set.x.min(axis=0).tolist(),
            "input_max": train_set.x.max(axis=0).tolist(),
            "label_min": train_set.u_m.min(axis=0).tolist(),
            "label_max": train_set.u_m.max(axis=0).tolist(),
        },
        "validation": {
            "loss": loss_and_gradients(model, valid.x, valid.u_m, w_valid)[0],
            "r2": r_squared(model, valid),
        },
    }
