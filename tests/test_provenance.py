"""config.toml and the provenance block (provenance.py): what a run was made with."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import pytest

from nnpid.config import Config, PathConfig, PlantConfig, load_config
from nnpid.controllers.nn_pid import online_variant
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.provenance import config_toml, provenance

CONFIGS = {
    "defaults": Config(),
    "changed": replace(
        Config(seed=7, laps=3, budget=1e6),
        path=PathConfig(points=((0.0, 0.0), (1.0, 0.5), (2.0, 0.0), (3.0, 1.0)), degree=2),
        plant=PlantConfig(scenario="combined"),
    ),
    # features switched off (None, written as `false`) and a model file
    "switched_off": replace(
        Config(model="/tmp/model.json"),
        pid_tv=PidTvGains(t_i=None),
        nn_pid=replace(online_variant(), trust_region=None),
    ),
}


@pytest.mark.parametrize("name", CONFIGS)
def test_config_toml_reads_back_into_an_equal_config(name: str, tmp_path: Path) -> None:
    config = CONFIGS[name]
    file = tmp_path / "config.toml"
    file.write_text(config_toml(config))
    assert load_config(file) == config


def test_provenance_names_version_command_seed_and_a_fixed_date(monkeypatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    block = provenance(Config(seed=4), ["track", "--points", "my path.csv"])
    assert block["command"] == "nnpid track --points 'my path.csv'"
    assert block["seed"] == 4 and block["nnpid_version"]
    assert block["date_utc"] == "2023-11-14T22:13:20+00:00"
    json.dumps(block, allow_nan=False)  # strict JSON


def test_a_trained_model_is_named_by_its_content(tmp_path: Path) -> None:
    model = tmp_path / "model.json"
    model.write_bytes(b'{"any": "bytes"}')
    assert "model_sha256" not in provenance(Config(), [])
    block = provenance(replace(Config(), model=str(model)), [])
    assert block["model_sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()


def test_a_bench_says_how_it_was_made_and_its_config_toml_runs_it_again(tmp_path: Path) -> None:
    from nnpid.cli import main

    (tmp_path / "c.toml").write_text("[pid_tv]\nzeta = 0.8\n")
    args = ["--runs", "2", "--paths", "circle", "--disturbances", "nominal,offset",
            "--controllers", "pid_tv", "--jobs", "1", "--quiet"]  # fmt: skip
    first, again = tmp_path / "first", tmp_path / "again"
    assert main(["bench", "--out", str(first), "--config", str(tmp_path / "c.toml"), *args]) == 0
    block = json.loads((first / "bench.json").read_text())["provenance"]
    assert block["command"].startswith(f"nnpid bench --out {first} --config ")
    assert block["seed"] == 0 and block["config_file"] == "config.toml"
    assert "## Provenance" not in (first / "summary.md").read_text()  # resumes compare it
    assert "Provenance" in (first / "report.html").read_text()
    assert load_config(first / "config.toml").pid_tv.zeta == 0.8
    assert main(["bench", "--out", str(again), "--config", str(first / "config.toml"), *args]) == 0
    assert (again / "results.csv").read_bytes() == (first / "results.csv").read_bytes()
    assert (again / "config.toml").read_bytes() == (first / "config.toml").read_bytes()
