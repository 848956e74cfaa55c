"""``report.md`` and a self-contained, deterministic ``report.html`` of a reproduction.

The report is written once as markdown; the HTML is that markdown through a tiny converter
(:func:`markdown_to_html`: headings, paragraphs, bullet and numbered lists, inline code, bold,
pipe tables, images) with every figure embedded as a base64 data URI. No external resources,
no timestamps: the same inputs give byte-identical files.
"""

from __future__ import annotations

import base64
import mimetypes
import os
import re
from collections.abc import Mapping, Sequence
from html import escape
from pathlib import Path

from nnpid.experiment import (
    DISCRIMINATING_DISTURBANCE,
    DISCRIMINATING_OFFSET,
    PAPER,
    Reproduction,
    Spread,
)
from nnpid.metrics import Metrics
from nnpid.report.tables import (
    MISSING,
    discrimination,
    md_table,
    metrics_markdown,
    primary_name,
    spread_markdown,
    table3_markdown,
)

TITLE = (
    "nnpid — reproduction of “Design of neural network-PID controller for trajectory "
    "tracking of differential drive mobile robot”"
)
# stem -> (the paper's caption, what our figure shows)
CAPTIONS: dict[str, tuple[str, str]] = {
    "fig03_desired_trajectory": (
        "Figure 3. The desired trajectory of DDMR",
        "the NURBS path through the interpolation points A1–A14 of Table 2, with the Table 3 "
        "points (start, direction changes, end) numbered",
    ),
    "fig04_cost": (
        "Figure 4. The cost function value",
        "E = ½‖u_m − u_n‖² (eq. 11) of every NN run over all laps on a log scale, laps marked",
    ),
    "fig05_biases": (
        "Figure 5. Update bias vector b in real-time of NN with: (a) hidden layer 1, "
        "(b) hidden layer 2 and (c) hidden layer 3",
        "the biases b1, b2, b3 of our network over all laps",
    ),
    "fig06_weights_layer3": (
        "Figure 6. Update weight W in real-time of hidden layer 3",
        "every entry of W3 (output layer) over all laps",
    ),
    "fig07a_weights_layer1": (
        "Figure 7a. Update weights W in real-time with: hidden layer 1",
        "every entry of W1 over all laps",
    ),
    "fig07b_weights_layer2": (
        "Figure 7b. Update weights W in real-time with: hidden layer 2",
        "every entry of W2 over all laps",
    ),
    "fig08_tracking": (
        "Figure 8. The moving trajectory tracking of the DDMR",
        "the desired path (orange) against every evaluated controller, the reported NN-PID lap "
        "in bold blue, with a zoom on its largest position error",
    ),
    "fig09_errors": (
        "Figure 9. Position and posture error of DDMR",
        "e_x, e_y (mm) and e_θ (rad) of the reported lap, baselines faint, Table 3 points dashed",
    ),
    "fig10_velocities": (
        "Figure 10. The linear and angular velocities of the DDMR",
        "commanded V, Ω (blue) against the feedforward V_d, Ω_d (red) over the reported lap",
    ),
    "fig11_velocity_errors": (
        "Figure 11. The errors in linear and angular velocity",
        "V − V_d and Ω − Ω_d over the reported lap with the paper's bounds 0.004 m/s and "
        "0.0007 rad/s dash-dotted",
    ),
    "fig12_wheel_speeds": (
        "Figure 12. The angular velocities of differential wheels",
        "desired (red) and realised (blue) speeds of the left and right wheels",
    ),
}
CSS = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em;
       line-height: 1.45; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; }
