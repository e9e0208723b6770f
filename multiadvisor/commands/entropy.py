"""``multiadvisor entropy``: advisor entropy of the pools in one or more results stores.

Fills the ``advisor_entropy`` rows a store lacks from its agent checkpoints (a store written
before the table existed, or with --force all of them again), then prints the markdown
table, tabular and neural advisors side by side, and with --out writes it with the figure.

    multiadvisor entropy --db out/results.sqlite
    multiadvisor entropy --db docs/results/paper.sqlite out/neural.sqlite --out out/entropy
"""

from __future__ import annotations

import dataclasses
import pathlib


#: the path options that take a folder (cli.folder_as_file: the others take files)
FOLDERS = ("out",)


@dataclasses.dataclass(frozen=True)
class Args:
    db: tuple[pathlib.Path, ...]
    """results stores (one or several: their advisors are grouped by backend and family)"""
    backfill: bool = True
    """compute the rows a store lacks from its agent checkpoints (--no-backfill: only read)"""
    force: bool = False
    """recompute every row, not only the missing ones"""
    out: pathlib.Path | None = None
    """folder for entropy.md and advisor_entropy.png (none: print the table only)"""


def run(args: Args) -> int:
    from multiadvisor._paths import check_output_folder
    from multiadvisor.experiments import entropy
    from multiadvisor.experiments.store import ResultsStore

    if not args.db:
        raise ValueError("--db names no results store")
    if args.out is not None:
        check_output_folder(args.out, "--out")
    unique: dict[pathlib.Path, pathlib.Path] = {}
    for path in args.db:  # a store named twice counts once
        unique.setdefault(path.resolve(), path)
    stores = tuple(unique.values())
    todo = {}
    for path in stores:  # every store checked before any is written: an empty or foreign file is refused
        with ResultsStore.open_existing(path) as store:  # missing, a directory, empty or foreign: named
            todo[path] = entropy.pending(store, force=args.force) if args.backfill else ([], [])
    not_found = 0
    for path in stores:
        if not args.backfill:
            continue
        written, missing = 0, todo[path][1]
        if todo[path][0]:  # opened for writing (which migrates an older store) only when there is a row to write
            with ResultsStore(path) as store:
                written, missing = entropy.backfill(store, force=args.force)
        print(f"{path}: {written} advisor-entropy row{'s' if written != 1 else ''} computed from checkpoints")
        if missing:
            not_found += len(missing)
            print(f"{path}: {len(missing)} advisor checkpoint{'s' if len(missing) != 1 else ''} not found "
                  f"(first: {missing[0]}); their rows stay missing")
    groups = entropy.load_groups(stores)
    if not groups:
        why = (f"their {not_found} pool and growing-pool checkpoints are missing (agents are not committed "
               "with stores)" if not_found else "no pool or growing-pool agents")
        print(f"no advisor-entropy rows in these stores: {why}")
        return 0
    table = entropy.entropy_table(groups)
    print(table)
    if args.out is not None:
        from multiadvisor._paths import write_text

        write_text(args.out / "entropy.md", entropy.entropy_section(groups, args.out))  # atomic
        print(f"wrote {args.out / 'entropy.md'} and {args.out / 'advisor_entropy.png'}")
    return 0
