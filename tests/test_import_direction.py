"""The house's direction of imports, enforced on the source (docs/architecture.md).

Every product module lives in the one `gazelink` namespace: the repository's folders sender/,
receiver/, protocol/ and models/ are installed as gazelink.sender, ... (pyproject's package-dir).
"""

import ast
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
