"""``data_manifest.json``: every artifact with its sha256, so anyone can check what they have.

A file's hash is its sha256; a folder's is the sha256 of the sorted lines
``"<relative path> <sha256 of the file>"`` of every file under it (so it does not depend on the
order a file system lists them in, and renaming a file inside changes it).

A manifest lists only artifacts inside its own folder (the project's), by path relative to it,
so that it holds for every clone; recording anything outside is an error. Verifying tells an
artifact that was never made (its path does not exist: a fresh clone has no ``data/``) from
one that differs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import NamedTuple

from dgmap.errors import DgmapError
from dgmap.io import atomic_write_text

SCHEMA = 1


class ManifestError(DgmapError):
    pass


class Problem(NamedTuple):
    """An artifact that does not match its entry: ``status`` is MISSING or DIFFERS."""

    name: str
    status: str
    detail: str


MISSING, DIFFERS = "not made yet", "differs"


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


def relative_path(manifest: str | Path, path: str | Path) -> str | None:
    """``path`` relative to the manifest's folder (posix), or None when it lies outside."""
    try:
        return Path(path).resolve().relative_to(Path(manifest).resolve().parent).as_posix()
    except ValueError:
        return None


def check_inside(manifest: str | Path, path: str | Path) -> str:
    """The relative path of ``path``; a ManifestError when it lies outside the manifest's folder
    (so a caller can refuse before making the artifact, not after)."""
    rel = relative_path(manifest, path)
    if rel is None:
        raise ManifestError(f"{path} lies outside {Path(manifest).resolve().parent}, the folder of "
                            f"{manifest}: a manifest records only artifacts inside its project "
                            "folder (choose an output there, or no manifest)")
    return rel


def record(manifest: str | Path, name: str, kind: str, path: str | Path, **fields) -> dict:
    """Add or replace the entry ``name``, hashing ``path`` now; returns the entry. ``path`` must
    lie inside the manifest's folder."""
    manifest = Path(manifest)
    rel = check_inside(manifest, path)
    doc = load(manifest)
    digest, size = artifact_sha256(path)
    entry = {"name": name, "kind": kind, "path": rel, "sha256": digest, "bytes": size, **fields}
    doc["artifacts"] = [a for a in doc["artifacts"] if a.get("name") != name] + [entry]
    doc["artifacts"].sort(key=lambda a: a["name"])
    atomic_write_text(manifest, json.dumps(doc, indent=2) + "\n")
    return entry


def entries(manifest: str | Path, names: list[str] | None = None) -> list[dict]:
    """The manifest's entries, or those called ``names`` (an unknown name is an error)."""
    doc = load(manifest)
    known = {a["name"] for a in doc["artifacts"]}
    unknown = [n for n in names or () if n not in known]
    if unknown:
        raise ManifestError(f"{manifest}: no artifacts named {unknown}")
    return [a for a in doc["artifacts"] if not names or a["name"] in names]


def verify(manifest: str | Path, names: list[str] | None = None) -> list[Problem]:
    """Recompute the hashes; returns a :class:`Problem` for each artifact that was not made yet
    (no file or folder at its path) or differs (an empty list means all match)."""
    manifest = Path(manifest)
    problems = []
    for entry in entries(manifest, names):
        path = Path(entry["path"])
        path = path if path.is_absolute() else manifest.parent / path
        if not path.exists():
            problems.append(Problem(entry["name"], MISSING, f"{path} does not exist"))
            continue
        digest, _ = artifact_sha256(path)
        if digest != entry["sha256"]:
            problems.append(Problem(entry["name"], DIFFERS,
                                    f"sha256 of {path} is {digest[:12]}..., the manifest says "
                                    f"{entry['sha256'][:12]}..."))
    return problems
