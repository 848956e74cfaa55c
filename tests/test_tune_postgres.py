"""`nnpid tune --storage postgresql://…`: two processes share one study on a real PostgreSQL
server (.ci/run starts one and sets NNPID_POSTGRES_URL; NNPID_REQUIRE_POSTGRES makes this test
fail instead of skipping when it is missing, as in CI)."""

from __future__ import annotations

import csv
import os
import uuid
from pathlib import Path

import pytest

from nnpid.cli import main

URL = os.environ.get("NNPID_POSTGRES_URL")
if URL is None and not os.environ.get("NNPID_REQUIRE_POSTGRES"):
    pytest.skip("no PostgreSQL server (NNPID_POSTGRES_URL)", allow_module_level=True)

TINY = ["--controller", "pid_tv", "--paths", "circle", "--disturbances", "nominal",
        "--runs", "2", "--batch", "1", "--quiet"]  # fmt: skip


def test_two_machines_share_one_study_on_postgresql(tmp_path: Path) -> None:
    assert URL, "NNPID_REQUIRE_POSTGRES is set but NNPID_POSTGRES_URL is not"
    study = f"test-{uuid.uuid4().hex}"  # a new study: the server may hold others
    shared = ["--storage", URL, "--study", study, *TINY]
    assert main(["tune", "--out", str(tmp_path / "a"), "--trials", "2", *shared]) == 0
    # The second machine goes on with the same study (its own sampler seed) to 4 trials.
    assert main(["tune", "--out", str(tmp_path / "b"), "--trials", "4", "--sampler-seed", "1",
                 *shared]) == 0  # fmt: skip
    with (tmp_path / "b" / "trials.csv").open() as f:
        trials = list(csv.DictReader(f))
    with (tmp_path / "a" / "trials.csv").open() as f:
        first = list(csv.DictReader(f))
    assert [t["trial"] for t in trials] == ["0", "1", "2", "3"] and trials[:2] == first
    assert not (tmp_path / "a" / "study.db").exists()  # the study is on the server
    assert (tmp_path / "b" / "best.toml").is_file()
