"""``multiadvisor pool``: train a pool of advisors from scratch on random members of a task
family (Five Rooms: door configurations)."""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated

from multiadvisor.commands._common import OWN_DEFAULT, report_failed
from multiadvisor.learner.config import check_positive, check_seed  # light: no JAX


@dataclasses.dataclass(frozen=True)
class Args:
    size: Annotated[int | None, OWN_DEFAULT] = None
    ("Agents in the pool, each on a member drawn without replacement from the family (Five Rooms: 676); "
     "default: the profile's (paper: 100), the pool its studies advise with.")
    episodes: Annotated[int | None, OWN_DEFAULT] = None
    ("Episodes per agent; default: the profile's (paper: 60). A pool of other sizes or episodes is "
     "another study from the profile's, so the profile's figure studies refuse a store that holds it.")
    seed: int = 0
    """Seed: the configurations and the agents' keys derive from it."""
    db: pathlib.Path = pathlib.Path("out/results.sqlite")
    """The SQLite results store."""
    profile: str = "paper"
    """Profile whose learner settings and parallel agents are used (smoke changes the learner)."""
    backend: Annotated[str | None, OWN_DEFAULT] = None
    """Function approximator: tabular or neural (default: the profile's: neural for the neural profile, tabular for the others)."""
    progress: bool = True
    """Show a progress bar (--no-progress to hide)."""
    family: str = "five_rooms"
    """Task family: five_rooms, offices, frozen_lake, or your own as package.module:ClassName."""
    allow_mixed: bool = False
    ("Resume a pool even where its recorded runs came from other numerics (another JAX, "
     "jaxlib, NumPy, device or XLA flags); the report then marks it mixed.")
    retry_failed: bool = False
    """Run the pool's failed runs again (a failed run is a result: it stays until asked for again)."""


def run(args: Args) -> int:
    from multiadvisor.experiments.definitions import get_profile, profile_backend

    profile = get_profile(args.profile)
    backend = profile_backend(args.profile, args.backend)
    check_seed(args.seed, "--seed")
    if args.episodes is not None:
        check_positive(args.episodes, "--episodes")
    if args.size is not None and args.size < 1:
        raise ValueError(f"--size must be at least 1, got {args.size}")  # before the store is made
    from multiadvisor.experiments.runner import StudyRunner
    from multiadvisor.families import get_family

    family = get_family(args.family)
    size = profile.pool_size if args.size is None else args.size
    if size > family.num_members:  # a pool is drawn without replacement; before the store is made
        given = f"got {size}" if args.size is not None else f"the {profile.name} profile's pool is {size}"
        raise ValueError(f"--size must be at most {family.num_members} (the {family.name} family's members), {given}")

    with StudyRunner(args.db, args.profile, args.seed, backend, args.progress, family=args.family,
                     allow_mixed=args.allow_mixed) as runner:
        if args.retry_failed:
            runner.discard_failed()
        study_id, specs = runner.run_pool(args.size, args.episodes)
        failed = runner.failed_runs()  # this pool's: the runner's one pool study
    print(f"pool of {len(specs)} agents ({specs[0].episodes} episodes each) recorded in {args.db} as study {study_id}")
    return report_failed(failed)
