"""Output paths checked before anything is computed or written: a result is never computed
only to be lost because it cannot be written where it was asked to go; and ``atomic_write``,
through which every output file is written (here, below the environment and the learner,
so both can use it), with ``write_text`` and ``save_figure`` for text and figures."""

from __future__ import annotations

import contextlib
import os
import pathlib
import re
import secrets
import time
from collections.abc import Mapping

#: ``_temporary``'s names; one older than ``STALE_TEMPORARY_S`` was left by a process killed mid-write
TEMPORARY_NAME = re.compile(r"\.[0-9a-f]{8}\.tmp")
#: seconds after which a temporary file is a killed write's: a write takes seconds at most
STALE_TEMPORARY_S = 600.0
_SWEPT: set[pathlib.Path] = set()  # folders whose stale temporaries this process removed


def _name(path: pathlib.Path, flag: str) -> str:
    return f"{flag} {path}" if flag else str(path)


def _blocking_ancestor(path: pathlib.Path) -> pathlib.Path | None:
    """The nearest existing ancestor of ``path`` when it is not a directory (no folder can be made there)."""
    for parent in path.absolute().parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def _temporary(folder: pathlib.Path) -> pathlib.Path:
    """A fresh temporary name in ``folder``: short whatever the file's name (13 characters),
    so that any name the folder takes can be written through it."""
    return folder / f".{secrets.token_hex(4)}.tmp"


def remove_stale_temporaries(folder: pathlib.Path) -> int:
    """Remove the temporary files (``_temporary``'s names) in ``folder`` last written more than
    ``STALE_TEMPORARY_S`` ago: a process killed while it wrote through ``atomic_write`` (``kill
    -9``) leaves one, and nothing else would remove it. Returns how many; once a folder per
    process (``atomic_write`` calls it before its first write there). The age is read against
    this machine's clock (a folder written from machines whose clocks differ by more than that
    is outside what this allows)."""
    folder = pathlib.Path(folder)
    key = folder.absolute()
    if key in _SWEPT:
        return 0
    _SWEPT.add(key)
    removed, now = 0, time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for entry in entries:
        if not TEMPORARY_NAME.fullmatch(entry.name):
            continue
        try:
            if entry.is_file(follow_symlinks=False) and now - entry.stat(follow_symlinks=False).st_mtime > STALE_TEMPORARY_S:
                os.unlink(entry.path)
                removed += 1
        except OSError:  # gone meanwhile, or not ours to remove
            pass
    return removed


