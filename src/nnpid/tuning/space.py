"""What `nnpid tune` may change in each controller: parameters of its config section, each with
a search range (docs/tuning.md gives the reasons), and how a trial's values become a Config.

A parameter is named as its TOML key, ``section.field`` or ``section.field[i]`` for one entry of
a tuple (e.g. ``nn_pid.trust_region[0]``). Gains, times and scales are positive and span
decades, so every range is searched log-uniformly; each contains the default.
NN-PID imitates the PID-TV of [pid_tv] (its teacher, config.py), so tuning nn_pid tunes its
teacher's gains with its own learning parameters.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import Any

from nnpid.config import Config
from nnpid.controllers.registry import REGISTRY
from nnpid.failures import BadInput


@dataclass(frozen=True)
class Param:
    """One tunable value: its TOML name and its log-uniform range [low, high]."""

    name: str
    low: float
    high: float


_PID_TV = (
    Param("pid_tv.zeta", 0.2, 5.0),  # damping of the scheduled poles
    Param("pid_tv.g", 1.0, 1000.0),  # lateral gain, 1/m²
    Param("pid_tv.a_min", 0.02, 2.0),  # floor of a(t), 1/s
    Param("pid_tv.t_i", 0.5, 200.0),  # integral time, s
    Param("pid_tv.t_d", 0.001, 1.0),  # derivative time, s
    Param("pid_tv.tau_d", 0.01, 2.0),  # derivative filter, s
    Param("pid_tv.i_max", 0.002, 0.5),  # integral clamp, m (rad)
)
_NN_PID = (
    Param("nn_pid.learning_rate", 0.01, 5.0),  # α of eq. (10)
    Param("nn_pid.output_scale[0]", 0.03, 3.0),  # s_u, m/s
    Param("nn_pid.output_scale[1]", 0.2, 20.0),  # s_u, rad/s
    Param("nn_pid.trust_region[0]", 0.002, 0.2),  # ε of the supervisor, m/s
    Param("nn_pid.trust_region[1]", 0.01, 1.0),  # ε, rad/s
)
SPACES: dict[str, tuple[Param, ...]] = {"pid_tv": _PID_TV, "nn_pid": _PID_TV + _NN_PID}
"""The tunable controllers and their parameters."""

_NAME = re.compile(r"(\w+)\.(\w+)(?:\[(\d+)\])?")


def space(controller: str) -> tuple[Param, ...]:
    """The parameters of `controller` (BadInput: a controller without a search space)."""
    if controller not in SPACES:
        known = ", ".join(REGISTRY) if controller not in REGISTRY else ""
        why = f"unknown controller {controller!r} (one of {known})" if known else (
            f"{controller} has no search space here"
        )  # fmt: skip
        raise BadInput(f"--controller: {why}; tunable: {', '.join(SPACES)}")
    return SPACES[controller]


def defaults(params: tuple[Param, ...], config: Config) -> dict[str, float]:
    """Each parameter's value in `config`."""
    found = {}
    for param in params:
        section, key, index = _parts(param.name)
        value = getattr(config.section(section), key)
        if value is None:
            raise ValueError(f"[{section}] {key}: is off (false); nnpid tune searches it as a "
                             "number: remove the `false` from the configuration")  # fmt: skip
        found[param.name] = float(value if index is None else value[index])
    return found


def apply(config: Config, values: dict[str, float]) -> Config:
    """`config` with `values` (name -> value) set (the networks are taught by its [pid_tv])."""
    changes: dict[str, dict[str, Any]] = {}
    for name, value in values.items():
        section, key, index = _parts(name)
        fields = changes.setdefault(section, {})
        if index is None:
            fields[key] = value
        else:
            entries = list(fields.get(key, getattr(config.section(section), key)))
            entries[index] = value
            fields[key] = tuple(entries)
    pid_tv = replace(config.pid_tv, **changes.pop("pid_tv", {}))
    sections = {name: replace(getattr(config, name), **fields) for name, fields in changes.items()}
    return replace(config, pid_tv=pid_tv, **sections)


def fragment(values: dict[str, float]) -> dict[str, dict[str, Any]]:
    """`values` as TOML tables ({section: {key: value}}); a tuple entry as the whole list, the
    entries not tuned at their defaults."""
    tables: dict[str, dict[str, Any]] = {}
    config = apply(Config(), values)
    for name in values:
        section, key, _ = _parts(name)
        value = getattr(config.section(section), key)
        tables.setdefault(section, {})[key] = list(value) if isinstance(value, tuple) else value
    return tables


def _parts(name: str) -> tuple[str, str, int | None]:
    match = _NAME.fullmatch(name)
    assert match is not None, name
    section, key, index = match.groups()
    return section, key, None if index is None else int(index)
