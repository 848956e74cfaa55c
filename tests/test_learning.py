"""`nnpid train`: loss gradient, model.json round-trip and refusals, nn_pid_frozen, determinism."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_gradients_match_central_differences

from nnpid.cli import main
from nnpid.config import Config, load_config
from nnpid.controllers.mlp import Mlp
from nnpid.controllers.nn_frozen import NnFrozen
from nnpid.controllers.nn_pid import NnPid, NnPidConfig, warm_config
from nnpid.learning.dataset import rollouts
from nnpid.learning.model import INPUTS, Model, load_model
from nnpid.learning.settings import TrainSettings
from nnpid.learning.train import FIT_DTYPE, Batch, _flat, _loss, loss_and_gradients, train
from nnpid.plants.kinematic import KinematicPlant
from nnpid.sim import simulate
from nnpid.trajectory.paths import circle as circle_points
from nnpid.trajectory.reference import Reference

TINY = """
seed = 3
[train]
paths = ["circle"]
disturbances = ["nominal", "offset"]
random_paths = 0
robots = 2
stride = 4
dagger_rounds = 1
hidden = [6]
activations = ["tanh", "linear"]
epochs = 3
batch_size = 64
"""


def _random_model(rng: np.random.Generator, hidden: tuple[int, ...] = (5, 4)) -> Model:
    network = Mlp((len(INPUTS), *hidden, 2), ("tanh",) * len(hidden) + ("linear",))
    weights, biases = network.init(rng, 1)
    return Model(
        network=network,
        weights=tuple(w[0] for w in weights),
        biases=tuple(rng.normal(scale=0.3, size=b[0].shape) for b in biases),
        input_offset=rng.normal(scale=0.1, size=len(INPUTS)),
        input_scale=rng.uniform(0.5, 2.0, size=len(INPUTS)),
        output_scale=np.array([0.3, 2.0]),
        teacher=Config().pid_tv,
    )


def test_training_loss_gradient_matches_central_differences() -> None:
    rng = np.random.default_rng(0)
    model = _random_model(rng)
    raw = rng.normal(scale=0.1, size=(7, len(INPUTS)))
    u_m = rng.normal(scale=0.1, size=(7, 2))
    w = rng.uniform(0.5, 2.0, size=7)
    _, grad_w, grad_b = loss_and_gradients(model, raw, u_m, w)
    assert_gradients_match_central_differences(
        [*model.weights, *model.biases], [*grad_w, *grad_b],
        lambda idx: loss_and_gradients(model, raw, u_m, w)[0], rtol=1e-5, atol=1e-9,
    )  # fmt: skip


def test_single_precision_fit_gradient_is_the_double_precision_one() -> None:
    """The fit back-propagates in FIT_DTYPE (float32): its loss and gradient are the float64
    ones to single-precision accuracy, on the model's own float64 weights cast down."""
    rng = np.random.default_rng(3)
    model = _random_model(rng, hidden=(32, 32))
    raw = rng.normal(scale=0.1, size=(64, len(INPUTS)))
    u_m = rng.normal(scale=0.1, size=(64, 2))
    w = rng.uniform(0.5, 2.0, size=64)
    loss, grad_w, grad_b = loss_and_gradients(model, raw, u_m, w)
    _, single = _flat(model, FIT_DTYPE)
    loss_32, grads_32 = _loss(single, Batch.of(model, raw, u_m, w, FIT_DTYPE), gradients=True)
    assert single.weights[0].dtype == np.float32 and grads_32[0].dtype == np.float32
    assert loss_32 == pytest.approx(loss, rel=1e-5)
    largest = max(np.abs(g).max() for g in grad_w + grad_b)  # the output bias's is 0
    for g32, g64 in zip(grads_32, grad_w + grad_b, strict=True):
        np.testing.assert_allclose(g32, g64, rtol=1e-3, atol=1e-5 * largest)


def test_batch_backpropagation_is_the_sum_of_the_per_network_eq10() -> None:
    net = Mlp((4, 5, 3, 2), ("bipolar", "logistic", "linear"))
    rng = np.random.default_rng(1)
    weights, biases = net.init(rng, 1)
    x, target = rng.normal(size=(6, 4)), rng.normal(size=(6, 2))
    tiled_w = [np.repeat(w, 6, axis=0) for w in weights]
    tiled_b = [np.repeat(b, 6, axis=0) for b in biases]
    per_w, per_b, _ = net.gradients(tiled_w, tiled_b, x, target)
    shared_w, shared_b = [w[0] for w in weights], [b[0] for b in biases]
    acts = net.forward_shared(shared_w, shared_b, x)
    np.testing.assert_allclose(acts[-1], net.forward(tiled_w, tiled_b, x)[-1], rtol=1e-13)
    grad_w, grad_b = net.backward_shared(shared_w, acts, -(target - acts[-1]))
    for a, b in zip(grad_w + grad_b, per_w + per_b, strict=True):
        np.testing.assert_allclose(a, b.sum(axis=0), rtol=1e-12, atol=1e-14)


