"""The layout rules of docs/architecture.md, checked on the source tree (ast, no imports executed).

* no import cycle between hwangmod's units (a unit is a package or a top-level module), nor between its
  files (modules; ``from pkg import mod`` is an import of the file ``mod``);
* the BOP file names are spelled only under hwangmod/bop/;
* bpy only in render/, torch only in pose/, dask only in farm/executors.py;
* no module over 500 lines.
"""

from __future__ import annotations

import ast
import re
from collections import defaultdict
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "hwangmod"
# spelled nowhere outside bop/, not even in a docstring or comment:
BOP_NAMES = re.compile(r"scene_gt\.json|scene_camera\.json|scene_gt_info\.json|models_info\.json|scene_tracks\.json"
                       r"|scene_gt_coco\.json")
# and these not in code (a docstring may name them):
CODE_NAMES = re.compile(r"\b(camera|camera_calibration|valid_poses_summary|scene_spec)\.json\b|\bvalid_poses\.txt\b")


def _modules():
    for p in sorted(PKG.rglob("*.py")):
        yield p, ast.parse(p.read_text(encoding="utf-8"))


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "hwangmod":
                yield from (f"hwangmod.{a.name}" for a in node.names)
            else:
                yield node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


def import_graph() -> dict[str, dict[str, list[str]]]:
    """{unit: {imported unit: [files]}} over every import statement, lazy ones included."""
    g: dict = defaultdict(lambda: defaultdict(list))
    for p, tree in _modules():
        rel = p.relative_to(PKG.parent).with_suffix("")
        src = _unit(".".join(rel.parts).removesuffix(".__init__"))
        for mod in _imports(tree):
            if mod.startswith("hwangmod."):
                dst = _unit(mod)
                if dst not in (src, "", "__version__"):
                    g[src][dst].append(str(p.relative_to(PKG.parent)))
    return g


def _reachable(g, start):
    seen, todo = set(), [start]
    while todo:
        for n in g.get(todo.pop(), {}):
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def test_graph_helper_finds_a_cycle():
    g = {"a": {"b": ["a.py"]}, "b": {"c": ["b.py"]}, "c": {"a": ["c.py"]}, "d": {"a": ["d.py"]}}
    assert "a" in _reachable(g, "a") and "d" not in _reachable(g, "a")


def test_no_import_cycle_between_units():
    g = import_graph()
    cycles = sorted(f"{a} -> {b} ({g[a][b][0]}) -> ... -> {a}" for a in g for b in g[a] if a in _reachable(g, b))
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def _module_name(p: Path) -> str:
    return ".".join(p.relative_to(PKG.parent).with_suffix("").parts).removesuffix(".__init__")


def _file_imports(tree, known: set[str]):
    """The hwangmod modules (files) an AST imports: ``from a.b import c`` is a.b.c where that is a module,
    else a.b; ``import a.b`` is a.b. Importing a submodule is not counted as importing its package."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                yield sub if sub in known else node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


def module_graph(modules=None) -> dict[str, dict[str, None]]:
    """{module: {imported hwangmod module}} over every import statement (lazy ones included) of
    ``modules`` = [(module name, ast)], by default every file of the package."""
    mods = modules if modules is not None else [(_module_name(p), tree) for p, tree in _modules()]
    known = {m for m, _ in mods}
    g: dict = defaultdict(dict)
    for src, tree in mods:
        for dst in _file_imports(tree, known):
            if dst in known and dst != src:
                g[src][dst] = None
    return g


def _file_cycles(g) -> list[str]:
    return sorted(f"{a} -> {b} -> ... -> {a}" for a in g for b in g[a] if a in _reachable(g, b))


def test_module_graph_finds_a_file_cycle():
    """Two files of one package that import each other (one lazily, one by ``from pkg import mod``)."""
    a = ast.parse("from hwangmod.scene import b\n")
    b = ast.parse("def f():\n    from hwangmod.scene.a import x\n")
    c = ast.parse("import hwangmod.scene.a\n")
    g = module_graph([("hwangmod.scene.a", a), ("hwangmod.scene.b", b), ("hwangmod.scene.c", c),
                      ("hwangmod.scene", ast.parse(""))])
    assert _file_cycles(g) == ["hwangmod.scene.a -> hwangmod.scene.b -> ... -> hwangmod.scene.a",
                               "hwangmod.scene.b -> hwangmod.scene.a -> ... -> hwangmod.scene.b"]
    assert "hwangmod.scene.a" in g["hwangmod.scene.c"]


def test_no_import_cycle_between_files():
    cycles = _file_cycles(module_graph())
    assert not cycles, "import cycles between modules:\n" + "\n".join(cycles)


def test_bop_file_names_live_in_bop():
    leaks = []
    for p, _ in _modules():
        rel = p.relative_to(PKG)
        if rel.parts[0] == "bop":
            continue
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            if BOP_NAMES.search(line):
                leaks.append(f"{rel}:{i}: {line.strip()}")
    assert not leaks, "BOP file names outside hwangmod/bop/:\n" + "\n".join(leaks)


def _docstrings(tree) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def test_bop_names_are_not_spelled_in_code_outside_bop():
    """File names as string literals (or f-string parts) in code, docstrings aside."""
    leaks = []
    for p, tree in _modules():
        rel = p.relative_to(PKG)
        if rel.parts[0] == "bop":
            continue
        docs = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                if CODE_NAMES.search(node.value):
                    leaks.append(f"{rel}:{node.lineno}: {node.value!r}")
    assert not leaks, "BOP names in code outside hwangmod/bop/:\n" + "\n".join(leaks)


def test_heavy_dependencies_stay_in_their_module():
    allowed = {"bpy": ("render",), "mathutils": ("render",), "torch": ("pose",), "dask": ("farm/executors.py",)}
    wrong = []
    for p, tree in _modules():
        rel = str(p.relative_to(PKG))
        for mod in _imports(tree):
            top = mod.split(".")[0]
            if top in allowed and not rel.startswith(allowed[top]):
                wrong.append(f"{rel} imports {mod}")
    assert not wrong, "\n".join(wrong)


def test_no_module_over_500_lines():
    big = [f"{p.relative_to(PKG)}: {n}" for p, _ in _modules() if (n := len(p.read_text().splitlines())) > 500]
    assert not big, big


def test_top_level_shows_the_layers():
    """At most 8 loose modules beside the packages (the dunders aside), and core/ is the bottom layer: it
    imports no other hwangmod unit."""
    loose = sorted(p.name for p in PKG.glob("*.py") if not p.name.startswith("__"))
    assert len(loose) <= 8, loose
    g = import_graph()
    assert not g.get("core"), dict(g.get("core", {}))
    for low in ("sensor", "bop"):
        assert set(g.get(low, {})) <= {"core"}, (low, dict(g[low]))
