"""The stand-alone network `nnpid train` writes: its inputs, its map (eq. 8) and model.json.

Inputs (:data:`INPUTS`): the robot-frame error e_r of eq. (4), the PID-TV's filtered error rate
and clamped error integral (controllers/pid_tv.py `PidStates`, so the teacher's u_m is a function
of the inputs), and the feedforward V_d, Ω_d (so the gain schedule k(V_d, Ω_d) is
representable); each is normalised as (raw - offset) / scale. The output is anchored: u_n(x) =
s_u · (N(x) - N(x₀)), x₀ the same feedforward with zero error, rate and integral, so the network
commands no correction on the path, as its teacher does (up to rounding). s_u is the teacher's
u_max, so N's outputs are O(1).

model.json is plain JSON (no pickle): floats are written with their shortest round-trip repr, so
a loaded model predicts bit-for-bit what the saved one did. :func:`load_model` validates
everything and raises ValueError with one line naming the file and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from nnpid.controllers.mlp import ACTIVATIONS, Mlp
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.validation import describe

FORMAT = "nnpid-model"
FORMAT_VERSION = 1
INPUTS = (
    "e_x", "e_y", "e_theta",  # robot-frame error, eq. (4): m, m, rad
    "de_x", "de_y", "de_theta",  # the teacher's filtered error rate: m/s, m/s, rad/s
    "ie_x", "ie_y", "ie_theta",  # the teacher's clamped error integral: m·s, m·s, rad·s
    "v_d", "omega_d",  # feedforward: m/s, rad/s
)  # fmt: skip
N_ERROR_INPUTS = 9  # the first nine are zero on the path (the anchor x₀)
OUTPUTS = ("u_1", "u_2")  # eq. (9): V_d - V in m/s, Ω_d - Ω in rad/s


def features(
    e_r: np.ndarray,
    derivative: np.ndarray,
    integral: np.ndarray,
    v_d: np.ndarray | float,
    omega_d: np.ndarray | float,
) -> np.ndarray:
    """The raw (unnormalised) network input (M, 11), in the order of :data:`INPUTS`."""
    m = len(e_r)
    ff = np.column_stack([np.broadcast_to(v_d, (m,)), np.broadcast_to(omega_d, (m,))])
    return np.concatenate([e_r, derivative, integral, ff], axis=1)


def anchor(raw: np.ndarray) -> np.ndarray:
    """x₀ of the anchored output: the raw inputs with error, rate and integral zeroed."""
    zero = raw.copy()
    zero[..., :N_ERROR_INPUTS] = 0.0
    return zero


@dataclass(frozen=True)
class Model:
    """A trained network with its normalisation, its teacher and how it was made (`info`)."""

    network: Mlp
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    input_offset: np.ndarray
    input_scale: np.ndarray
    output_scale: np.ndarray
    teacher: PidTvGains
    info: dict[str, Any] = field(default_factory=dict)

    def normalise(self, raw: np.ndarray) -> np.ndarray:
        normalised: np.ndarray = (raw - self.input_offset) / self.input_scale
        return normalised

    def anchored(self, raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The normalised inputs x and their anchors x₀ (zero error, rate and integral)."""
        return self.normalise(raw), self.normalise(anchor(raw))

    def predict(self, raw: np.ndarray) -> np.ndarray:
        """u_n (M, 2) in m/s and rad/s for raw inputs (M, 11), before any clipping."""
        x, x0 = self.anchored(raw)
        out = self.network.forward_shared(self.weights, self.biases, np.vstack([x, x0]))[-1]
        u_n: np.ndarray = (out[: len(raw)] - out[len(raw) :]) * self.output_scale
        return u_n

    def document(self) -> dict[str, Any]:
        """The JSON document of model.json (insertion-ordered, deterministic)."""
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "nnpid_version": version("nnpid"),
            "architecture": {
                "sizes": list(self.network.sizes),
                "activations": list(self.network.activations),
                "output": "u_n = output_scale * (N(x) - N(x0)), x0: zero error, rate, integral",
            },
            "inputs": {
                "names": list(INPUTS),
                "offset": self.input_offset.tolist(),
                "scale": self.input_scale.tolist(),
            },
            "outputs": {"names": list(OUTPUTS), "scale": self.output_scale.tolist()},
            "teacher": {"name": "pid_tv", "gains": asdict(self.teacher)},
            "weights": [w.tolist() for w in self.weights],
            "biases": [b.tolist() for b in self.biases],
            **self.info,
        }

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.document(), indent=1, allow_nan=False) + "\n")


