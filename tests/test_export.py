"""`nnpid export`: the ONNX graph and the C99 controller against nnpid's own forward pass.

The model is a random 11-32-32-2 network with non-trivial input offsets and scales (the export
must not depend on how the weights were found); the oracles are Model.predict, NnFrozen (with
Robot.saturate, as the plant applies it) and PidTv.
"""

from __future__ import annotations

import ctypes
import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime
import pytest

from nnpid.cli import main
from nnpid.config import load_config
from nnpid.controllers.mlp import Mlp
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.pid_tv import PidTv, PidTvGains
from nnpid.errors import robot_frame_error
from nnpid.export.c_source import anchor_bias, c_files
from nnpid.export.onnx_graph import OPSET, to_onnx
from nnpid.learning.model import N_ERROR_INPUTS, Model, anchor, load_model
from nnpid.robot import Robot
from nnpid.trajectory.reference import Reference

DT = 0.1
ROBOT = Robot(max_wheel_speed=6.5)  # binds for |V| + 0.15|Ω| > 0.31 m/s: exercised below
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
DOUBLE = ctypes.POINTER(ctypes.c_double)


def _model(activations: tuple[str, ...], seed: int = 0) -> Model:
    rng = np.random.default_rng(seed)
    network = Mlp((11, 32, 32, 2), activations)
    weights, biases = network.init(rng, 1)
    return Model(
        network=network,
        weights=tuple(w[0] for w in weights),
        biases=tuple(0.1 * rng.standard_normal(b[0].shape) for b in biases),
        input_offset=0.01 * rng.standard_normal(11),
        input_scale=rng.uniform(0.02, 2.0, 11),
        output_scale=np.array([0.3, 2.0]),
        teacher=PidTvGains(),
    )


MODELS = {
    "tanh": _model(("tanh", "tanh", "linear")),
    "paper_activations": _model(("bipolar", "logistic", "linear"), seed=1),
}


def _inputs(model: Model, n: int, seed: int = 0) -> np.ndarray:
    """Raw inputs over the model's normalised range: (raw - offset)/scale in [-3, 3]."""
    rng = np.random.default_rng(seed)
    return model.input_offset + model.input_scale * rng.uniform(-3, 3, (n, 11))


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize(("dtype", "tol"), [("float64", 1e-12), ("float32", 1e-6)])
def test_onnx_runtime_equals_the_forward_pass(name: str, dtype: str, tol: float) -> None:
    """To `tol` of each output's scale s_u (0.3 m/s, 2 rad/s): float32's 24-bit mantissa leaves
    about 1e-6 relative after 11-32-32-2 sums and the anchor's subtraction."""
    model = MODELS[name]
    proto = to_onnx(model, dtype)
    assert proto.opset_import[0].version == OPSET >= 17
    ops = [node.op_type for node in proto.graph.node]
    assert ("Sigmoid" in ops) == (name == "paper_activations")
    assert "Tanh" in ops  # f1 and tanh both as Tanh (f1 after a Mul by 0.5)
    session = onnxruntime.InferenceSession(
        proto.SerializeToString(), providers=["CPUExecutionProvider"]
    )
    raw = _inputs(model, 10_000).astype(dtype)  # the oracle sees the same (rounded) inputs
    (got,) = session.run(None, {"raw": raw})
    assert got.dtype == np.dtype(dtype)
    error = np.abs(got - model.predict(raw.astype(float))) / model.output_scale
    assert error.max() <= tol, error.max()


def _library(model: Model, folder: Path, real: str = "double") -> ctypes.CDLL:
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    for file, text in c_files(model, DT, ROBOT, real).items():
        (folder / file).write_text(text)
    lib = folder / "libnnpid.so"
    subprocess.run(
        ["gcc", *CFLAGS, "-shared", "-fPIC", "-o", str(lib), str(folder / "nnpid_controller.c"),
         "-lm"], check=True, capture_output=True, text=True,
    )  # fmt: skip
    return ctypes.CDLL(str(lib))


class _State(ctypes.Structure):
    """nnpid_controller_t for double: integral, derivative, previous (3 each), started."""

    _fields_ = [("reals", ctypes.c_double * 9), ("started", ctypes.c_int)]


class _FloatState(ctypes.Structure):
    _fields_ = [("reals", ctypes.c_float * 9), ("started", ctypes.c_int)]


def _reference(n: int, seed: int) -> tuple[Reference, np.ndarray]:
    """A random desired motion and random robot poses around it (n steps)."""
    rng = np.random.default_rng(seed)
    pose = np.cumsum(rng.normal(0, 0.03, (n, 3)), axis=0)
    v, omega = rng.uniform(-0.35, 0.35, n), rng.uniform(-1.5, 1.5, n)
    zeros = np.zeros(n)
    ref = Reference(dt=DT, t=np.arange(n) * DT, pose=pose, v=v, omega=omega, kappa=zeros,
                    s=zeros, lap=zeros.astype(int), closed=False)  # fmt: skip
    robots = pose[:, None, :] + rng.normal(0, [0.05, 0.05, 0.3], (n, 20, 3))
    return ref, robots


