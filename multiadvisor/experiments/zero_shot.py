"""Advice executed alone: what each run's advice does on its target before anything is learned.

An advised agent's actor starts uniform (tables) or nearly uniform (networks), so Eq. 4 first
executes the advice itself (Eq. 7 of its advisors at its rho). This module runs that policy
zero-shot, learning nothing (``multiadvisor.learner.evaluation``), for every done advised run
of a store (figure studies, rho maps, study files) and growing-pool run on its target, and
each pool agent's own actor on its own task ("at home"):

- ``measure(store, episodes, seed, greedy)``: one row a run: the share of its episodes
  that reach the goal, their mean return and bumps, beside what the store recorded of the
  run's learning (its first episode's return and its jump-start) and the return of a
  shortest episode where the family knows it. Runs without advisors
  execute the uniform random policy. The advisors' checkpoints must lie where the store
  names them (agents are not committed with stores: training the pool again computes them);
- ``summarise(rows)``: per study and curve, means over runs with 95 % bootstrap intervals;
- ``markdown(summary, ...)``: the table ``multiadvisor zero-shot`` prints and writes;
  ``plot_summary``: its goal shares as a bar chart.

Each run's episodes draw from a key of its own (``seed``, the study and the run key), so a
run's numbers do not depend on the others measured beside it. Families with a JAX core run in
batches (``evaluation.rollout``), the others through their Gymnasium environments
(``evaluation.run_table``, the same draws). The goal share is read by the family
(``episode_success``); where it cannot tell, it is the share of episodes the environment ended.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from . import stats
from .checkpoints import checkpoint_paths, load_run_agent, run_member
from .runner import seed_for
from .store import ResultsStore

#: run kinds measured: advised and growing-pool runs (their advice), pool agents (their own actor, at home)
KINDS = ("advised", "growing", "pool")
AT_HOME = "at home: its own actor on its own task"
#: the order of the summary's studies (any other after them, by name)
STUDY_ORDER = ("pool", "fig3", "fig5", "fig7", "fig9", "growing", "rho-map")
#: runs computed in one compiled call (a shorter last chunk is padded: one shape, compiled once)
BATCH = 64
#: the files ``write_outputs`` writes into its folder
FILES = ("zero-shot.md", "zero-shot.json", "zero-shot.png")


class CannotMeasure(ValueError):
    """A store whose runs cannot be executed here: an advisor checkpoint is missing,
    unreadable or another task's, or a study's family is unknown to this process."""


class MissingCheckpoints(CannotMeasure):
    """Advisor checkpoints a store names are not where it says (agents are not committed)."""


class BadCheckpoint(CannotMeasure):
    """A checkpoint that cannot be read, or is not an agent of its run's task."""


def fingerprint(store: ResultsStore) -> str:
    """A digest of the store's measured runs (their ids, studies, keys and creation times):
    equal only while the store holds the runs a table measured."""
    import hashlib
    import json

    runs = sorted((r["id"], r["study_id"], r["run_key"], r["created_at"])
                  for r in store.runs(status="done") if r["kind"] in KINDS)
    return hashlib.sha256(json.dumps(runs).encode()).hexdigest()


