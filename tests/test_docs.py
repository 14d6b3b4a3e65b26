"""The README stays short and every page it sends a reader to exists.

README words are counted without the generated results block (between ``<!-- results:start -->``
and ``<!-- results:end -->``, written by ``unav readme`` from ``paper_tables/``): the prose a
newcomer reads is at most 1,500 words.
"""

from __future__ import annotations

import re
from pathlib import Path

from unav_core.report.readme import END, START

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = [README, ROOT / "benchmarks" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def prose_words(text: str) -> int:
    """Words of ``text`` outside the generated results block."""
    if START in text:
        text = text[:text.index(START)] + text[text.index(END) + len(END):]
    return len(text.split())


def local_links(page: Path) -> list[str]:
    """Targets of ``page``'s Markdown links that point into the repository (no URL, no bare anchor)."""
    targets = LINK.findall(page.read_text(encoding="utf-8"))
    return [t.split("#")[0] for t in targets if not re.match(r"[a-z]+:", t) and not t.startswith("#")]


def test_prose_words_skip_the_generated_block():
    assert prose_words(f"one two\n{START}\nmany generated words here\n{END}\nthree") == 3
    assert prose_words("no block at all") == 4


def test_readme_is_at_most_1500_words_besides_the_generated_block():
    words = prose_words(README.read_text(encoding="utf-8"))
    assert words <= 1500, f"README.md has {words} words of prose; move detail to docs/"


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(README.parent / t).resolve() for t in local_links(README)}
    missing = [p.name for p in sorted((ROOT / "docs").glob("*.md")) if p.resolve() not in linked]
    assert not missing, f"docs pages not linked from README.md: {missing}"


def test_every_link_resolves():
    broken = [f"{page.relative_to(ROOT)} -> {t}" for page in PAGES for t in local_links(page)
              if not (page.parent / t).exists()]
    assert not broken, f"links to nothing: {broken}"
