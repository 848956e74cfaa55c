"""`--plant`, `--scenario`, `--odometry`, `--animate` and the [plant]/[physics] config sections."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nnpid.cli import main
from nnpid.config import load_config
from nnpid.report.animation import frame_count
from nnpid.report.outputs import ANIMATION_STRIDE

LOOP = np.array([[0, 0], [1, 0], [1.5, 0.8], [1, 1.6], [0, 1.6], [-0.5, 0.8], [0, 0]])


@pytest.fixture
def loop(tmp_path: Path) -> Path:
    path = tmp_path / "loop.csv"
    path.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in LOOP))
    return path


def test_track_on_mujoco_reports_both_plants_and_animates(tmp_path: Path, loop: Path) -> None:
    out = tmp_path / "out"
    args = ["track", "--points", str(loop), "--controller", "pid_tv", "--plant", "mujoco",
            "--out", str(out), "--animate", "--quiet"]  # fmt: skip
    assert main(args) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["plant"] == "mujoco/nominal" and doc["baseline_plant"] == "kinematic/nominal"
    physics = doc["runs"]["pid_tv"]["max_position_error_m"]
    ideal = doc["baseline_runs"]["pid_tv"]["max_position_error_m"]
    assert ideal < 1e-4 < physics < 0.01  # the physics plant differs, and still tracks
    assert (
        "## On both plants: kinematic/nominal and mujoco/nominal" in (out / "report.md").read_text()
    )
    (animation,) = out.glob("animation_pid_tv.*")
    if animation.suffix == ".gif":
        k = 2 * doc["trajectory"]["n_points"]
        with Image.open(animation) as gif:
            assert gif.n_frames == frame_count(k, ANIMATION_STRIDE)


def test_a_disturbed_kinematic_scenario_is_selected_by_name(tmp_path: Path, loop: Path) -> None:
    out = tmp_path / "out"
    args = ["track", "--points", str(loop), "--controller", "pid_tv", "--scenario", "offset",
            "--out", str(out), "--quiet"]  # fmt: skip
    assert main(args) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["plant"] == "kinematic/offset"
    assert doc["runs"]["pid_tv_first_lap"]["max_position_error_m"] > 0.19  # starts 0.2 m off


@pytest.mark.parametrize(
    ("extra", "toml", "message"),
    [
        (["--plant", "mujoco", "--scenario", "ice"], "", "unknown 'ice' for the mujoco plant"),
        (["--scenario", "low_friction"], "", "unknown 'low_friction' for the kinematic plant"),
        (["--odometry"], "", "odometry: got true; expected kind = 'mujoco'"),
        (
            ["--plant", "mujoco"],
            "[physics]\nchassis_mass = -1.0\n",
            "[physics] chassis_mass: got -1.0",
        ),
        (["--plant", "mujoco"], "[physics]\nfriction = 0.0\n", "[physics] friction: got 0.0"),
        (
            [],
            '[plant]\nkind = "bullet"\n',
            "[plant] kind: got 'bullet'; expected 'kinematic' or 'mujoco'",
        ),
        (["--plant", "mujoco"], "[physics]\ntimestep = 0.0015\n", "physics.timestep: the control"),
    ],
)
def test_bad_plant_settings_exit_2_with_one_line(
    tmp_path: Path, loop: Path, capsys: pytest.CaptureFixture[str], extra: list[str], toml: str,
    message: str,
) -> None:  # fmt: skip
    config = tmp_path / "c.toml"
    config.write_text(toml)
    out = tmp_path / "out"
    args = ["track", "--points", str(loop), "--controller", "pid_tv", "--out", str(out),
            "--config", str(config), "--quiet", *extra]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists()


def test_physics_section_reaches_the_plant(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text('[plant]\nkind = "mujoco"\nscenario = "payload"\n[physics]\nfriction = 0.8\n')
    loaded = load_config(config)
    plant = loaded.make_plant()
    assert loaded.physics.friction == 0.8
    assert plant.params.friction == 0.8  # type: ignore[attr-defined]
    assert plant.params.payload_mass > 0  # type: ignore[attr-defined]


def test_bench_on_mujoco_uses_physics_scenarios(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    args = ["bench", "--plant", "mujoco", "--runs", "1", "--paths", "circle", "--disturbances",
            "nominal", "--controllers", "pid_tv", "--no-throughput", "--quiet",
            "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 3 and ",circle/nominal," in rows[1] and rows[1].endswith(",0,")


def test_an_unstable_physics_run_fails_with_one_line_and_writes_nothing(
    tmp_path: Path, loop: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "c.toml"
    config.write_text("[physics]\nservo_gain = 1000.0\nservo_force_limit = 1000.0\n"
                      "timestep = 0.01\ncontact_timeconst = 0.02\n")  # fmt: skip
    out = tmp_path / "out"
    args = ["track", "--points", str(loop), "--controller", "pid_tv", "--plant", "mujoco",
            "--config", str(config), "--out", str(out), "--quiet"]  # fmt: skip
    assert main(args) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: the run failed: MuJoCo plant, robot 0") and err.count("\n") == 1
    assert not out.exists() and not list(tmp_path.glob(".*partial"))
