"""The reporting layer on small hand-built runs with known errors (no simulation)."""

from __future__ import annotations

import csv
import io
import re
import struct
from dataclasses import replace
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.image import imread
from PIL import Image

from nnpid import paper
from nnpid.controllers.mlp import parameter_names
from nnpid.errors import global_error, to_robot_frame, wrap_angle
from nnpid.experiment import Evaluation, Reproduction, evaluate, nn_stats, teacher_share
from nnpid.report import comparison, document, figures, html, tables
from nnpid.report.outputs import file_tasks
from nnpid.report.plotting import new_figure, png_bytes
from nnpid.robot import Robot
from nnpid.sim import Run
from nnpid.trajectory.reference import Reference, from_samples

SIZES = (3, 4, 4, 2)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ODD_NAME = "pid<tv>&co"
# Known errors: lap 0 of the NN runs has δ = 10 mm, lap 1 (the reported one) δ = 5 mm.
LAP_ERRORS = (np.array([0.006, 0.008, 0.02]), np.array([0.003, -0.004, -0.01]))


def _figure_eight(n: int = 161, dt: float = 0.1) -> Reference:
    """Gerono's lemniscate, closed: its curvature changes sign, so Table 3 has interior points."""
    u = np.linspace(0.0, 2 * np.pi, n)
    xy = np.column_stack([2 * np.sin(u), 2 * np.sin(u) * np.cos(u)])
    d1 = np.column_stack([2 * np.cos(u), 2 * np.cos(2 * u)])
    d2 = np.column_stack([-2 * np.sin(u), -4 * np.sin(2 * u)])
    theta = np.unwrap(np.arctan2(d1[:, 1], d1[:, 0]))
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.hypot(d1[:, 0], d1[:, 1]) ** 3
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    return from_samples(xy, theta, kappa, s, dt, closed=True)


def _run(ref: Reference, name: str, nn: bool, seed: int = 0) -> Run:
    """A run whose global error is LAP_ERRORS[lap], with NN telemetry if `nn`."""
    rng = np.random.default_rng(seed)
    k = ref.n_samples
    pose = ref.pose - np.stack([LAP_ERRORS[lap] for lap in ref.lap])
    v, omega = ref.v + 1e-3 * np.sin(ref.t), ref.omega - 2e-4 * np.cos(ref.t)
    extra: dict[str, np.ndarray] = {}
    if nn:
        cost = np.abs(rng.normal(size=k)) * 1e-3
        cost[::7] = 0.0  # Figure 4's log axis must cope with E = 0
        extra = {
            "cost": cost,
            "u_m": rng.normal(size=(k, 2)),
            "u_n": rng.normal(size=(k, 2)),
            "u": rng.normal(size=(k, 2)),
            "clipped": rng.random(k) < 0.25,
            "params": np.cumsum(rng.normal(size=(k, len(parameter_names(SIZES)))), axis=0),
        }
    e = global_error(ref.pose, pose)
    robot = Robot()
    return Run(
        name=name,
        t=ref.t,
        lap=ref.lap,
        pose=pose,
        pose_d=ref.pose,
        e=e,
        e_r=to_robot_frame(e, pose[:, 2]),
        v=v,
        omega=omega,
        v_d=ref.v,
        omega_d=ref.omega,
        wheel=robot.wheel_speeds(v, omega),
        wheel_d=robot.wheel_speeds(ref.v, ref.omega),
        kappa=ref.kappa,
        extra=extra,
    )


def _reproduction() -> Reproduction:
    lap = _figure_eight()
    two = lap.laps(2)
    changes = lap.direction_changes()
    runs = {
        "pid_tv": _run(two, "pid_tv", nn=False),
        "nn_pid": _run(two, "nn_pid", nn=True, seed=1),
        "nn_pid_paper": _run(two, "nn_pid_paper", nn=True, seed=2),
    }
    evaluations = {
        "pid_tv": evaluate("pid_tv", runs["pid_tv"], changes),
        ODD_NAME: evaluate(ODD_NAME, runs["pid_tv"].select(two.lap == 0), changes),
    }
    for name in ("nn_pid", "nn_pid_paper"):
        run = runs[name]
        for label, part in ((f"{name}_first_lap", run.select(run.lap == 0)),
                            (name, run.select(run.lap == 1))):  # fmt: skip
            evaluations[label] = evaluate(label, part, changes, nn_stats(part, run, 1e-4, True))
    points = np.vstack([lap.pose[5:-1:20, :2], lap.pose[5:6, :2]])  # last point repeats the first
    return Reproduction(points, lap, runs, evaluations, parameter_names(SIZES))


