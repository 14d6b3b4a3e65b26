"""Small notebooks made by hand for the reproduction tests: a parameters cell, then one code cell."""

from __future__ import annotations

from pathlib import Path

import nbformat


def write_notebook(path: Path, code: str, *, parameters: str = 'profile = "quick"\nout_dir = ".."') -> Path:
    """Write ``path``: a tagged ``parameters`` cell (``parameters``), then one cell of ``code``."""
    book = nbformat.v4.new_notebook()
    book.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    params = nbformat.v4.new_code_cell(parameters)
    params.metadata["tags"] = ["parameters"]
    book.cells = [params, nbformat.v4.new_code_cell(code)]
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(book, path)
    return path
