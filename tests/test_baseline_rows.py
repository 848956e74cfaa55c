"""Issue 8 §1: every report and bench has a `feedforward` row (V_d, Ω_d only, no feedback), and
says plainly when every controller is within 2× of it (baseline.NOT_DISCRIMINATING)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

import nnpid.tuning.study as study
from nnpid import workflows
from nnpid.baseline import NOT_DISCRIMINATING, not_discriminating, with_baseline
from nnpid.bench.report import write_summary
from nnpid.cli import main
from nnpid.report.tables import discrimination

SQUARE = "x,y\n0,0\n1,0\n1,1\n0,1\n0,0\n"
NOT = "does not discriminate between controllers"


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_the_baseline_is_added_once_after_the_named_controllers() -> None:
    assert with_baseline(("pid_tv", "kanayama")) == ("pid_tv", "kanayama", "feedforward")
    assert with_baseline(("pid_tv", "feedforward")) == ("pid_tv", "feedforward")
    assert with_baseline(("feedforward",)) == ("feedforward",)


def test_a_track_report_has_a_feedforward_row_and_records_the_named_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    points, out, record = tmp_path / "square.csv", tmp_path / "out", tmp_path / "run.csv"
    points.write_text(SQUARE)
    assert main(["track", "--points", str(points), "--controller", "pid_tv", "--out", str(out),
                 "--record", str(record)]) == 0  # fmt: skip
    printed = capsys.readouterr().out
    assert "\nfeedforward " in printed and "(the run of pid_tv," in printed  # not feedforward's
    doc = json.loads((out / "metrics.json").read_text())
    assert list(doc["runs"]) == ["pid_tv_first_lap", "pid_tv", "feedforward_first_lap",
                                 "feedforward"]  # fmt: skip
    assert set(doc["discriminating"]["runs"]) == set(doc["runs"])
    report = (out / "report.md").read_text()
    assert "\n| feedforward | " in report
    # the ideal scenario's sentence and the discriminating one's: tables.discrimination works
    assert report.count("against feedforward alone") + report.count(NOT) == 2
    assert (out / "run_feedforward.csv").exists()


def test_feedforward_named_runs_once(tmp_path: Path) -> None:
    points, out = tmp_path / "square.csv", tmp_path / "out"
    points.write_text(SQUARE)
    assert main(["track", "--points", str(points), "--controller", "feedforward,pid_tv",
                 "--out", str(out), "--quiet"]) == 0  # fmt: skip
    runs = json.loads((out / "metrics.json").read_text())["runs"]
    assert list(runs) == ["feedforward_first_lap", "feedforward", "pid_tv_first_lap", "pid_tv"]


def test_a_bench_of_one_controller_has_feedforward_rows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bench"
    assert main(["bench", "--out", str(out), "--runs", "2", "--paths", "circle",
                 "--disturbances", "nominal,offset", "--controllers", "pid_tv"]) == 0  # fmt: skip
    # feedforward loses the path from the offset start; the summary line says whose failures
    assert "8 runs, 2 failed (2 of them feedforward's, the baseline)" in capsys.readouterr().out
    rows = _rows(out / "results.csv")
    assert [(r["disturbance"], r["controller"]) for r in rows[::2]] == [
        ("nominal", "pid_tv"), ("nominal", "feedforward"),
        ("offset", "pid_tv"), ("offset", "feedforward"),
    ]  # fmt: skip
    summary = (out / "summary.md").read_text()
    assert "| feedforward | 2 | 0 |" in summary and "| feedforward | 2 | 2 |" in summary
    assert "## Against feedforward alone" in summary
    # nominal: both within a µm of the path, so within 2× of each other; offset: pid_tv settles
    assert "**1 of 2 cells do not discriminate between controllers:** circle/nominal." in summary
    nominal, offset = summary.split("### circle/nominal")[1].split("### circle/offset")
    assert f"**This cell {NOT}.**" in nominal
    assert "p95 final-lap max δ against feedforward alone" in offset and NOT not in offset
    assert f"<strong>This cell {NOT}.</strong>" in (out / "report.html").read_text()


def _evaluations(ff: float, **others: float) -> dict[str, Any]:
    """Made-up evaluations: last laps with these max δ (m), and first laps that do not count."""
    named = {"feedforward": ff, **others}
    made = {f"{n}_first_lap": 1.0 for n in named} | named
    return {n: SimpleNamespace(metrics=SimpleNamespace(max_position_error_m=v))
            for n, v in made.items()}  # fmt: skip


def test_discrimination_says_so_when_every_controller_is_within_2x_of_feedforward() -> None:
    assert NOT_DISCRIMINATING == 2.0
    text = discrimination(_evaluations(0.010, pid_tv=0.006, nn_pid=0.019))
    assert text.startswith(f"**This scenario {NOT}.**")
    assert "(no feedback, 10.000 mm): `pid_tv` 0.6×, `nn_pid` 1.9×." in text


@pytest.mark.parametrize("better", [0.0049, 1e-6])
def test_discrimination_is_silent_when_a_controller_is_more_than_2x_better(better: float) -> None:
    text = discrimination(_evaluations(0.010, pid_tv=0.006, nn_pid=better))
    assert NOT not in text
    assert text.startswith("Last-lap max δ against feedforward alone (10.000 mm): `pid_tv` 0.6×")


def test_the_rule_is_two_sided_and_needs_another_controller() -> None:
    assert not_discriminating(1.0, [0.5, 2.0])
    assert not not_discriminating(1.0, [0.5, 2.01])  # far worse tells them apart too
    assert not not_discriminating(1.0, [])
    assert discrimination(_evaluations(0.010)) == ""  # feedforward alone: nothing to compare
    assert discrimination({k: v for k, v in _evaluations(0.01, x=0.01).items()
                           if not k.startswith("feedforward")}) == ""  # fmt: skip


def test_a_failed_or_unscored_error_is_no_evidence_of_not_discriminating() -> None:
    """A run that lost the path (or was not scored) has an infinite or NaN error: no ratio and
    no "does not discriminate", even when every error is infinite."""
    for ff, others in [(math.inf, [math.inf]), (1.0, [math.inf, 1.0]), (math.nan, [1.0]),
                       (0.0, [0.0]), (1.0, [math.nan])]:  # fmt: skip
        assert not not_discriminating(ff, others), (ff, others)
    text = discrimination(_evaluations(math.inf, pid_tv=0.006, nn_pid=math.inf))
    assert NOT not in text and "`pid_tv` —, `nn_pid` —." in text and "nan" not in text


def _bench_rows(cell: str, finals: dict[str, list[float]]) -> list[dict[str, Any]]:
    path, disturbance = cell.split("/")
    return [{"path": path, "disturbance": disturbance, "controller": c, "seed": i,
             "failed": False, "failure_reason": "", "max_position_error_final_m": v}
            for c, values in finals.items() for i, v in enumerate(values)]  # fmt: skip


def test_the_bench_summary_applies_the_same_rule_per_cell(tmp_path: Path) -> None:
    """Made-up final-lap max δ: a cell within 2× of feedforward, one where pid_tv is 2.5×
    better (the p95 of 2 runs is the larger, inverted-CDF)."""
    rows = _bench_rows("a/x", {"pid_tv": [0.001, 0.009], "feedforward": [0.002, 0.005]})
    rows += _bench_rows("b/y", {"pid_tv": [0.001, 0.002], "feedforward": [0.003, 0.005]})
    header = {"suite": "standard", "version": 2, "runs": 2, "seed": 0, "settle_threshold": 0.05,
              "failure_threshold": 0.5}  # fmt: skip
    write_summary(rows, header, tmp_path / "summary.md")
    summary = (tmp_path / "summary.md").read_text()
    assert "**1 of 2 cells do not discriminate between controllers:** a/x." in summary
    first, second = summary.split("### a/x")[1].split("### b/y")
    assert f"**This cell {NOT}.**" in first and "(no feedback, 5.000 mm): `pid_tv` 1.8×." in first
    assert NOT not in second and "(5.000 mm): `pid_tv` 0.4×." in second


def test_tune_runs_only_the_tuned_controller(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """tune's trials are benches of the tuned controller alone: its objective is its own."""
    seen: list[tuple[str, ...]] = []

    class Stop(Exception):
        pass

    def run_trials(work: study.Tuning, *_: object) -> None:
        seen.append(work.bench.controllers)
        raise Stop

    monkeypatch.setattr(study, "run_trials", run_trials)
    with pytest.raises(Stop):
        workflows.tune(tmp_path / "t", controller="pid_tv", trials=1, paths="circle",
                       disturbances="nominal", runs=1, quiet=True)  # fmt: skip
    assert seen == [("pid_tv",)]