@pytest.fixture(scope="module")
def repro() -> Reproduction:
    return _reproduction()


@pytest.fixture(scope="module")
def figure_dirs(repro: Reproduction, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The figures written twice, into two folders."""
    dirs = [tmp_path_factory.mktemp(f"figures{i}") for i in range(2)]
    for d in dirs:
        figures.write_figures(repro, d)
    return dirs


def _read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with path.open(newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert data[12:16] == b"IHDR", path
    width, height = struct.unpack(">II", data[16:24])
    return width, height


# --- Table 3 and metrics -------------------------------------------------------------------------


def test_table3_beside_the_papers_puts_the_known_error_beside_the_papers(
    repro: Reproduction,
) -> None:
    text = comparison.table3_beside_paper(repro)
    assert "21.705" in text  # the paper's largest δ, point 3
    rows = [line for line in text.splitlines() if re.match(r"\| \d+ \|", line)]
    ours = repro.evaluations["nn_pid_paper"].table3
    assert len(rows) == max(len(ours), len(paper.TABLE3))
    # every Table 3 point of the reported (second) lap has δ = 5 mm, none the first lap's 10 mm
    for i, row in enumerate(rows[: len(ours)]):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[-3:] == ["3.000", "-4.000", "5.000"], i
    assert "10.000" not in text
    assert "(sic)" in text  # the paper's point 4: δ = 13.963 but √(1.330² + 4.247²) = 4.450
    assert "Point counts may differ" in text


def test_table3_markdown_is_ours_alone(repro: Reproduction) -> None:
    text = tables.table3_markdown(repro)
    rows = [line for line in text.splitlines() if re.match(r"\| \d+ \|", line)]
    assert len(rows) == len(repro.evaluations["nn_pid_paper"].table3)
    assert all(row.rstrip().endswith("| 3.000 | -4.000 | 5.000 |") for row in rows)
    assert "paper e_x" not in text and "21.7" not in text


def test_table3_rows_and_csv(repro: Reproduction, tmp_path: Path) -> None:
    ev = repro.evaluations["nn_pid"]
    rows = tables.table3_rows(ev)
    assert [r["point"] for r in rows] == list(range(1, len(ev.table3) + 1))
    assert rows[0]["sample"] == 0 and rows[-1]["sample"] == len(ev.run.t) - 1
    header, body = _read_csv(tables.write_table3_csv(repro, tmp_path / "t3.csv"))
    assert header == list(tables.TABLE3_COLUMNS)
    blocks = [r[0] for r in body]
    expected = ["nn_pid", "nn_pid_paper", "pid_tv"]
    assert sorted(set(blocks), key=blocks.index) == expected
    mine = [r for r in body if r[0] == "nn_pid"]
    assert [[float(c) for c in r[3:]] for r in mine] == ev.table3[:, 1:].tolist()
    assert [int(r[2]) for r in mine] == ev.table3[:, 0].astype(int).tolist()


def test_metrics_markdown_has_every_evaluation_in_fixed_point(repro: Reproduction) -> None:
    text = tables.metrics_markdown(repro.evaluations)
    lines = {line.split("|")[1].strip(): line for line in text.splitlines()[2:]}
    assert set(lines) == set(repro.evaluations)  # no paper row: the report is generic
    assert "| 5.000 | 5.000 |" in lines["nn_pid"]  # max and RMS δ in mm
    assert "| 10.000 | 10.000 |" in lines["nn_pid_first_lap"]
    # |e_θ| = 10 mrad; |V − V_d| <= 1 mm/s and |Ω − Ω_d| <= 0.2 mrad/s: fixed point, no e-notation
    assert "| 10.000 | 1.000 | 0.200 |" in lines["nn_pid"]
    assert not re.search(r"\de-\d", text) and "-0.000" not in text
    clipped = 100 * np.mean(repro.evaluations["nn_pid"].run.extra["clipped"])
    assert lines["nn_pid"].rstrip().endswith(f"| {clipped:.1f} |")
    assert lines["pid_tv"].rstrip().endswith("| — | — | — |")


@pytest.mark.parametrize(
    ("value", "decimals", "text"),
    [(-1e-5, 3, "0.000"), (-0.0004, 3, "0.000"), (-0.0006, 3, "-0.001"), (12.3456, 1, "12.3"),
     (float("nan"), 3, "—"), (None, 3, "—"), (float("inf"), 3, "∞"), (0.0, 2, "0.00")],
)  # fmt: skip
def test_fixed_never_prints_a_negative_zero(value: float | None, decimals: int, text: str) -> None:
    assert tables.fixed(value, decimals) == text


def test_headline_compares_with_the_papers_published_numbers(repro: Reproduction) -> None:
    text = comparison.headline(repro)
    assert "| max position error δ (mm) | 21.700 | 5.000 |" in text
    assert f"| reference points (one lap) | {paper.N_POINTS} | 161 |" in text


# --- CSV exports ---------------------------------------------------------------------------------


def test_timeseries_csv_round_trips_exactly(repro: Reproduction, tmp_path: Path) -> None:
    run = repro.runs["nn_pid"]
    header, body = _read_csv(tables.write_timeseries_csv(run, tmp_path / "run.csv"))
    assert header[:5] == ["t_s", "lap", "x_m", "y_m", "theta_rad"] and header[-1] == "clipped"
    assert len(body) == len(run.t)
    cols = {name: [row[i] for row in body] for i, name in enumerate(header)}
    expected = {
        "lap": run.lap,
        "theta_unwrapped_rad": run.pose[:, 2],
        "e_y_m": run.e[:, 1],
        "e_thetar_rad": run.e_r[:, 2],
        "omega_radps": run.omega,
        "wheel_right_d_radps": run.wheel_d[:, 1],
        "cost": run.extra["cost"],
        "u_n_omega_radps": run.extra["u_n"][:, 1],
        "clipped": run.extra["clipped"],
    }
    # times without float noise (k Δt to 1 ns), angles wrapped to [-π, π)
    t = np.array([float(c) for c in cols["t_s"]])
    np.testing.assert_allclose(t, run.t, rtol=0, atol=1e-9)
    assert all(len(c) <= 12 for c in cols["t_s"])  # "58.3", never "58.300000000000004"
    for name, angle in (("theta_rad", run.pose[:, 2]), ("theta_d_rad", run.pose_d[:, 2])):
        read = np.array([float(c) for c in cols[name]])
        assert ((-np.pi <= read) & (read < np.pi)).all(), name
        np.testing.assert_allclose(np.cos(read), np.cos(angle), atol=1e-12)
        np.testing.assert_allclose(np.sin(read), np.sin(angle), atol=1e-12)
    for name, values in expected.items():
        read = np.array([float(c) for c in cols[name]])
        np.testing.assert_array_equal(read, np.asarray(values, dtype=float), err_msg=name)
    assert set(cols["lap"]) == {"0", "1"} and set(cols["clipped"]) <= {"0", "1"}
    again = tables.write_timeseries_csv(run, tmp_path / "again.csv")
    assert again.read_bytes() == (tmp_path / "run.csv").read_bytes()


def test_timeseries_csv_without_telemetry_and_batches(repro: Reproduction, tmp_path: Path) -> None:
    header, _ = _read_csv(tables.write_timeseries_csv(repro.runs["pid_tv"], tmp_path / "p.csv"))
    assert header[-1] == "wheel_right_d_radps" and "cost" not in header
    run = repro.runs["pid_tv"]
    per_robot = ("pose", "e", "e_r", "v", "omega", "wheel")
    batch = replace(run, **{f: np.stack([getattr(run, f)] * 2) for f in per_robot}, extra={})
    with pytest.raises(ValueError, match="batch"):
        tables.write_timeseries_csv(batch, tmp_path / "batch.csv")


@settings(max_examples=30, deadline=None)
@given(
    floats=st.lists(st.floats(-1e3, 1e3, allow_subnormal=False) | st.just(float("nan")),
                    max_size=20),
    data=st.data(),
)  # fmt: skip
def test_columns_csv_is_the_rows_csv(floats: list[float], data: st.DataObject) -> None:
    """The column-at-a-time writer gives the bytes of csv.writer over format_cell of each row
    (the oracle), for float, int, bool and float32 columns, and falls back for text."""
    n = len(floats)
    ints = data.draw(st.lists(st.integers(-(2**40), 2**40), min_size=n, max_size=n))
    flags = data.draw(st.lists(st.booleans(), min_size=n, max_size=n))
    columns = [("x_m", np.array(floats)), ("lap", np.array(ints, dtype=np.int64)),
               ("clipped", np.array(flags, dtype=bool)),
               ("f32", np.array(floats, dtype=np.float32)),
               ("name", np.array(["a,b"] * n))]  # fmt: skip
    with TemporaryDirectory() as tmp:
        fast = tables._write_columns(Path(tmp) / "fast.csv", columns).read_bytes()
        rows = zip(*(values.tolist() for _, values in columns), strict=True)
        oracle = tables._write_csv(Path(tmp) / "rows.csv", [n for n, _ in columns], rows)
        assert fast == oracle.read_bytes()
        numeric = columns[:4]
        fast = tables._write_columns(Path(tmp) / "fast.csv", numeric).read_bytes()
        rows = zip(*(values.tolist() for _, values in numeric), strict=True)
        oracle = tables._write_csv(Path(tmp) / "rows.csv", [n for n, _ in numeric], rows)
        assert fast == oracle.read_bytes()


def test_trajectory_csv_round_trips_exactly(repro: Reproduction, tmp_path: Path) -> None:
    ref = repro.reference
    header, body = _read_csv(tables.write_trajectory_csv(ref, tmp_path / "trajectory.csv"))
    assert header == [
        "t_s", "x_d_m", "y_d_m", "theta_d_rad", "v_d_mps", "omega_d_radps", "kappa_per_m"
    ]  # fmt: skip
    read = np.array(body, dtype=float)
    expected = np.column_stack([ref.pose[:, :2], ref.v, ref.omega, ref.kappa])
    np.testing.assert_array_equal(read[:, [1, 2, 4, 5, 6]], expected)
    np.testing.assert_allclose(read[:, 0], ref.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(read[:, 3], wrap_angle(ref.pose[:, 2]), rtol=0, atol=0)


# --- figures -------------------------------------------------------------------------------------


def test_write_figures_writes_eleven_valid_pngs(figure_dirs: list[Path]) -> None:
    names = sorted(p.name for p in figure_dirs[0].iterdir())
    assert names == sorted(f"{stem}.png" for stem in figures.FIGURES)
    assert len(names) == 11
    for name in names:
        width, height = _png_size(figure_dirs[0] / name)
        assert 400 <= width <= 2000 and 250 <= height <= 2000, (name, width, height)
        assert imread(figure_dirs[0] / name).shape[:2] == (height, width)


def test_write_figures_is_byte_identical(figure_dirs: list[Path]) -> None:
    for path in figure_dirs[0].iterdir():
        assert path.read_bytes() == (figure_dirs[1] / path.name).read_bytes(), path.name


class _Draws(Artist):
    """An artist that counts how often its figure is drawn."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def draw(self, renderer: object) -> None:
        self.count += 1


def test_png_bytes_lays_out_and_draws_a_figure_once() -> None:
    """png_bytes draws once; savefig with the placeholder of set_layout_engine("none") drew
    twice (a disabled draw first), which is what png_bytes used to leave behind."""
    fig = new_figure((3.0, 2.0))
    fig.subplots().plot([0.0, 1.0], [0.0, 1.0])
    counter = fig.add_artist(_Draws())
    assert png_bytes(fig).startswith(b"\x89PNG")
    assert counter.count == 1 and fig.get_layout_engine() is None
    fig.set_layout_engine("constrained")
    fig.set_layout_engine("none")
    fig.savefig(io.BytesIO(), format="png")
    assert counter.count == 3  # the check can fail: that way draws twice


def test_png_bytes_holds_the_drawn_pixels_at_the_figure_size() -> None:
    """The PNG decodes to the canvas as drawn, at size x dpi pixels: RGB for an opaque figure
    (its alpha dropped, nothing else), RGBA for one with transparent pixels."""
    for facecolor, mode in (("white", "RGB"), ("none", "RGBA")):
        fig = new_figure((3.0, 2.0), dpi=50)
        fig.set_facecolor(facecolor)
        fig.subplots().plot([0.0, 1.0], [0.0, 1.0], color="tab:red")
        image = Image.open(io.BytesIO(png_bytes(fig)))
        drawn = np.asarray(fig.canvas.buffer_rgba())
        assert image.mode == mode and image.size == (150, 100)
        np.testing.assert_array_equal(np.asarray(image), drawn[..., : len(mode)])


def test_every_figure_is_drawn_costliest_first_once() -> None:
    """file_tasks draws the figures in COSTLIEST_FIRST's order: a figure missing there would
    never be written."""
    assert sorted(figures.COSTLIEST_FIRST) == sorted(figures.FIGURES)
    tasks = file_tasks(_reproduction(), Path("out"))
    stems = [task.args[0] for task in tasks if task.args[0] in figures.FIGURES]
    assert stems == list(figures.COSTLIEST_FIRST)


def test_fig03_labels_a_repeated_closing_point_once(repro: Reproduction) -> None:
    fig = figures.fig03(repro)
    labels = [t.get_text() for t in fig.axes[0].texts]
    n = len(repro.points)
    assert f"A1/A{n}" in labels and f"A{n}" not in labels and "A1" not in labels
    assert sum(label.startswith("A") for label in labels) == n - 1
    n_table3 = len(repro.reference.direction_changes()) + 2
    assert f"1/{n_table3}" in labels  # start and end of the closed lap coincide


def test_figures_degrade_gracefully_without_runs(repro: Reproduction, tmp_path: Path) -> None:
    bare = replace(repro, runs={}, evaluations={})
    written = figures.write_figures(bare, tmp_path)
    assert list(written) == list(figures.FIGURES)
    assert all(_png_size(p)[0] > 0 for p in written.values())
    only_pid = replace(repro, runs={}, evaluations={"pid_tv": repro.evaluations["pid_tv"]})
    fig = figures.fig09(only_pid)
    assert isinstance(fig, Figure) and "pid_tv" in fig.get_suptitle()


# --- report --------------------------------------------------------------------------------------

NOTES = """## Where and why we differ

- **Sample count.** ours differs
  on purpose.
- The `x<y` check.

| a | b |
| --- | ---: |
| 1 \\| 2 | 3 |
"""
PAPER_TEXTS = ("21.7", "21.700", "892", "Table 2", "A1–A14", "within paper", "paper's")


def _report(
    repro: Reproduction, figure_dir: Path, paper_section: bool
) -> tuple[Path, Path, str, str]:
    figs = {p.stem: p for p in sorted(figure_dir.glob("*.png"))}
    md_path, html_path = document.write_report(repro, figs, figure_dir, NOTES, paper_section)
    return md_path, html_path, md_path.read_text("utf-8"), html_path.read_text("utf-8")


def test_report_is_self_contained_and_escaped(repro: Reproduction, figure_dirs: list[Path]) -> None:
    md_path, html_path, md, text = _report(repro, figure_dirs[0], True)
    uris = re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    assert len(uris) == 11
    stripped = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)
    assert "http" not in stripped.lower() and "src=" not in stripped.replace('src=""', "")
    assert "<link" not in stripped and '<meta name="viewport"' in text
    assert "pid&lt;tv&gt;&amp;co" in text and ODD_NAME not in text
    assert "<code>x&lt;y</code>" in text
    assert "<td>1 | 2</td>" in text and "<h2>Where and why we differ</h2>" in text
    assert "<strong>Sample count.</strong> ours differs\non purpose." in text
    assert text.count('<div class="table-wrap"><table class="sortable">') == md.count("| :---")
    assert all(f"]({stem}.png)" in md for stem in figures.FIGURES)
    assert "21.705" in md and "| max position error δ (mm) | 21.700 |" in md
    first = (md_path.read_bytes(), html_path.read_bytes())
    _report(repro, figure_dirs[0], True)
    assert (md_path.read_bytes(), html_path.read_bytes()) == first


