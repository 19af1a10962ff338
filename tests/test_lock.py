"""The install is reproducible: every declared package is locked by version and hash, the environment the
tests run in is the lock's, and every package the code imports that can change an output is in the manifests.
"""

import ast
import os
import re
import tomllib
from importlib import metadata

import pytest

from pipeline.core.files import RECORDED_PACKAGES, package_versions

from conftest import REPO

LOCK = REPO / "requirements.lock"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)")
# Imported by the package but unable to change an output: tqdm draws progress bars on stderr, mujoco-studio
# is mujoco 4's viewer (the simulation is mujoco-core's).
NOT_RECORDED = {"tqdm", "mujoco-studio"}


def canonical(name):
    return re.sub(r"[-_.]+", "-", name).lower()


def requirement_name(requirement):
    return canonical(re.match(r"[A-Za-z0-9._-]+", requirement)[0])


def declared():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    names = {requirement_name(r) for r in project["dependencies"]}
    return names | {requirement_name(r) for r in project["optional-dependencies"]["test"]}


def locked():
    """{name: (version, number of hashes)} of the lock."""
    pins, current = {}, None
    for line in LOCK.read_text().splitlines():
        match = PIN.match(line)
        if match:
            current = canonical(match[1])
            pins[current] = [match[2].rstrip("\\ "), 0]
        elif current and line.strip().startswith("--hash=sha256:"):
            pins[current][1] += 1
    return pins


def test_every_declared_package_is_locked_with_hashes():
    pins = locked()
    assert declared() <= set(pins), f"not in the lock: {sorted(declared() - set(pins))} (run make lock)"
    assert all(n_hashes > 0 for _, n_hashes in pins.values())


@pytest.mark.skipif(
    os.environ.get("PIPELINE_UNLOCKED") == "1", reason="make test-latest: newest releases, not the lock"
)
def test_the_environment_is_the_lock():
    wrong = {
        name: (version, metadata.version(name))
        for name, (version, _) in locked().items()
        if metadata.version(name) != version
    }
    assert not wrong, f"installed versions differ from the lock (lock, installed): {wrong}"


def third_party_imports():
    """Top-level names of the modules the package imports, anywhere in a file (inside functions too)."""
    names = set()
    for path in (REPO / "pipeline").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names.add(node.module.split(".")[0])
    return names


def test_every_imported_package_that_can_change_an_output_is_recorded():
    distributions = metadata.packages_distributions()
    imported = {canonical(d) for name in third_party_imports() for d in distributions.get(name, ())}
    imported -= {canonical(n) for n in NOT_RECORDED}
    recorded = {canonical(n) for n in RECORDED_PACKAGES}
    assert imported <= recorded, f"imported but not in the manifests: {sorted(imported - recorded)}"
    assert recorded <= declared() | imported, (
        f"recorded but neither declared nor imported: {sorted(recorded - declared())}"
    )
    versions = package_versions()
    missing = [name for name in RECORDED_PACKAGES if canonical(name) in declared() and not versions[name]]
    assert not missing, f"a recorded, declared package is not installed: {missing}"
