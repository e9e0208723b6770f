"""What the commands that take a task and advisors share: the target task of --family,
--doors and --member, the --advisors files, loading agent checkpoints checked against a
family, and refusing to replace a --log that is not one of the command's own."""

from __future__ import annotations

import csv
import pathlib
import sys

import tyro

#: for an option whose help says its default itself: tyro would add "(default: None)" after it
OWN_DEFAULT = tyro.conf.arg(help_behavior_hint="")


def advisor_paths(text: str | None, command: str = "train") -> list[pathlib.Path]:
    """The files of a comma-separated --advisors (none: []); warns of a file given twice."""
    if text is None:
        return []
    paths = [pathlib.Path(p.strip()) for p in text.split(",") if p.strip()]
    if not paths:
        raise ValueError(f"--advisors names no files: {text!r}")
    seen: set[pathlib.Path] = set()
    for path in paths:
        if path.resolve() in seen:
            print(f"multiadvisor {command}: warning: advisor {path} is given more than once; each time counts as one "
                  "more advisor in Eq. 7's average", file=sys.stderr)
        seen.add(path.resolve())
    return paths


def target_task(args, need_jax_core: bool = True):
    """(family, member, label) of the target task of ``args`` (its ``family``, ``doors`` and
    ``member``), checked; ``need_jax_core``: refuse a family without one."""
    from multiadvisor.envs import parse_doors
    from multiadvisor.families import get_family

    family = get_family(args.family)
    if args.doors is not None:
        if args.member is not None:
            raise ValueError("give --doors or --member, not both")
        try:
            member = family.member_from_doors(parse_doors(args.doors))
        except NotImplementedError:
            raise ValueError(f"--doors is for Five Rooms; give --member for the {family.name} family") from None
    elif args.member is not None:
        member = family.check_member(args.member)
    else:
        raise ValueError("give the target task: --doors i,j (Five Rooms) or --member K")
    if need_jax_core and not family.has_jax_core:
        raise ValueError(f"the {family.name} family has no JAX core; train it with multiadvisor.learn in Python")
    return family, member, family.describe(member)


def check_checkpoint_files(files) -> None:
    """ValueError naming the first of ``files`` ((what, path) pairs: "advisor", "--agent") that
    is a directory or missing."""
    for what, path in files:
        if path.is_dir():
            raise ValueError(f"{what} {path} is a directory, not an agent checkpoint")
        if not path.is_file():
            raise ValueError(f"{what} file not found: {path}")


def load_checked(paths, family) -> list:
    """The agents at ``paths``, each checked to be one of ``family``'s and, where its actor is a
    table over indices, to hold probabilities (a ValueError naming the file)."""
    from multiadvisor.learner import load_agent
    from multiadvisor.learner.advice import check_advice

    agents = []
    for path in paths:
        agent = load_agent(path)  # a ValueError names the file
        try:
            agent.check_task(family)
            if agent.index_inputs:  # a NaN or negative actor executes nothing meaningful, as agent or advisor
                check_advice(agent.advice_table(), "its actor", (agent.num_observations, agent.num_actions))
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None
        agents.append(agent)
    return agents


def check_csv_replaceable(log: pathlib.Path, columns, command: str) -> None:
    """An existing, non-empty --log is replaced only if its first line is ``columns``."""
    if log.is_file() and log.stat().st_size > 0:
        try:
            with open(log, newline="", encoding="utf-8") as handle:
                first = next(csv.reader(handle), None)
        except (OSError, UnicodeDecodeError, csv.Error):
            first = None
        if first != list(columns):
            raise ValueError(f"--log {log} exists and is not an episode CSV (its first line is not "
                             f"{','.join(columns)}); {command} would replace it: give another --log or remove it")


def register_families(specs) -> dict[str, str]:
    """Import and register each ``package.module:Class`` of ``specs`` (a command's --family),
    so that the studies of a store that name those families by name can be read; each spec to
    the name of its family."""
    from multiadvisor.families import get_family

    names = {}
    for spec in specs:
        if ":" not in spec:
            raise ValueError(f"--family {spec!r}: give a family of your own as package.module:Class "
                             "(the built-in ones are known already)")
        names[spec] = get_family(spec).name
    return names


def unused_families(store, db, registered: dict[str, str]) -> str | None:
    """A warning naming the --family specs (``register_families``' result) whose family none of
    the store's studies uses, a misspelt module or another store's family; None where all are used."""
    used = {s["family"] for s in store.studies()}
    unused = [f"{spec} (the {name!r} family)" for spec, name in registered.items() if name not in used]
    if not unused:
        return None
    return f"warning: no study of {db} is of --family {', '.join(unused)}"


def unknown_families(store, db, consequence: str = "") -> str | None:
    """Where a store's studies name families that this process does not know: a message naming
    them, ``consequence`` and the flag that brings them in; None where it knows them all."""
    from multiadvisor.families import family_names

    unknown = sorted({s["family"] for s in store.studies()} - set(family_names()))
    if not unknown:
        return None
    return (f"{db}: task famil{'ies' if len(unknown) > 1 else 'y'} {', '.join(map(repr, unknown))} not known "
            f"to this process{consequence}; --family package.module:Class brings in a family of your own")


def report_failed(failed: list[tuple[str, str, str]]) -> int:
    """The exit status of a command whose runs are ``failed`` (``StudyRunner.failed_runs``): 0
    when none failed, else 1 after a line on standard error that counts them and names the
    first, so that scripts see what the study's progress did not say."""
    if not failed:
        return 0
    study, run_key, line = failed[0]
    print(f"{len(failed)} run{'s' if len(failed) > 1 else ''} failed, recorded with {'their errors' if len(failed) > 1 else 'its error'} "
          f"(the runs table's error column); the first, {run_key} of study {study!r}: {line.rstrip('.')}. "
          "--retry-failed computes them again", file=sys.stderr)
    return 1