def test_a_report_without_the_paper_names_none_of_it(
    repro: Reproduction, figure_dirs: list[Path], tmp_path: Path
) -> None:
    """A report of your own path: captions and texts from the run, nothing of the paper's."""
    for png in figure_dirs[0].glob("*.png"):
        (tmp_path / png.name).write_bytes(png.read_bytes())
    _, _, md, _ = _report(repro, tmp_path, False)
    body = md.replace(NOTES.strip(), "")
    found = [t for t in PAPER_TEXTS if re.search(rf"(?<![\w.]){re.escape(t)}(?![\w])", body)]
    assert found == []
    n = len(repro.points)
    assert f"through the {n} way-points A1–A{n}" in body
    assert f"{repro.reference.n_samples} samples at Δt = 0.1 s" in body
    with_paper = _report(repro, tmp_path, True)[2]
    assert "## The paper's experiment: nnpid beside the paper" in with_paper


def test_markdown_to_html_embeds_known_media_only() -> None:
    text = "\n".join(
        [
            "# Title <1>",
            "",
            "first *line* with `a|b` and ` an odd backtick",
            "",
            "![missing](elsewhere.png) ![a gif](run.gif) ![a film](run.mp4)",
            "",
            "| h1 | h2 |",
            "| :--- | ---: |",
            "| x | **y** |",
        ]
    )
    media = {"run.gif": "data:image/gif;base64,R0lG", "run.mp4": "data:video/mp4;base64,AAAA"}
    out = html.markdown_to_html(text, media)
    assert "<h1>Title &lt;1&gt;</h1>" in out
    assert "<em>line</em> with <code>a|b</code> and ` an odd" in out
    assert "<em>[missing]</em>" in out and "elsewhere.png" not in out
    assert '<img src="data:image/gif;base64,R0lG" alt="a gif">' in out
    assert '<video src="data:video/mp4;base64,AAAA" title="a film" controls loop muted>' in out
    assert '<th style="text-align:right">h2</th>' in out
    assert '<td style="text-align:right"><strong>y</strong></td>' in out


