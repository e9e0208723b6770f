"""``multiadvisor evaluate``: an agent, advice or both executed on one task, learning nothing.

    multiadvisor evaluate --agent a.npz --doors 3,20                      # the agent at home
    multiadvisor evaluate --advisors a.npz,b.npz --rho 1.0 --doors 4,20   # the advice alone (zero-shot)
    multiadvisor evaluate --agent b.npz --advisors a.npz --doors 4,20 --greedy --log episodes.csv

Executes Eq. 4 of the agent's actor and the advisors' Eq. 7 (either uniform when not given;
``multiadvisor.evaluate``, docs/learner.md) and prints how many episodes reach the goal and
their mean return, length and bumps.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys

from multiadvisor.commands._common import (
    advisor_paths,
    check_checkpoint_files,
    check_csv_replaceable,
    load_checked,
    target_task,
)

#: the per-episode CSV's header; goal: the episode reached the goal (read by the family; where
#: it cannot tell, the environment ended the episode)
LOG_COLUMNS = ("episode", "return", "length", "bumps", "terminated", "goal")


@dataclasses.dataclass(frozen=True)
class Args:
    agent: pathlib.Path | None = None
    """the agent checkpoint whose actor acts (.npz); none: a uniform actor"""
    doors: str | None = None
    """Five Rooms: the task's configuration 'i,j', each in 0..25"""
    family: str = "five_rooms"
    """task family: five_rooms, offices, frozen_lake, or package.module:ClassName"""
    member: int | None = None
    """the task's member of the family (Five Rooms: 26 i + j; give --doors or --member)"""
    advisors: str | None = None
    """comma-separated advisor checkpoints, combined by Eq. 7; none: no advice"""
    rho: float = 0.99
    """Eq. 7's rho in [0, 1] (1: the advisors' plain average)"""
    episodes: int = 10
    """episodes to execute"""
    seed: int = 0
    """seed of the draws"""
    greedy: bool = False
    """take the most probable action of each state (ties drawn) instead of drawing from the policy"""
    log: pathlib.Path | None = None
    """where to write the per-episode CSV: episode,return,length,bumps,terminated,goal"""


def run(args: Args) -> int:
    from multiadvisor.learner.config import check_positive, check_rho, check_seed

    family, member, label = target_task(args, need_jax_core=False)
    check_rho(args.rho, "--rho")
    check_seed(args.seed, "--seed")
    check_positive(args.episodes, "--episodes")
    paths = advisor_paths(args.advisors, "evaluate")
    if not paths and args.rho != Args.rho:
        print(f"multiadvisor evaluate: warning: --rho {args.rho} has no effect without --advisors", file=sys.stderr)
    inputs = ([] if args.agent is None else [("--agent", args.agent)]) + [("advisor", p) for p in paths]
    check_checkpoint_files(inputs)
    if args.log is not None:
        from multiadvisor._paths import check_output_files

        check_output_files({"--log": args.log}, inputs={f"{what} {path}": path for what, path in inputs})
        check_csv_replaceable(args.log, LOG_COLUMNS, "evaluate")

    import numpy as np

    from multiadvisor.learner import evaluate

    agents = load_checked([path for _, path in inputs], family)
    agent = agents.pop(0) if args.agent is not None else None
    env = family.make_env(member)
    try:
        rho = args.rho if agents else Args.rho  # without advisors it does nothing: warned above, once
        log = evaluate(env, agent, agents or None, rho, args.episodes, args.seed, args.greedy)
    finally:
        env.close()
    reached = family.goal_reached(log)
    optimal = family.optimal_return(member)
    count = f"{len(agents)} advisor{'s' if len(agents) != 1 else ''} (rho {args.rho})"
    if agent is not None:
        what = "the agent" + (f" with {count}" if agents else "")
    else:  # Eq. 4 with a uniform actor: the advice alone
        what = f"the advice of {count} alone" if agents else "a uniform actor"
    plural = "s" if args.episodes != 1 else ""
    print(f"{what} on {label}, {args.episodes} episode{plural} ({'greedy' if args.greedy else 'drawn'}): the goal in "
          f"{int(np.sum(reached))}, mean return {float(np.mean(log['return'])):.1f}"
          + (f" (optimal {optimal:.0f})" if optimal is not None else "")
          + f", mean length {float(np.mean(log['length'])):.1f}, bumps {float(np.mean(log['bumps'])):.1f} an episode")
    if args.log is not None:
        from multiadvisor._paths import write_text

        lines = [",".join(LOG_COLUMNS)] + [
            f"{k + 1},{float(log['return'][k]):g},{int(log['length'][k])},{int(log['bumps'][k])},"
            f"{int(log['terminated'][k])},{int(reached[k])}" for k in range(args.episodes)]
        write_text(args.log, "\n".join(lines) + "\n")
        print(f"wrote {args.log}")
    return 0
