"""TOML configuration: defaults are the paper's; unknown keys and bad values name the field."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from nnpid.config import Config, load_config
from nnpid.controllers.pure_pursuit import NAV2_LEFT_OUT, RENAMED


def test_defaults_are_the_papers() -> None:
    c = Config()
    assert (c.robot.wheel_radius, c.robot.track_width) == (0.0475, 0.3)
    assert (c.timing.dt, c.timing.v_max, c.timing.law) == (0.1, 0.3, "paper")
    assert c.nn_pid.network.sizes == (11, 16, 16, 2)
    assert c.nn_pid_paper.network.sizes == (3, 4, 4, 2)
    assert c.nn_pid_paper.inputs == "paper"
    assert c.path.degree == 3 and c.points().shape == (14, 2)


def test_toml_sets_nested_fields_and_the_teacher_follows_pid_tv(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(
        "seed = 7\nlaps = 3\n[robot]\nwheel_radius = 0.05\nmax_wheel_speed = 12\n"
        "[timing]\nlaw = 'profile'\na_max = 0.2\n[pid_tv]\nzeta = 0.7\nu_max = [0.2, 1.0]\n"
        "[nn_pid]\ninputs = 'robot_ff'\ntrust_region = false\n"
        "[nn_pid_paper]\nlearning_rate = 0.1\n"
        "[path]\npoints = [[0, 0], [1, 0], [2, 1], [3, 0]]\nparametrization = 'centripetal'\n"
    )
    c = load_config(path)
    assert (c.seed, c.laps, c.robot.wheel_radius, c.robot.max_wheel_speed) == (7, 3, 0.05, 12.0)
    assert c.timing.law == "profile" and c.timing.a_max == 0.2
    assert c.pid_tv.u_max == (0.2, 1.0)
    assert c.taught("nn_pid").teacher.zeta == 0.7 and c.taught("nn_pid_paper").teacher.zeta == 0.7
    assert c.nn_pid.trust_region is None and c.nn_pid.network.sizes == (5, 16, 16, 2)
    assert c.nn_pid_paper.learning_rate == 0.1 and c.nn_pid_paper.inputs == "paper"
    assert c.points().shape == (4, 2)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("speed = 1\n", r"speed: unknown key; did you mean 'seed'\?"),
        ("[robot]\nradius = 1\n", r"\[robot\] radius: unknown key; did you mean 'wheel_radius'"),
        ("[nn_pid]\nteacher = {}\n", r"\[nn_pid\] teacher: unknown key; every network's teacher"),
        ("[robot]\nwheel_radius = 0\n", r"\[robot\] wheel_radius: got 0; expected a number > 0$"),
        (
            "[robot]\ntrack_width = -0.3\n",
            r"\[robot\] track_width: got -0.3; expected a number > 0",
        ),
        ("[timing]\ndt = 0\n", r"\[timing\] dt: got 0; expected a number > 0"),
        ("[timing]\nv_max = -1\n", r"\[timing\] v_max: got -1; expected a number > 0"),
        ("[timing]\ndt = 'fast'\n", r"\[timing\] dt: got 'fast'; expected a number$"),
        (
            "[timing]\nlaw = 'magic'\n",
            r"\[timing\] law: got 'magic'; expected 'paper' or 'profile'",
        ),
        ("[pid_tv]\nu_max = [1]\n", r"\[pid_tv\] u_max: got \[1\]; expected 2 entries"),
        ("[pid_tv]\nu_max = [1, 2, 3]\n", r"\[pid_tv\] u_max: got 3 entries; expected 2"),
        (
            "[pid_tv]\nt_i = -1\n",
            r"\[pid_tv\] t_i: got -1; expected a number > 0 \(or false: off\)",
        ),
        ("laps = 1\n", r"laps: got 1; expected an integer >= 2"),
        ("laps = 2.5\n", r"laps: got 2.5; expected an integer"),
        ("robot = 3\n", r"robot: got 3; expected a table"),
        ("reference_config = {}\n", r"reference_config: unknown key; expected one of budget, "),
        (
            "[rpp]\nmax_lookahead_dist = 0.1\n",
            r"\[rpp\] max_lookahead_dist: got 0.1; expected >= min_lookahead_dist = 0.25",
        ),
        ("[path]\ntimes = [0, 1]\n", r"\[path\] times: got 2 times; expected one per point"),
        ("[robot\n", "Expected"),
    ],
)
def test_bad_config_names_file_and_field(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match) as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such file"):
        load_config(tmp_path / "none.toml")


def test_reference_feedforward_paper_is_eqs_13_to_15(tmp_path: Path) -> None:
    """[reference] feedforward = "paper": V_d = chord/Δt (eq. 13), Ω_d = V_d κ (eqs. 14-15)."""
    path = tmp_path / "c.toml"
    path.write_text('[reference]\nfeedforward = "paper"\n')
    config = load_config(path)
    paper = config.reference(config.curve())
    ours = Config().reference(Config().curve())
    np.testing.assert_array_equal(paper.pose, ours.pose)
    chord = np.hypot(*np.diff(ours.pose[:, :2], axis=0).T) / ours.dt
    np.testing.assert_allclose(paper.v[:-1], chord, rtol=1e-15)
    np.testing.assert_allclose(paper.omega, paper.v * ours.kappa, rtol=1e-15)
    # the consistent V_d is the arc over the step, longer than the chord
    assert np.all(ours.v[:-1] >= chord) and np.abs(paper.omega - ours.omega).max() > 1e-3
    path.write_text('[reference]\nfeedforward = "exact"\n')
    with pytest.raises(ValueError, match=r"c\.toml: \[reference\] feedforward: got 'exact'"):
        load_config(path)


def _sections() -> list[tuple[str, str]]:
    """(TOML section, one of its keys) for every section of Config, [reference] included."""
    out = []
    for f in dataclasses.fields(Config):
        default = getattr(Config(), f.name)
        if dataclasses.is_dataclass(default):
            section = "reference" if f.name == "reference_config" else f.name
            keys = [g.name for g in dataclasses.fields(default) if g.init and g.name != "teacher"]
            out += [(section, key) for key in keys]
    return out


@pytest.mark.parametrize(("section", "key"), _sections())
def test_a_misspelt_key_of_every_section_suggests_the_nearest(tmp_path, section, key) -> None:
    """A key with its last letter doubled (a typo) is refused naming the valid key it meant."""
    path = tmp_path / "c.toml"
    path.write_text(f"[{section}]\n{key + key[-1]} = 1\n")
    with pytest.raises(ValueError, match=rf"\[{section}\] {key}{key[-1]}: unknown key") as info:
        load_config(path)
    assert f"did you mean '{key}'?" in str(info.value) and "\n" not in str(info.value)


def test_a_misspelt_top_level_key_or_section_suggests_the_nearest(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    for text, near in (("sed = 1\n", "seed"), ("[rp]\n", "rpp"), ("[refrence]\n", "reference"),
                       ("[nn_pd]\n", "nn_pid")):  # fmt: skip
        path.write_text(text)
        with pytest.raises(ValueError, match=f"did you mean '{near}'"):
            load_config(path)
    path.write_text("zzz = 1\n")  # nothing near: the valid keys are listed
    with pytest.raises(ValueError, match="zzz: unknown key; expected one of budget, .*rpp, seed"):
        load_config(path)


@pytest.mark.parametrize(("old", "new"), sorted(RENAMED.items()))
def test_rpp_old_names_say_their_nav2_name(tmp_path: Path, old: str, new: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f"[rpp]\n{old} = 1\n")
    with pytest.raises(ValueError, match=rf"\[rpp\] {old}: unknown key; renamed '{new}'"):
        load_config(path)


def test_rpp_takes_nav2_names_and_says_which_nav2_ones_it_lacks(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(
        "[rpp]\ndesired_linear_vel = 0.4\nlookahead_time = 1.5\nmin_lookahead_dist = 0.3\n"
        "max_lookahead_dist = 0.9\nregulated_linear_scaling_min_radius = 0.9\n"
        "regulated_linear_scaling_min_speed = 0.25\nuse_velocity_scaled_lookahead_dist = false\n"
        "lookahead_dist = 0.6\nuse_regulated_linear_velocity_scaling = true\n"
    )
    rpp = load_config(path).rpp
    assert (rpp.desired_linear_vel, rpp.lookahead_time, rpp.min_lookahead_dist) == (0.4, 1.5, 0.3)
    assert not rpp.use_velocity_scaled_lookahead_dist and rpp.lookahead_dist == 0.6
    for key in NAV2_LEFT_OUT:
        path.write_text(f"[rpp]\n{key} = 1\n")
        with pytest.raises(ValueError, match=rf"\[rpp\] {key}: unknown key; a Nav2 parameter this"):
            load_config(path)
