"""``multiadvisor report``: write the claims report (report.md, report.json, figures) from a
results database."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Args:
    db: pathlib.Path
    """The results database (SQLite) written by ``multiadvisor pool`` / ``multiadvisor study``."""
    out: pathlib.Path
    """Folder for report.md, report.json and the figures (created if missing)."""


def run(args: Args) -> int:
    from multiadvisor._paths import check_output_folder
    from multiadvisor.experiments.report import write_report
    from multiadvisor.experiments.store import ResultsStore

    check_output_folder(args.out, "--out")  # before the analysis, not after it
    ResultsStore.open_existing(args.db).close()  # a missing or foreign db fails before the heavy imports
    path = write_report(args.db, args.out)  # optimal returns from each study's task family
    print(f"wrote {path} and {path.with_name('report.json')}")
    return 0
