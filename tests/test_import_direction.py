"""The house's direction of imports, enforced on the source (docs/architecture.md).

Every product module lives in the one `gazelink` namespace: the repository's folders sender/,
receiver/, protocol/ and models/ are installed as gazelink.sender, ... (pyproject's package-dir).
Packages import only downwards (errors ← protocol ← models ← sender, receiver ← study ← commands),
and no module imports itself back through others: the module graph, read from every import
statement (in functions too), has no cycle.
"""

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: repository folder -> the package it installs as
FOLDERS = {"protocol": "gazelink.protocol", "models": "gazelink.models", "sender": "gazelink.sender",
           "receiver": "gazelink.receiver", "gazelink": "gazelink"}
TOP_LEVEL_NAMES = {"protocol", "sender", "receiver", "models"}


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def modules(folder: str):
    return sorted((ROOT / folder).rglob("*.py"))


def within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


FORBIDDEN = {
    "protocol": ("gazelink.sender", "gazelink.receiver", "gazelink.models", "gazelink.commands",
                 "gazelink.study"),
    "models": ("gazelink.sender", "gazelink.receiver", "gazelink.commands", "gazelink.study"),
    "sender": ("gazelink.receiver", "gazelink.commands", "gazelink.study", "moderngl"),
    "receiver": ("gazelink.sender", "gazelink.commands", "gazelink.study"),
    "gazelink/study": ("gazelink.commands", "gazelink.cli"),
}


def test_packages_import_only_downwards():
    bad = []
    for folder, forbidden in FORBIDDEN.items():
        for path in modules(folder):
            for name in imports_of(path):
                if any(within(name, f) for f in forbidden):
                    bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, bad


def test_nothing_imports_the_old_top_level_names():
    bad = []
    for folder in (*FOLDERS, "tests", "bench", "tools"):
        for path in modules(folder):
            for name in imports_of(path):
                if name.split(".")[0] in TOP_LEVEL_NAMES:
                    bad.append(f"{path.relative_to(ROOT)} imports {name}")
    assert not bad, bad


def test_the_product_never_imports_test_support():
    for folder in FOLDERS:
        for path in modules(folder):
            assert not any(within(n, "tests") for n in imports_of(path)), path


def test_moderngl_only_in_the_render_layer_and_zmq_only_in_transport():
    for folder in FOLDERS:
        for path in modules(folder):
            rel = str(path.relative_to(ROOT))
            names = {n.split(".")[0] for n in imports_of(path)}
            if "moderngl" in names:
                assert rel == "receiver/render.py", rel
            if "zmq" in names:
                assert rel == "protocol/transport.py", rel


# ---------------------------------------------------------------- the module graph

def module_name(path: Path) -> str:
    """gazelink.receiver.session for receiver/session.py; a package by its __init__."""
    rel = path.relative_to(ROOT).with_suffix("")
    parts = [FOLDERS[rel.parts[0]], *rel.parts[1:]]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def product_modules() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for folder in FOLDERS:
        for path in modules(folder):
            found[module_name(path)] = path
    return found


def imported_modules(path: Path, name: str, known: set[str]) -> set[str]:
    """The product modules that `path` (module `name`) imports, at any depth of its code.

    `from a.b import c` names the module a.b.c when there is one, else a.b; relative imports
    are resolved against the module's package.
    """
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in known and t != name}
    return out


def import_graph() -> dict[str, set[str]]:
    found = product_modules()
    known = set(found)
    return {name: imported_modules(path, name, known) for name, path in found.items()}


def cycles(graph: dict[str, set[str]]) -> Iterator[list[str]]:
    """One cycle (a → b → … → a) per strongly connected group of modules (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.add(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    for group in groups:
        yield _a_cycle_in(group, graph)


def _a_cycle_in(group: set[str], graph: dict[str, set[str]]) -> list[str]:
    """The shortest path from the group's first module back to itself, inside the group."""
    start = min(group)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & group):
                if w == start:
                    return [*paths[v], start]
                if w not in paths:
                    paths[w] = [*paths[v], w]
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"no cycle through {start}")  # a strongly connected group always has one


def test_no_import_cycle_among_the_products_modules():
    found = [" → ".join(c) for c in cycles(import_graph())]
    assert not found, "import cycles:\n" + "\n".join(found)


def test_the_cycle_finder_sees_a_cycle_through_a_function_level_import(tmp_path):
    """The check itself: the three-module circle the study once had, one edge inside a function."""
    graph = {"a.study": {"a.observer"}, "a.observer": {"a.present"}, "a.present": {"a.study"}, "a.leaf": set()}
    assert list(cycles(graph)) == [["a.observer", "a.present", "a.study", "a.observer"]]
    src = tmp_path / "m.py"
    src.write_text("def late():\n    from a.observer import run\n    return run\n")
    assert imported_modules(src, "a.m", {"a.observer", "a.m"}) == {"a.observer"}


def test_the_graph_is_the_products():
    graph = import_graph()
    assert {"gazelink.cli", "gazelink.errors", "gazelink.protocol.layout", "gazelink.study.options",
            "gazelink.receiver.session"} <= set(graph)
    assert "gazelink.protocol.messages" in graph["gazelink.protocol.layout"]  # a top-level import
    assert "gazelink.study.observer" in graph["gazelink.commands.study"]  # one inside a function


def test_errors_is_a_leaf_every_package_may_import():
    assert import_graph()["gazelink.errors"] == set()
    assert import_graph()["gazelink.toml_schema"] == {"gazelink.errors"}


#: modules every package may import: they import nothing of gazelink but each other
LEAVES = {"gazelink.errors", "gazelink.toml_schema"}


def test_the_leaves_import_only_leaves():
    graph = import_graph()
    for leaf in LEAVES:
        assert graph[leaf] <= LEAVES, (leaf, graph[leaf])


def test_the_wire_contract_imports_only_itself_and_the_leaves():
    bad = []
    for name, imported in import_graph().items():
        if within(name, "gazelink.protocol"):
            outside = {m for m in imported if not within(m, "gazelink.protocol") and m not in LEAVES}
            if outside:
                bad.append(f"{name} imports {sorted(outside)}")
    assert not bad, bad
