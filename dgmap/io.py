"""Small file helpers: atomic writes, so an interrupted run never leaves a half-written file,
and paths written into artifacts relative to the checkout, so an artifact's bytes do not depend
on where the checkout lies."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[1]
"""The folder holding the ``dgmap`` package: the checkout, for an editable install."""


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    """``obj`` as JSON at ``path``, atomically; a dict gets one top-level key per line."""
    if isinstance(obj, dict):
        body = ",\n".join(f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in obj.items())
        text = "{\n" + body + "\n}\n"
    else:
        text = json.dumps(obj) + "\n"
    atomic_write_text(path, text)


def checkout_relative(path: str | os.PathLike) -> str:
    """``path`` as written into an artifact (a checkpoint's metadata, a history): posix and
    relative to the checkout when it lies inside it, else as given. A run in a clone at /tmp/x
    and one in /work/kit then write the same bytes."""
    try:
        return Path(path).resolve().relative_to(CHECKOUT).as_posix()
    except ValueError:
        return str(path)
