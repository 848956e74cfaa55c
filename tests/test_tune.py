"""`nnpid tune`: the search space maps onto the config, the objective is the bench's p95, a tiny
tune writes a best.toml that --config loads and that reproduces its score in `nnpid bench`, the
same seed gives the same trials, a study goes on, and bad input is one line, exit 2."""

from __future__ import annotations

import csv
import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nnpid.cli import main
from nnpid.config import Config, load_config
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.names import TUNABLE
from nnpid.tuning.space import SPACES, apply, defaults, fragment, space
from nnpid.tuning.study import score

TINY = ["--controller", "pid_tv", "--paths", "circle", "--disturbances", "odometry_noise",
        "--runs", "4", "--batch", "2", "--quiet"]  # fmt: skip


def test_the_tunable_names_are_the_spaces() -> None:
    assert tuple(SPACES) == TUNABLE


@pytest.mark.parametrize("controller", TUNABLE)
def test_every_range_is_positive_and_holds_the_default(controller: str) -> None:
    params = space(controller)
    found = defaults(params, Config())
    for p in params:
        assert 0 < p.low < found[p.name] < p.high, p.name


def test_defaults_are_the_dataclass_defaults() -> None:
    found = defaults(space("pid_tv"), Config())
    gains = PidTvGains()
    assert found == {f"pid_tv.{f.name}": getattr(gains, f.name) for f in fields(gains)
                     if f"pid_tv.{f.name}" in found}  # fmt: skip


@st.composite
def _values(draw: st.DrawFn) -> dict[str, float]:
    """A point of nn_pid's space (which holds pid_tv's): each value log-uniform in its range."""
    return {p.name: math.exp(draw(st.floats(math.log(p.low), math.log(p.high))))
            for p in space("nn_pid")}  # fmt: skip


@given(_values())
def test_a_trials_values_set_the_config_and_best_toml_reads_back_the_same(
    tmp_path_factory: pytest.TempPathFactory, values: dict[str, float]
) -> None:
    config = apply(Config(), values)
    assert defaults(space("nn_pid"), config) == values
    assert config.taught("nn_pid").teacher == config.pid_tv  # it imitates the tuned PID-TV
    import tomli_w

    path = tmp_path_factory.mktemp("toml") / "best.toml"
    path.write_text(tomli_w.dumps(fragment(values)))
    assert load_config(path) == config


def _rows(values: list[float], failed: list[bool], scenario: str = "a/b") -> list[dict]:
    return [{"scenario": scenario, "max_position_error_final_m": v, "failed": f}
            for v, f in zip(values, failed, strict=True)]  # fmt: skip


def test_the_objective_is_the_inverted_cdf_p95_in_mm_failures_as_infinity() -> None:
    values = [i / 1000 for i in range(1, 21)]  # 1 … 20 mm: p95 of 20 is the 19th
    assert score(_rows(values, [False] * 20), 0.5).value == pytest.approx(19.0)
    one = score(_rows(values, [False] * 19 + [True]), 0.5)
    assert one.value == pytest.approx(19.0) and one.failures == 1  # one run in 20 is the top 5 %
    two = score(_rows(values, [True, True] + [False] * 18), 0.5)
    assert two.value == pytest.approx(500.0) and two.failures == 2  # capped at the threshold
    cells = _rows([0.001] * 20, [False] * 20) + _rows([0.003] * 20, [False] * 20, "c/d")
    assert score(cells, 0.5).value == pytest.approx(2.0)  # the mean over the cells


def _trials(folder: Path) -> list[dict[str, str]]:
    with (folder / "trials.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tune") / "pid"
    assert main(["tune", "--out", str(out), "--trials", "4", *TINY]) == 0
    return out


def test_a_tiny_tune_writes_its_outputs_and_starts_from_the_defaults(tuned: Path) -> None:
    written = {"best.toml", "report.html", "trials.csv", "history.png", "study.db", ".nnpid.json"}
    assert {p.name for p in tuned.iterdir()} >= written
    trials = _trials(tuned)
    assert [t["trial"] for t in trials] == ["0", "1", "2", "3"]
    assert defaults(space("pid_tv"), Config()) == {
        k: float(v) for k, v in trials[0].items() if k.startswith("pid_tv.")
    }
    page = (tuned / "report.html").read_text()
    assert page.count('<img src="data:image/png;base64,') == 1 and "pid_tv.zeta" in page