def test_figures_tell_desired_from_actual_and_runs_apart(repro: Reproduction) -> None:
    """Issue 10: Figs 10/12 desired (wide pale band) vs actual (thin line); Fig. 8 one colour
    per controller; Fig. 11 without an offset text above the axes; the zoom in mm from x₀."""
    for fig in (figures.fig10(repro), figures.fig12(repro)):
        lines = {line.get_label(): line for line in fig.axes[0].lines}
        desired = [lines[k] for k in lines if k in ("desired", "$V_d$")]
        actual = [lines[k] for k in lines if k in ("actual", "$V$")]
        assert desired[0].get_linewidth() >= 4 * actual[0].get_linewidth()
        assert desired[0].get_alpha() < 1 and actual[0].get_zorder() > desired[0].get_zorder()
    assert len(figures.fig12(repro).axes) == 3  # with realised − desired below
    fig8 = figures.fig08(repro)
    colours = [line.get_color() for line in fig8.axes[0].lines[1:]]
    assert len(set(colours)) == len(colours) >= 3
    assert fig8.axes[1].get_xlabel() == "x − x₀ (mm)"
    fig11 = figures.fig11(repro)
    fig11.canvas.draw()
    assert all(ax.yaxis.get_offset_text().get_text() == "" for ax in fig11.axes)


