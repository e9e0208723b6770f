"""What the dependency locks (locks/*.txt) are made from, read off pyproject.toml.

    python scripts/lock_inputs.py hash     # the sha256 the locks record (their first line)
    python scripts/lock_inputs.py build    # the build requirements, one a line
    python scripts/lock_inputs.py entries locks/dev.txt setuptools wheel   # those pins with their hashes

The hash covers requires-python, the dependencies, every locked extra and the build
requirements, so editing any of them without refreshing the locks (scripts/lock.sh) fails
tests/test_lock.py. The extras of ``UNLOCKED_EXTRAS`` are left out of the hash and of the locks.
``entries`` prints named packages' entries of a lock (the pinned line and its hash lines) as a
requirements file for ``pip install --require-hashes``: scripts/setup.sh installs the build
requirements that way before the lock, scripts/gpu_neural.sh downloads the wheels it carries.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
HASH_PREFIX = "# pyproject-dependencies-sha256: "
#: extras no lock covers: ``bench`` (PyTorch for benchmarks/against_original.py), whose CPU
#: build comes from PyTorch's own index; PyPI's Linux wheel is the CUDA build with several GB
#: of NVIDIA libraries (docs/dependencies.md)
UNLOCKED_EXTRAS = ("bench",)


def dependency_tables(pyproject: pathlib.Path = ROOT / "pyproject.toml") -> dict:
    import tomllib  # here: ``entries`` runs on any Python 3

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


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_entries(lock_text: str, names: list[str]) -> str:
    """The entries of ``names`` in a lock, in that order: each pinned line with the lines it
    continues onto (its hashes). ValueError naming a package the lock does not pin."""
    entries: dict[str, list[str]] = {}
    current = None
    for line in lock_text.splitlines():
        pin = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==", line)
        if pin:
            current = entries.setdefault(_canonical(pin.group(1)), [])
        if current is not None:
            current.append(line)
            if not line.rstrip().endswith("\\"):
                current = None
    missing = [name for name in names if _canonical(name) not in entries]
    if missing:
        raise ValueError(f"the lock pins no {', '.join(missing)}")
    return "".join(line + "\n" for name in names for line in entries[_canonical(name)])


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else ""
    if what == "hash":
        print(dependency_hash())
    elif what == "build":
        print("\n".join(dependency_tables()["build-system.requires"]))
    elif what == "entries" and len(sys.argv) > 3:
        lock = pathlib.Path(sys.argv[2])
        try:
            sys.stdout.write(lock_entries(lock.read_text(), sys.argv[3:]))
        except (OSError, ValueError) as error:
            sys.exit(f"lock_inputs: {lock}: {error}")
    else:
        sys.exit("usage: python scripts/lock_inputs.py hash|build|entries LOCK NAME...")