def test_best_toml_loads_and_bench_with_it_reproduces_the_tuned_score(
    tuned: Path, tmp_path: Path
) -> None:
    trials = _trials(tuned)
    best = min((t for t in trials if t["failures"] == "0"), key=lambda t: float(t["value_mm"]))
    config = load_config(tuned / "best.toml")
    expected = {k: float(v) for k, v in best.items() if k.startswith("pid_tv.")}
    assert defaults(space("pid_tv"), config) == pytest.approx(expected, rel=1e-9)
    out = tmp_path / "bench"
    assert main(["bench", "--out", str(out), "--config", str(tuned / "best.toml"), "--paths",
                 "circle", "--disturbances", "odometry_noise", "--controllers", "pid_tv",
                 "--runs", "4", "--quiet"]) == 0  # fmt: skip
    with (out / "results.csv").open() as f:
        final = [float(r["max_position_error_final_m"]) for r in csv.DictReader(f)
                 if r["controller"] == "pid_tv"]  # fmt: skip
    p95 = 1e3 * float(np.percentile(final, 95, method="inverted_cdf"))
    assert p95 == pytest.approx(float(best["value_mm"]), rel=1e-8)


def test_the_same_seed_gives_the_same_trials_and_a_study_goes_on(
    tuned: Path, tmp_path: Path
) -> None:
    out = tmp_path / "again"
    assert main(["tune", "--out", str(out), "--trials", "2", *TINY]) == 0
    assert _trials(out) == _trials(tuned)[:2]  # the same seed: the same trials and scores
    assert main(["tune", "--out", str(out), "--trials", "3", *TINY]) == 0  # goes on: one more
    trials = _trials(out)
    assert trials[:2] == _trials(tuned)[:2] and len(trials) == 3
    params = [tuple(v for k, v in t.items() if k.startswith("pid_tv.")) for t in trials]
    assert len(set(params)) == 3  # not the first run's start-up points again


def test_an_explicit_storage_asks_the_same_trials_as_the_default_one(
    tuned: Path, tmp_path: Path
) -> None:
    """--storage runs a check that opens the study first (and enqueues its baseline): that
    enqueued trial must not count as a study going on, which reseeds the sampler."""
    out, url = tmp_path / "explicit", f"sqlite:///{tmp_path / 'shared.db'}"
    assert main(["tune", "--out", str(out), "--trials", "2", "--storage", url, *TINY]) == 0
    assert _trials(out) == _trials(tuned)[:2]


def test_a_study_with_other_arguments_is_refused_naming_them(
    tuned: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = list(TINY)
    other[other.index("--runs") + 1] = "5"
    argv = ["tune", "--out", str(tuned), "--trials", "4", *other]
    before = (tuned / "trials.csv").read_bytes()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --storage sqlite:///") and "--runs (4 → 5)" in err
    assert "\n" not in err and (tuned / "trials.csv").read_bytes() == before


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controller", "nosuch"], "--controller: unknown controller 'nosuch'"),
        (["--controller", "mpc"], "--controller: mpc has no search space here"),
        (["--storage", "nosuchdb://x/y"], "--storage nosuchdb://x/y: "),
        (["--storage", "sqlite:////nonexistent/folder/s.db"], "--storage sqlite:////nonexist"),
        (["--paths", "nowhere"], "--paths: unknown nowhere"),
    ],
)
def test_bad_input_is_one_line_exit_2_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    out = tmp_path / "never"
    assert main(["tune", "--out", str(out), "--trials", "1", *TINY, *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.startswith("error: ") and "\n" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("controller", "section"), [("pid_tv", "[pid_tv]\nt_i = false"),
                                ("nn_pid", "[nn_pid]\ntrust_region = false")],
)  # fmt: skip
def test_a_tuned_key_switched_off_is_one_line_exit_2_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], controller: str, section: str
) -> None:
    """A key the search varies cannot be `false` (off): it was a traceback, exit 70, with the
    folder and a study already made."""
    config = tmp_path / "off.toml"
    config.write_text(section + "\n")
    out = tmp_path / "never"
    argv = ["tune", "--out", str(out), "--trials", "1", *TINY, "--controller", controller,
            "--config", str(config)]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {config}: ") and "is off (false)" in err and "\n" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["off.toml"]


def test_fewer_than_one_trial_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["tune", "--out", str(tmp_path / "x"), "--trials", "0", *TINY])
    assert exit_.value.code == 2
    assert "--trials: must be >= 1, got 0" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
