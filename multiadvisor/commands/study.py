"""``multiadvisor study NAME``: run one of the paper's studies (or all), then report."""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Annotated

import tyro


@dataclasses.dataclass(frozen=True)
class Args:
    name: Annotated[tyro.conf.Positional[str], tyro.conf.arg(metavar="NAME")]
    """Study: fig3, fig5, fig7, fig9, growing or all."""
    profile: str = "quick"
    """Scale: smoke (tests), quick (the README's main job) or paper (the paper's run counts)."""
    db: pathlib.Path = pathlib.Path("out/results.sqlite")
    """The SQLite results store (created if missing; a study already in it resumes)."""
    out: pathlib.Path = pathlib.Path("out/study")
    """Folder for the figures and report.md."""
    seed: int = 0
    """Seed of the study: pool, targets, advisor subsets and agents' keys derive from it."""
    backend: str = "tabular"
    """Function approximator: tabular or neural."""
    progress: bool = True
    """Show progress bars (--no-progress to hide)."""
    report: bool = True
    """Write report.md and the figures when the study is done (--no-report to skip)."""
    pool_size: int | None = None
    """Advisors in the pool (default: the profile's: 100 for paper, 30 for quick, 6 for smoke)."""
    family: str = "five_rooms"
    """Task family: five_rooms (the paper's), offices, frozen_lake, or your own as
    package.module:ClassName (a multiadvisor.families.TaskFamily subclass)."""
    executor: str = "local"
    """Where batches run: local (in this process) or ray (pip install multiadvisor[ray])."""
    ray_address: str | None = None
    """With --executor ray: the cluster to join (e.g. 'auto' or 'ray://head:10001'); default:
    a cluster started on this machine."""
    max_retries: int | None = None
    """With --executor ray: how often Ray retries a task whose worker died (default 3)."""
    num_cpus: float | None = None
    """With --executor ray: CPUs per task (default 1)."""
    num_gpus: float | None = None
    """With --executor ray: GPUs per task (for the neural backend on a GPU cluster)."""
    batch_size: int | None = None
    """Agents vmapped in one batch (one Ray task); default: the profile's (64, smoke 8). Smaller
    batches spread a study over more Ray workers; results do not depend on it."""
    retry_failed: bool = False
    """Run again the runs recorded as failed (they are kept, with their error, otherwise)."""
    allow_mixed: bool = False
    """Resume even where the recorded runs came from other numerics (another JAX, jaxlib,
    NumPy, device or XLA flags); the report then marks the study mixed."""


def run(args: Args) -> int:
    from multiadvisor.experiments.executors import make_executor
    from multiadvisor.experiments.runner import StudyRunner, check_study, resolve_profile

    # bad names, a pool too small, a bad family, backend or executor fail before anything is created
    check_study(args.name, resolve_profile(args.profile, args.pool_size, args.family), args.family)
    from multiadvisor.learner.config import BDPIConfig

    BDPIConfig(backend=args.backend)
    if args.batch_size is not None and args.batch_size < 1:
        raise ValueError(f"batch size must be at least 1, got {args.batch_size}")
    started = time.perf_counter()  # Ray's start-up counts
    executor = make_executor(args.executor, address=args.ray_address, max_retries=args.max_retries,
                             num_cpus=args.num_cpus, num_gpus=args.num_gpus)
    try:
        with StudyRunner(args.db, args.profile, args.seed, args.backend, args.progress, pool_size=args.pool_size,
                         family=args.family, executor=executor, batch_size=args.batch_size,
                         allow_mixed=args.allow_mixed) as runner:
            runner.check_numerics(args.name)  # before anything is computed
            if args.retry_failed:
                runner.discard_failed(args.name)
            runner.run(args.name)
            if args.report:
                write_study_report(runner, args.name, args.out)
    finally:
        executor.close()
    print(f"study {args.name} ({args.profile}, {args.family}) done in {time.perf_counter() - started:.0f} s; "
          f"results in {args.db}")
    if args.report:
        print(f"report: {args.out / 'report.md'}")
    return 0


def write_study_report(runner, name: str, out: pathlib.Path) -> pathlib.Path:
    from multiadvisor.experiments.advice_map import draw_advice_maps
    from multiadvisor.experiments.report import write_report
    from multiadvisor.experiments.study_lock import StoreLock

    out.mkdir(parents=True, exist_ok=True)
    # one report at a time per store: two studies ending together may share --out
    with StoreLock(runner.db, "report", f"the report of {runner.db}", quiet=True):
        draw_advice_maps(runner, name, out)
        return write_report(runner.db, out)  # optimal returns from each study's family
