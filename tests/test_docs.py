"""The README stays short, every page it sends a reader to exists, and the docs list what the code has.

README words are counted without the generated results block (between ``<!-- results:start -->``
and ``<!-- results:end -->``, written by ``unav readme`` from ``paper_tables/``): the prose a
newcomer reads is at most 1,500 words. ``docs/usage.md`` has a row per notebook of ``notebooks/``
with the parameters its ``parameters`` cell declares, and names every learned method of the
registry; ``docs/architecture.md`` has a row per module of ``unav_core/`` (``__init__.py`` aside).
"""

from __future__ import annotations

import ast
import json
import re
from pathlib import Path

from unav_core.report.readme import END, START
from unav_core.study.registry.methods import METHODS

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
USAGE, ARCHITECTURE = ROOT / "docs" / "usage.md", ROOT / "docs" / "architecture.md"
NOTEBOOKS, PACKAGE = ROOT / "notebooks", ROOT / "unav_core"
PAGES = [README, ROOT / "benchmarks" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
ROW = re.compile(r"^\| `([^`]+)` \|(.*)\|\s*$", re.M)
"""A Markdown table row whose first cell is one code span: (that name, the row's other cells)."""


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


def notebook_parameters(book: Path) -> set[str]:
    """Names assigned in the cell of ``book`` tagged ``parameters``."""
    cells = json.loads(book.read_text(encoding="utf-8"))["cells"]
    cell = next(c for c in cells if "parameters" in c.get("metadata", {}).get("tags", []))
    tree = ast.parse("".join(cell["source"]))
    return {t.id for node in tree.body if isinstance(node, ast.Assign) for t in node.targets if isinstance(t, ast.Name)}


def notebook_problems(usage: str, notebooks: Path) -> list[str]:
    """Notebooks of ``notebooks`` without a row in ``usage`` or whose row's last cell lists other
    parameters than the notebook's ``parameters`` cell, and rows of notebooks that are gone."""
    rows = dict(ROW.findall(usage))
    problems = []
    for book in sorted(notebooks.glob("*.ipynb")):
        if book.stem not in rows:
            problems.append(f"{book.stem}: no row")
            continue
        listed, declared = set(re.findall(r"`(\w+)`", rows[book.stem].split("|")[-1])), notebook_parameters(book)
        if listed != declared:
            problems.append(f"{book.stem}: its cell declares {sorted(declared)}, the row lists {sorted(listed)}")
    problems += [f"{name}: a row, no notebook" for name in rows
                 if re.fullmatch(r"\d\d_\w+", name) and not (notebooks / f"{name}.ipynb").exists()]
    return problems


def module_problems(architecture: str, package: Path) -> list[str]:
    """Modules of ``package`` (``__init__.py`` aside) without a row in ``architecture``, and rows of
    modules that are gone."""
    listed = {name for name, _ in ROW.findall(architecture) if name.endswith(".py")}
    modules = {p.relative_to(package).as_posix() for p in package.rglob("*.py") if p.name != "__init__.py"}
    return [f"{m}: no row" for m in sorted(modules - listed)] + [f"{m}: a row, no module"
                                                                for m in sorted(listed - modules)]


def test_the_listings_catch_a_missing_and_a_gone_notebook_and_module(tmp_path):
    cell = {"cell_type": "code", "metadata": {"tags": ["parameters"]}, "source": ["profile = 1\n", "seed = 0"]}
    book = {"cells": [{"cell_type": "markdown", "metadata": {}, "source": ["# A"]}, cell]}
    (tmp_path / "01_a.ipynb").write_text(json.dumps(book))
    (tmp_path / "02_b.ipynb").write_text(json.dumps(book))
    usage = "| `01_a` | makes a | `profile` |\n| `03_c` | makes c | `profile`, `seed` |\n"
    assert notebook_problems(usage, tmp_path) == [
        "01_a: its cell declares ['profile', 'seed'], the row lists ['profile']", "02_b: no row",
        "03_c: a row, no notebook"]
    (tmp_path / "pkg").mkdir()
    for name in ("__init__.py", "kept.py", "new.py"):
        (tmp_path / "pkg" / name).write_text("")
    assert module_problems("| `kept.py` | one job |\n| `gone.py` | another |\n", tmp_path / "pkg") == [
        "new.py: no row", "gone.py: a row, no module"]


def test_usage_lists_every_notebook_with_its_parameters():
    problems = notebook_problems(USAGE.read_text(encoding="utf-8"), NOTEBOOKS)
    assert not problems, "docs/usage.md's notebook table is out of date:\n" + "\n".join(problems)


def test_usage_names_every_learned_method():
    text = USAGE.read_text(encoding="utf-8")
    missing = [key for key, method in METHODS.items() if method.learned and f"`{key}`" not in text]
    assert not missing, f"learned methods docs/usage.md does not name (unav train --method): {missing}"


def test_architecture_lists_every_module():
    problems = module_problems(ARCHITECTURE.read_text(encoding="utf-8"), PACKAGE)
    assert not problems, "docs/architecture.md's module table is out of date:\n" + "\n".join(problems)