def _c_run(
    lib: ctypes.CDLL, step: str, ref: Reference, robots: np.ndarray, state: type = _State
) -> np.ndarray:
    """(V, Ω) of the C controller for each robot (its own state) at each step: (n, M, 2)."""
    n, m = robots.shape[:2]
    states = [state() for _ in range(m)]
    for s in states:
        lib.nnpid_controller_init(ctypes.byref(s))
    out = np.zeros((n, m, 2))
    buffer = np.zeros(2)
    fn = getattr(lib, step)
    fn.argtypes = [ctypes.POINTER(state), DOUBLE, ctypes.c_double, ctypes.c_double, DOUBLE]
    for k in range(n):
        errors = robot_frame_error(ref.pose[k], robots[k])
        for i, s in enumerate(states):
            e = np.ascontiguousarray(errors[i])
            flags = fn(ctypes.byref(s), e.ctypes.data_as(DOUBLE), ref.v[k], ref.omega[k],
                       buffer.ctypes.data_as(DOUBLE))  # fmt: skip
            assert flags >= 0
            out[k, i] = buffer
    return out


def _python_run(controller: NnFrozen | PidTv, ref: Reference, robots: np.ndarray) -> np.ndarray:
    n, m = robots.shape[:2]
    controller.reset(m)
    out = np.zeros((n, m, 2))
    for k in range(n):
        v, omega = controller.command(k, robots[k], ref)
        out[k] = np.column_stack(ROBOT.saturate(v, omega))
    return out