def measure(store: ResultsStore, episodes: int = 20, seed: int = 0, greedy: bool = False,
            progress: bool = True, families=None, skip_missing: bool = False) -> list[dict[str, Any]]:
    """One row per done advised, growing-pool and pool run of ``store`` (see the module
    docstring). ``families``: name -> ``TaskFamily`` for families not registered by name (a
    runner's own); the others come from ``get_family``. A missing checkpoint raises
    ``MissingCheckpoints``; with ``skip_missing`` the runs that need one are left out
    (``unmeasurable`` lists them), unless none of the checkpoints needed is there."""
    import jax
    from tqdm.auto import tqdm

    from multiadvisor.families import get_family
    from multiadvisor.learner import equations
    from multiadvisor.learner.config import check_flag, check_positive, check_seed
    from multiadvisor.learner.evaluation import executed_policy, rollout, run_table
    from multiadvisor.learner.train import uniform_advice

    episodes, seed, greedy = check_positive(episodes, "episodes"), check_seed(seed), check_flag(greedy, "greedy")
    studies = {s["id"]: s for s in store.studies()}
    done = store.runs(status="done")
    runs = [r for r in done if r["kind"] in KINDS]
    by_id = {r["id"]: r for r in done}
    paths = checkpoint_paths(store)
    needed = sorted({i for r in runs for i in _needed(r)})
    missing = [i for i in needed if not _present(paths, i)]
    skipped = {r["run_id"] for r in unmeasurable(store, runs, paths)}
    if missing and not (skip_missing and len(missing) < len(needed)):  # none there: a store without its agents
        first = paths.get(missing[0], f"run {missing[0]}: no checkpoint recorded")
        raise MissingCheckpoints(
            f"{store.path}: {len(missing)} of the {len(needed)} advisor checkpoints are missing (first: {first}); "
            "agents are not committed with stores: train the pool again into a copy of the store "
            "(docs/experiments.md, 'Advice executed alone')")
    runs = [r for r in runs if r["id"] not in skipped]
    labels = _study_labels(studies.values())
    groups: dict[str, list] = {}
    for run in runs:
        study = studies[run["study_id"]]
        groups.setdefault(study["family"], []).append(({**study, "label": labels[study["id"]]}, run))
    known = dict(families or {})
    for name in groups:
        if name not in known:
            try:
                known[name] = get_family(name)
            except ValueError as error:
                raise CannotMeasure(f"{store.path}: {error}") from None

    tables: dict[int, np.ndarray] = {}

    def table(run_id: int, family) -> np.ndarray:
        if run_id not in tables:
            try:
                tables[run_id] = load_run_agent(store, by_id[run_id], paths[run_id], family).advice_table()
            except ValueError as error:  # unreadable, or another task's agent: named
                raise BadCheckpoint(str(error)) from None
        return tables[run_id]

    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(runs), disable=not progress, unit="run", desc="zero-shot")
    try:
        for family_name, members in groups.items():
            family = known[family_name]
            env = family.jax_env()
            if env is not None:
                run_batch = jax.jit(jax.vmap(lambda p, e, k: rollout(env, p, e, k, episodes)))
            uniform = np.asarray(uniform_advice(family.num_observations, family.num_actions))
            for start in range(0, len(members), BATCH):
                chunk = members[start:start + BATCH]
                policies, params, seeds = [], [], []
                for study, run in chunk:
                    if run["kind"] == "pool":
                        policy = executed_policy(table(run["id"], family), None, greedy)
                    elif _advisor_ids(run):
                        advice = equations.combine_advisors(np.stack([table(i, family) for i in _advisor_ids(run)]),
                                                            run["rho"])
                        policy = executed_policy(None, advice, greedy)
                    else:
                        policy = executed_policy(uniform, None, greedy)
                    policies.append(np.asarray(policy))
                    seeds.append(seed_for(seed, "zero-shot", study["name"], run["run_key"]))
                    if env is not None:
                        params.append(family.params(run_member(run, family)))
                if env is not None:
                    pad = BATCH - len(chunk)  # copies of the last run, dropped below
                    stacked = jax.tree_util.tree_map(lambda *leaves: np.stack(leaves), *params, *[params[-1]] * pad)
                    keys = np.stack([jax.random.PRNGKey(s) for s in seeds + [seeds[-1]] * pad])
                    out = jax.device_get(run_batch(np.stack(policies + [policies[-1]] * pad), stacked, keys))
                    outs = [{name: value[k] for name, value in out.items()} for k in range(len(chunk))]
                else:  # no JAX core: the Gymnasium loop, the same draws
                    outs = []
                    for (study, run), policy, s in zip(chunk, policies, seeds):
                        gym_env = family.make_env(run_member(run, family))
                        try:
                            outs.append(run_table(gym_env, policy, episodes, s))
                        finally:
                            gym_env.close()
                for (study, run), out in zip(chunk, outs):
                    rows.append(_row(store, family, study, run, out))
                bar.update(len(chunk))
    finally:
        bar.close()
    return rows


