"""End to end: `nnpid reproduce` and `nnpid track`, and every bad input of the core issue."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nnpid.cli import main
from nnpid.config import Config
from nnpid.experiment import run_experiment
from nnpid.recording import read_recording

FILES = {
    "metrics.json", "trajectory.csv", "table3.csv", "table3.md", "report.html", "report.md",
    "fig03_desired_trajectory.png", "fig04_cost.png", "fig05_biases.png",
    "fig06_weights_layer3.png", "fig07a_weights_layer1.png", "fig07b_weights_layer2.png",
    "fig08_tracking.png", "fig09_errors.png", "fig10_velocities.png",
    "fig11_velocity_errors.png", "fig12_wheel_speeds.png",
}  # fmt: skip
COARSE = "laps = 2\n[timing]\ndt = 0.5\n"  # the paper's experiment sampled every 0.5 s
RUN_KEYS = {
    "max_position_error_m", "rms_position_error_m", "max_heading_error_rad",
    "max_linear_velocity_error_mps", "max_angular_velocity_error_radps",
    "max_wheel_speed_error_radps",
}  # fmt: skip
# The default nn_pid drove (not its teacher): metrics.json's median teacher share
# ‖u − u_m‖ / ‖u_m‖ is 0 when the teacher's command is applied. Measured: reproduce 0.97 (first
# lap) and 0.95 (last lap); track of the open path below 0.92 and 0.71; the supervisor clipped
# 0 % of the steps in each.
MIN_TEACHER_SHARE = 0.25
MAX_CLIPPED = 0.05


def assert_the_network_drove(nn: dict[str, float | None]) -> None:
    share, clipped = nn["teacher_share_median"], nn["clipped_fraction"]
    assert share is not None and share > MIN_TEACHER_SHARE, f"the teacher drove ({share})"
    assert clipped is not None and clipped < MAX_CLIPPED, f"the supervisor clipped {clipped}"


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("repro") / "paper"
    record = out.parent / "pid_tv.mcap"
    assert main(["reproduce", "--out", str(out), "--quiet", "--jobs", "2", "--record",
                 str(record)]) == 0  # fmt: skip
    return out


def test_reproduce_records_pid_tvs_run_not_the_baselines(reproduced: Path) -> None:
    """docs/recording.md: reproduce --record writes pid_tv's run (its list starts with the
    feedforward baseline), the true pose of every lap."""
    recording = read_recording(reproduced.parent / "pid_tv.mcap")
    with (reproduced / "run_pid_tv.csv").open() as f:
        rows = list(csv.DictReader(f))
    xy = np.array([[float(r["x_m"]), float(r["y_m"])] for r in rows])
    assert len(recording.pose) == len(xy) and np.abs(xy).max() > 1  # every lap of a 14.6 m path
    np.testing.assert_allclose(recording.pose[:, :2], xy, atol=1e-12)


def test_reproduce_writes_every_output(reproduced: Path) -> None:
    names = {p.name for p in reproduced.iterdir()}
    assert FILES <= names
    for run in ("pid_tv", "kanayama", "nn_pid", "nn_pid_paper"):
        assert f"run_{run}.csv" in names
    doc = json.loads((reproduced / "metrics.json").read_text())
    assert set(doc["trajectory"]) >= {"n_points", "duration_s", "length_m", "max_speed_mps"}
    assert doc["trajectory"]["max_speed_mps"] <= 0.3 + 1e-9
    required = {"pid_tv", "kanayama", "nn_pid", "nn_pid_first_lap", "nn_pid_paper"}
    assert required <= set(doc["runs"])
    for metrics in doc["runs"].values():
        assert set(metrics) == RUN_KEYS
    assert not list(reproduced.parent.glob(".*partial"))  # no staging folder left behind


def test_reproduce_meets_the_papers_bounds(reproduced: Path) -> None:
    """The paper's headline: δ <= 21.7 mm, |e_θ| <= 0.021 rad, δV <= 0.004, δΩ <= 0.0007, with
    the network driving (not its teacher)."""
    doc = json.loads((reproduced / "metrics.json").read_text())
    runs = doc["runs"]
    for name in ("nn_pid_first_lap", "nn_pid"):
        assert_the_network_drove(doc["nn"][name])
    assert runs["nn_pid_first_lap"]["max_position_error_m"] <= 0.0217
    for name in ("nn_pid", "pid_tv"):
        assert runs[name]["max_position_error_m"] <= 0.002
        assert runs[name]["max_linear_velocity_error_mps"] <= 0.004
    assert runs["nn_pid"]["max_heading_error_rad"] <= 0.007
    assert runs["nn_pid"]["max_angular_velocity_error_radps"] <= 0.0007


def test_the_written_config_reproduces_the_run_byte_identically(tmp_path: Path) -> None:
    """--config DIR/config.toml (the effective configuration) gives the same outputs, byte for
    byte, also in one process (the first run's in two); only the provenance block (date,
    command line) differs. (The paper's experiment sampled every 0.5 s: the same code, cheaper.)"""
    (tmp_path / "coarse.toml").write_text(COARSE)
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["reproduce", "--out", str(first), "--quiet", "--jobs", "2", "--config",
                 str(tmp_path / "coarse.toml")]) == 0  # fmt: skip
    config = first / "config.toml"
    assert main(["reproduce", "--out", str(again), "--quiet", "--jobs", "1", "--config",
                 str(config)]) == 0  # fmt: skip
    names = sorted(p.name for p in first.iterdir() if not p.name.startswith("."))
    assert sorted(p.name for p in again.iterdir() if not p.name.startswith(".")) == names
    for name in names:
        if name in ("metrics.json", "report.html", "report.md"):
            continue
        assert (again / name).read_bytes() == (first / name).read_bytes(), name
    docs = [json.loads((d / "metrics.json").read_text()) for d in (first, again)]
    assert docs[0].pop("provenance")["command"] == (
        f"nnpid reproduce --out {first} --quiet --jobs 2 --config {tmp_path / 'coarse.toml'}"
    )
    assert docs[1].pop("provenance")["command"].endswith(f"--config {config}")
    assert docs[0] == docs[1]
    for name in ("report.md", "report.html"):
        texts = [(d / name).read_text().split("Provenance")[0] for d in (first, again)]
        assert texts[0] == texts[1], name


