"""``multiadvisor study NAME`` or ``multiadvisor study --file STUDY.toml``: run a built-in
study (or all of the paper's) or a study file (docs/study-files.md), then report."""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Annotated

import tyro

from multiadvisor.commands._common import OWN_DEFAULT, report_failed


#: the path options that take a folder (cli.folder_as_file: the others take files)
FOLDERS = ("out",)


@dataclasses.dataclass(frozen=True)
class Args:
    name: Annotated[tyro.conf.Positional[str | None], tyro.conf.arg(metavar="[NAME]", help_behavior_hint="")] = None
    """Built-in study: fig3, fig5, fig7, fig9, growing, rho-map, or all (the paper's five); none with --file."""
    file: pathlib.Path | None = None
    ("A study file (TOML, docs/study-files.md) to run instead of a built-in study; it sets "
     "its own scale, family, backend and seed (--seed overrides the file's).")
    profile: str | None = None
    ("Scale of a built-in study: smoke (tests), quick (the README's main job; taken when none "
     "is given), paper (the paper's run counts) or neural (neural advisors on 2 cores, "
     "docs/results/neural/). Refused with --file: a study file sets its own.")
    db: pathlib.Path = pathlib.Path("out/results.sqlite")
    """The SQLite results store (created if missing; a study already in it resumes)."""
    out: pathlib.Path = pathlib.Path("out/study")
    """Folder for the figures, report.md and the advice executed alone (zero-shot.md, .json, .png)."""
    seed: Annotated[int | None, OWN_DEFAULT] = None
    ("Seed of the study: pool, targets, advisor subsets and agents' keys derive from it "
     "(default: the study file's, else 0).")
    backend: Annotated[str | None, OWN_DEFAULT] = None
    ("Function approximator: tabular or neural (default: the profile's: neural for the "
     "neural profile, tabular for the others; a study file's).")
    progress: bool = True
    """Show progress bars (--no-progress to hide)."""
    report: bool = True
    """Write report.md and the figures when the study is done (--no-report to skip)."""
    zero_shot: bool = True
    ("With the report: execute each run's advice alone and write zero-shot.md/.json/.png "
     "(multiadvisor zero-shot's defaults: 20 episodes a run, seed 0, drawn; --no-zero-shot to skip).")
    pool_size: Annotated[int | None, OWN_DEFAULT] = None
    """Advisors in the pool (default: the profile's: 100 for paper, 30 for quick and neural, 6 for smoke)."""
    family: str | None = None
    ("Task family: five_rooms (the paper's; taken when none is given), offices, frozen_lake, or "
     "your own as package.module:ClassName (a multiadvisor.families.TaskFamily subclass). With "
     "--file it must be the file's.")
    executor: str = "local"
    """Where batches run: local (in this process) or ray (pip install multiadvisor[ray])."""
    ray_address: Annotated[str | None, OWN_DEFAULT] = None
    ("With --executor ray: the cluster to join (e.g. 'auto' or 'ray://head:10001'); default: "
     "$RAY_ADDRESS where set, else a cluster started on this machine.")
    max_retries: Annotated[int | None, OWN_DEFAULT] = None
    """With --executor ray: how often Ray retries a task whose worker died (default 3)."""
    num_cpus: Annotated[float | None, OWN_DEFAULT] = None
    ("With --executor ray: CPUs per task, a whole number (default 1); a task splits its batch "
     "over as many XLA CPU devices.")
    num_gpus: float | None = None
    """With --executor ray: GPUs per task (for the neural backend on a GPU cluster)."""
    parallel_agents: Annotated[int | None, OWN_DEFAULT] = None
    ("Agents trained side by side, vmapped in one batch (one Ray task); default: the "
     "profile's (64, smoke 8). Fewer spread a study over more Ray workers; results do not "
     "depend on it.")
    batch_size: int | None = None
    """Deprecated: the old spelling of --parallel-agents."""
    retry_failed: bool = False
    """Run again the runs recorded as failed (they are kept, with their error, otherwise)."""
    allow_mixed: bool = False
    ("Resume even where the recorded runs came from other numerics (another JAX, jaxlib, "
     "NumPy, device or XLA flags); the report then marks the study mixed.")


