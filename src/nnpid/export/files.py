"""`nnpid export`: write a trained model as JSON, ONNX or C99 into a folder."""

from __future__ import annotations

from pathlib import Path

from nnpid.failures import BadInput
from nnpid.learning.model import Model
from nnpid.names import EXPORT_FORMATS as FORMATS
from nnpid.robot import Robot

PRECISIONS = {"double": ("float64", "double"), "single": ("float32", "float")}


def write_export(
    model: Model, fmt: str, out: Path, dt: float, robot: Robot, precision: str = "double"
) -> list[Path]:
    """The files of format `fmt` for `model` in folder `out` (control period `dt`, `robot`'s
    wheel limit for C); returns them. ValueError names a bad format or precision."""
    if fmt not in FORMATS:
        raise ValueError(f"--format: unknown {fmt!r} (one of {', '.join(FORMATS)})")
    if precision not in PRECISIONS:
        raise ValueError(f"--precision: unknown {precision!r} (one of {', '.join(PRECISIONS)})")
    onnx_type, c_type = PRECISIONS[precision]
    if fmt == "json":
        path = out / "model.json"
        model.save(path)
        return [path]
    if fmt == "onnx":
        try:  # the optional ONNX stack (pip install "nnpid[export]") only when asked for
            import onnx

            from nnpid.export.onnx_graph import to_onnx
        except ImportError:
            raise BadInput(
                '--format onnx needs the onnx package: pip install "nnpid[export]"'
            ) from None

        path = out / "model.onnx"
        onnx.save(to_onnx(model, onnx_type), path)
        return [path]
    from nnpid.export.c_source import c_files

    paths = []
    for name, text in c_files(model, dt, robot, c_type).items():
        (out / name).write_text(text)
        paths.append(out / name)
    return paths
