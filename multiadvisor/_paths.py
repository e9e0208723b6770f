"""Output paths checked before anything is computed or written: a result is never computed
only to be lost because it cannot be written where it was asked to go."""

from __future__ import annotations

import pathlib
from collections.abc import Mapping


def _name(path: pathlib.Path, flag: str) -> str:
    return f"{flag} {path}" if flag else str(path)


def _blocking_ancestor(path: pathlib.Path) -> pathlib.Path | None:
    """The nearest existing ancestor of ``path`` when it is not a directory (no folder can be made there)."""
    for parent in path.absolute().parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def check_output_file(path: pathlib.Path, flag: str = "") -> None:
    """A file to write: named, not a directory, and in folders that exist or can be made."""
    path = pathlib.Path(path)
    if not path.name:
        raise ValueError(f"{flag or 'the output'} names no file: {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"{_name(path, flag)} is a directory; give a file name")
    blocking = _blocking_ancestor(path)
    if blocking is not None:
        raise ValueError(f"{_name(path, flag)}: {blocking} is a file, not a folder")


def check_output_folder(path: pathlib.Path, flag: str = "") -> None:
    """A folder to write into: a directory, or a path where one can be made."""
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{_name(path, flag)} is a file; give a folder")
    blocking = _blocking_ancestor(path)
    if blocking is not None:
        raise ValueError(f"{_name(path, flag)}: {blocking} is a file, not a folder")


def check_output_files(paths: Mapping[str, pathlib.Path | None]) -> None:
    """Files to write, keyed by what names them (an option; None: not written): each as
    ``check_output_file``, and no two the same file, as the second write would replace the first."""
    seen: dict[pathlib.Path, str] = {}
    for label, path in paths.items():
        if path is None:
            continue
        check_output_file(path, label)
        resolved = pathlib.Path(path).resolve()
        if resolved in seen:
            raise ValueError(f"{seen[resolved]} and {label} name the same file, {path}")
        seen[resolved] = label
