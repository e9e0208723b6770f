"""Advisory locks beside a results store, so several processes can run studies on one store.

A process holds a study's lock while it plans the study's missing runs, computes them and
records them; another process that wants the same study waits, then finds those runs
recorded and computes only what is still missing (usually nothing). Studies that share the
pool thus train it once, and different studies run side by side.

The locks are ``flock`` locks on files in ``<store>.locks/`` (one per study id). The kernel
drops them when their process ends, however it ends, so a killed study never leaves a
stale lock. They work between processes of one machine on a local file system, which is
also what SQLite's WAL mode needs; on network file systems neither is reliable. Where
``fcntl`` is missing (Windows), there is no lock and studies must not share a store.
"""

from __future__ import annotations

import os
import pathlib
import sys

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None


def lock_folder(db: str | os.PathLike) -> pathlib.Path:
    db = pathlib.Path(db)
    return db.with_name(db.name + ".locks")


class StoreLock:
    """``with StoreLock(db, 'study-3', 'study fig3'):`` waits for, then holds, one named lock."""

    def __init__(self, db: str | os.PathLike, name: str, what: str, quiet: bool = False):
        self.path = lock_folder(db) / f"{name}.lock"
        self.what = what
        self.quiet = quiet
        self._fd: int | None = None

    def __enter__(self) -> "StoreLock":
        if fcntl is None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
                if not self.quiet:
                    print(f"multiadvisor: {self.what} is being run by {holder}; waiting for it to finish",
                          file=sys.stderr, flush=True)
                fcntl.flock(fd, fcntl.LOCK_EX)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"process {os.getpid()}\n".encode(), 0)
        except BaseException:
            os.close(fd)
            raise
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)  # closing the only descriptor releases the flock