def run(args: Args) -> int:
    from multiadvisor.experiments.executor_choice import make_executor
    from multiadvisor.experiments.runner import StudyRunner

    # bad names, a bad study file, a pool too small, a bad family, backend or executor fail
    # before anything is created
    setup = study_setup(args)
    from multiadvisor._paths import check_output_file, check_output_folder

    check_output_file(args.db, "--db")  # before the executor (Ray) starts
    if args.report:
        check_output_folder(args.out, "--out")  # before the study, not after it
    parallel = parallel_agents(args)
    started = time.perf_counter()  # Ray's start-up counts
    ray_options = {"--ray-address": args.ray_address, "--max-retries": args.max_retries,
                   "--num-cpus": args.num_cpus, "--num-gpus": args.num_gpus}
    if args.executor == "local" and any(v is not None for v in ray_options.values()):
        given = ", ".join(k for k, v in ray_options.items() if v is not None)
        raise ValueError(f"{given} {'is' if ',' not in given else 'are'} for --executor ray; "
                         "the local executor takes no options")
    executor = make_executor(args.executor, address=args.ray_address, max_retries=args.max_retries,
                             num_cpus=args.num_cpus, num_gpus=args.num_gpus)
    try:
        with StudyRunner(args.db, setup["profile"], setup["seed"], setup["backend"], args.progress,
                         pool_size=args.pool_size, family=setup["family"], executor=executor,
                         parallel_agents=parallel, studies=setup["studies"], allow_mixed=args.allow_mixed,
                         comparisons=setup["comparisons"]) as runner:
            runner.check_numerics(setup["name"])  # before anything is computed
            if args.retry_failed:
                runner.discard_failed(setup["name"])
            runner.run(setup["name"])
            if args.report:
                write_study_report(runner, setup["name"], args.out, zero_shot=args.zero_shot)
            failed = runner.failed_runs(setup["name"])
    finally:
        executor.close()
    print(f"study {setup['name']} ({runner.profile.name}, {setup['family']}) done in "
          f"{time.perf_counter() - started:.0f} s; results in {args.db}")
    if args.report:
        print(f"report: {args.out / 'report.md'}")
    return report_failed(failed)


def parallel_agents(args: Args) -> int | None:
    """--parallel-agents (or its old spelling --batch-size), checked; None: the profile's."""
    from multiadvisor.experiments.study_file import deprecated

    value = args.parallel_agents
    if args.batch_size is not None:
        if value is not None and value != args.batch_size:
            raise ValueError(f"--batch-size {args.batch_size} and --parallel-agents {value} disagree: "
                             "give --parallel-agents only")
        deprecated("--batch-size", "--parallel-agents", "multiadvisor study")
        value = args.batch_size
    if value is not None and value < 1:
        raise ValueError(f"--parallel-agents must be at least 1, got {value}")
    return value