def test_anchored_output_is_zero_on_the_path() -> None:
    model = _random_model(np.random.default_rng(2))
    raw = np.zeros((3, len(INPUTS)))
    raw[:, 9], raw[:, 10] = [0.1, 0.2, 0.3], [0.0, -0.5, 1.0]
    np.testing.assert_array_equal(model.predict(raw), 0.0)


def test_a_model_built_in_memory_round_trips_through_model_json(tmp_path: Path) -> None:
    """save then load_model gives the same model: predictions bit-equal, documents equal (the
    model is built in memory, so a lossy save, e.g. 17 → 8 digits, would fail here)."""
    rng = np.random.default_rng(8)
    teacher = replace(Config().pid_tv, zeta=0.77, t_i=None, u_max=(0.25, 1.5))
    model = replace(_random_model(rng, hidden=(7, 3)), teacher=teacher,
                    info={"training": {"seed": 8, "note": "in memory"}})  # fmt: skip
    path = tmp_path / "model.json"
    model.save(path)
    loaded = load_model(path)
    raw = rng.normal(scale=0.1, size=(40, len(INPUTS)))
    raw[:, 9], raw[:, 10] = rng.uniform(0.0, 0.3, 40), rng.uniform(-1.0, 1.0, 40)
    np.testing.assert_array_equal(loaded.predict(raw), model.predict(raw))
    assert loaded.document() == model.document()
    assert loaded.teacher == teacher and loaded.info == model.info
    assert loaded.network.sizes == (len(INPUTS), 7, 3, 2)
    for a, b in zip(loaded.weights + loaded.biases, model.weights + model.biases, strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in ((loaded.input_offset, model.input_offset), (loaded.input_scale,
                 model.input_scale), (loaded.output_scale, model.output_scale)):  # fmt: skip
        np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("train")
    (root / "tiny.toml").write_text(TINY)
    out = root / "model"
    assert main(["train", "--out", str(out), "--config", str(root / "tiny.toml"), "--quiet"]) == 0
    return out


def test_train_writes_a_model_that_loads_and_predicts_exactly(trained: Path) -> None:
    assert {"model.json", "report.html"} <= {p.name for p in trained.iterdir()}
    doc = json.loads((trained / "model.json").read_text())
    for key in ("architecture", "inputs", "outputs", "teacher", "weights", "biases",
                "training", "dataset", "validation", "nnpid_version"):  # fmt: skip
        assert key in doc
    assert doc["architecture"]["sizes"] == [11, 6, 2]
    assert len(doc["dataset"]["samples_per_round"]) == 2  # the teacher's round and one DAgger
    model = load_model(trained / "model.json")
    config = Config(seed=3)
    settings = replace(config.train, paths=("circle",), disturbances=("nominal",), robots=2)
    data = rollouts(config, settings, 11)
    weights = [np.array(w) for w in doc["weights"]]
    biases = [np.array(b) for b in doc["biases"]]
    again = replace(model, weights=tuple(weights), biases=tuple(biases))
    np.testing.assert_array_equal(model.predict(data.x), again.predict(data.x))
    assert len(doc["validation"]["r2"]) == 2 and doc["validation"]["loss"] > 0
    page = (trained / "report.html").read_text()
    assert page.count('<img src="data:image/png;base64,') == 3  # curves, map, parity
    assert '<meta name="viewport"' in page and '<code class="language-json">' in page


def test_same_seed_gives_a_byte_identical_model(trained: Path, tmp_path: Path) -> None:
    (tmp_path / "tiny.toml").write_text(TINY)
    out = tmp_path / "again"
    assert main(["train", "--out", str(out), "--config", str(tmp_path / "tiny.toml"),
                 "--quiet"]) == 0  # fmt: skip
    assert (out / "model.json").read_bytes() == (trained / "model.json").read_bytes()
    other = tmp_path / "other"
    assert main(["train", "--out", str(other), "--config", str(tmp_path / "tiny.toml"),
                 "--seed", "4", "--quiet"]) == 0  # fmt: skip
    assert (other / "model.json").read_bytes() != (trained / "model.json").read_bytes()


def test_training_reports_every_rollout_and_epoch_without_changing_the_model(
    trained: Path, tmp_path: Path
) -> None:
    (tmp_path / "tiny.toml").write_text(TINY)
    calls: list[tuple[str, float, int]] = []
    model = train(load_config(tmp_path / "tiny.toml"), None, None,
                  lambda *call: calls.append(call), jobs=1)  # fmt: skip
    rounds = [call for call in calls if call[0].startswith("rollouts")]
    assert rounds == [("rollouts 0", 1, 2), ("rollouts 0", 2, 2),
                      ("rollouts 1", 1, 2), ("rollouts 1", 2, 2)]  # fmt: skip
    fits = [call for call in calls if call[0].startswith("fit")]
    assert [c[0] for c in fits] == ["fit 0"] * 3 + ["fit 1"] * 3  # epochs = 3, no stop
    assert [c[1:] for c in fits] == [(e, 3) for e in (1, 2, 3)] * 2
    model[0].save(tmp_path / "model.json")
    assert (tmp_path / "model.json").read_bytes() == (trained / "model.json").read_bytes()


def test_the_data_set_does_not_depend_on_the_worker_processes() -> None:
    config = Config(seed=3)
    settings = replace(config.train, paths=("circle", "s_curve"), disturbances=("nominal",
                       "combined"), random_paths=0, robots=3, stride=4)  # fmt: skip
    one, two = (rollouts(config, settings, 5, jobs=jobs) for jobs in (1, 2))
    for field in ("x", "u_m", "group"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field))
    assert sorted(set(one.group.tolist())) == list(range(4 * 3))  # a group per robot and rollout


