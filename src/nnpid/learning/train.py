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

FIT_DTYPE = np.float32  # the simulated fit's forward and back-propagation (Adam: float64)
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


@dataclass(frozen=True)
class Batch:
    """Samples as the loss sees them: normalised inputs x, their anchors x₀ (zero error, rate
    and integral), the labels u_m / u_max and the unnormalised loss weights w."""

    x: np.ndarray
    x0: np.ndarray
    target: np.ndarray
    w: np.ndarray

    @classmethod
    def of(
        cls, model: Model, raw: np.ndarray, u_m: np.ndarray, w: np.ndarray,
        dtype: type[np.floating[Any]] = np.float64,
    ) -> Batch:  # fmt: skip
        x, x0 = model.anchored(raw)
        arrays = (x, x0, u_m / model.output_scale, w)
        return cls(*(np.ascontiguousarray(a, dtype=dtype) for a in arrays))

    def take(self, rows: np.ndarray | slice) -> Batch:
        return Batch(self.x[rows], self.x0[rows], self.target[rows], self.w[rows])


def _loss(model: Model, batch: Batch, gradients: bool) -> tuple[float, list[np.ndarray]]:
    """The weighted loss of the module docstring and, if `gradients`, its gradient for every
    W_m then every b_m (eq. 10, through both terms of the anchored output)."""
    n = len(batch.x)
    acts = model.network.forward_shared(model.weights, model.biases,
                                        np.concatenate([batch.x, batch.x0]))  # fmt: skip
    residual = acts[-1][:n] - acts[-1][n:] - batch.target
    w = batch.w / batch.w.sum()
    loss = float(0.5 * np.sum(w[:, None] * residual**2))
    if not gradients:
        return loss, []
    grad = w[:, None] * residual
    grad_w, grad_b = model.network.backward_shared(model.weights, acts,
                                                   np.concatenate([grad, -grad]))  # fmt: skip
    return loss, grad_w + grad_b


def loss_and_gradients(
    model: Model, raw: np.ndarray, u_m: np.ndarray, w: np.ndarray
) -> tuple[float, list[np.ndarray], list[np.ndarray]]:
    """The weighted loss of the module docstring and its gradient for every W_m and b_m."""
    loss, grads = _loss(model, Batch.of(model, raw, u_m, w), gradients=True)
    n_layers = len(model.weights)
    return loss, grads[:n_layers], grads[n_layers:]


def r_squared(model: Model, data: DataSet) -> list[float]:
    """R² of the network's output against the teacher's, per output."""
    u_n = model.predict(data.x)
    ss_res = np.sum((u_n - data.u_m) ** 2, axis=0)
    ss_tot = np.sum((data.u_m - data.u_m.mean(axis=0)) ** 2, axis=0)
    return [float(v) for v in 1.0 - ss_res / ss_tot]


class Adam:
    """Adam (Kingma & Ba, 2015) over one flat parameter vector, updated in place."""

    def __init__(self, size: int, lr: float, b1: float = 0.9, b2: float = 0.999):
        self.lr, self.b1, self.b2, self.eps = lr, b1, b2, 1e-8
        self.m, self.v = np.zeros(size), np.zeros(size)
        self.t = 0

    def step(self, params: np.ndarray, grads: np.ndarray) -> None:
        """p -= lr · (m / c1) / (√(v / c2) + ε), element by element."""
        self.t += 1
        c1, c2 = 1 - self.b1**self.t, 1 - self.b2**self.t
        m, v = self.m, self.v
        m *= self.b1
        m += (1 - self.b1) * grads
        v *= self.b2
        v += (1 - self.b2) * grads * grads
        step = self.lr * (m / c1)
        root = v / c2
        np.sqrt(root, out=root)
        root += self.eps
        step /= root
        params -= step


def split(data: DataSet, fraction: float, rng: np.random.Generator) -> tuple[DataSet, DataSet]:
    """Whole robot trajectories held out for validation (neighbouring samples are alike)."""
    groups = np.unique(data.group)
    held = rng.permutation(groups)[: max(1, round(fraction * len(groups)))]
    mask = np.isin(data.group, held)
    pick = [DataSet(data.x[m], data.u_m[m], data.group[m]) for m in (~mask, mask)]
    return pick[0], pick[1]


def _unflat(model: Model, flat: np.ndarray) -> Model:
    """`model` with its weights and biases taken in order from the vector `flat`."""
    arrays, start = [], 0
    for a in [*model.weights, *model.biases]:
        arrays.append(flat[start : start + a.size].reshape(a.shape).copy())
        start += a.size
    n_layers = len(model.weights)
    return replace(model, weights=tuple(arrays[:n_layers]), biases=tuple(arrays[n_layers:]))


def _flat(model: Model, dtype: type[np.floating[Any]]) -> tuple[np.ndarray, Model]:
    """All of `model`'s weights then biases copied into one vector of `dtype`, and the model
    whose weights and biases are views of it."""
    arrays = [*model.weights, *model.biases]
    flat = np.concatenate([a.ravel() for a in arrays]).astype(dtype)
    views, start = [], 0
    for a in arrays:
        views.append(flat[start : start + a.size].reshape(a.shape))
        start += a.size
    n_layers = len(model.weights)
    return flat, replace(model, weights=tuple(views[:n_layers]), biases=tuple(views[n_layers:]))


def fit(
    model: Model, train: DataSet, valid: DataSet, settings: TrainSettings,
    rng: np.random.Generator, history: History, round_: int, progress: Progress | None = None,
    dtype: type[np.floating[Any]] = FIT_DTYPE,
) -> Model:  # fmt: skip
    """Mini-batch Adam from `model`'s weights with early stopping; returns the best model.
    progress: called after every epoch with (f"fit {round_}", epoch, settings.epochs).
    Inputs are normalised once per fit, the validation loss needs no gradient. dtype: the
    forward and back-propagation's (Adam's moments and steps, and the result: float64)."""
    params, _ = _flat(model, np.float64)  # Adam's state and steps: double precision
    single, current = _flat(model, dtype)
    scale, floor = model.output_scale, settings.relative_floor
    samples = Batch.of(model, train.x, train.u_m, weights_of(train.u_m, scale, floor), dtype)
    held = Batch.of(model, valid.x, valid.u_m, weights_of(valid.u_m, scale, floor), dtype)
    adam = Adam(len(params), settings.learning_rate / 3**round_)  # later rounds refine
    best = _loss(current, held, gradients=False)[0]
    best_params = params.copy()
    stale = 0
    for epoch in range(settings.epochs):
        shuffled = samples.take(rng.permutation(len(train)))
        total = 0.0
        for start in range(0, len(train), settings.batch_size):
            batch = shuffled.take(slice(start, start + settings.batch_size))
            loss, grads = _loss(current, batch, gradients=True)
            adam.step(params, np.concatenate([g.ravel() for g in grads], dtype=np.float64))
            single[:] = params
            total += loss * len(batch.x)
        val = _loss(current, held, gradients=False)[0]
        history.round.append(round_)
        history.train_loss.append(total / len(train))
        history.validation_loss.append(val)
        if progress is not None:
            progress(f"fit {round_}", epoch + 1, settings.epochs)
        if val < best:
            best = val
            best_params = params.copy()
            stale = 0
        else:
            stale += 1
            if stale >= settings.patience:
                break
    return _unflat(model, best_params)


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
    # From recordings the fit stays in float64: docs/recording.md's figure was measured so.
    dtype = FIT_DTYPE if recorded is None else np.float64
    model = fit(model, train_set, valid, settings, rng, history, 0, progress, dtype)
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