def test_another_seed_changes_the_network_only() -> None:
    """--seed reaches Config.seed; the seed sets the network's initial weights, nothing else."""
    runs = [
        run_experiment(Config(seed=seed), ("pid_tv", "nn_pid"), discriminating=False).evaluations
        for seed in (0, 1)
    ]
    assert runs[0]["pid_tv"].metrics == runs[1]["pid_tv"].metrics
    assert runs[0]["nn_pid_first_lap"].metrics != runs[1]["nn_pid_first_lap"].metrics


def test_track_open_path_with_nn_reports_both_laps(tmp_path: Path) -> None:
    csv = tmp_path / "s.csv"
    xs = np.linspace(0, 3, 7)
    csv.write_text("x,y\n" + "".join(f"{x},{0.4 * np.sin(2 * x)}\n" for x in xs))
    out = tmp_path / "out"
    assert main(["track", "--points", str(csv), "--controller", "nn_pid", "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    doc = json.loads((out / "metrics.json").read_text())
    runs = doc["runs"]
    assert {"nn_pid", "nn_pid_first_lap"} <= set(runs)
    assert runs["nn_pid"]["max_position_error_m"] < 0.01
    for name in ("nn_pid_first_lap", "nn_pid"):
        assert_the_network_drove(doc["nn"][name])


def test_overwrite_never_replaces_a_user_folder(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    for extra in ([], ["--overwrite"]):
        assert main(["reproduce", "--out", str(out), "--quiet", *extra]) == 2
        assert "not written by nnpid" in capsys.readouterr().err
        assert [p.name for p in out.iterdir()] == ["mine.txt"]
        assert (out / "mine.txt").read_text() == "keep me"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


GOOD_CSV = "x,y\n0,0\n1,1\n2,0\n3,1\n"
BAD_INPUTS = [
    ("too_few", "x,y\n0,0\n1,1\n2,0\n", [], "needs 4"),
    ("duplicate", "x,y\n0,0\n1,1\n1,1\n2,0\n3,1\n", [], "same point"),
    ("nan", "x,y\n0,0\n1,nan\n2,0\n3,1\n", [], "not finite"),
    ("inf", "x,y\n0,0\n1,inf\n2,0\n3,1\n", [], "not finite"),
    ("text", "x,y\n0,0\n1,one\n2,0\n3,1\n", [], "not a number"),
    ("no_y", "x,z\n0,0\n1,1\n2,0\n3,1\n", [], "missing column"),
    ("empty", "", [], "empty"),
    ("bad_r", GOOD_CSV, ["[robot]", "wheel_radius = 0"], "[robot] wheel_radius: got 0"),
    ("neg_l", GOOD_CSV, ["[robot]", "track_width = -0.3"], "[robot] track_width: got -0.3"),
    ("zero_dt", GOOD_CSV, ["[timing]", "dt = 0"], "[timing] dt: got 0"),
    ("neg_v", GOOD_CSV, ["[timing]", "v_max = -0.3"], "[timing] v_max: got -0.3"),
    ("unknown_key", GOOD_CSV, ["colour = 'red'"], "colour: unknown key; expected one of budget"),
    ("neg_seed", GOOD_CSV, ["seed = -1"], "c.toml: seed: got -1; expected an integer >= 0"),
    ("nan_laps", GOOD_CSV, ["laps = nan"], "c.toml: laps: got nan; expected an integer"),
    (
        "nan_dt",
        GOOD_CSV,
        ["[timing]", "dt = nan"],
        "c.toml: [timing] dt: got nan; expected a finite",
    ),
    (
        "inf_horizon",
        GOOD_CSV,
        ["[mpc]", "horizon = inf"],
        "c.toml: [mpc] horizon: got inf; expected an int",
    ),
    (
        "nan_degree",
        GOOD_CSV,
        ["[path]", "degree = nan"],
        "c.toml: [path] degree: got nan; expected an int",
    ),
    (
        "nan_scale",
        GOOD_CSV,
        ["[nn_pid]", "input_scale = [nan, 1, 1]"],
        "[nn_pid] input_scale[0]: got nan",
    ),
    ("no_hidden", GOOD_CSV, ["[nn_pid]", "hidden = []"], "c.toml: [nn_pid] hidden: got 0 entries"),
    (
        "hidden_vs_activations",
        GOOD_CSV,
        ["[nn_pid]", "hidden = [4]"],
        "c.toml: [nn_pid] activations: got 3 names",
    ),
    (
        "config_duplicate",
        GOOD_CSV,
        ["[path]", "points = [[0, 0], [1, 0], [1, 0], [2, 1], [3, 1]]"],
        "c.toml: path.points: points 2 and 3 are the same point",
    ),
]


@pytest.mark.parametrize(("label", "csv", "toml", "match"), BAD_INPUTS)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    tmp_path: Path, capsys, label: str, csv: str, toml: list[str], match: str
) -> None:
    points = tmp_path / "p.csv"
    points.write_text(csv)
    args = [
        "track",
        "--points",
        str(points),
        "--controller",
        "pid_tv",
        "--out",
        str(tmp_path / "o"),
    ]
    if toml:
        (tmp_path / "c.toml").write_text("\n".join(toml) + "\n")
        args += ["--config", str(tmp_path / "c.toml")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and match in err, err
    assert not (tmp_path / "o").exists()


def test_missing_file_unknown_controller_and_bad_arguments(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "o")
    assert main(["track", "--points", str(tmp_path / "none.csv"), "--controller", "pid_tv",
                 "--out", out]) == 2  # fmt: skip
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "p.csv").write_text(GOOD_CSV)
    assert main(["track", "--points", str(tmp_path / "p.csv"), "--controller", "lqr",
                 "--out", out]) == 2  # fmt: skip
    assert "unknown lqr" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["track", "--points", str(tmp_path / "p.csv"), "--controller", "pid_tv",
              "--out", out, "--seed", "-1"])  # fmt: skip
    assert info.value.code == 2
    assert (
        capsys.readouterr().err
        == "error: argument --seed: must be >= 0, got -1 (see 'nnpid --help')\n"
    )
    with pytest.raises(SystemExit) as info:
        main(["reproduce", "--out", out, "--jobs", "0"])
    assert info.value.code == 2
    assert (
        capsys.readouterr().err
        == "error: argument --jobs: must be >= 1, got 0 (see 'nnpid --help')\n"
    )
    with pytest.raises(SystemExit) as info:
        main(["reproduce"])
    assert info.value.code == 2
    assert capsys.readouterr().err.startswith("error: ")
    assert not (tmp_path / "o").exists()


def test_console_script_has_no_traceback_on_bad_input(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "nnpid.cli", "track", "--points", str(tmp_path / "x.csv"),
         "--controller", "nn_pid", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error:") and "Traceback" not in proc.stderr


def test_reports_have_the_feedforward_baseline_and_the_discriminating_scenario(
    reproduced: Path,
) -> None:
    doc = json.loads((reproduced / "metrics.json").read_text())
    assert {"feedforward", "feedforward_paper"} <= set(doc["runs"])
    assert "feedforward" in doc["discriminating"]["runs"]
    paper = doc["spreads"]["ideal"]["nn_pid_paper"]["max_position_error_m"]
    assert paper["min"] <= paper["median"] <= paper["max"]
    report = (reproduced / "report.md").read_text()
    assert "| feedforward |" in report and "## Discriminating scenario" in report
    # from 0.1 m, 0.2 rad off the path with disturbances, feedforward alone loses the path
    hard = doc["discriminating"]["runs"]
    assert hard["feedforward"]["max_position_error_m"] > 10 * hard["pid_tv"]["max_position_error_m"]


def test_run_to_csv_is_the_file_reproduce_writes(reproduced: Path, tmp_path: Path) -> None:
    """Run.to_csv of the library's pid_tv run writes `nnpid reproduce`'s run_pid_tv.csv, byte
    for byte (the same run: each controller's is independent of the others')."""
    run = run_experiment(Config(), ("pid_tv",), discriminating=False).runs["pid_tv"]
    written = run.to_csv(tmp_path / "again.csv")
    assert written == tmp_path / "again.csv"
    assert written.read_bytes() == (reproduced / "run_pid_tv.csv").read_bytes()
