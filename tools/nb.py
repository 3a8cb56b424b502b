"""Write a notebook from a compact cell list (kept so notebooks can be regenerated and diffed).

Usage inside a builder: ``write(path, [("md", text), ("params", code), ("code", code), ...])``.
Notebooks are written without outputs; the ``params`` cell is tagged ``parameters`` for papermill.
"""

from __future__ import annotations

import nbformat


def write(path, cells) -> None:
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "dgmap", "display_name": "dgmap (.venv)", "language": "python"}
    nb.metadata["language_info"] = {"name": "python"}
    for kind, text in cells:
        text = text.strip("\n")
        if kind == "md":
            nb.cells.append(nbformat.v4.new_markdown_cell(text))
        else:
            cell = nbformat.v4.new_code_cell(text)
            if kind == "params":
                cell.metadata["tags"] = ["parameters"]
            nb.cells.append(cell)
    for i, cell in enumerate(nb.cells):
        cell["id"] = f"c{i:02d}"
    nbformat.validate(nb)
    nbformat.write(nb, str(path))
