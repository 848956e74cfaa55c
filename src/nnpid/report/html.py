"""A markdown report as one self-contained, deterministic HTML page.

The markdown is rendered by markdown-it-py (CommonMark with pipe tables, raw HTML off) into the
Jinja2 template templates/page.html.j2 (viewport, styles, a tiny inline script that sorts a
table by the column whose header is clicked). Every image and animation the markdown references
is embedded as a data URI; a reference to anything else becomes its alt text, so the page loads
nothing from anywhere. No timestamps: the same inputs give byte-identical files.
"""

from __future__ import annotations

import base64
import mimetypes
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from jinja2 import Environment, PackageLoader, StrictUndefined
from markdown_it import MarkdownIt
from markdown_it.token import Token
from markupsafe import Markup, escape

_TEMPLATES = Environment(
    loader=PackageLoader("nnpid.report", "templates"),
    autoescape=True,
    undefined=StrictUndefined,
    keep_trailing_newline=True,
)


def data_uri(path: Path) -> str:
    """The file at `path` as a data URI (its type from its suffix)."""
    mime = mimetypes.guess_type(Path(path).name)[0] or "application/octet-stream"
    return f"data:{mime};base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _renderer(media: Mapping[str, str]) -> MarkdownIt:
    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    rules = md.add_render_rule

    def table_open(self: Any, tokens: Sequence[Token], idx: int, options: Any, env: Any) -> str:
        return '<div class="table-wrap"><table class="sortable">\n'

    def table_close(self: Any, tokens: Sequence[Token], idx: int, options: Any, env: Any) -> str:
        return "</table></div>\n"

    def image(self: Any, tokens: Sequence[Token], idx: int, options: Any, env: Any) -> str:
        token = tokens[idx]
        src = str(token.attrGet("src") or "")
        alt = escape(self.renderInlineAsText(token.children or [], options, env))
        if src not in media:
            return f"<em>[{alt}]</em>"
        if media[src].startswith("data:video/"):
            return f'<video src="{media[src]}" title="{alt}" controls loop muted></video>'
        return f'<img src="{media[src]}" alt="{alt}">'

    rules("table_open", table_open)
    rules("table_close", table_close)
    rules("image", image)
    return md


def markdown_to_html(text: str, media: Mapping[str, str] | None = None) -> str:
    """`text` (CommonMark with pipe tables) as HTML; `media` maps an image's src to the data URI
    embedded in its place (images elsewhere become their alt text)."""
    html: str = _renderer(media or {}).render(text)
    return html


def write_html(markdown: str, title: str, media: Mapping[str, Path | bytes], path: Path) -> Path:
    """Write `markdown` as the page `path`, embedding `media` (src in the markdown -> the file,
    or a PNG's bytes)."""
    uris = {
        src: data_uri(item) if isinstance(item, Path) else _png_uri(item)
        for src, item in media.items()
    }
    body = Markup(markdown_to_html(markdown, uris))
    page = _TEMPLATES.get_template("page.html.j2").render(title=title, body=body)
    Path(path).write_text(page, encoding="utf-8")
    return Path(path)


def _png_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
