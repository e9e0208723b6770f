"""What the dependency locks (locks/*.txt) are made from, read off pyproject.toml.

    python scripts/lock_inputs.py hash     # the sha256 the locks record (their first line)
    python scripts/lock_inputs.py build    # the build requirements, one a line

The hash covers requires-python, the dependencies, every locked extra and the build
requirements, so editing any of them without refreshing the locks (scripts/lock.sh) fails
tests/test_lock.py. The extras of ``UNLOCKED_EXTRAS`` are left out of the hash and of the locks.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
HASH_PREFIX = "# pyproject-dependencies-sha256: "
#: extras no lock covers: ``bench`` (PyTorch for benchmarks/against_original.py), whose CPU
#: build comes from PyTorch's own index; PyPI's Linux wheel is the CUDA build with several GB
#: of NVIDIA libraries (docs/dependencies.md)
UNLOCKED_EXTRAS = ("bench",)


def dependency_tables(pyproject: pathlib.Path = ROOT / "pyproject.toml") -> dict:
    data = tomllib.loads(pyproject.read_text())
    project = data["project"]
    return {
        "requires-python": project.get("requires-python"),
        "dependencies": project.get("dependencies", []),
        "optional-dependencies": {name: requirements for name, requirements in
                                  project.get("optional-dependencies", {}).items() if name not in UNLOCKED_EXTRAS},
        "build-system.requires": data.get("build-system", {}).get("requires", []),
    }


def dependency_hash(pyproject: pathlib.Path = ROOT / "pyproject.toml") -> str:
    canonical = json.dumps(dependency_tables(pyproject), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(canonical.encode()).hexdigest()


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else ""
    if what == "hash":
        print(dependency_hash())
    elif what == "build":
        print("\n".join(dependency_tables()["build-system.requires"]))
    else:
        sys.exit("usage: python scripts/lock_inputs.py hash|build")
