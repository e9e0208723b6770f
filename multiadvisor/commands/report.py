"""``multiadvisor report``: write the claims report (report.md, report.json, figures) from a
results database."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass


#: the path options that take a folder (cli.folder_as_file: the others take files)
FOLDERS = ("out",)


@dataclass(frozen=True)
class Args:
    db: pathlib.Path
    """The results database (SQLite) written by multiadvisor pool or multiadvisor study."""
    out: pathlib.Path
    """Folder for report.md, report.json and the figures (created if missing)."""
    family: tuple[str, ...] = ()
    ("Task families of your own that the store's studies use, as package.module:Class (the "
     "store records a family by its name only).")


def run(args: Args) -> int:
    import sys

    from multiadvisor._paths import check_output_folder
    from multiadvisor.experiments.report import write_report
    from multiadvisor.experiments.store import ResultsStore

    from ._common import register_families, unknown_families, unused_families

    registered = register_families(args.family)
    check_output_folder(args.out, "--out")  # before the analysis, not after it
    with ResultsStore.open_existing(args.db) as store:  # a missing or foreign db fails before the heavy imports
        unknown = unknown_families(store, args.db, ": goal shares and normalised scores are left out for their studies")
        unused = unused_families(store, args.db, registered)
    for line in (unknown, unused):
        if line:
            print(f"report: {line}", file=sys.stderr)
    path = write_report(args.db, args.out)  # optimal returns from each study's task family
    print(f"wrote {path} and {path.with_name('report.json')}")
    return 0
