"""The package as a newcomer meets it: its version, its licence, its metadata."""

import importlib.metadata
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_version_flag_prints_the_version_pyproject_declares():
    run = subprocess.run([sys.executable, "-m", "gazelink", "--version"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == f"gazelink {pyproject()['version']}"
    assert run.stderr == ""


def test_licence_is_an_spdx_expression_with_the_apache_text_beside_it():
    project = pyproject()
    assert project["license"] == "Apache-2.0"
    assert project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text
    assert importlib.metadata.metadata("gazelink")["License-Expression"] == "Apache-2.0"


def test_metadata_names_its_authors_and_classifiers():
    meta = importlib.metadata.metadata("gazelink")
    assert meta["Author"] == "gazelink developers"
    classifiers = meta.get_all("Classifier")
    assert "Programming Language :: Python :: 3.11" in classifiers
    # no invented homepage: every project URL is one of the files that ship with the source
    for entry in meta.get_all("Project-URL") or []:
        _, url = entry.split(", ", 1)
        assert (ROOT / url).is_file(), url


def test_the_docker_image_gets_every_licence_file_the_build_needs():
    """setuptools refuses to build when a license-files pattern matches nothing."""
    copied = set()
    for line in (ROOT / "Dockerfile").read_text().splitlines():
        if line.startswith("COPY "):
            copied |= set(line.split()[1:-1])
    assert set(pyproject()["license-files"]) <= copied


def test_the_wheel_installs_one_top_level_name_and_every_package():
    """pyproject lists the packages by hand (package-dir maps sender/, receiver/, protocol/ and
    models/ into gazelink.*): each listed package is under `gazelink`, and every folder of the
    product that holds an __init__.py is listed, so none is left out of a wheel."""
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed, dirs = set(tool["packages"]), tool["package-dir"]
    assert {name.split(".")[0] for name in listed} == {"gazelink"}
    found = set()
    for package, folder in dirs.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            name = ".".join([package, *rel.parts])
            # a mapped folder inside gazelink/ is owned by its own mapping, not by gazelink's tree
            if not any(name.startswith(other + ".") or name == other for other in dirs if other != package
                       and other.startswith(package + ".")):
                found.add(name)
    assert found == listed
