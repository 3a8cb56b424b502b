"""``data_manifest.json``: every artifact with its sha256, so anyone can check what they have.

A file's hash is its sha256; a folder's is the sha256 of the sorted lines
``"<relative path> <sha256 of the file>"`` of every file under it (so it does not depend on the
order a file system lists them in, and renaming a file inside changes it).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from dgmap.errors import DgmapError
from dgmap.io import atomic_write_text

SCHEMA = 1


class ManifestError(DgmapError):
    pass


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def artifact_sha256(path: str | Path) -> tuple[str, int]:
    """(sha256, total bytes) of a file or a folder."""
    path = Path(path)
    if path.is_file():
        return file_sha256(path), path.stat().st_size
    if not path.is_dir():
        raise ManifestError(f"{path}: no such file or folder")
    files = sorted(p for p in path.rglob("*") if p.is_file())
    lines = [f"{p.relative_to(path).as_posix()} {file_sha256(p)}" for p in files]
    digest = hashlib.sha256("\n".join(lines).encode()).hexdigest()
    return digest, sum(p.stat().st_size for p in files)


def load(manifest: str | Path) -> dict:
    manifest = Path(manifest)
    if not manifest.exists():
        return {"schema": SCHEMA, "artifacts": []}
    try:
        doc = json.loads(manifest.read_text())
    except json.JSONDecodeError as e:
        raise ManifestError(f"{manifest}: not valid JSON ({e})") from None
    if not isinstance(doc.get("artifacts"), list):
        raise ManifestError(f"{manifest}: no 'artifacts' list")
    return doc


def record(manifest: str | Path, name: str, kind: str, path: str | Path, **fields) -> dict:
    """Add or replace the entry ``name``, hashing ``path`` now; returns the entry."""
    manifest = Path(manifest)
    doc = load(manifest)
    digest, size = artifact_sha256(path)
    rel = _relative(Path(path), manifest.parent)
    entry = {"name": name, "kind": kind, "path": rel, "sha256": digest, "bytes": size, **fields}
    doc["artifacts"] = [a for a in doc["artifacts"] if a.get("name") != name] + [entry]
    doc["artifacts"].sort(key=lambda a: a["name"])
    atomic_write_text(manifest, json.dumps(doc, indent=2) + "\n")
    return entry


def _relative(path: Path, root: Path) -> str:
    try:
        return path.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return str(path.resolve())


def verify(manifest: str | Path, names: list[str] | None = None) -> list[tuple[str, str]]:
    """Recompute the hashes; returns ``(name, problem)`` for each artifact that differs or is
    missing (an empty list means all match)."""
    manifest = Path(manifest)
    doc = load(manifest)
    problems = []
    for entry in doc["artifacts"]:
        if names and entry["name"] not in names:
            continue
        path = Path(entry["path"])
        path = path if path.is_absolute() else manifest.parent / path
        if not path.exists():
            problems.append((entry["name"], f"missing: {path}"))
            continue
        digest, _ = artifact_sha256(path)
        if digest != entry["sha256"]:
            problems.append((entry["name"], f"sha256 differs: {path} is {digest[:12]}..., "
                                            f"the manifest says {entry['sha256'][:12]}..."))
    return problems