_KNOWN = {"format", "format_version", "nnpid_version", "architecture", "inputs", "outputs",
          "teacher", "weights", "biases"}  # fmt: skip


def load_model(path: Path) -> Model:
    """Read and validate model.json; ValueError("FILE: field: problem") on any defect."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a JSON model file ({exc})") from None
    try:
        return _from_document(doc)
    except (ValueError, TypeError, KeyError) as exc:
        text = f"missing field {exc}" if isinstance(exc, KeyError) else str(exc)
        raise ValueError(f"{path}: {text}".splitlines()[0]) from None


def _array(value: Any, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (ValueError, TypeError):
        raise ValueError(f"{where} is not an array of numbers") from None
    if array.shape != shape:
        raise ValueError(f"{where} has shape {array.shape}, expected {shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{where} has a non-finite value")
    return array


def _positive(value: Any, n: int, where: str) -> np.ndarray:
    array = _array(value, (n,), where)
    if not np.all(array > 0):
        raise ValueError(f"{where} must be positive")
    return array


def _from_document(doc: Any) -> Model:
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(f"format: not an {FORMAT} file (found {found!r})")
    if doc.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"format_version: unknown version {doc.get('format_version')!r} "
            f"(this nnpid reads {FORMAT_VERSION})"
        )
    arch = doc["architecture"]
    sizes = arch["sizes"]
    if not isinstance(sizes, list) or not all(type(s) is int for s in sizes):
        raise ValueError(f"architecture.sizes must be a list of integers, got {sizes!r}")
    if len(sizes) < 2 or sizes[0] != len(INPUTS) or sizes[-1] != len(OUTPUTS):
        raise ValueError(
            f"architecture.sizes must start with {len(INPUTS)} inputs and end with "
            f"{len(OUTPUTS)} outputs, got {sizes}"
        )
    activations = arch["activations"]
    if (
        not isinstance(activations, list)
        or len(activations) != len(sizes) - 1
        or not all(isinstance(a, str) and a in ACTIVATIONS for a in activations)
    ):
        raise ValueError(
            f"architecture.activations must be {len(sizes) - 1} names from "
            f"{sorted(ACTIVATIONS)}, got {activations!r}"
        )
    network = Mlp(tuple(sizes), tuple(activations))
    n_layers = len(sizes) - 1
    for key in ("weights", "biases"):
        if not isinstance(doc[key], list) or len(doc[key]) != n_layers:
            raise ValueError(f"{key} must be a list of {n_layers} layers")
    weights = tuple(
        _array(w, (o, i), f"weights[{m}]")
        for m, (w, i, o) in enumerate(zip(doc["weights"], sizes[:-1], sizes[1:], strict=True))
    )
    biases = tuple(
        _array(b, (o,), f"biases[{m}]")
        for m, (b, o) in enumerate(zip(doc["biases"], sizes[1:], strict=True))
    )
    if doc["inputs"]["names"] != list(INPUTS):
        raise ValueError(f"inputs.names must be {list(INPUTS)}")
    if doc["outputs"]["names"] != list(OUTPUTS):
        raise ValueError(f"outputs.names must be {list(OUTPUTS)}")
    teacher = doc["teacher"]
    if teacher.get("name") != "pid_tv":
        raise ValueError(f"teacher.name: unknown teacher {teacher.get('name')!r}")
    if not isinstance(teacher["gains"], dict):
        raise ValueError(f"teacher.gains must be an object, got {teacher['gains']!r}")
    gains = dict(teacher["gains"])
    if isinstance(gains.get("u_max"), list):
        gains["u_max"] = tuple(gains["u_max"])
    for key, value in gains.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"teacher.gains.{key} is not finite")
    try:
        gains_obj = PidTvGains(**gains)
    except ValidationError as exc:  # pydantic's own text names the field on its second line
        raise ValueError(describe(exc, PidTvGains, "teacher.gains")) from None
    except TypeError as exc:
        raise ValueError(f"teacher.gains: {exc}") from None
    return Model(
        network=network,
        weights=weights,
        biases=biases,
        input_offset=_array(doc["inputs"]["offset"], (len(INPUTS),), "inputs.offset"),
        input_scale=_positive(doc["inputs"]["scale"], len(INPUTS), "inputs.scale"),
        output_scale=_positive(doc["outputs"]["scale"], len(OUTPUTS), "outputs.scale"),
        teacher=gains_obj,
        info={k: v for k, v in doc.items() if k not in _KNOWN},
    )