th { background: #eee; }
code { background: #f3f3f3; padding: 0 0.2em; }
figure { margin: 1.5em 0; }
img { max-width: 100%; height: auto; }
"""


# --- content -------------------------------------------------------------------------------------


HEADLINE = (
    ("max position error δ (mm)", 1e3, "max_position_error_m", "max_position_error_m"),
    (r"max heading error \|e_θ\| (rad)", 1, "max_heading_error_rad", "max_heading_error_rad"),
    (
        r"max linear velocity error \|V − V_d\| (m/s)",
        1,
        "max_linear_velocity_error_mps",
        "max_linear_velocity_error_mps",
    ),
    (
        r"max angular velocity error \|Ω − Ω_d\| (rad/s)",
        1,
        "max_angular_velocity_error_radps",
        "max_angular_velocity_error_radps",
    ),
    ("wheel speed error (rad/s)", 1, "wheel_speed_error_radps", "max_wheel_speed_error_radps"),
)


def _headline_rows(ours: Metrics | None, spread: Spread | None, n_points: int) -> list[list[str]]:
    """'Paper vs nnpid' rows: quantity, paper, ours (seed), min / median / max over the seeds,
    whether the worst seed is within the paper's bound and by how much it misses."""
    rows = []
    for label, scale, paper_key, ours_key in HEADLINE:
        paper = PAPER[paper_key] * scale
        value = MISSING if ours is None else f"{getattr(ours, ours_key) * scale:.4g}"
        if spread is None:
            rows.append([label, f"{paper:.4g}", value, MISSING, MISSING])
            continue
        lo, mid, hi = (scale * v for v in spread.stats(ours_key))
        within = "yes" if hi <= paper else f"no ({hi / paper:.2g}× the paper's)"
        rows.append([label, f"{paper:.4g}", value, f"{lo:.4g} / {mid:.4g} / {hi:.4g}", within])
    rows.append(
        ["reference points (one lap)", str(PAPER["n_points"]), str(n_points), MISSING, MISSING]
    )
    return rows


def _headline(repro: Reproduction) -> str:
    name = primary_name(repro)
    ours = None if name is None else repro.evaluations[name].metrics
    spread = repro.spreads.get("ideal", {}).get(name or "")
    rows = _headline_rows(ours, spread, repro.reference.n_samples)
    n = len(spread.seeds) if spread else 0
    header = ["quantity", "paper", "nnpid (this seed)", f"min / median / max over {n} seeds",
              "worst seed within paper's"]  # fmt: skip
    table = md_table(header, "lrrrl", rows)
    which = "no evaluation" if name is None else f"the last (trained) lap of `{name}`"
    note = (
        f"Ours: maxima over {which}. The paper states δV and δΩ at the direction-change points "
        "and δ, e_θ as overall bounds (§5.2)."
    )
    if name == "nn_pid_paper":
        note += (
            " `nn_pid_paper` is the paper as written: global-frame error e (eq. 3) in, unscaled; "
            "the prediction made before the step's update drives; one eq. (10) step per sample; "
            "no supervisor; the paper's literal feedforward (V_d of eq. 13, Ω_d = V_d κ of eqs. "
            "14–15), against which its velocity errors are measured."
        )
    return table + "\n\n" + note


def _setup(repro: Reproduction) -> str:
    ref = repro.reference
    runs = ", ".join(f"`{n}`" for n in repro.evaluations) or MISSING
    return (
        f"Reference: {ref.n_samples} samples at Δt = {ref.dt:g} s over {ref.duration:.1f} s, "
        f"path length {ref.length:.3f} m. Evaluations: {runs}."
    )


def _ideal_note(repro: Reproduction) -> str:
    return (
        f"Seed of the networks: one run each, on the {repro.plant.label} plant, the robot "
        "starting on the path. NAME_first_lap is lap 1, NAME the last lap (the same window for "
        "every controller), NAME_online_frozen one more lap of the learned network alone. Teacher "
        "share: ‖u − u_m‖/‖u_m‖ of the applied command against the teacher's for the same state "
        "(0 means the teacher's command was applied); prediction error: ‖u_n − u_m‖ before the "
        "step's update (m/s and rad/s); clipped: steps on which the supervisor changed the "
        "network's command. `feedforward_paper` is feedforward alone on the paper's literal "
        "(V_d, Ω_d), the trivial baseline of `nn_pid_paper`."
    )


def _discriminating(repro: Reproduction) -> list[str]:
    if not repro.discriminating:
        return []
    lateral, heading = DISCRIMINATING_OFFSET
    return [
        "## Discriminating scenario: metrics of every evaluation",
        f"The same path and robot, starting {lateral:g} m and {heading:g} rad off the path, on "
        f"the kinematic plant with the standard suite's `{DISCRIMINATING_DISTURBANCE}` "
        "disturbance (mismatch, slip, wheel dynamics, jitter, latency, odometry noise).",
        metrics_markdown(repro.discriminating, paper=False).strip(),
        discrimination(repro.discriminating),
    ]


def _spreads(repro: Reproduction) -> list[str]:
    out = []
    for scenario, spreads in repro.spreads.items():
        if spreads:
            seeds = next(iter(spreads.values())).seeds
            out += [
                f"## Over seeds {seeds[0]}–{seeds[-1]}: {scenario} scenario",
                "Robot i of one batch has network seed i; the disturbance draws of the batch "
                "come from the first seed. The single-seed rows above are the first robot.",
                spread_markdown(spreads),
            ]
    return out


def _relative(path: Path, out_dir: Path) -> str:
    """`path` relative to the report folder, with forward slashes."""
    return Path(os.path.relpath(Path(path).resolve(), Path(out_dir).resolve())).as_posix()


def _figure_order(figures: Mapping[str, Path]) -> list[str]:
    known = [stem for stem in CAPTIONS if stem in figures]
    return known + sorted(stem for stem in figures if stem not in CAPTIONS)


def _caption(stem: str) -> str:
    if stem not in CAPTIONS:
        return stem
    paper, ours = CAPTIONS[stem]
    return f"**{paper}** (paper) — ours shows {ours}."


def _figures_section(figures: Mapping[str, Path], out_dir: Path) -> str:
    """Each figure as an image line (alt: the paper's caption) followed by its caption."""
    blocks = []
    for stem in _figure_order(figures):
        alt = CAPTIONS[stem][0] if stem in CAPTIONS else stem
        blocks.append(f"![{alt}]({_relative(figures[stem], out_dir)})\n\n{_caption(stem)}")
    return "\n\n".join(blocks)


def report_markdown(
    repro: Reproduction, figures: Mapping[str, Path], out_dir: Path, notes: str = ""
) -> str:
    """The report as markdown; figures are referenced relative to `out_dir`."""
    sections = [
        f"# {TITLE}",
        _setup(repro),
        "## Paper vs nnpid",
        _headline(repro),
        "## Ideal scenario: metrics of every evaluation",
        _ideal_note(repro),
        metrics_markdown(repro.evaluations).strip(),
        discrimination(repro.evaluations),
        *_discriminating(repro),
        *_spreads(repro),
        "## Table 3 — position error at the direction changes",
        table3_markdown(repro).strip(),
        "## Figures",
        _figures_section(figures, out_dir),
    ]
    if notes.strip():
        sections.append(notes.strip())
    return "\n\n".join(s for s in sections if s) + "\n"


# --- markdown -> HTML ----------------------------------------------------------------------------

_HEADING = re.compile(r"(#{1,6})\s+(.*)")
_IMAGE = re.compile(r"!\[([^\]]*)\]\(([^)\s]+)\)")
_BULLET = re.compile(r"[-*+]\s+(.*)")
_ORDERED = re.compile(r"\d+[.)]\s+(.*)")
_RULE_CELL = re.compile(r":?-+:?")
_STRONG = re.compile(r"\*\*(.+?)\*\*")
_EM = re.compile(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])")


def _inline(text: str) -> str:
    """Escaped text with `code`, **bold** and *emphasis*; markdown's \\| and \\* unescaped."""
    parts = text.split("`")
    if len(parts) % 2 == 0:  # an unmatched backtick is literal
        parts[-2:] = ["`".join(parts[-2:])]
    out = []
    for i, part in enumerate(parts):
        if i % 2:
            out.append(f"<code>{escape(part)}</code>")
        else:
            html = _EM.sub(r"<em>\1</em>", _STRONG.sub(r"<strong>\1</strong>", escape(part)))
            out.append(html.replace("\\|", "|").replace("\\*", "*"))
    return "".join(out)


def _cells(line: str) -> list[str]:
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip() for c in re.split(r"(?<!\\)\|", body)]