def _edit(doc: dict, change: str) -> None:
    """One defect of model.json (the trained fixture's: sizes [11, 6, 2], two layers)."""
    arch, inputs, outputs, teacher = (doc[k] for k in ("architecture", "inputs", "outputs",
                                                        "teacher"))  # fmt: skip
    if change == "version":
        doc["format_version"] = 2
    elif change == "shape":
        doc["weights"][0] = doc["weights"][0][:-1]
    elif change == "nan":
        doc["biases"][-1][0] = float("nan")
    elif change == "sizes":
        arch["sizes"][0] = 5
    elif change == "sizes_float":
        arch["sizes"][1] = 6.0
    elif change == "activation":
        arch["activations"][0] = "relu"
    elif change == "missing":
        del doc["teacher"]
    elif change == "scale":
        inputs["scale"][0] = 0.0
    elif change == "output_scale":
        outputs["scale"][1] = -2.0
    elif change == "offset_shape":
        inputs["offset"].pop()
    elif change == "input_names":
        inputs["names"][0] = "x"
    elif change == "output_names":
        outputs["names"] = ["v", "omega"]
    elif change == "teacher_name":
        teacher["name"] = "kanayama"
    elif change == "gains_key":
        teacher["gains"]["kp"] = 1.0
    elif change == "gains_nan":
        teacher["gains"]["zeta"] = float("nan")
    elif change == "gains_type":
        teacher["gains"]["zeta"] = "fast"
    elif change == "gains_not_an_object":
        teacher["gains"] = [0.9, 30.0]
    elif change == "layers":
        doc["weights"].append(doc["weights"][-1])
    elif change == "non_numeric":
        doc["weights"][0][0][0] = "a"
    else:
        raise AssertionError(change)


