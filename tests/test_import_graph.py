"""The layering that docs/extending.md states is the code's: no import cycle between ctem's modules (counting
the imports hidden inside functions and under ``TYPE_CHECKING``), and no package importing one above it.

An ``ast`` walk of every module of ``ctem/``: each ``import`` / ``from ... import`` anywhere in a file is an
edge to the ctem module it names (``from ctem.a import b`` names ``ctem.a.b`` when that is a module, else
``ctem.a``)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the layers, lowest first; a module may import its own layer and those below
LAYERS = [
    ("ctem", "ctem.errors", "ctem.interrupts", "ctem.allocator", "ctem.console", "ctem.stage", "ctem.compute",
     "ctem.parallel", "ctem.schemas"),
    ("ctem.geometry", "ctem.terramech"),  # pure models: numpy and scipy only
    ("ctem.io",),
    ("ctem.synth", "ctem.labels", "ctem.splits"),
    ("ctem.seg",),
    ("ctem.properties", "ctem.mapping"),
    ("ctem.report",),
    ("ctem.demo", "ctem.cli"),
    ("ctem.entry", "ctem.__main__"),
]
LEVEL = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted((ROOT / "ctem").rglob("*.py"))}


def targets(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    names = []
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            package = module.split(".") if MODULES[module].name == "__init__.py" else module.split(".")[:-1]
            package = package[: len(package) - node.level + 1]
            base = ".".join(package + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    out = []
    for name in names:
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        if name.startswith("ctem"):
            out.append(name)
    return out


def import_graph() -> dict[str, set[str]]:
    graph = {}
    for module, path in MODULES.items():
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import | ast.ImportFrom):
                edges.update(t for t in targets(module, node) if t != module and not module.startswith(t + "."))
        graph[module] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iteratively)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def layer(module: str) -> tuple[str, int]:
    if module == "ctem":
        return module, 0
    parts = module.split(".")
    for k in range(len(parts), 1, -1):
        key = ".".join(parts[:k])
        if key in LEVEL:
            return key, LEVEL[key]
    raise AssertionError(f"{module} is in no layer of LAYERS: add its package to the layering (and the docs)")


def test_no_import_cycles():
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" -> ".join(c) for c in found)


def test_no_arrow_up():
    ups = []
    for module, edges in import_graph().items():
        _, here = layer(module)
        for t in sorted(edges):
            name, there = layer(t)
            if name != "ctem" and there > here:
                ups.append(f"{module} -> {t}")
    assert not ups, "imports of a higher layer: " + ", ".join(ups)


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


#: what only the command line (ctem/cli, ctem/demo.py) and ctem/console.py itself may take from ctem.console:
#: printing and the global quiet flag; library modules report through logging and may draw progress bars
CONSOLE_ONLY = {"info", "warn", "error", "console", "set_quiet", "is_quiet", "labelled"}


def test_library_reports_through_logging():
    offenders = []
    for module, path in MODULES.items():
        if module.startswith("ctem.cli") or module in ("ctem.console", "ctem.demo"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "ctem.console":
                taken = {a.name for a in node.names} & CONSOLE_ONLY
                if taken:
                    offenders.append(f"{module}: {', '.join(sorted(taken))}")
    assert not offenders, "library modules that print instead of logging: " + "; ".join(offenders)


MAX_MODULE_LINES = 500


def test_no_module_over_500_lines():
    long = {m: n for m, p in MODULES.items() if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by job): {long}"


def local_imports_without_reason(module: str, source: str) -> list[str]:
    """Function-local imports of ctem modules whose block (consecutive import lines) carries no comment on its
    first line or the line above: a local import says why it is not at the top (torch or Open3D kept off the
    command line's path, a package that imports the module)."""
    lines = source.splitlines()
    out = []
    for fn in ast.walk(ast.parse(source)):
        if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        previous_end = -2
        for node in ast.walk(fn):
            if not isinstance(node, ast.Import | ast.ImportFrom) or not targets(module, node):
                continue
            if node.lineno == previous_end + 1:  # the same block as the import above
                previous_end = node.end_lineno
                continue
            previous_end = node.end_lineno
            said = "#" in lines[node.lineno - 1] or lines[node.lineno - 2].strip().startswith("#")
            if not said:
                out.append(f"{module}:{node.lineno}")
    return out


def test_function_local_imports_say_why():
    silent = [site for module, path in MODULES.items() if not module.startswith("ctem.cli")
              for site in local_imports_without_reason(module, path.read_text())]
    assert not silent, "function-local imports without a comment saying why (move them to the top): " + \
        ", ".join(silent)


def test_a_silent_local_import_is_found():
    source = "def f():\n    from ctem.io.layout import Collection\n    return Collection\n"
    said = "def f():\n    # torch-heavy\n    from ctem.io.layout import Collection\n    return Collection\n"
    assert local_imports_without_reason("ctem.demo", source) == ["ctem.demo:2"]
    assert local_imports_without_reason("ctem.demo", said) == []
