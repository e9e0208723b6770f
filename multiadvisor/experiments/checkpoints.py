"""The agent checkpoints of a results store's runs: where they lie and loading them checked.

Agents are saved beside a store (``<store>-agents/``) and not committed with it, so a
checkpoint may be missing; one that is there must be an agent of its run's family and member.
"""

from __future__ import annotations

import pathlib
from typing import Any

from .store import ResultsStore


def checkpoint_paths(store: ResultsStore) -> dict[int, pathlib.Path]:
    """Run id -> the path of its agent checkpoint (relative paths from the store's folder)."""
    paths = {}
    for row in store.agents():
        path = pathlib.Path(row["path"])
        paths[int(row["run_id"])] = path if path.is_absolute() else store.path.parent / path
    return paths


def run_member(run: dict[str, Any], family) -> int:
    """The member of ``family`` that ``run`` trained on."""
    member = run["curve_json"].get("member")
    return int(family.member_from_columns(run["member_i"], run["member_j"]) if member is None else member)


def load_run_agent(store: ResultsStore, run: dict[str, Any], path: pathlib.Path, family):
    """The agent at ``path``, checked to be one of ``family``'s on ``run``'s member with
    ``run``'s backend; a ValueError naming the checkpoint, the run and the store otherwise."""
    from multiadvisor.learner.agent import load_agent

    agent = load_agent(path)
    try:  # another family's agent would be indexed by this family's cells
        agent.check_task(family, run_member(run, family))
        if run.get("backend") and agent.config.backend != run["backend"]:
            raise ValueError(f"it is a {agent.config.backend} agent, where the run is {run['backend']}")
    except ValueError as error:
        raise ValueError(f"{path}: the checkpoint of run {run['id']} ({run['run_key']}) in {store.path}: {error}") from None
    return agent