@pytest.mark.parametrize(
    ("change", "message"),
    [("version", "format_version: unknown version 2"), ("shape", "weights[0] has shape"),
     ("nan", "biases[1] has a non-finite value"), ("sizes", "architecture.sizes must start"),
     ("sizes_float", "architecture.sizes must be a list of integers"),
     ("activation", "architecture.activations must be 2 names"),
     ("missing", "missing field 'teacher'"), ("scale", "inputs.scale must be positive"),
     ("output_scale", "outputs.scale must be positive"),
     ("offset_shape", "inputs.offset has shape (10,), expected (11,)"),
     ("input_names", "inputs.names must be"), ("output_names", "outputs.names must be"),
     ("teacher_name", "teacher.name: unknown teacher 'kanayama'"),
     ("gains_key", "[teacher.gains] kp: unknown key"),
     ("gains_nan", "teacher.gains.zeta is not finite"),
     ("gains_type", "[teacher.gains] zeta: got 'fast'; expected a number"),
     ("gains_not_an_object", "teacher.gains must be an object"),
     ("layers", "weights must be a list of 2 layers"),
     ("non_numeric", "weights[0] is not an array of numbers")],
)  # fmt: skip
def test_loading_refuses_a_malformed_model_in_one_line(
    trained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], change: str, message: str
) -> None:
    doc = json.loads((trained / "model.json").read_text())
    _edit(doc, change)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="^" + str(bad).replace(".", r"\.")) as info:
        load_model(bad)
    assert message in str(info.value) and "\n" not in str(info.value)
    out = tmp_path / "out"
    code = main(["track", "--points", str(bad), "--controller", "nn_pid_frozen", "--model",
                 str(bad), "--out", str(out), "--quiet"])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err
    assert not out.exists()


def test_loading_refuses_what_is_not_a_model(tmp_path: Path) -> None:
    for text, message in (("{", "not a JSON model file"), ("[]", "not an nnpid-model file")):
        path = tmp_path / "m.json"
        path.write_text(text)
        with pytest.raises(ValueError, match=message):
            load_model(path)


