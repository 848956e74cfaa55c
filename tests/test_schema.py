"""docs/configuration.md is the page nnpid.schema writes from the configuration's classes."""

from __future__ import annotations

from pathlib import Path

from nnpid.schema import markdown

PAGE = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


def test_the_committed_page_is_the_generated_one() -> None:
    """If this fails: python -m nnpid.schema > docs/configuration.md"""
    assert PAGE.read_text(encoding="utf-8") == markdown()


def test_the_page_shows_each_keys_default_and_range() -> None:
    page = markdown()
    assert "zeta = 0.9  # a number > 0\n" in page
    assert "horizon = 15  # an integer >= 1 and <= 100\n" in page
    assert "t_i = 10.0  # a number > 0 (or false)\n" in page
    assert "law = \"paper\"  # 'paper' or 'profile'\n" in page