def test_parameter_figures_start_from_the_initial_weights(repro: Reproduction) -> None:
    """Issue 10: Figures 5-7 draw the weights before the first update at t = −Δt, so the first
    update's jump shows (it was never drawn)."""
    run = repro.runs["nn_pid"]
    initial = run.extra["params"][0] - 5.0
    fig = figures.fig05(replace(repro, initial_parameters={"nn_pid": initial}))
    names = repro.parameter_names
    (lines,) = fig.axes[0].collections  # b1's, one line per bias, in the legend's order
    labels = [str(h.get_label()) for h in fig.axes[0].get_legend().legend_handles]
    assert len(lines.get_segments()) == len(labels) - 1 >= 2  # and the lap boundary
    for segment, label in zip(lines.get_segments(), labels, strict=False):
        col = names.index(label)
        assert segment[0, 0] == pytest.approx(run.t[0] - repro.reference.dt)
        assert segment[0, 1] == initial[col] and segment[1, 1] == run.extra["params"][0, col]
    # the view holds every line (matplotlib < 3.11 does not autoscale to a collection by itself)
    values = np.concatenate([segment[:, 1] for segment in lines.get_segments()])
    low, high = fig.axes[0].get_ylim()
    assert low <= values.min() and values.max() <= high


def test_figure_titles_carry_no_number_of_their_own(repro: Reproduction) -> None:
    """Issue 10: the images said "Figure 5 — …" (the paper's numbering) in reports that number
    them 1-11 in their captions; the number is the caption's alone."""
    for stem, maker in figures.FIGURES.items():
        text = maker(repro).get_suptitle()
        assert text and not re.match(r"Figure\s*\d", text), (stem, text)


