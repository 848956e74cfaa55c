"""The one plotting style of nnpid: matplotlib's object API on the Agg canvas, no pyplot state.

Every figure of a report is made by :func:`new_figure` (a ``Figure`` with its Agg canvas: the
backend is chosen here, once) and written by :func:`save_png`, which lays the figure out once
and draws it once (``savefig`` on a figure with a layout engine, even the placeholder that
``set_layout_engine("none")`` leaves, draws it twice: once to lay it out, once to render), with
no metadata, so the same data gives byte-identical files; :func:`png_bytes` gives the same PNG
in memory. The PNG is RGB where the figure is opaque (every pixel's alpha 255: the same decoded
colours, a quarter less to compress) and zlib level PNG_COMPRESS_LEVEL, as measured in
docs/outputs.md ("The figures": the time and the sizes).
"""

from __future__ import annotations

import io
from pathlib import Path

from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

DPI = 110
PNG_COMPRESS_LEVEL = 1  # zlib: fastest; Pillow's default 6 is 1.5x slower for 7 % smaller files
OPAQUE = 255


def new_figure(size: tuple[float, float], dpi: float = DPI, constrained: bool = True) -> Figure:
    """A figure of `size` inches at `dpi` on its own Agg canvas (constrained layout)."""
    fig = Figure(figsize=size, dpi=dpi, layout="constrained" if constrained else None)
    FigureCanvasAgg(fig)
    return fig


def png_bytes(fig: Figure) -> bytes:
    """Lay `fig` out once, then draw it once into a PNG at its own dpi, with no metadata (RGB
    when every pixel is opaque)."""
    engine = fig.get_layout_engine()
    if engine is not None:
        engine.execute(fig)
        # no engine at all, whatever the rc says
        with rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)
    canvas = fig.canvas
    if not isinstance(canvas, FigureCanvasAgg):  # not an assert: it must hold under -O too
        raise TypeError(f"png_bytes draws on Agg (new_figure's), not {type(canvas).__name__}")
    canvas.draw()
    image = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw",
                             "RGBA", 0, 1)  # fmt: skip
    if image.getchannel("A").getextrema()[0] == OPAQUE:
        image = image.convert("RGB")
    buffer = io.BytesIO()
    image.save(buffer, format="png", dpi=(fig.dpi, fig.dpi), compress_level=PNG_COMPRESS_LEVEL)
    return buffer.getvalue()


def save_png(fig: Figure, path: Path) -> Path:
    """`fig` written as the PNG `path` (:func:`png_bytes`)."""
    Path(path).write_bytes(png_bytes(fig))
    return Path(path)
