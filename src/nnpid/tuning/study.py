"""An optuna study of one controller's gains on a set of bench cells (docs/tuning.md).

A trial is a small bench: the controller, configured with the trial's values (space.py), on
each chosen (path, disturbance) cell for `runs` seeded runs, exactly as ``nnpid bench --seed S
--runs R --config best.toml`` would run it (the same units, seeds and scores: bench/runner.py).
Its value is the mean over the cells of each cell's 95th percentile of the final lap's max δ,
in mm (inverted-CDF percentile; a failed run counts as ∞, capped at the suite's failure
threshold); its constraint is its number of failed runs, ≤ 0 to be feasible (optuna's
`Trial.set_constraint`: TPE models feasibility apart from the value, and the best trial is the
best feasible one). The first trial of a study is the configuration's own values (the defaults,
user attribute `baseline`), so the study holds its baseline.

Trials are asked from a seeded TPE sampler `batch` at a time, their units run in the pool
(executors.py) and the results told in trial order: the same sampler seed and batch give the
same trials on any executor of any size. The study lives in any optuna storage (SQLite, a
PostgreSQL URL shared by several machines); a study started again with the same name goes on,
its sampler seeded by the seed and the number of trials it already has (so that it does not
draw the first run's points again): an uninterrupted tune and one stopped and resumed ask
different trials after the stop.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import Future, wait
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from nnpid.bench.runner import Bench, UnitResult, run_unit
from nnpid.executors import Pool
from nnpid.failures import BadInput
from nnpid.interrupts import raise_if_interrupted
from nnpid.parallel import POLL_S
from nnpid.tuning.space import Param, apply, defaults

if TYPE_CHECKING:
    import optuna

OBJECTIVE = "p95 final-lap max δ [mm]"


@dataclass(frozen=True)
class Tuning:
    """What a study tunes and on what: its manifest (a resumed study must have the same)."""

    bench: Bench  # the cells, runs and seed; its config holds the untuned values
    params: tuple[Param, ...]

    @property
    def controller(self) -> str:
        return self.bench.controllers[0]

    def manifest(self) -> dict[str, Any]:
        return {**self.bench.manifest(),
                "space": [[p.name, p.low, p.high] for p in self.params]}  # fmt: skip


@dataclass(frozen=True)
class Score:
    """A trial's result: its objective in mm and its failed runs."""

    value: float
    failures: int
    runs: int


def score(rows: list[dict[str, Any]], failure_threshold: float) -> Score:
    """The objective of a trial's rows (one bench, one controller): the mean over its cells of
    the p95 final-lap max δ in mm; failures count as ∞, capped at `failure_threshold`."""
    cells: dict[str, list[float]] = {}
    for row in rows:
        value = row.get("max_position_error_final_m", math.nan)
        if row["failed"] or not math.isfinite(value):
            value = math.inf
        cells.setdefault(row["scenario"], []).append(value)
    p95 = [float(np.percentile(v, 95, method="inverted_cdf")) for v in cells.values()]
    capped = [min(v, failure_threshold) for v in p95]
    failures = sum(bool(row["failed"]) for row in rows)
    return Score(1e3 * float(np.mean(capped)), failures, len(rows))


def sampler(seed: int) -> optuna.samplers.BaseSampler:
    """The seeded TPE sampler (constant liar: a batch's trials differ from one another)."""
    import optuna

    return optuna.samplers.TPESampler(seed=seed, constant_liar=True)


def open_study(tuning: Tuning, storage: str, name: str, seed: int) -> optuna.Study:
    """The study `name` in `storage`, created with the baseline trial enqueued, or loaded if it
    exists (BadInput: the storage cannot be used, or the study tunes something else)."""
    import optuna
    import sqlalchemy.exc
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    shown = _hide_password(storage)
    try:
        rdb = optuna.storages.RDBStorage(_driver(storage))
        study = optuna.create_study(storage=rdb, study_name=name, sampler=sampler(seed),
                                    direction="minimize", load_if_exists=True)  # fmt: skip
    except (sqlalchemy.exc.SQLAlchemyError, ValueError, ImportError, OSError) as exc:
        raise BadInput(f"--storage {shown}: {_line(exc)}") from None
    manifest = _plain(tuning.manifest())
    stored = study.user_attrs.get("manifest")
    if stored is None:
        study.set_user_attr("manifest", manifest)
        study.set_user_attr("controller", tuning.controller)
    elif stored != manifest:
        from nnpid.bench.store import differences

        raise BadInput(
            f"--storage {shown}: study {name!r} tunes other code or arguments ("
            + "; ".join(differences(stored, manifest))
            + "); rerun with the same ones to go on, or name a new --study"
        )
    ran = (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED, TrialState.RUNNING)
    started = len(study.get_trials(deepcopy=False, states=ran))  # not the enqueued baseline
    if started:  # going on: a new stream, not the start-up points of the first run again
        study.sampler = sampler(int(np.random.SeedSequence([seed, started]).generate_state(1)[0]))
    states = (TrialState.COMPLETE, TrialState.WAITING, TrialState.RUNNING)
    if not any(t.user_attrs.get("baseline") for t in study.get_trials(False, states=states)):
        study.enqueue_trial(defaults(tuning.params, tuning.bench.config),
                            user_attrs={"baseline": True})  # fmt: skip
    return study