@pytest.mark.parametrize("name", sorted(MODELS))
def test_c_controller_equals_nn_pid_frozen_on_ten_thousand_states(
    name: str, tmp_path: Path
) -> None:
    model = MODELS[name]
    lib = _library(model, tmp_path)
    ref, robots = _reference(500, seed=3)  # 500 steps × 20 robots, each with its own state
    expected = _python_run(NnFrozen(model), ref, robots)
    got = _c_run(lib, "nnpid_controller_step", ref, robots)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    peak = np.abs(ROBOT.wheel_speeds(got[..., 0], got[..., 1])).max(axis=-1)
    assert np.isclose(peak, 6.5).any()  # the wheel limit was applied somewhere
    raw, u_n = _inputs(model, 10_000, seed=4), np.zeros(2)
    forward = np.array([_forward(lib, x, u_n) for x in raw])
    np.testing.assert_allclose(forward, model.predict(raw), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_folded_anchor_bias_is_the_first_layer_on_the_anchor(name: str) -> None:
    """The C evaluates the anchor's first layer as anchor_bias + W₁[:, 9:] x₀[9:] (its nine
    constant inputs folded at export time): equal to W₁ x₀ + b₁ to rounding."""
    model = MODELS[name]
    x0 = model.normalise(anchor(_inputs(model, 10_000, seed=7)))
    w = model.weights[0]
    expected = x0 @ w.T + model.biases[0]
    got = anchor_bias(model) + x0[:, N_ERROR_INPUTS:] @ w[:, N_ERROR_INPUTS:].T
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    source = c_files(model, DT, ROBOT)["nnpid_controller.c"]
    assert "g1[0] = B1_ANCHOR[0] + f;" in source  # x₀'s first layer: no product but f


def test_c_tanh_through_expm1_is_tanh_to_a_few_ulp(tmp_path: Path) -> None:
    """The C's tanh is e / (e + 2), e = expm1(2n) (±1 beyond |n| > 20): np.tanh to a few units
    in the last place, absolutely and relatively (near 0 too), and NaN stays NaN."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    for file, text in c_files(MODELS["tanh"], DT, ROBOT).items():
        (tmp_path / file).write_text(text)
    (tmp_path / "probe.c").write_text(
        '#include "nnpid_controller.c"\ndouble probe(double n) { return hyperbolic(n); }\n'
    )
    lib = tmp_path / "libprobe.so"
    subprocess.run(["gcc", *CFLAGS, "-Wno-unused-function", "-shared", "-fPIC", "-o", str(lib),
                    str(tmp_path / "probe.c"), "-lm"], check=True, capture_output=True)  # fmt: skip
    probe = ctypes.CDLL(str(lib)).probe
    probe.argtypes, probe.restype = [ctypes.c_double], ctypes.c_double
    small = np.geomspace(1e-300, 1, 2_000)
    edges = [20.0, -20.0, np.nextafter(20, 21), 1e300, -1e300, np.inf, -np.inf]
    n = np.concatenate([np.linspace(-25, 25, 20_001), small, -small, edges])
    got = np.array([probe(x) for x in n])
    assert np.abs(got - np.tanh(n)).max() <= 4e-16
    exact = np.tanh(n) != 0
    assert (np.abs(got - np.tanh(n))[exact] / np.abs(np.tanh(n))[exact]).max() <= 1e-15
    assert np.isnan(probe(float("nan")))


def test_c_stops_the_robot_when_the_network_overflows(tmp_path: Path) -> None:
    """Finite inputs so large that the network's sums overflow (inf - inf = NaN): out = (0, 0)
    and NNPID_NOT_FINITE (-2), never a NaN command."""
    fine = replace(MODELS["tanh"], input_scale=np.full(11, 1e-3))  # 1e306 m becomes ∞
    lib = _library(fine, tmp_path)
    state, out = _State(), np.full(2, 7.0)
    lib.nnpid_controller_init(ctypes.byref(state))
    huge = np.array([1e306, -1e306, 1e306])
    flags = lib.nnpid_controller_step(ctypes.byref(state), huge.ctypes.data_as(DOUBLE),
                                      ctypes.c_double(0.3), ctypes.c_double(0.0),
                                      out.ctypes.data_as(DOUBLE))  # fmt: skip
    assert flags == -2 and np.all(out == 0.0)


def _forward(lib: ctypes.CDLL, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    x = np.ascontiguousarray(x)
    lib.nnpid_network_forward(x.ctypes.data_as(DOUBLE), out.ctypes.data_as(DOUBLE))
    return out.copy()


def test_c_teacher_equals_pid_tv(tmp_path: Path) -> None:
    model = MODELS["tanh"]
    lib = _library(model, tmp_path)
    ref, robots = _reference(200, seed=5)
    expected = _python_run(PidTv(model.teacher), ref, robots)
    np.testing.assert_allclose(_c_run(lib, "nnpid_teacher_step", ref, robots), expected,
                               rtol=0, atol=1e-12)  # fmt: skip


def test_c_in_single_precision_is_close(tmp_path: Path) -> None:
    model = MODELS["paper_activations"]
    lib = _library(model, tmp_path, real="float")
    ref, robots = _reference(100, seed=6)
    got = _c_run(lib, "nnpid_controller_step", ref, robots, _FloatState)
    np.testing.assert_allclose(got, _python_run(NnFrozen(model), ref, robots), rtol=0, atol=1e-5)


def test_c_refuses_non_finite_input_and_keeps_its_state(tmp_path: Path) -> None:
    lib = _library(MODELS["tanh"], tmp_path)
    state, out = _State(), np.full(2, 7.0)
    lib.nnpid_controller_init(ctypes.byref(state))
    bad = np.array([np.nan, 0.0, 0.0])
    flags = lib.nnpid_controller_step(ctypes.byref(state), bad.ctypes.data_as(DOUBLE),
                                      ctypes.c_double(0.3), ctypes.c_double(0.0),
                                      out.ctypes.data_as(DOUBLE))  # fmt: skip
    assert flags == -1 and np.all(out == 0.0)
    assert state.started == 0 and all(x == 0.0 for x in state.reals)


def test_generated_c_has_no_heap_and_no_writable_globals() -> None:
    source = c_files(MODELS["tanh"], DT, ROBOT)["nnpid_controller.c"]
    assert "malloc" not in source and "free(" not in source
    for line in source.splitlines():  # every file-scope object is static const
        if line.startswith("static") and "[]" in line:
            assert line.startswith("static const"), line


def test_export_through_the_command_line(tmp_path: Path) -> None:
    model_file = tmp_path / "model.json"
    MODELS["paper_activations"].save(model_file)
    for fmt, names in (("json", {"model.json"}), ("onnx", {"model.onnx"}),
                       ("c", {"nnpid_controller.h", "nnpid_controller.c"})):  # fmt: skip
        out = tmp_path / fmt
        assert main(["export", "--model", str(model_file), "--format", fmt, "--out", str(out),
                     "--quiet"]) == 0  # fmt: skip
        assert {p.name for p in out.iterdir()} == names | {".nnpid.json"}
    assert (
        load_model(tmp_path / "json" / "model.json").document() == load_model(model_file).document()
    )
    onnx.checker.check_model(str(tmp_path / "onnx" / "model.onnx"))


def test_onnx_without_the_export_extra_is_one_line_exit_2(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    model_file = tmp_path / "model.json"
    MODELS["paper_activations"].save(model_file)
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx raises ImportError
    out = tmp_path / "out"
    assert main(["export", "--model", str(model_file), "--format", "onnx", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --format onnx needs the onnx package") and err.count("\n") == 1
    assert not out.exists()


def test_a_bad_model_file_is_one_line_exit_2(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "model.json"
    bad.write_text(json.dumps({"format": "nnpid-model", "format_version": 99}))
    out = tmp_path / "out"
    assert main(["export", "--model", str(bad), "--format", "c", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}: format_version") and err.count("\n") == 1
    assert not out.exists()


def test_the_deploy_example_config_trains_the_small_network() -> None:
    """examples/deploy_small.toml (docs/deploy.md): 11-4-2, more epochs; the rest the defaults."""
    config = load_config(Path(__file__).parents[1] / "examples" / "deploy_small.toml")
    train = config.train
    assert (train.hidden, train.activations) == ((4,), ("tanh", "linear"))
    assert (train.epochs, train.patience) == (80, 12)
    assert train.paths == type(train)().paths  # the default data set