def test_the_literal_feedforwards_gap_is_measured_on_the_references(repro: Reproduction) -> None:
    """The paper's Ω_d = V_d κ differs from the exact step's; the report printed feedforward's
    own Ω − Ω_d (0 by construction) as that gap."""
    evaluations = dict(repro.evaluations, feedforward_paper=repro.evaluations["pid_tv"])
    text = comparison.differences(replace(repro, evaluations=evaluations))
    literal = repro.reference.with_paper_feedforward()
    gap = float(np.abs(repro.reference.omega - literal.omega).max())
    assert gap > 1e-4
    assert f"Ω − Ω_d of up to {tables.fixed(gap * 1e3)} mrad/s" in text
    # [reference] feedforward = "paper": the configured reference is the literal one, no gap
    literal_repro = replace(repro, evaluations=evaluations, reference=literal)
    assert "tracks the path exactly needs" not in comparison.differences(literal_repro)


def test_parameter_captions_name_the_initial_weights_only_when_drawn(repro: Reproduction) -> None:
    run = repro.runs["nn_pid"]
    drawn = replace(repro, initial_parameters={"nn_pid": run.extra["params"][0]})
    for case, expected in ((repro, False), (drawn, True)):
        caption = document.captions(case, False)["fig05_biases"]
        assert ("from the initial weights" in caption) is expected


