"""The package's layout is a picture of the method: layers import only the layers below them,
and no file reads another file's private names."""

import ast
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "dgmap"
LAYERS = ("world", "data", "models", "planner", "experiments", "viz", "pickplace")
BASE = ("errors", "io", "manifest", "runner")
"""Used by every layer."""
NAMEDTUPLE_API = {"_replace", "_asdict", "_fields", "_make"}
"""Public by design, underscore and all."""
THIRD_PARTY = {"_version"}
"""Other packages' underscored names the kit reads on purpose, each with no public equivalent:
torch.Tensor's in-place version counter (dgmap.models.engine keeps a network's prepared
weights until a weight changes in place)."""


def _rank(module: str) -> int:
    """dgmap.world.x -> 1 ... dgmap.pickplace.x -> 7; dgmap.errors etc. 0; dgmap.cli the top."""
    parts = module.split(".")
    if len(parts) < 2:
        return 0
    if parts[1] in BASE:
        return 0
    if parts[1] in LAYERS:
        return 1 + LAYERS.index(parts[1])
    return len(LAYERS) + 1


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(tree: ast.AST) -> list[tuple[int, str, list[str]]]:
    """(line, module, names) of every dgmap import, top-level or inside functions."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dgmap"):
            names = [a.name for a in node.names]
            out.append((node.lineno, node.module, names))
            for name in names:  # "from dgmap.world import collision" imports dgmap.world.collision
                out.append((node.lineno, f"{node.module}.{name}", []))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names if a.name.startswith("dgmap")]
    return out


def _package_files():
    return sorted(PACKAGE.rglob("*.py"))


def test_no_layer_imports_a_higher_one():
    wrong = []
    for path in _package_files():
        me = _module_name(path)
        for line, module, _ in _imports(ast.parse(path.read_text())):
            if not (ROOT / Path(*module.split("."))).with_suffix(".py").exists() and \
                    not (ROOT / Path(*module.split("."))).is_dir():
                continue  # a name imported from a module, not a module
            if me == "dgmap" and module == "dgmap.api":
                continue  # the front door: dgmap.plan, imported on first use (dgmap/__init__.py)
            if _rank(module) > _rank(me):
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {module}")
    assert not wrong, "a lower layer imports a higher one:\n" + "\n".join(wrong)


def _defined_privates(tree: ast.AST) -> set[str]:
    """Private names a file defines: functions, classes, globals and attributes it assigns."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
    return {n for n in names if n.startswith("_")}


def _private_reads(source: str, where: str, own: set[str]) -> list[str]:
    tree = ast.parse(source)
    own = own | _defined_privates(tree) | NAMEDTUPLE_API | THIRD_PARTY
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("dgmap"):
            found += [f"{where}:{node.lineno} imports {a.name}" for a in node.names
                      if a.name.startswith("_") and not a.name.startswith("__")]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and \
                not node.attr.startswith("__") and node.attr not in own:
            found.append(f"{where}:{node.lineno} reads .{node.attr}")
    return found


def test_no_file_reads_another_files_private_names():
    """Package modules, tests, bench and tools scripts, and the notebooks' code cells."""
    found = []
    for path in [*_package_files(), *sorted((ROOT / "tests").glob("*.py")),
                 *sorted((ROOT / "bench").glob("*.py")), *sorted((ROOT / "tools").glob("*.py"))]:
        found += _private_reads(path.read_text(), str(path.relative_to(ROOT)), set())
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        code = "\n".join(line for line in code.splitlines() if not line.lstrip().startswith(("%", "!")))
        found += _private_reads(code, str(nb.relative_to(ROOT)), set())
    assert not found, "private names read from outside their file:\n" + "\n".join(found)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every module of ``graph`` that reaches itself again, with the way round."""
    def cycle_from(start):
        stack, seen = [(start, [start])], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    return path + [start]
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, path + [nxt]))
        return None

    return [c for c in map(cycle_from, graph) if c]


def _layer_graph(layer: Path) -> dict[str, set[str]]:
    mods = {_module_name(p): p for p in sorted(layer.glob("*.py")) if p.stem != "__init__"}
    return {me: {m for _, m, _ in _imports(ast.parse(p.read_text())) if m in mods and m != me}
            for me, p in mods.items()}


def test_no_layer_has_an_import_cycle_inside_it():
    """Inside each layer too the modules form layers: no module imports (at the top or inside a
    function) one that imports it back, directly or through others (world: env -> tasks ->
    config; experiments: ablations -> benchmark, profiles -> benchmark, never back)."""
    layers = [p for p in sorted(PACKAGE.iterdir()) if p.is_dir() and (p / "__init__.py").exists()]
    assert {"world", "experiments", "planner", "models"} <= {p.name for p in layers}
    world = _layer_graph(PACKAGE / "world")
    assert world["dgmap.world.env"] >= {"dgmap.world.tasks", "dgmap.world.config"}
    found = {layer.name: _cycles(_layer_graph(layer)) for layer in layers}
    assert not any(found.values()), " ; ".join(" -> ".join(c) for cs in found.values() for c in cs)
    # the check itself says no to a circle
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"],
                                                                        ["b", "c", "a", "b"],
                                                                        ["c", "a", "b", "c"]]