def finished(study: optuna.Study) -> list[optuna.trial.FrozenTrial]:
    import optuna

    return study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))


def run_trials(
    tuning: Tuning,
    study: optuna.Study,
    trials: int,
    pool: Pool,
    batch: int,
    tick: Callable[[optuna.trial.FrozenTrial], None] | None = None,
) -> None:
    """Run trials until `study` has `trials` finished ones, `batch` at a time in `pool`."""
    import optuna

    refs = tuning.bench.references()
    units = tuning.bench.units()
    threshold = tuning.bench.suite.failure_threshold
    while (left := trials - len(finished(study))) > 0:
        asked = [study.ask() for _ in range(min(batch, left))]
        try:
            benches = [_trial_bench(tuning, trial) for trial in asked]
            results = _run(benches, units, refs, pool)
        except BaseException:  # interrupted: the batch's trials are not left running for ever
            for trial in asked:
                study.tell(trial, state=optuna.trial.TrialState.FAIL)
            raise
        for trial, bench_results in zip(asked, results, strict=True):
            rows = [row for result in bench_results for row in result.rows]
            got = score(rows, threshold)
            trial.set_user_attr("failures", got.failures)
            trial.set_user_attr("runs", got.runs)
            trial.set_constraint("failures", got.failures)  # feasible: <= 0
            frozen = study.tell(trial, got.value, state=optuna.trial.TrialState.COMPLETE)
            if tick is not None:
                tick(frozen)


def _trial_bench(tuning: Tuning, trial: optuna.trial.Trial) -> Bench:
    values = {p.name: trial.suggest_float(p.name, p.low, p.high, log=True) for p in tuning.params}
    return replace(tuning.bench, config=apply(tuning.bench.config, values))


def _run(benches: list[Bench], units: list[Any], refs: dict[str, Any],
         pool: Pool) -> list[list[UnitResult]]:  # fmt: skip
    """Every unit of every bench, in bench and unit order (in `pool`)."""
    if pool.executor is None:
        out = []
        for bench in benches:
            out.append([run_unit(bench, unit, refs[unit.path]) for unit in units])
            raise_if_interrupted()
        return out
    futures: list[list[Future[UnitResult]]] = [
        [pool.executor.submit(run_unit, bench, unit, refs[unit.path]) for unit in units]
        for bench in benches
    ]
    pending = {f for row in futures for f in row}
    while pending:
        done, pending = wait(pending, timeout=POLL_S)
        raise_if_interrupted()
        for future in done:
            future.result()  # a bug in a unit stops the tune at once
    return [[f.result() for f in row] for row in futures]


def best(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    """The best feasible trial (no failed run; the lowest value, the earliest of equals)."""
    feasible = [t for t in finished(study) if t.user_attrs.get("failures", 1) == 0]
    return min(feasible, key=lambda t: (t.value, t.number)) if feasible else None


def baseline(study: optuna.Study) -> optuna.trial.FrozenTrial | None:
    """The trial of the configuration's own values (if it has finished)."""
    done = [t for t in finished(study) if t.user_attrs.get("baseline")]
    return done[0] if done else None


def _plain(document: dict[str, Any]) -> dict[str, Any]:
    import json

    plain: dict[str, Any] = json.loads(json.dumps(document, allow_nan=False))
    return plain


def _driver(url: str) -> str:
    """`url` with psycopg2 (the tune extra's) as the driver of a plain postgresql:// URL when
    psycopg 3, SQLAlchemy's default for it, is not installed."""
    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    if parsed.drivername != "postgresql":
        return url
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return str(parsed.set(drivername="postgresql+psycopg2").render_as_string(False))
    return url


def _hide_password(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url

        return str(make_url(url).render_as_string(hide_password=True))
    except Exception:  # not a URL at all: shown as given
        return url


def _line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
