"""Whether two results stores hold the same numbers: their episode rows, run by run.

    .venv/bin/python scripts/same_rows.py /tmp/z5/neural.sqlite docs/results/neural-zen2/neural.sqlite

Runs are matched by study (its name, profile, family and seed) and run key; a run's rows are
its status and every episode's
index, return, length, environment steps, bumps, fallbacks and correction fallbacks. Prints,
study by study, how many matched runs are equal in every row and, for the others, the first
episode that differs (a study named with its profile, family and seed where a store holds
several of that name); then the runs only one store holds. Exit status 0 when every matched
run is equal, 1 otherwise. Both stores are opened read-only.
"""

from __future__ import annotations

import argparse
import collections
import sqlite3
import sys

ROWS = ('SELECT s.name, s.profile, s.family, s.seed, r.run_key, r.status, e.idx, e."return", e.length, '
        "e.env_steps, e.bumps, e.fallbacks, e.correction_fallbacks FROM runs r JOIN studies s ON s.id = r.study_id "
        "LEFT JOIN episodes e ON e.run_id = r.id ORDER BY s.id, r.run_key, e.idx")

Study = tuple  # (name, profile, family, seed)


def episode_rows(path: str) -> dict[tuple[Study, str], list[tuple]]:
    """(study, run key) -> the run's rows, from the store at ``path`` (read-only)."""
    try:
        conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        found = conn.execute(ROWS).fetchall()
    except sqlite3.Error as error:
        raise SystemExit(f"{path}: not a results store that can be read ({error})") from None
    runs: dict[tuple[Study, str], list[tuple]] = collections.defaultdict(list)
    for name, profile, family, seed, key, *row in found:
        runs[((name, profile, family, seed), key)].append(tuple(row))
    conn.close()
    return runs


def labels(studies) -> dict[Study, str]:
    """Each study's name, with its profile, family and seed where the name is not unique."""
    names = collections.Counter(study[0] for study in studies)
    return {study: study[0] if names[study[0]] == 1 else f"{study[0]} ({study[1]}, {study[2]}, seed {study[3]})"
            for study in studies}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("first")
    parser.add_argument("second")
    args = parser.parse_args(argv)
    a, b = episode_rows(args.first), episode_rows(args.second)
    studies: dict[Study, list] = collections.defaultdict(lambda: [0, []])
    for run in sorted(set(a) & set(b)):
        if a[run] == b[run]:
            studies[run[0]][0] += 1
        else:
            first = next((i for i, (x, y) in enumerate(zip(a[run], b[run])) if x != y), min(len(a[run]), len(b[run])))
            studies[run[0]][1].append((first, run[1]))
    label = labels({run[0] for run in set(a) | set(b)})
    for study, (same, differ) in sorted(studies.items(), key=lambda item: label[item[0]]):
        line = f"{label[study]}: {same} runs equal in every row, {len(differ)} differ"
        if differ:
            line += " (first differing episode: " + ", ".join(f"{key} {i}" for i, key in sorted(differ)) + ")"
        print(line)
    print(f"runs only in {args.first}: {len(set(a) - set(b))}; only in {args.second}: {len(set(b) - set(a))}")
    return 0 if all(not d for _, d in studies.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
