"""Print the installed packages whose versions differ from a lock (``make test-latest``).

Usage: ``python scripts/lock_diff.py requirements.lock``. Standard library only;
always exits 0 (the difference is information; the tests that follow are the verdict).
"""

import re
import sys
from importlib import metadata

PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)")


def canonical(name):
    """A distribution name as PEP 503 compares it."""
    return re.sub(r"[-_.]+", "-", name).lower()


def locked_versions(path):
    """{canonical name: version} of every ``name==version`` line of a pip-style lock."""
    with open(path, encoding="utf-8") as handle:
        return {canonical(m[1]): m[2] for m in map(PIN.match, handle) if m}


def installed_versions():
    """{canonical name: version} of the running interpreter's environment."""
    return {canonical(d.metadata["Name"]): d.version for d in metadata.distributions() if d.metadata["Name"]}


def main(path):
    locked, installed = locked_versions(path), installed_versions()
    rows = [
        (name, locked[name], installed.get(name, "(absent)"))
        for name in sorted(locked)
        if installed.get(name) != locked[name]
    ]
    rows += [
        (name, "(not locked)", installed[name])
        for name in sorted(set(installed) - set(locked))
        if name not in ("pip", "setuptools", "middle-ear-pipeline")
    ]
    print(f"{len(rows)} package(s) differ from {path}" + (":" if rows else ""))
    for name, old, new in rows:
        print(f"  {name}: {old} (lock) -> {new} (installed)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else "requirements.lock"))
