"""``multiadvisor export``: every episode of a results store as one CSV row, with its run's
fields, for pandas or R.

    multiadvisor export --db out/paper.sqlite --out episodes.csv
    multiadvisor export --db out/paper.sqlite --out fig5.csv --study fig5

Columns (``COLUMNS``): the study (name, profile, family, seed), the run (id, key, kind,
curve, the paper's curve label as ``role``, rho (empty without advice), correction as 0/1,
number of advisors, the task as ``member`` and its columns ``member_i``, ``member_j``: the
door configuration in Five Rooms, (member, 0) in other families; seed, backend, status,
code version, JAX and jaxlib versions (empty where unknown)), then the episode (``episode``,
numbered from 1 as in ``train --log``; the store's ``idx`` + 1), return, length, cumulative env_steps, bumps, fallbacks, correction_fallbacks).
Returns are written exactly (shortest round-trip decimal).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib

from multiadvisor.learner.episodes import CSV_COLUMNS

RUN_COLUMNS = ("study", "profile", "family", "study_seed", "run_id", "run_key", "kind", "curve", "role", "rho",
               "correction", "n_advisors", "member", "member_i", "member_j", "seed", "backend", "status",
               "code_version", "jax", "jaxlib")
EPISODE_COLUMNS = CSV_COLUMNS  # the episode (from 1, as train --log), then its fields
COLUMNS = RUN_COLUMNS + EPISODE_COLUMNS


@dataclasses.dataclass(frozen=True)
class Args:
    db: pathlib.Path
    """The SQLite results store written by multiadvisor study or multiadvisor pool."""
    out: pathlib.Path
    """The CSV file to write (written atomically; folders are created)."""
    study: tuple[str, ...] = ()
    """Only these studies (names such as pool, fig3, growing); default: every study."""
    overwrite: bool = False
    """Replace --out if it exists (refused otherwise)."""


def run(args: Args) -> int:
    from multiadvisor._paths import check_output_file
    from multiadvisor.experiments.store import ResultsStore

    check_output_file(args.out, "--out")
    if args.out.exists() and args.out.resolve() == args.db.resolve():
        raise ValueError(f"--out {args.out} is the results store itself")
    with ResultsStore.open_existing(args.db) as store:  # a missing or foreign file is refused here
        studies = store.studies()
        names = {s["name"] for s in studies}
        unknown = sorted(set(args.study) - names)
        if unknown:
            raise ValueError(f"{args.db}: no study {', '.join(map(repr, unknown))}; it holds "
                             f"{', '.join(sorted(names)) or 'no studies'}")
        if args.out.exists() and not args.overwrite:
            raise ValueError(f"{args.out} exists; pass --overwrite to replace it")
        wanted = [s for s in studies if not args.study or s["name"] in args.study]
        count = write_csv(store, wanted, args.out)
    print(f"wrote {args.out}: {count:,} episodes of {len(wanted)} stud{'y' if len(wanted) == 1 else 'ies'}")
    return 0


def write_csv(store, studies, path: pathlib.Path) -> int:
    """Write the episodes of ``studies`` (rows of ``store.studies()``) to ``path``; returns
    the number of episode rows."""
    from multiadvisor._paths import atomic_write

    provenance = store.provenances()
    count = 0
    with atomic_write(path, "x", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        for study in studies:
            member_of = _members(study["family"])
            for run in store.runs(study_id=study["id"], status=None):
                fields = _run_fields(study, run, member_of, provenance.get(run["provenance_id"], {}))
                episodes = store.episodes(run["id"])
                columns = [episodes[name] for name in EPISODE_COLUMNS[1:]]
                for episode, values in enumerate(zip(*columns), start=1):
                    ret, *counts = values
                    writer.writerow([*fields, episode, repr(float(ret)), *(int(c) for c in counts)])
                    count += 1
    return count


def _run_fields(study: dict, run: dict, member_of, provenance: dict) -> list:
    curve = run["curve_json"] if isinstance(run["curve_json"], dict) else json.loads(run["curve_json"])
    member = curve.get("member")
    if member is None:
        member = member_of(run["member_i"], run["member_j"])
    return [study["name"], study["profile"], study["family"], study["seed"], run["id"], run["run_key"],
            run["kind"], run["curve"], curve.get("role", run["curve"]),
            "" if run["rho"] is None else repr(float(run["rho"])), int(run["correction"]),
            len(run["advisor_ids_json"]), "" if member is None else int(member), run["member_i"], run["member_j"],
            run["seed"], run["backend"], run["status"], run["code_version"],
            provenance.get("jax", ""), provenance.get("jaxlib", "")]


def _members(family_name: str):
    """(member_i, member_j) -> member of a registered family; None where it is not registered."""
    from multiadvisor.families import get_family

    try:
        family = get_family(family_name)
    except ValueError:
        return lambda i, j: None
    return lambda i, j: family.member_from_columns(int(i), int(j))
