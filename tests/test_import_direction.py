"""The house's direction of imports (DESIGN.md): enforced on the source."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "sender", "receiver", "models", "gazelink")


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def modules(package: str):
    return sorted((ROOT / package).rglob("*.py"))


FORBIDDEN = {
    "protocol": {"sender", "receiver", "models", "gazelink"},
    "models": {"sender", "receiver", "gazelink"},
    "sender": {"receiver", "gazelink", "moderngl"},
    "receiver": {"sender", "gazelink"},
}


def test_packages_import_only_downwards():
    bad = []
    for package, forbidden in FORBIDDEN.items():
        for path in modules(package):
            hit = imports_of(path) & forbidden
            if hit:
                bad.append(f"{path.relative_to(ROOT)} imports {sorted(hit)}")
    assert not bad, bad


def test_moderngl_only_in_the_render_layer_and_zmq_only_in_transport():
    for package in PACKAGES:
        for path in modules(package):
            rel = str(path.relative_to(ROOT))
            names = imports_of(path)
            if "moderngl" in names:
                assert rel == "receiver/render.py", rel
            if "zmq" in names:
                assert rel == "protocol/transport.py", rel
