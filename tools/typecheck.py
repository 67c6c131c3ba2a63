"""Type-check the product with mypy, as the one `gazelink` namespace it installs as.

pyproject maps the repository's folders sender/, receiver/, protocol/ and models/ into
gazelink.* (package-dir), which mypy cannot be told; so this lays out the installed tree as
symbolic links in a temporary folder, runs mypy on `-p gazelink` there with pyproject's [tool.mypy]
settings, and prints the findings with the repository's own paths.

    python tools/typecheck.py [mypy options]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAPPED = {"protocol": "protocol", "sender": "sender", "receiver": "receiver", "models": "models"}


def main(argv: list[str]) -> int:
    with tempfile.TemporaryDirectory(prefix="gazelink-mypy-") as tmp:
        tree = Path(tmp) / "gazelink"
        tree.mkdir()
        for entry in (ROOT / "gazelink").iterdir():
            if entry.name != "__pycache__":
                (tree / entry.name).symlink_to(entry)
        for name, folder in MAPPED.items():
            (tree / name).symlink_to(ROOT / folder)
        run = subprocess.run([sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
                              "--cache-dir", str(ROOT / ".mypy_cache"), *argv, "-p", "gazelink"],
                             cwd=tmp, capture_output=True, text=True)
        out = run.stdout + run.stderr
        for name, folder in MAPPED.items():
            out = out.replace(f"gazelink{os.sep}{name}{os.sep}", f"{folder}{os.sep}")
        print(out, end="")
        return run.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
