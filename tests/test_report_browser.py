"""report.html of `reproduce`, `track` and `bench` opened in a real headless Chromium.

Debian's chromium (/usr/bin/chromium) driven by Playwright, never a downloaded browser. Each page
is loaded at 1280 and 390 px wide and fails on a console error, a broken image, a request for
anything but the file itself and its data URIs, or a table (its visible box) or the page wider
than the viewport; screenshots are saved under the test's temporary folder. Without Chromium the
test skips, unless NNPID_REQUIRE_BROWSER is set (.ci/run sets it): then it fails.
"""

from __future__ import annotations

import math
import os
import re
import shutil
from pathlib import Path
from typing import Any

import pytest

from nnpid.cli import main

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
WIDTHS = (1280, 390)
CSV = "x,y\n0,0\n1,0.4\n2,0\n3,-0.4\n4,0\n"
# One lap sampled every 0.5 s: the paper's experiment, small.
COARSE = "laps = 2\n[timing]\ndt = 0.5\n"
LAYOUT = """() => {
  const width = window.innerWidth;
  const wide = [...document.querySelectorAll('.table-wrap, table')]
    .filter(t => !t.closest('.table-wrap') || t.classList.contains('table-wrap'))
    .filter(t => t.getBoundingClientRect().right > width + 1).length;
  const broken = [...document.images].filter(i => !i.complete || i.naturalWidth === 0).length;
  return {wide, broken, images: document.images.length,
          page: document.documentElement.scrollWidth - width};
}"""


def _browser_available() -> bool:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return False
    return shutil.which(CHROMIUM) is not None


if not _browser_available():
    if os.environ.get("NNPID_REQUIRE_BROWSER"):
        raise RuntimeError(f"NNPID_REQUIRE_BROWSER is set but {CHROMIUM} or playwright is missing")
    pytest.skip(f"no Chromium at {CHROMIUM} or no playwright: browser test skipped",
                allow_module_level=True)  # fmt: skip

from playwright.sync_api import sync_playwright  # noqa: E402


@pytest.fixture(scope="module")
def reports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("reports")
    (root / "path.csv").write_text(CSV)
    (root / "coarse.toml").write_text(COARSE)
    commands = {
        "reproduce": ["reproduce", "--config", str(root / "coarse.toml"), "--jobs", "1"],
        "track": [
            "track",
            "--points",
            str(root / "path.csv"),
            "--controller",
            "pid_tv,nn_pid",
            "--animate",
            "--jobs",
            "1",
        ],  # fmt: skip
        "bench": [
            "bench",
            "--runs",
            "2",
            "--paths",
            "circle",
            "--disturbances",
            "nominal",
            "--controllers",
            "pid_tv,nn_pid",
            "--no-throughput",
        ],  # fmt: skip
    }
    pages = {}
    for name, args in commands.items():
        out = root / name
        assert main([*args, "--out", str(out), "--quiet"]) == 0, name
        pages[name] = out / "report.html"
    return pages


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("name", ["reproduce", "track", "bench"])
def test_report_renders_in_chromium(
    name: str, width: int, reports: dict[str, Path], tmp_path: Path
) -> None:
    url = reports[name].as_uri()
    errors: list[str] = []
    requests: list[str] = []
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM, headless=True, args=FLAGS
        )
        try:
            page = context.new_page()
            page.set_viewport_size({"width": width, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(url, wait_until="load")
            layout = page.evaluate(LAYOUT)
            page.screenshot(path=str(tmp_path / f"{name}_{width}.png"))
            orders = _sorted_by_a_click(page)
        finally:
            context.close()
    assert errors == []
    assert [u for u in requests if u != url and not u.startswith("data:")] == []
    assert layout["broken"] == 0 and layout["images"] >= 1, layout
    assert layout["wide"] == 0 and layout["page"] <= 0, layout
    assert (tmp_path / f"{name}_{width}.png").stat().st_size > 0
    (up, ascending), (down, descending) = orders
    assert (up, down) == ("ascending", "descending")
    assert ascending == sorted(ascending) and descending == sorted(ascending, reverse=True)


def _sorted_by_a_click(page: Any) -> list[tuple[str, list[tuple[int, float | str]]]]:
    """Click the second column's header of the first sortable table with two rows or more,
    twice: each time its aria-sort and the column's sort keys, in the order shown."""
    table = page.locator("table.sortable", has=page.locator("tbody tr:nth-child(2)")).first
    header = table.locator("thead th").nth(1)
    orders = []
    for _ in range(2):
        header.click()
        cells = table.locator("tbody tr td:nth-child(2)").all_text_contents()
        orders.append((header.get_attribute("aria-sort") or "", [_key(c) for c in cells]))
    return orders


def _key(text: str) -> tuple[int, float | str]:
    """The page's sort key of a cell (its script's parseFloat: a leading number, ∞ included)
    with numbers before text."""
    text = text.strip().replace("\u2212", "-").replace(",", "")
    if text.startswith("\u221e"):
        return (0, math.inf)
    number = re.match(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?", text)
    return (0, float(number.group())) if number else (1, text.lower())
