"""The dependency locks (locks/*.txt, written by scripts/lock.sh) agree with pyproject.toml:
each records the hash of pyproject's dependency tables, pins every dependency, extra and build
requirement it covers at a version its specifier admits, with sha256 hashes, and the two locks
pin shared packages at the same versions. Offline: it reads files only."""

from __future__ import annotations

import importlib.util
import pathlib
import re
import tomllib

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = pathlib.Path(__file__).resolve().parents[1]
LOCKS = {"dev.txt": ("dev",), "dev-ray.txt": ("dev", "ray")}  # lock -> the extras it holds (scripts/setup.sh)
# what a Linux x86-64 CPython 3.11 evaluates markers as
TARGET = {"python_version": "3.11", "python_full_version": "3.11.0", "sys_platform": "linux",
          "platform_system": "Linux", "platform_machine": "x86_64", "os_name": "posix",
          "implementation_name": "cpython", "platform_python_implementation": "CPython"}


def _load_inputs():
    spec = importlib.util.spec_from_file_location("lock_inputs", ROOT / "scripts" / "lock_inputs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


INPUTS = _load_inputs()  # scripts/lock_inputs.py: what scripts/lock.sh hashes


def parse_lock(text: str) -> tuple[str | None, dict[str, tuple[Version, int]]]:
    """(the recorded pyproject hash, {canonical name: (version, number of sha256 hashes)})."""
    recorded = None
    pins: dict[str, tuple[Version, int]] = {}
    current = None
    for line in text.splitlines():
        if line.startswith(INPUTS.HASH_PREFIX):
            recorded = line[len(INPUTS.HASH_PREFIX):].strip()
        pin = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)", line)
        if pin:
            current = canonicalize_name(pin.group(1))
            if current in pins:
                raise ValueError(f"{current} is pinned twice")
            pins[current] = (Version(pin.group(2)), 0)
        elif current and re.match(r"^\s+--hash=sha256:[0-9a-f]{64}", line):
            version, hashes = pins[current]
            pins[current] = (version, hashes + 1)
    return recorded, pins


def disagreements(pyproject: pathlib.Path, lock_text: str, extras: tuple[str, ...]) -> list[str]:
    """What the lock gets wrong about ``pyproject`` with ``extras`` (empty: they agree)."""
    inputs = INPUTS
    tables = inputs.dependency_tables(pyproject)
    recorded, pins = parse_lock(lock_text)
    problems = []
    if recorded != inputs.dependency_hash(pyproject):
        problems.append(f"the lock records pyproject hash {recorded}, pyproject's tables hash to "
                        f"{inputs.dependency_hash(pyproject)}: run bash scripts/lock.sh")
    wanted = list(tables["dependencies"]) + list(tables["build-system.requires"])
    for extra in extras:
        if extra not in tables["optional-dependencies"]:
            problems.append(f"pyproject has no extra {extra!r}")
        wanted += tables["optional-dependencies"].get(extra, [])
    for text in wanted:
        requirement = Requirement(text)
        if requirement.marker is not None and not requirement.marker.evaluate(TARGET):
            continue
        name = canonicalize_name(requirement.name)
        if name not in pins:
            problems.append(f"{text}: not in the lock")
        elif not requirement.specifier.contains(pins[name][0], prereleases=True):
            problems.append(f"{text}: the lock pins {pins[name][0]}")
    problems += [f"{name}=={version}: no sha256 hash" for name, (version, hashes) in pins.items() if not hashes]
    return problems


@pytest.mark.parametrize("lock", sorted(LOCKS))
def test_each_lock_agrees_with_pyproject(lock):
    assert disagreements(ROOT / "pyproject.toml", (ROOT / "locks" / lock).read_text(), LOCKS[lock]) == []


def test_the_locks_cover_every_extra_and_share_their_versions():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(extras) - set(INPUTS.UNLOCKED_EXTRAS) == {extra for held in LOCKS.values() for extra in held}
    assert INPUTS.UNLOCKED_EXTRAS == ("bench",) and [Requirement(r).name for r in extras["bench"]] == ["torch"]
    _, dev = parse_lock((ROOT / "locks" / "dev.txt").read_text())
    _, full = parse_lock((ROOT / "locks" / "dev-ray.txt").read_text())
    assert "ray" in full and "ray" not in dev
    assert {name: full.get(name, (None,))[0] for name in dev} == {name: pin[0] for name, pin in dev.items()}
    assert "torch" not in full  # only the unlocked bench extra asks for it: the locks stay free of its CUDA builds
    _, pip = parse_lock((ROOT / "locks" / "pip.txt").read_text())  # what setup.sh installs first
    assert list(pip) == ["pip"] and pip["pip"][1] >= 1


def test_the_check_sees_a_changed_pyproject(tmp_path):
    text = (ROOT / "pyproject.toml").read_text()
    lock = (ROOT / "locks" / "dev.txt").read_text()
    # a description or version change does not touch the dependency tables
    same = tmp_path / "same.toml"
    same.write_text(text.replace('version = "0.1.0"', 'version = "9.9.9"'))
    assert disagreements(same, lock, ("dev",)) == []
    # nor does the unlocked bench extra, which the hash leaves out
    bench = tmp_path / "bench.toml"
    bench.write_text(text.replace('bench = ["torch==2.13.0"]', 'bench = ["torch==9.9", "leftpad-nowhere>=1"]'))
    assert bench.read_text() != text and disagreements(bench, lock, ("dev",)) == []
    # a new lower bound no pin satisfies, and a new dependency: both named, with the stale hash
    changed = tmp_path / "pyproject.toml"
    changed.write_text(text.replace('"numpy>=1.26",', '"numpy>=99", "leftpad-nowhere>=1",'))
    problems = disagreements(changed, lock, ("dev",))
    assert any(p.startswith("the lock records pyproject hash") for p in problems)
    assert any(p.startswith("numpy>=99: the lock pins") for p in problems)
    assert "leftpad-nowhere>=1: not in the lock" in problems
    assert disagreements(ROOT / "pyproject.toml", lock, ("dev", "gpu"))[-1] == "pyproject has no extra 'gpu'"
    unhashed = re.sub(r"(?m)^\s+--hash=sha256:.*\n", "", lock)
    missing = [p for p in disagreements(ROOT / "pyproject.toml", unhashed, ("dev",)) if p.endswith(": no sha256 hash")]
    assert len(missing) == len(parse_lock(lock)[1]) > 40


def test_lock_entries_give_each_named_pin_with_all_its_hashes():
    """``lock_inputs.py entries``, which scripts/setup.sh installs the build requirements from."""
    text = (ROOT / "locks" / "dev.txt").read_text()
    _, pins = parse_lock(text)
    got = INPUTS.lock_entries(text, ["setuptools", "Farama_Notifications"])  # names as pip compares them
    recorded, entries = parse_lock(got)
    assert recorded is None and entries == {n: pins[n] for n in ("setuptools", "farama-notifications")}
    assert got.splitlines()[0].startswith("setuptools==") and got.count("--hash=") == sum(h for _, h in entries.values())
    with pytest.raises(ValueError, match="pins no nosuch"):
        INPUTS.lock_entries(text, ["wheel", "nosuch"])