def _check_file_name(path: pathlib.Path, flag: str) -> None:
    """Named, not a directory, in folders that exist or can be made; nothing is created."""
    if not path.name:
        raise ValueError(f"{flag or 'the output'} names no file: {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"{_name(path, flag)} is a directory; give a file name")
    blocking = _blocking_ancestor(path)
    if blocking is not None:
        raise ValueError(f"{_name(path, flag)}: {blocking} is a file, not a folder")


def _probe_folder(path: pathlib.Path, flag: str, inside: bool = False) -> None:
    """Create and remove a temporary file as ``atomic_write`` does, in the nearest folder of
    ``path`` that exists (``inside``: ``path`` itself when it exists, a folder to write into):
    a folder where no file can be made (/proc, read-only) is found now."""
    absolute = path.absolute()
    folder = next(p for p in ([absolute] if inside else []) + list(absolute.parents) if p.exists())
    probe = _temporary(folder)
    try:
        with open(probe, "xb"):
            pass
    except OSError as error:
        raise ValueError(f"{_name(path, flag)}: cannot create a file in {folder} ({error.strerror or error})") from None
    try:
        probe.unlink(missing_ok=True)
    except OSError as error:  # created but not removable (an append-only folder): atomic_write's rename would fail too
        raise ValueError(f"{_name(path, flag)}: cannot remove a file in {folder} ({error.strerror or error}; "
                         f"{probe.name} is left there)") from None


def check_output_file(path: pathlib.Path, flag: str = "") -> None:
    """A file to write: named, not a directory, and in folders that exist or can be made and
    where a file can be created (probed)."""
    path = pathlib.Path(path)
    _check_file_name(path, flag)
    _probe_folder(path, flag)


def check_output_folder(path: pathlib.Path, flag: str = "") -> None:
    """A folder to write into: a directory, or a path where one can be made, where a file can
    be created (probed)."""
    path = pathlib.Path(path)
    if path.is_symlink() and not path.exists():
        raise ValueError(f"{_name(path, flag)} is a symbolic link to nothing ({os.readlink(path)})")
    if path.exists() and not path.is_dir():
        raise ValueError(f"{_name(path, flag)} is a file; give a folder")
    blocking = _blocking_ancestor(path)
    if blocking is not None:
        raise ValueError(f"{_name(path, flag)}: {blocking} is a file, not a folder")
    _probe_folder(path, flag, inside=True)  # a study's report must not fail only once it is computed


def check_output_files(paths: Mapping[str, pathlib.Path | None],
                       inputs: Mapping[str, pathlib.Path] | None = None) -> None:
    """Files to write, keyed by what names them (an option; None: not written): each as
    ``check_output_file``, and no two the same file, as the second write would replace the first;
    nor any the same file as one of ``inputs`` (files read, keyed so), which it would replace."""
    seen: dict[pathlib.Path, str] = {}
    for label, path in paths.items():
        if path is None:
            continue
        check_output_file(path, label)
        resolved = pathlib.Path(path).resolve()
        if resolved in seen:
            raise ValueError(f"{seen[resolved]} and {label} name the same file, {path}")
        seen[resolved] = label
    for label, path in (inputs or {}).items():
        resolved = pathlib.Path(path).resolve()
        if resolved in seen:
            raise ValueError(f"{seen[resolved]} and {label} name the same file, {path}: writing it would replace what is read")


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "xb", **open_args):
    """Open a temporary file beside ``path`` for writing, then ``os.replace`` it onto
    ``path``, so a reader never sees half a file and a crash leaves none at ``path``; on an
    error the temporary file is removed, and one that a killed process left is removed by
    the first write into its folder ten minutes later (``remove_stale_temporaries``). The
    file and then its folder are fsynced, so the new file is on disk before anything that
    refers to it is written. Mode "x" creates it
    with the usual permissions. An OSError of the write names ``path``."""
    path = pathlib.Path(path)
    _check_file_name(path, "")  # a directory, or a file where a folder must be: ValueError, nothing written
    remove_stale_temporaries(path.parent)
    temporary = _temporary(path.parent)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(temporary, mode, **open_args) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException as error:
        temporary.unlink(missing_ok=True)
        if isinstance(error, OSError) and error.filename in (None, str(temporary)):
            # the temporary's name (or none) means nothing to the user: name the file asked for
            raise OSError(error.errno, error.strerror or str(error), str(path)) from error
        raise
    _fsync_folder(path.parent)


def write_text(path: str | os.PathLike, text: str) -> pathlib.Path:
    """Write ``text`` (UTF-8) to ``path`` through ``atomic_write``; returns the path."""
    path = pathlib.Path(path)
    with atomic_write(path, "x", encoding="utf-8") as handle:
        handle.write(text)
    return path


def figure_path(path: str | os.PathLike) -> pathlib.Path:
    """Where a figure asked for at ``path`` is written: a name without a suffix gets ".png",
    as matplotlib's own ``savefig`` names it."""
    path = pathlib.Path(path)
    if path.name and not path.suffix:
        path = path.with_name(path.name.rstrip(".") + ".png")
    return path


def save_figure(figure, path: str | os.PathLike, **savefig_args) -> pathlib.Path:
    """Save a matplotlib figure through ``atomic_write`` at ``figure_path(path)``, in the
    format its suffix names, so a failed write leaves an earlier figure whole; returns the
    path written."""
    path = figure_path(path)
    with atomic_write(path) as handle:  # a handle has no suffix: the format comes from the path's
        figure.savefig(handle, format=path.suffix[1:].lower(), **savefig_args)
    return path


def _fsync_folder(folder: pathlib.Path) -> None:
    """Make a rename in ``folder`` durable (POSIX; a no-op where folders cannot be opened)."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)
