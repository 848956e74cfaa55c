"""How a result was made: nnpid version, command line, seed, effective configuration, platform.

`reproduce` and `track` write it as the "provenance" block of metrics.json and of the report,
and the effective configuration as config.toml beside them: the same command with
`--config DIR/config.toml` runs the same experiment again, with byte-identical CSVs and figures
(tests/test_cli.py). The block (its date and command line) and the folder's `.nnpid.json`
marker are the only parts of the outputs that differ between two such runs; SOURCE_DATE_EPOCH,
where set, fixes the block's date.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import shlex
import sys
from datetime import UTC, datetime
from hashlib import sha256
from importlib.metadata import version
from pathlib import Path
from typing import Any

import tomli_w

from nnpid.config import Config

# Config fields written under another TOML name, and fields load_config does not read.
SECTION_NAMES = {"reference_config": "reference"}
EXTRA_SECTIONS = "sections"  # registered controllers' own sections: top-level tables
NOT_WRITTEN = ("teacher",)  # a network's teacher is [pid_tv] (Config sets it)
LIBRARIES = ("numpy", "scipy", "matplotlib", "osqp")


def config_toml(config: Config) -> str:
    """`config` as TOML that load_config reads back into an equal Config (every field)."""
    table = {SECTION_NAMES.get(k, k): v for k, v in dataclasses.asdict(config).items()}
    table |= table.pop(EXTRA_SECTIONS)
    return tomli_w.dumps(_plain(table))


def _plain(value: Any) -> Any:
    """TOML's values: None (a feature switched off; TOML has no null) as `false`, which
    load_config reads back as None; lists for tuples; tables without the fields not read."""
    if value is None:
        return False
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items() if k not in NOT_WRITTEN}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def model_sha256(path: str | Path) -> str:
    """The SHA-256 of a model file: what identifies a trained network, wherever it lies."""
    return sha256(Path(path).read_bytes()).hexdigest()


def provenance(config: Config, argv: list[str] | None = None) -> dict[str, Any]:
    """The provenance block: what ran, with what, where and when (with a trained model
    (`--model`), that file's SHA-256: config.toml names it by its path only)."""
    stamp = os.environ.get("SOURCE_DATE_EPOCH")
    when = datetime.fromtimestamp(int(stamp), UTC) if stamp else datetime.now(UTC)
    args = sys.argv[1:] if argv is None else argv
    model = {} if config.model is None else {"model_sha256": model_sha256(config.model)}
    return {
        "nnpid_version": version("nnpid"),
        "command": shlex.join(["nnpid", *args]),
        "seed": config.seed,
        "config_file": "config.toml",
        **model,
        "python": platform.python_version(),
        "libraries": {name: version(name) for name in LIBRARIES},
        "platform": platform.platform(),
        "date_utc": when.replace(microsecond=0).isoformat(),
    }