def test_nn_pid_frozen_through_the_command_line(trained: Path, tmp_path: Path) -> None:
    points = tmp_path / "circle.csv"
    points.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in circle_points(1.0, 12)) + "\n")
    out = tmp_path / "track"
    code = main(["track", "--points", str(points), "--controller", "pid_tv,nn_pid_frozen",
                 "--model", str(trained / "model.json"), "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    runs = json.loads((out / "metrics.json").read_text())["runs"]
    assert set(runs) == {"pid_tv", "pid_tv_first_lap", "nn_pid_frozen", "nn_pid_frozen_first_lap",
                         "feedforward", "feedforward_first_lap"}  # fmt: skip
    assert np.isfinite(runs["nn_pid_frozen"]["max_position_error_m"])


def test_nn_pid_frozen_needs_a_model(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    points = tmp_path / "circle.csv"
    points.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in circle_points(1.0, 12)) + "\n")
    code = main(["track", "--points", str(points), "--controller", "nn_pid_frozen",
                 "--out", str(tmp_path / "o"), "--quiet"])  # fmt: skip
    assert code == 2 and "needs a trained model" in capsys.readouterr().err


def test_the_frozen_network_drives_not_the_teacher(circle: Reference) -> None:
    """A network whose last layer is zero commands exactly the feedforward (eq. 9, u_n = 0)."""
    ref = circle
    model = _random_model(np.random.default_rng(4))
    silent = replace(model, weights=(*model.weights[:-1], np.zeros_like(model.weights[-1])))
    start = ref.pose[0] + np.array([0.0, 0.1, 0.1])
    run = simulate(NnFrozen(silent), KinematicPlant(), ref, initial_pose=start)
    np.testing.assert_array_equal(run.v, ref.v)
    np.testing.assert_array_equal(run.omega, ref.omega)
    moved = simulate(NnFrozen(model), KinematicPlant(), ref, initial_pose=start)
    assert not np.allclose(moved.v, ref.v)


def test_train_settings_are_validated() -> None:
    with pytest.raises(ValueError, match=r"paths: got \['nowhere'\]; expected names from paper"):
        TrainSettings(paths=("nowhere",))
    with pytest.raises(ValueError, match="activations: got 1 names; expected 2"):
        TrainSettings(hidden=(4,), activations=("tanh",))


def _warm(model: Model, **changes: object) -> NnPid:
    config = warm_config(replace(NnPidConfig(), **changes), model)  # type: ignore[arg-type]
    return NnPid(config, model=model)


def test_warm_start_commands_what_nn_pid_frozen_commands_then_learns(circle: Reference) -> None:
    """§3: `--model` warm-starts nn_pid: its first command is nn_pid_frozen's on the same state
    (same features, weights, normalisation, anchor), then eq. (10) changes the weights."""
    model = _random_model(np.random.default_rng(5))
    start = circle.pose[0] + np.array([0.0, 0.05, 0.1])
    frozen = simulate(NnFrozen(model), KinematicPlant(), circle, initial_pose=start)
    warm = _warm(model, trust_region=None, learning_rate=0.01)
    run = simulate(warm, KinematicPlant(), circle, initial_pose=start)
    np.testing.assert_allclose(run.v[0], frozen.v[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.omega[0], frozen.omega[0], rtol=0, atol=1e-15)
    assert abs(run.v[0] - circle.v[0]) > 1e-3  # a correction, not the feedforward
    assert warm.n_updates_ == circle.n_samples
    assert not np.allclose(run.extra["params"][-1], run.extra["params"][0])
    frozen_mode = simulate(_warm(model, mode="frozen"), KinematicPlant(), circle,
                           initial_pose=start)  # fmt: skip
    np.testing.assert_allclose(frozen_mode.v[:5], frozen.v[:5], rtol=0, atol=1e-12)


def test_online_anchored_loss_gradient_matches_central_differences() -> None:
    """The online eq. (10) step on the anchored output of "model" inputs (both terms)."""
    rng = np.random.default_rng(6)
    model = _random_model(rng)
    nn = _warm(model)
    nn.reset(2)
    raw = rng.normal(scale=0.1, size=(2, len(INPUTS)))
    target = rng.normal(scale=0.5, size=(2, 2))
    grad_w, grad_b, _ = nn.gradients(raw, target)
    assert_gradients_match_central_differences(  # robot idx[0]'s cost
        [*nn.weights_, *nn.biases_], [*grad_w, *grad_b],
        lambda idx: nn.gradients(raw, target)[2][idx[0]], rtol=1e-5, atol=1e-9,
    )  # fmt: skip


def _first_row(path: Path) -> dict[str, float]:
    with path.open(newline="") as f:
        return {k: float(v) for k, v in next(csv.DictReader(f)).items()}


def test_warm_start_through_the_command_line(trained: Path, tmp_path: Path) -> None:
    """track --model runs nn_pid from the trained weights (11 inputs) beside nn_pid_frozen: from
    an offset start (no supervisor), its first command is nn_pid_frozen's, a correction of the
    feedforward, where a fresh nn_pid (its output layer zero, anchored) commands the feedforward
    alone; the tiny model corrects by (3.0e-5 m/s, 2.2e-4 rad/s), the teacher by (0.18, 2.0)."""
    points = tmp_path / "circle.csv"
    points.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in circle_points(1.0, 12)) + "\n")
    (tmp_path / "c.toml").write_text(
        '[plant]\nscenario = "offset"\n[nn_pid]\ntrust_region = false\n'
    )
    out = tmp_path / "o"
    code = main(["track", "--points", str(points), "--controller", "nn_pid,nn_pid_frozen",
                 "--model", str(trained / "model.json"), "--config", str(tmp_path / "c.toml"),
                 "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    warm, frozen = (_first_row(out / f"run_{name}.csv") for name in ("nn_pid", "nn_pid_frozen"))
    assert warm["e_y_m"] != 0 or warm["e_x_m"] != 0  # off the path
    for signal in ("v_mps", "omega_radps", "u_n_v_mps", "u_n_omega_radps"):
        assert abs(warm[signal] - frozen[signal]) <= 1e-15, signal
    correction = np.array(
        [warm["v_d_mps"] - warm["v_mps"], warm["omega_d_radps"] - warm["omega_radps"]]
    )
    assert np.all(np.abs(correction) > 1e-5)  # not the feedforward a fresh network commands
    assert abs(warm["u_m_omega_radps"] - warm["u_omega_radps"]) > 0.1  # nor the teacher's


def test_bench_with_a_model_has_nn_pid_frozen_rows(trained: Path, tmp_path: Path) -> None:
    """bench --model: nn_pid_frozen runs in every cell (beside pid_tv here), as the model, not
    as the teacher nor as the feedforward baseline that runs beside it: its errors differ from
    both (the tiny fixture model tracks badly)."""
    out = tmp_path / "bench"
    code = main(["bench", "--out", str(out), "--runs", "1", "--paths", "circle",
                 "--disturbances", "nominal,offset", "--controllers", "pid_tv,nn_pid_frozen",
                 "--model", str(trained / "model.json"), "--quiet"])  # fmt: skip
    assert code == 0
    with (out / "results.csv").open(newline="") as f:
        delta = {(r["disturbance"], r["controller"]): float(r["max_position_error_m"])
                 for r in csv.DictReader(f) if r["path"] == "circle"}  # fmt: skip
    for disturbance in ("nominal", "offset"):
        frozen = delta[(disturbance, "nn_pid_frozen")]
        others = (delta[(disturbance, "pid_tv")], delta[(disturbance, "feedforward")])
        assert np.isfinite(frozen) and frozen not in others, disturbance
