"""docs/configuration.md, written from the configuration's classes (config.py, validation.py):
every key with its default and what it accepts, so that the page cannot drift from the code
(tests/test_schema.py compares the committed page with :func:`markdown`).

    python -m nnpid.schema > docs/configuration.md
"""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Annotated, Any, Literal

import tomli_w
from annotated_types import Ge, Gt, Le, Lt, MaxLen, MinLen

from nnpid.config import NOT_KEYS, TOML_NAMES, Config
from nnpid.validation import OFF

INTRO = """\
# Configuration (`--config FILE.toml`)

<!-- written by `python -m nnpid.schema > docs/configuration.md` from the classes of config.py;
tests/test_schema.py checks that this page is what it writes -->

Every key is optional; the defaults are the paper's. Each section is a strict pydantic v2
dataclass (validation.py), so a value is checked where the class is built, from a file or from
Python (`Config(laps=2.5)`, `PathConfig(degree=2.5)` and `MpcParams(horizon=7.5)` are refused:
2.5 is not an integer). An unknown key, a wrong type or an invalid value stops the command with
one line and exit status 2:

```
error: c.toml: [pid_tv] zeta: got -1; expected a number > 0
error: c.toml: [pid_tv] zetaa: unknown key; did you mean 'zeta'?
error: c.toml: [rpp] v_max: unknown key; renamed 'desired_linear_vel' (Nav2's name, …)
error: c.toml: laps: got 2.5; expected an integer
```

An unknown key names the nearest valid one of its section, or lists them when none is near.
Numbers are finite; an integer is accepted for a number, never a number for an integer, nor a
string for either. A setting marked *or false* is switched off by `key = false`
(e.g. `trust_region = false`). A list is a TOML array.

Why pydantic rather than msgspec (both are in the registry): pydantic's dataclasses validate at
construction, so the classes the library itself builds (`replace(config, seed=…)`,
`Robot(wheel_radius=…)`) are checked with the same rules as a file; msgspec checks only when it
decodes or converts, and its `Struct`s would replace the dataclasses every module uses
(`dataclasses.replace`, `fields`, `asdict`). Importing pydantic costs ~0.1 s, paid only where a
configuration is built (`nnpid --help` and `import nnpid` do not load it,
tests/test_cli_imports.py).
"""

OUTRO = """
## Controllers' sections and the networks' teacher

A controller registered with its own parameters (controllers/registry.py, docs/architecture.md)
reads its own table, e.g. `[heading_p]`, checked like every other section. Every network's
teacher is the PID-TV of `[pid_tv]`: a file cannot set `teacher` in `[nn_pid]`,
`[nn_pid_paper]` or `[nn_pid_adaptive]`, and a network's `teacher` is None in a `Config` (what
was set: nothing); `Config.taught(name)` gives the network with `[pid_tv]` as its teacher, which
is what the controllers are built with. From Python, `Config(nn_pid=NnPidConfig(teacher=…))`
with gains other than `pid_tv` (the default gains included, when `pid_tv` is not them) is
refused with a ValueError naming `nn_pid.teacher`, not replaced.
"""


def markdown() -> str:
    """The page: the top-level keys, then one TOML block per section, keys in field order."""
    config = Config()
    top = [f for f in dataclasses.fields(Config) if not _is_section(f) and f.name not in NOT_KEYS]
    parts = [INTRO, "## Top-level keys\n", _block(config, top, "")]
    for f in dataclasses.fields(Config):
        if _is_section(f) and f.name not in NOT_KEYS:
            section = getattr(config, f.name)
            name = TOML_NAMES.get(f.name, f.name)
            doc = (type(section).__doc__ or "").strip().split("\n\n")[0]
            keys = [g for g in dataclasses.fields(section) if g.name not in NOT_KEYS]
            parts.append(f"## [{name}]\n\n{_unwrap_doc(doc)}\n")
            parts.append(_block(section, keys, name))
    parts.append(OUTRO)
    return "\n".join(parts)