def unmeasurable(store: ResultsStore, runs=None, paths=None) -> list[dict[str, Any]]:
    """The done runs of ``KINDS`` (or ``runs``) that need a checkpoint that is missing: a pool
    run its own, an advised or growing run its advisors'. One entry a run: its id, study id,
    run key and the first missing checkpoint's path."""
    runs = [r for r in store.runs(status="done") if r["kind"] in KINDS] if runs is None else runs
    paths = checkpoint_paths(store) if paths is None else paths
    out = []
    for run in runs:
        missing = [i for i in _needed(run) if not _present(paths, i)]
        if missing:
            out.append({"run_id": run["id"], "study_id": run["study_id"], "run_key": run["run_key"],
                        "missing": str(paths.get(missing[0], f"run {missing[0]}: no checkpoint recorded"))})
    return out


def _needed(run: dict[str, Any]) -> list[int]:
    """The runs whose checkpoints executing ``run`` needs: its own (a pool agent at home) or its advisors'."""
    return [run["id"]] if run["kind"] == "pool" else _advisor_ids(run)


def _present(paths, run_id: int) -> bool:
    return run_id in paths and paths[run_id].is_file()


def _study_labels(studies) -> dict[int, str]:
    """Study id -> its name, or, where the store holds several studies of that name (profiles,
    families or seeds), the name with its profile, family and seed."""
    studies = list(studies)
    names = [s["name"] for s in studies]
    return {s["id"]: s["name"] if names.count(s["name"]) == 1 else
            f"{s['name']} ({s['profile']}, {s['family']}, seed {s['seed']})" for s in studies}


def _advisor_ids(run: dict[str, Any]) -> list[int]:
    return [int(i) for i in run["advisor_ids_json"] or []]  # decoded by the store


def _row(store, family, study, run, episodes: dict[str, np.ndarray]) -> dict[str, Any]:
    learned = store.episodes(run["id"])["return"]
    member = run_member(run, family)
    optimal = family.optimal_return(member)
    return {
        "study": study["label"], "study_name": study["name"], "curve": AT_HOME if run["kind"] == "pool" else run["curve"],
        "kind": run["kind"], "run_id": run["id"], "run_key": run["run_key"], "member": member,
        "advisors": len(_advisor_ids(run)), "rho": run["rho"], "goal": float(np.mean(family.goal_reached(episodes))), "return": float(np.mean(episodes["return"])),
        "bumps": float(np.mean(episodes["bumps"])), "optimal": None if optimal is None else float(optimal),
        "learned_first": float(learned[0]) if len(learned) else None,
        "learned_jumpstart": float(stats.jumpstart(learned[None])[0]) if len(learned) else None,
    }


