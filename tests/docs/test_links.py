"""Every relative link of README.md and docs/**/*.md points at a file or folder that exists."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCED = re.compile(r"^ *```.*?^ *```", re.S | re.M)


def links(path: Path) -> list[str]:
    """The relative targets of a page's markdown links, outside fenced blocks, anchors dropped."""
    text = FENCED.sub("", path.read_text())
    targets = [m.group(1).split("#", 1)[0] for m in LINK.finditer(text)]
    return [t for t in targets if t and not re.match(r"^[a-z][a-z0-9+.-]*:", t)]


PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def test_the_link_reader_skips_urls_anchors_and_code():
    page = ROOT / "README.md"
    assert "docs/getting-started.md" in links(page)
    assert not [t for t in links(page) if t.startswith("http")]


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_relative_links_resolve(page: Path):
    missing = [t for t in links(page) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing {missing}"