def _table(lines: Sequence[str]) -> str:
    rows = [_cells(line) for line in lines]
    header: list[str] = []
    align: list[str] = []
    if len(rows) > 1 and all(_RULE_CELL.fullmatch(c) for c in rows[1]):
        header, rule, rows = rows[0], rows[1], rows[2:]
        align = ["right" if c.endswith(":") and not c.startswith(":") else "" for c in rule]

    def cell(tag: str, i: int, text: str) -> str:
        style = f' style="text-align:{align[i]}"' if i < len(align) and align[i] else ""
        return f"<{tag}{style}>{_inline(text)}</{tag}>"

    out = ["<table>"]
    if header:
        out.append("<thead><tr>" + "".join(cell("th", i, c) for i, c in enumerate(header)))
        out[-1] += "</tr></thead>"
    out.append("<tbody>")
    out += ["<tr>" + "".join(cell("td", i, c) for i, c in enumerate(r)) + "</tr>" for r in rows]
    out.append("</tbody></table>")
    return "\n".join(out)


def _list(items: Sequence[str], ordered: bool) -> str:
    tag = "ol" if ordered else "ul"
    return f"<{tag}>\n" + "\n".join(f"<li>{_inline(i)}</li>" for i in items) + f"\n</{tag}>"


def _image(alt: str, src: str, images: Mapping[str, str]) -> str:
    """A figure embedded from `images` (src -> data URI); unknown sources become their alt text."""
    if src not in images:
        return f"<p><em>[image: {escape(alt)}]</em></p>"
    return f'<figure><img src="{images[src]}" alt="{escape(alt)}"></figure>'