def summarise(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (study, curve): the run count and means over runs, the goal share and the return
    with 95 % bootstrap intervals. Studies in ``STUDY_ORDER`` (then by name), curves in the
    rows' order."""
    keyed: dict[tuple[str, str], list] = {}
    for row in rows:
        keyed.setdefault((row["study"], row["curve"]), []).append(row)
    rank = {name: k for k, name in enumerate(STUDY_ORDER)}
    name_of = {row["study"]: row.get("study_name", row["study"]) for row in rows}
    keyed = dict(sorted(keyed.items(), key=lambda item: (rank.get(name_of[item[0][0]], len(rank)), item[0][0])))
    summary = []
    for (study, curve), group in keyed.items():
        entry = {"study": study, "curve": curve, "runs": len(group)}
        for name in ("goal", "return"):
            entry[name] = stats.bootstrap_ci([r[name] for r in group])
        entry["bumps"] = float(np.mean([r["bumps"] for r in group]))
        for name in ("optimal", "learned_first", "learned_jumpstart"):
            values = [r[name] for r in group if r[name] is not None]
            entry[name] = float(np.mean(values)) if values else None
        summary.append(entry)
    return summary


def _interval(point_low_high, digits: int, scale: float = 1.0) -> str:
    point, low, high = (scale * v for v in point_low_high)
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def markdown(summary: Sequence[dict[str, Any]], episodes: int, seed: int, greedy: bool, store: str,
             skipped: Sequence[dict[str, Any]] = ()) -> str:
    """The summary as a markdown table with a header that says what was run, and a line on
    the runs left out (``unmeasurable``'s entries) when there are some."""
    drawn = "the most probable action of each state (ties drawn)" if greedy else "actions drawn from the policy"
    lines = [
        f"Advice executed alone, zero-shot, on each run's target (`{store}`): {episodes} episodes a run, "
        f"{drawn}, seed {seed}. Goal: the share of episodes that reach the goal (where the family cannot "
        "tell, that the environment ends); return and bumps: "
        "per episode; optimal: the return of a shortest episode; means over runs with 95 % bootstrap "
        "intervals. 'Learned': the run's recorded learning, its first episode's return and its "
        "jump-start (the first 10 % of its episodes).",
        "",
        "| study | curve | runs | goal (advice alone) | return (advice alone) | bumps | optimal | learned: first episode | learned: jump-start |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for e in summary:
        known = [f"{e[n]:.1f}" if e[n] is not None else "" for n in ("optimal", "learned_first", "learned_jumpstart")]
        lines.append(f"| {e['study']} | {e['curve']} | {e['runs']} | {_interval(e['goal'], 1, 100.0)} % | "
                     f"{_interval(e['return'], 1)} | {e['bumps']:.1f} | {' | '.join(known)} |")
    if skipped:
        lines += ["", f"Not measured: {len(skipped)} run{'s' if len(skipped) > 1 else ''}, whose checkpoints "
                  f"(a pool agent's own, an advised run's advisors') are missing (first: `{skipped[0]['missing']}`)."]
    return "\n".join(lines) + "\n"


def plot_summary(summary: Sequence[dict[str, Any]], path, title: str):
    """One bar per study and curve: the share of episodes the advice alone takes to the goal,
    with its 95 % interval; returns the PNG's path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from multiadvisor._paths import save_figure

    labels = [f"{e['study']}: {e['curve']}" for e in summary]
    goal = np.array([[100.0 * v for v in e["goal"]] for e in summary]).reshape(-1, 3)
    fig = Figure(figsize=(7.5, 1.2 + 0.22 * len(summary)))  # no pyplot: no global figure state
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    rows = np.arange(len(summary))[::-1]
    colors = ["C1" if e["curve"] == AT_HOME else "C0" for e in summary]
    ax.barh(rows, goal[:, 0], color=colors, height=0.7,
            xerr=np.abs(goal[:, 1:].T - goal[:, 0]), error_kw={"lw": 0.8, "capsize": 2})
    ax.set_yticks(rows, labels, fontsize=7)
    ax.set_xlim(0, 100)
    ax.set_xlabel("episodes that reach the goal, executed alone: the advice, or an agent at home (%)")
    ax.set_title(title, fontsize=9)
    ax.grid(axis="x", color="0.9")
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)


def write_outputs(store: ResultsStore, out, episodes: int = 20, seed: int = 0, greedy: bool = False,
                  progress: bool = True, families=None, skip_missing: bool = False) -> list[dict[str, Any]]:
    """``measure`` the store and write ``FILES`` into the folder ``out`` (nothing when the store
    has no run to measure), removing the folder's earlier ones first; returns the summary.
    ``zero-shot.json``'s settings name the store (its path relative to ``out``, so a folder
    moved with its store still names it) and its runs (``fingerprint``), so that a report
    embeds only a table of the store as it is; its ``skipped`` lists the runs ``skip_missing``
    left out."""
    import json
    import os
    import pathlib

    from multiadvisor._paths import write_text

    out = pathlib.Path(out)
    for name in FILES:  # an earlier table of the folder is never left beside a failed measurement
        (out / name).unlink(missing_ok=True)
    # before the runs are read: a run recorded meanwhile (another process) makes the table out of
    # date rather than a table that seems to hold it
    runs_measured = fingerprint(store)
    rows = measure(store, episodes, seed, greedy, progress, families, skip_missing)
    if not rows:
        return []
    skipped = unmeasurable(store) if skip_missing else []
    summary = summarise(rows)
    name = store.path.name
    write_text(out / FILES[0], markdown(summary, episodes, seed, greedy, name, skipped))
    settings = {"db": os.path.relpath(store.path.resolve(), out.resolve()), "episodes": episodes, "seed": seed,
                "greedy": greedy, "fingerprint": runs_measured}
    write_text(out / FILES[1], json.dumps({"settings": settings, "summary": summary, "runs": rows,
                                           "skipped": skipped}, indent=1) + "\n")
    drawn = "greedy" if greedy else "drawn"
    plot_summary(summary, out / FILES[2], f"{name}: executed alone, {episodes} episodes a run ({drawn})")
    return summary