def _with_delta(ev: Evaluation, name: str, delta: float) -> Evaluation:
    return replace(ev, name=name, metrics=replace(ev.metrics, max_position_error_m=delta))


def test_findings_give_the_same_window_ratios_to_pid_tv(repro: Reproduction) -> None:
    """nn_pid's first lap over pid_tv's first lap, its last lap over pid_tv's last lap (2 decimals;
    the windows chosen so that every other pairing gives another number), with the measured
    teacher share and clipped fraction of the last lap."""
    ev = repro.evaluations
    evaluations = {
        "pid_tv_first_lap": _with_delta(ev["pid_tv"], "pid_tv_first_lap", 0.008),
        "pid_tv": _with_delta(ev["pid_tv"], "pid_tv", 0.002),
        "nn_pid_first_lap": ev["nn_pid_first_lap"],  # δ = 10 mm (LAP_ERRORS)
        "nn_pid": ev["nn_pid"],  # 5 mm
        "nn_pid_online_frozen": _with_delta(ev["nn_pid"], "nn_pid_online_frozen", 0.006),
    }
    text = document.findings(replace(repro, evaluations=evaluations))
    line = next(li for li in text.splitlines() if li.startswith("- **nn_pid.**"))
    assert "first lap from fresh weights: max δ = 10.000 mm; last lap: 5.000 mm" in line.lower()
    assert "one more lap gives 6.000 mm" in line
    assert "Same-window ratios to `pid_tv`: first lap 1.25, last lap 2.50." in line
    nn = ev["nn_pid"].nn
    assert nn is not None and nn.clipped_fraction is not None
    assert f"by a median {tables.fixed(nn.teacher_share_median)} of the teacher's norm" in line
    assert f"the supervisor clipping {tables.fixed(100 * nn.clipped_fraction, 1)} %" in line
    without = document.findings(replace(repro, evaluations={
        k: v for k, v in evaluations.items() if not k.startswith("pid_tv")}))  # fmt: skip
    assert "nn_pid" in without and "Same-window" not in without