def _starts_block(line: str) -> bool:
    s = line.strip()
    return bool(
        not s
        or _HEADING.fullmatch(s)
        or _IMAGE.fullmatch(s)
        or s.startswith("|")
        or _BULLET.fullmatch(s)
        or _ORDERED.fullmatch(s)
    )


def _take_list(lines: Sequence[str], i: int, item: re.Pattern[str]) -> tuple[list[str], int]:
    """Items of the list starting at line i (indented lines continue an item); next line."""
    items: list[str] = []
    while i < len(lines) and lines[i].strip():
        match = item.fullmatch(lines[i].strip())
        if match:
            items.append(match.group(1))
        elif lines[i][:1].isspace() and items:
            items[-1] += " " + lines[i].strip()
        else:
            break
        i += 1
    return items, i


def markdown_to_html(text: str, images: Mapping[str, str] | None = None) -> str:
    """The small markdown subset the report uses, as HTML; `images` maps src -> data URI."""
    lines = text.splitlines()
    blocks: list[str] = []
    i = 0
    while i < len(lines):
        s = lines[i].strip()
        if not s:
            i += 1
        elif heading := _HEADING.fullmatch(s):
            level = len(heading.group(1))
            blocks.append(f"<h{level}>{_inline(heading.group(2))}</h{level}>")
            i += 1
        elif image := _IMAGE.fullmatch(s):
            blocks.append(_image(image.group(1), image.group(2), images or {}))
            i += 1
        elif s.startswith("|"):
            start = i
            while i < len(lines) and lines[i].strip().startswith("|"):
                i += 1
            blocks.append(_table(lines[start:i]))
        elif _BULLET.fullmatch(s) or _ORDERED.fullmatch(s):
            ordered = not _BULLET.fullmatch(s)
            items, i = _take_list(lines, i, _ORDERED if ordered else _BULLET)
            blocks.append(_list(items, ordered))
        else:
            start = i
            i += 1
            while i < len(lines) and not _starts_block(lines[i]):
                i += 1
            paragraph = " ".join(line.strip() for line in lines[start:i])
            blocks.append(f"<p>{_inline(paragraph)}</p>")
    return "\n".join(blocks)


# --- files ---------------------------------------------------------------------------------------


def _data_uri(path: Path) -> str:
    mime = mimetypes.guess_type(path.name)[0] or "application/octet-stream"
    return f"data:{mime};base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _page(body: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{escape(TITLE)}</title>\n<style>{CSS}</style>\n</head>\n"
        f"<body>\n{body}\n</body>\n</html>\n"
    )


def write_report(
    repro: Reproduction, figures: dict[str, Path], out_dir: Path, notes: str = ""
) -> tuple[Path, Path]:
    """Write ``report.md`` and self-contained ``report.html`` into `out_dir`; returns both paths.

    figures: {stem: png path} as returned by :func:`nnpid.report.figures.write_figures`.
    notes: markdown appended as given (e.g. the 'where and why we differ' section, with its
    own heading).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    markdown = report_markdown(repro, figures, out_dir, notes)
    images = {_relative(path, out_dir): _data_uri(path) for path in figures.values()}
    md_path, html_path = out_dir / "report.md", out_dir / "report.html"
    md_path.write_text(markdown, encoding="utf-8")
    html_path.write_text(_page(markdown_to_html(markdown, images)), encoding="utf-8")
    return md_path, html_path
