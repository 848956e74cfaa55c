"""The trained network (learning/model.py) as an ONNX graph, opset 17.

Input ``raw`` (N, 11): the model's raw inputs in the order of ``learning.model.INPUTS``; output
``u_n`` (N, 2): u_n = s_u · (N(x) − N(x₀)) in m/s and rad/s, before any clipping, exactly
:meth:`Model.predict`. x = (raw − offset)/scale; x₀ the same with the nine error inputs zeroed
(the anchor). Eq. (8) layer by layer: MatMul by Wᵀ, Add b, then the activation — f1 (bipolar)
as Tanh(n/2) (Mul 0.5, Tanh), the logistic as Sigmoid, tanh as Tanh, linear as nothing.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from nnpid.learning.model import INPUTS, N_ERROR_INPUTS, OUTPUTS, Model

OPSET = 17
DTYPES = {"float32": (np.float32, TensorProto.FLOAT), "float64": (np.float64, TensorProto.DOUBLE)}


def to_onnx(model: Model, dtype: str = "float32") -> onnx.ModelProto:
    """The checked ONNX model of `model`'s forward pass in `dtype` ("float32" or "float64")."""
    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    np_type, onnx_type = DTYPES[dtype]
    consts: list[onnx.TensorProto] = []

    def const(name: str, value: np.ndarray | float) -> str:
        consts.append(numpy_helper.from_array(np.asarray(value, dtype=np_type), name))
        return name

    mask = np.zeros(len(INPUTS))
    mask[N_ERROR_INPUTS:] = 1.0
    nodes = [
        helper.make_node("Mul", ["raw", const("anchor_mask", mask)], ["raw0"]),
        helper.make_node("Sub", ["raw", const("offset", model.input_offset)], ["shift"]),
        helper.make_node("Div", ["shift", const("scale", model.input_scale)], ["x"]),
        helper.make_node("Sub", ["raw0", "offset"], ["shift0"]),
        helper.make_node("Div", ["shift0", "scale"], ["x0"]),
    ]
    if "bipolar" in model.network.activations:
        const("half", 0.5)
    layers = [
        (const(f"W{m}T", w.T), const(f"b{m}", b), act)
        for m, (w, b, act) in enumerate(
            zip(model.weights, model.biases, model.network.activations, strict=True), start=1
        )
    ]
    tops = []
    for branch in ("x", "x0"):
        a = branch
        for m, (w, b, act) in enumerate(layers, start=1):
            n = f"{branch}_n{m}"
            nodes += [helper.make_node("MatMul", [a, w], [f"{n}_w"]),
                      helper.make_node("Add", [f"{n}_w", b], [n])]  # fmt: skip
            a = _activation(nodes, act, n)
        tops.append(a)
    nodes += [
        helper.make_node("Sub", tops, ["difference"]),
        helper.make_node(
            "Mul", ["difference", const("output_scale", model.output_scale)], ["u_n"]
        ),  # fmt: skip
    ]
    graph = helper.make_graph(
        nodes,
        "nnpid_network",
        [helper.make_tensor_value_info("raw", onnx_type, ["N", len(INPUTS)])],
        [helper.make_tensor_value_info("u_n", onnx_type, ["N", len(OUTPUTS)])],
        initializer=consts,
        doc_string="u_n = output_scale * (N(x) - N(x0)); inputs: " + ", ".join(INPUTS),
    )
    proto = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="nnpid"
    )
    proto.ir_version = 8  # the oldest IR that carries opset 17: readable by older runtimes too
    onnx.checker.check_model(proto, full_check=True)
    return proto


def _activation(nodes: list[onnx.NodeProto], name: str, n: str) -> str:
    if name == "linear":
        return n
    out = f"{n}_a"
    if name == "bipolar":  # f1(n) = (1 - e^-n)/(1 + e^-n) = tanh(n/2)
        nodes += [helper.make_node("Mul", [n, "half"], [f"{n}_half"]),
                  helper.make_node("Tanh", [f"{n}_half"], [out])]  # fmt: skip
    elif name == "logistic":
        nodes.append(helper.make_node("Sigmoid", [n], [out]))
    elif name == "tanh":
        nodes.append(helper.make_node("Tanh", [n], [out]))
    else:
        raise ValueError(f"activation {name!r} has no ONNX form")
    return out
