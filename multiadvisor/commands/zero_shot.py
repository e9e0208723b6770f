"""``multiadvisor zero-shot``: each run's advice executed alone on its target, learning nothing.

Runs, for every done advised and growing-pool run of a store, the policy its agent executes
before learning anything (Eq. 4 of a uniform actor and its advice), and each pool agent's own actor on its
own task; prints per study and curve the share of episodes that reach the goal and their
return beside what the run learned (docs/experiments.md, "Advice executed alone").

    multiadvisor zero-shot --db out/results.sqlite
    multiadvisor zero-shot --db out/paper.sqlite --episodes 20 --out out/zero-shot
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys


#: the path options that take a folder (cli.folder_as_file: the others take files)
FOLDERS = ("out",)


@dataclasses.dataclass(frozen=True)
class Args:
    db: pathlib.Path = pathlib.Path("out/results.sqlite")
    """The results store; its advisors' checkpoints must lie where it names them."""
    episodes: int = 20
    """Episodes executed per run."""
    seed: int = 0
    """Seed of the draws (each run's key derives from it, the study and the run key)."""
    greedy: bool = False
    """Execute the most probable action of each state instead of drawing from the policy."""
    out: pathlib.Path | None = None
    """Folder for zero-shot.md, zero-shot.json and zero-shot.png (none: print the table only)."""
    skip_missing: bool = False
    ("Leave out the runs whose checkpoints are missing (their own, or their advisors'), and "
     "say how many, instead of stopping; a store with no checkpoint there still stops.")
    progress: bool = True
    """Show a progress bar (--no-progress to hide)."""
    family: tuple[str, ...] = ()
    ("Task families of your own that the store's studies use, as package.module:Class (the "
     "store records a family by its name only).")


def run(args: Args) -> int:
    from multiadvisor._paths import check_output_folder
    from multiadvisor.experiments import zero_shot
    from multiadvisor.experiments.store import ResultsStore
    from multiadvisor.learner.config import check_positive, check_seed

    from ._common import register_families, unknown_families, unused_families

    check_seed(args.seed, "--seed")
    check_positive(args.episodes, "--episodes")
    registered = register_families(args.family)
    if args.out is not None:
        check_output_folder(args.out, "--out")
    with ResultsStore.open_existing(args.db) as store:
        unknown = unknown_families(store, args.db)
        if unknown:
            raise ValueError(unknown)
        unused = unused_families(store, args.db, registered)
        if unused:
            print(f"zero-shot: {unused}", file=sys.stderr)
        if args.out is not None:
            summary = zero_shot.write_outputs(store, args.out, args.episodes, args.seed, args.greedy, args.progress,
                                              skip_missing=args.skip_missing)
        else:
            rows = zero_shot.measure(store, args.episodes, args.seed, args.greedy, args.progress,
                                     skip_missing=args.skip_missing)
            summary = zero_shot.summarise(rows) if rows else []
        skipped = zero_shot.unmeasurable(store) if args.skip_missing and summary else []
    if not summary:
        print(f"{args.db}: no done advised, growing-pool or pool runs"
              + ("; nothing written to --out" if args.out is not None else ""))
        return 0
    print(zero_shot.markdown(summary, args.episodes, args.seed, args.greedy, args.db.name, skipped))
    if args.out is not None:
        print("wrote " + ", ".join(str(args.out / name) for name in zero_shot.FILES))
    return 0
