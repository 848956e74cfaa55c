"""Progress and summaries (issue 10 §4): a bar is redrawn while its work is silent, and `track`
on your own path prints no comparison with the paper."""

from __future__ import annotations

import io
import re
import threading
from pathlib import Path

import pytest
from tqdm import tqdm

from nnpid import workflows
from nnpid.cli import main
from nnpid.paper import is_paper_path
from nnpid.trajectory.points import PAPER_POINTS


def test_a_bar_is_redrawn_while_its_work_reports_nothing(monkeypatch: pytest.MonkeyPatch):
    class Bar:
        def __init__(self) -> None:
            self.redraws = 0
            self.twice = threading.Event()

        def refresh(self) -> None:
            self.redraws += 1
            if self.redraws >= 2:
                self.twice.set()

    monkeypatch.setattr(workflows, "REDRAW_S", 0.01)
    bar = Bar()
    with workflows._kept_alive(bar):  # type: ignore[arg-type]
        assert bar.twice.wait(timeout=30)  # a silent block: redrawn all the same
    assert not any(t.name == "nnpid-progress" for t in threading.enumerate())  # ended with it


def test_track_on_your_path_prints_no_paper_comparison(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = tmp_path / "loop.csv"
    csv.write_text("x,y\n0,0\n1,0\n1,1\n0,1\n0,0\n")
    out = tmp_path / "out"
    assert main(["track", "--points", str(csv), "--controller", "pid_tv", "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == f"wrote {out}/ (report.html, metrics.json, figures, CSVs)"
    assert not any("paper" in line for line in lines)
    assert any(line.startswith("path: ") for line in lines)
    head = next(line for line in lines if line.startswith("run "))
    assert "[mrad/s]" in head and "[mm/s]" in head  # milli-units, as the report's tables
    row = next(line for line in lines if line.startswith("pid_tv ")).split()[1:]
    assert len(row) == 5 and all(re.fullmatch(r"\d+\.\d{3}", cell) for cell in row), row


def test_only_table_2_is_the_papers_path() -> None:
    assert is_paper_path(PAPER_POINTS.copy())
    assert not is_paper_path(PAPER_POINTS[:-1].copy())
    assert not is_paper_path(PAPER_POINTS + 0.01)


def test_a_bench_counts_its_outputs_as_it_writes_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[int, int, bool]] = []
    out = tmp_path / "out"

    def writing(bar: object, done: int, total: int) -> None:
        calls.append((done, total, (out / "report.html").exists()))

    monkeypatch.setattr(workflows, "_writing", writing)
    args = ["--runs", "1", "--paths", "circle", "--disturbances", "nominal,offset",
            "--controllers", "pid_tv", "--jobs", "1", "--quiet"]  # fmt: skip
    assert main(["bench", "--out", str(out), *args]) == 0
    # results.csv, summary.md, a box plot per disturbance, report.html, bench.json; all staged
    assert calls == [(i, 6, False) for i in range(7)]


def test_the_bench_bar_turns_into_a_count_of_files_written() -> None:
    stream = io.StringIO()
    bar = tqdm(total=10_000, unit="robot-step", unit_scale=True, desc="bench", file=stream)
    bar.update(10_000)
    started, drawn = bar.start_t, len(stream.getvalue())
    for done in range(4):
        workflows._writing(bar, done, 3)
    assert (bar.desc, bar.n, bar.total, bar.unit) == ("writing", 3, 3, "file")
    assert bar.start_t == started  # the bar's clock times the whole bench
    bar.close()
    text = stream.getvalue()[drawn:]
    assert "writing" in text and "3/3" in text and "robot-step" not in text