def _is_section(f: dataclasses.Field[Any]) -> bool:
    return dataclasses.is_dataclass(_core(_hints(Config)[f.name])[0])


def _hints(cls: Any) -> dict[str, Any]:
    return typing.get_type_hints(cls, include_extras=True)


def _block(instance: Any, keys: list[dataclasses.Field[Any]], section: str) -> str:
    hints = _hints(type(instance))
    header = [f"[{section}]"] if section else []
    lines = [
        f"{_toml(f.name, getattr(instance, f.name))}  # {_accepts(hints[f.name])}" for f in keys
    ]
    return "```toml\n" + "\n".join(header + lines) + "\n```\n"


def _toml(key: str, value: Any) -> str:
    return f"{key} = {_value(value)}"


def _value(value: Any) -> str:
    """A default as TOML writes it, a list on one line; None (off) as false."""
    if value is None:
        return "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).strip()[len("v = ") :]


def _core(hint: Any) -> tuple[Any, list[Any]]:
    """The type inside Annotated and `X | None`, and the metadata met on the way."""
    meta: list[Any] = []
    while True:
        if typing.get_origin(hint) is Annotated:
            args = typing.get_args(hint)
            hint, meta = args[0], [*meta, *args[1:]]
            continue
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            options = [a for a in typing.get_args(hint) if a is not type(None)]
            if len(options) == 1:
                hint = options[0]
                continue
        return hint, meta


def _accepts(hint: Any) -> str:
    """What a key accepts, in words: "a number > 0", "2 numbers >= 0", "'paper' or 'profile'"."""
    core, meta = _core(hint)
    off = " (or false)" if any(m is OFF for m in meta) else ""
    bounds = _bounds(meta)
    if typing.get_origin(core) is tuple:
        args = typing.get_args(core)
        if len(args) == 2 and args[1] is Ellipsis:
            inner = _accepts(args[0])
            items = f"lists of {inner}" if typing.get_origin(args[0]) is tuple else _plural(inner)
            return f"a list of {_length(meta)}{items}{off}"
        if len(set(args)) == 1:
            return f"{len(args)} {_plural(_accepts(args[0]))}{off}"
        return f"a list of {len(args)}{off}"
    if typing.get_origin(core) is Literal:
        return " or ".join(repr(a) for a in typing.get_args(core)) + off
    name = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}
    return f"{name.get(core, getattr(core, '__name__', str(core)))}{bounds}{off}"


def _bounds(meta: list[Any]) -> str:
    signs = {Gt: (">", "gt"), Ge: (">=", "ge"), Lt: ("<", "lt"), Le: ("<=", "le")}
    out = []
    for m in _flat(meta):
        for kind, (sign, attr) in signs.items():
            if isinstance(m, kind):
                out.append(f" {sign} {getattr(m, attr)}")
    return " and".join(out)


def _length(meta: list[Any]) -> str:
    lo = next((m.min_length for m in _flat(meta) if isinstance(m, MinLen)), None)
    hi = next((m.max_length for m in _flat(meta) if isinstance(m, MaxLen)), None)
    if lo is not None and lo == hi:
        return f"{lo} "
    return f"at least {lo} " if lo else ""


def _flat(meta: list[Any]) -> list[Any]:
    """Field(...)'s constraints as annotated_types objects (pydantic keeps them in .metadata)."""
    return [c for m in meta for c in getattr(m, "metadata", [m])]


def _plural(words: str) -> str:
    for one, many in (("a number", "numbers"), ("an integer", "integers"), ("a string", "strings")):
        if words.startswith(one):
            return many + words[len(one) :]
    return words


def _unwrap_doc(doc: str) -> str:
    return " ".join(line.strip() for line in doc.splitlines())


if __name__ == "__main__":
    print(markdown(), end="")