def study_setup(args: Args) -> dict:
    """What the runner needs, checked: from the study file, or a built-in study and profile."""
    from multiadvisor.experiments.runner import check_study, resolve_profile
    from multiadvisor.experiments.study_file import load_study_file
    from multiadvisor.learner.config import BDPIConfig, check_seed

    if args.seed is not None:
        check_seed(args.seed, "--seed")
    if (args.name is None) == (args.file is None):
        builtin = "a built-in study (fig3, fig5, fig7, fig9, growing, rho-map, all)"
        raise ValueError(f"name {builtin} or give --file, not both" if args.name is not None
                         else f"no study given: name {builtin} or give --file PATH.toml")
    if args.file is None:
        from multiadvisor.experiments.definitions import profile_backend

        if args.name == "growing" and args.pool_size is not None:
            raise ValueError("--pool-size sets the pool that advises the figures' runs; the growing pool trains "
                             "its own chains (the profile's growing sizes) and has none")

        family = args.family or "five_rooms"
        profile = resolve_profile(args.profile or "quick", args.pool_size, family)
        for study in check_study(args.name, profile, family):
            note_alike_curves(study, profile)
        backend = profile_backend(profile.name, args.backend)
        BDPIConfig(backend=backend)
        return {"name": args.name, "profile": profile, "seed": 0 if args.seed is None else args.seed,
                "backend": backend, "family": family, "studies": None, "comparisons": None}
    if args.pool_size is not None:
        raise ValueError("--pool-size applies to built-in studies; a study file sets [pool] size")
    if args.profile is not None:
        raise ValueError("--profile applies to built-in studies; a study file sets its scale itself "
                         "(and `profile`, the key its pool is stored under)")
    study = load_study_file(args.file)
    for option, given in (("--family", args.family), ("--backend", args.backend)):
        if given is not None and given != getattr(study, option[2:]):
            raise ValueError(f"{option} {given} disagrees with the study file {args.file}, which sets "
                             f"{option[2:]} = {getattr(study, option[2:])!r}: set it in the file")
    check_study(study.name, study.profile, study.family, study.studies)
    return {"name": study.name, "profile": study.profile, "seed": study.seed if args.seed is None else args.seed,
            "backend": study.backend, "family": study.family, "studies": study.studies,
            "comparisons": {study.name: study.comparisons}}


def note_alike_curves(study: str, profile) -> None:
    """A note on stderr where the profile's pool caps curves of a built-in figure to one advisor
    count (docs/experiments.md): each keeps its label, and their comparisons compare alike runs."""
    import sys

    from multiadvisor.experiments.definitions import BUILTIN_STUDIES
    from multiadvisor.experiments.runner import run_labels

    curves = BUILTIN_STUDIES[study] or ()
    alike: dict[str, list[str]] = {}
    for curve, label in zip(curves, run_labels(curves, profile)):
        alike.setdefault(label, []).append(curve.role)
    groups = [roles for roles in alike.values() if len(roles) > 1]
    if groups:
        more = f" (and {len(groups) - 1} more such group{'s' if len(groups) > 2 else ''})" if len(groups) > 1 else ""
        print(f"multiadvisor study: note: {study}: a pool of {profile.pool_size} advisors caps the curves "
              f"{' and '.join(groups[0])} at {profile.pool_size} advisors each{more}: comparisons between "
              "them compare the same runs", file=sys.stderr)


def write_study_report(runner, name: str, out: pathlib.Path, zero_shot: bool = True) -> pathlib.Path:
    import sys

    from multiadvisor.experiments import zero_shot as advice_alone
    from multiadvisor.experiments.advice_map import draw_advice_maps
    from multiadvisor.experiments.report import write_report
    from multiadvisor.experiments.study_lock import StoreLock

    out.mkdir(parents=True, exist_ok=True)
    # one report at a time per store: two studies ending together may share --out
    with StoreLock(runner.db, "report", f"the report of {runner.db}", quiet=True):
        runner.store_comparisons(name)  # this process's [[compare]] tables, whatever another stored since
        draw_advice_maps(runner, name, out)
        try:  # from the agents' checkpoints, as the advice maps (report cannot recompute it)
            if zero_shot:
                advice_alone.write_outputs(runner.store, out, progress=runner.progress,
                                           families={runner.family.name: runner.family}, skip_missing=True)
        except advice_alone.CannotMeasure as error:  # no agent there, one unreadable, or a family unknown: the report goes on
            print(f"multiadvisor: the advice executed alone is not measured: {error}", file=sys.stderr)
        return write_report(runner.db, out)  # optimal returns from each study's family
