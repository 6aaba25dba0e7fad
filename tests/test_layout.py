"""The package's architecture: layers as folders, dependencies one way, no import cycle,
no oversized module."""

import ast
from pathlib import Path

LANDER = Path(__file__).resolve().parent.parent / "lander"

#: Layers, lowest first: a module may import only from its own layer or a lower one.
LAYERS = (
    ("lander.fields", "lander.config_rules", "lander.config", "lander.hashing"),
    ("lander.artifacts", "lander.paper"),
    ("lander.choices",),
    ("lander.sim",),
    ("lander.learn",),
    ("lander.demos",),
    ("lander.analysis",),
    ("lander.pipeline", "lander.testing", "lander.ray_test_runner"),
    ("lander.book",),
    ("lander.cli", "lander.__main__"),
)
#: Longest module, in lines; the paper's data and the config tree are allowed a little more.
MAX_LINES = 800
#: (the config: the field list, every leaf documented, and the presets; its ranges, parser,
#: rules between fields, hashes and docstring reader live in their own modules)
LONGER = {"lander.paper": 900, "lander.config": 700}


def _modules() -> dict[str, Path]:
    out = {}
    for path in LANDER.rglob("*.py"):
        parts = path.relative_to(LANDER.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """Every lander module ``path`` imports, at module level or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("lander"):
            base = node.module
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in modules else base)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("lander"))
    return {m for m in found if m in modules}


def _layer(name: str) -> int:
    for i, prefixes in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"module {name} belongs to no layer")


def test_modules_import_only_from_their_layer_or_below():
    modules = _modules()
    bad = []
    for name, path in modules.items():
        if name == "lander":  # the package root only registers the environment
            continue
        for dep in _imports(path, modules) - {"lander"}:
            if _layer(dep) > _layer(name):
                bad.append(f"{name} -> {dep}")
    assert not bad, bad


def test_there_is_no_import_cycle():
    modules = _modules()
    graph = {n: _imports(p, modules) - {n, "lander"} for n, p in modules.items()}
    # a package imports its own submodules on purpose (registration); not a cycle
    for n in graph:
        graph[n] = {d for d in graph[n] if not d.startswith(n + ".")}
    state: dict[str, int] = {}

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for d in graph[n]:
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack, n, d]))
            if d not in state:
                visit(d, [*stack, n])
        state[n] = 2

    for n in graph:
        if n not in state:
            visit(n, [])


def test_at_least_three_subpackages_and_no_oversized_module():
    modules = _modules()
    packages = {p.parent for p in modules.values() if p.name == "__init__.py"} - {LANDER}
    assert len(packages) >= 3
    long = {
        n: len(p.read_text().splitlines())
        for n, p in modules.items()
        if len(p.read_text().splitlines()) > LONGER.get(n, MAX_LINES)
    }
    assert not long, long


#: The book's rooms, lowest first: the kit every chapter uses; the report and its grading
#: (and the checks of the built book, which read no chapter); one module per chapter; the
#: papermill build. A module of the book may import only from its own room or a lower one.
BOOK_LAYERS = (
    ("lander.book.kit",),
    ("lander.book.report", "lander.book.checks"),
    ("lander.book.chapters",),
    ("lander.book.build",),
)
NOTEBOOKS = LANDER.parent / "notebooks"


def _book_layer(name: str) -> int:
    for i, prefixes in enumerate(BOOK_LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"module {name} belongs to no room of the book")


def _chapter_of(name: str) -> str | None:
    """``lander.book.chapters.ch09_gap.closing`` -> ``ch09_gap``; None outside a chapter."""
    parts = name.split(".")
    return parts[3] if len(parts) > 3 and parts[2] == "chapters" else None


def test_book_rooms_import_one_way():
    modules = _modules()
    bad = []
    for name, path in modules.items():
        if not name.startswith("lander.book."):
            continue
        for dep in _imports(path, modules):
            if not dep.startswith("lander.book"):
                continue
            if dep == "lander.book" or _book_layer(dep) > _book_layer(name):
                bad.append(f"{name} -> {dep}")
            elif _chapter_of(dep) and _chapter_of(dep) != _chapter_of(name):
                bad.append(f"{name} -> {dep} (another chapter's module)")
    assert not bad, bad


def test_each_chapter_module_is_named_after_a_notebook():
    notebooks = {p.stem for p in NOTEBOOKS.glob("[0-9][0-9]_*.py")}
    chapters = LANDER / "book" / "chapters"
    rooms = [p for p in chapters.iterdir() if p.name != "__init__.py" and p.name[:1] != "_"]
    rooms = [p for p in rooms if p.suffix == ".py" or (p / "__init__.py").exists()]
    assert rooms
    for p in rooms:
        stem = p.stem if p.suffix == ".py" else p.name
        assert stem.startswith("ch") and stem[2:] in notebooks, f"{p.name}: no notebook {stem[2:]}"


def test_no_module_imports_another_modules_private_name():
    """What another module needs is public: no `from lander.x import _name` across modules
    (the package, its notebooks and benchmarks)."""
    roots = [LANDER, LANDER.parent / "notebooks", LANDER.parent / "bench"]
    bad = []
    for path in (p for r in roots for p in r.rglob("*.py")):
        me = ".".join(path.relative_to(LANDER.parent).with_suffix("").parts)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("lander"):
                if node.module == me:
                    continue
                bad += [
                    f"{me}: {node.module}.{a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert not bad, bad


def test_no_two_modules_share_a_name():
    """A module's name says its room (#45): no basename stands in two places of the tree,
    so an import never needs an alias to tell two modules apart. The package's own
    ``__init__``/``__main__`` and the two command lines (``lander`` and ``lander.book.checks``)
    are the exceptions."""
    import collections

    allowed = {"__init__", "__main__", "cli"}
    names = collections.defaultdict(list)
    for path in sorted(LANDER.rglob("*.py")):
        names[path.stem].append(str(path))
    shared = {n: p for n, p in names.items() if len(p) > 1 and n not in allowed}
    assert not shared, shared