def _telemetry_run(t: np.ndarray, **extra: np.ndarray) -> Run:
    """A run of zeros but its time and telemetry (nn_stats reads nothing else)."""
    k = len(t)
    z, z2, z3 = np.zeros(k), np.zeros((k, 2)), np.zeros((k, 3))
    return Run(name="nn", t=t, lap=np.zeros(k, dtype=int), pose=z3, pose_d=z3, e=z3, e_r=z3,
               v=z, omega=z, v_d=z, omega_d=z, wheel=z2, wheel_d=z2, kappa=z,
               extra=extra)  # fmt: skip


def test_teacher_share_and_prediction_error_on_a_constructed_run() -> None:
    """Hand-computed: ‖u − u_m‖ / ‖u_m‖ per step (NaN where u_m = 0, left out of the median),
    ‖u_n − u_m‖ of the prediction, the clipped share, the cost settling timed from the start of
    the whole run (t starts at 10 s)."""
    u_m = np.array([[3.0, 4.0], [0.0, 0.0], [1.0, 0.0], [0.0, 2.0], [0.6, 0.8]])  # ‖u_m‖ 5 0 1 2 1
    u = u_m + np.array([[0.0, 0.0], [0.3, 0.4], [0.5, 0.0], [0.0, 2.0], [0.0, 0.25]])
    u_n = u_m + np.array([[0.3, 0.4], [0.0, 0.0], [0.0, 0.0], [0.0, 0.1], [0.0, 0.2]])
    whole = _telemetry_run(
        10.0 + 0.5 * np.arange(5), u=u, u_m=u_m, u_n=u_n, cost=np.array([1, 1e-6, 2e-4, 1e-5, 0]),
        clipped=np.array([False, False, True, False, True]),
    )  # fmt: skip
    share = teacher_share(whole)
    np.testing.assert_allclose(share[[0, 2, 3, 4]], [0.0, 0.5, 1.0, 0.25], rtol=1e-12)
    assert np.isnan(share[1])  # u_m = 0: no share
    stats = nn_stats(whole, whole, 1e-4, supervised=True)
    assert stats.teacher_share_median == pytest.approx(0.375)  # median of 0, 0.25, 0.5, 1
    assert stats.teacher_share_max == pytest.approx(1.0)
    assert stats.prediction_error_median == pytest.approx(0.1)  # of 0.5, 0, 0, 0.1, 0.2
    assert stats.prediction_error_max == pytest.approx(0.5)
    assert stats.clipped_fraction == pytest.approx(0.4)
    assert stats.cost_settling_s == pytest.approx(1.5)  # E >= 1e-4 last at step 2 (t = 11 s)
    assert nn_stats(whole, whole, 1e-4, supervised=False).clipped_fraction is None
    tail = whole.select(whole.t >= 11.0)  # the slice's shares, the whole run's settling
    part = nn_stats(tail, whole, 1e-4, supervised=True)
    assert part.teacher_share_median == pytest.approx(0.5) and part.teacher_share_max == 1.0
    assert part.clipped_fraction == pytest.approx(2 / 3) and part.cost_settling_s == 1.5
