"""What a study costs on one device, from measured seconds per vmapped step.

The study runner trains its runs in vmapped batches (``StudyRunner._jobs``): a batch of K
agents advances every agent one environment step per step of the fused loop, so a batch
training E episodes of at most L steps each costs about E * L * t(K) seconds, where t(K) is
the measured time of one vmapped step at width K (agent-steps/s = K / t(K)). Batches run one
after another, the growing pool's stages too. ``paper_batches`` lists the batches the paper's
studies (``definitions.STUDIES``) would be run in, ``wall_seconds`` prices them, and
``size_episodes`` picks the episode count of a smaller study that fits a time budget.

Five Rooms truncates an episode at 500 steps (``WORST_LENGTH``): an agent that never reaches
the goal spends 500 steps an episode, which is the upper bound of every figure here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping, Sequence

WORST_LENGTH = 500  # Five Rooms' step limit an episode


@dataclasses.dataclass(frozen=True)
class Batch:
    study: str
    width: int  # agents vmapped together (runs of the batch)
    episodes: int


def balanced_widths(runs: int, width: int) -> list[int]:
    """Widths of the batches the runner splits ``runs`` runs into at ``width`` parallel agents:
    the fewest batches, of equal size (100 runs at 64: two of 50)."""
    if runs < 1 or width < 1:
        raise ValueError(f"runs and width must be positive, got {runs} and {width}")
    count = -(-runs // width)
    size = -(-runs // count)
    return [min(size, runs - start) for start in range(0, runs, size)]


def _group_batches(study: str, specs, width: int) -> list[Batch]:
    groups: dict[tuple[int, bool], int] = {}
    for spec in specs:
        key = (spec.episodes, spec.correction)
        groups[key] = groups.get(key, 0) + 1
    return [Batch(study, w, episodes) for (episodes, _), n in groups.items() for w in balanced_widths(n, width)]


def paper_batches(profile_name: str = "paper", seed: int = 0, studies: Sequence[str] | None = None) -> list[Batch]:
    """The batches a profile's pool and studies (default: the paper's, ``definitions.STUDIES``)
    are run in on Five Rooms, planned as the runner plans them (no training)."""
    from .definitions import BUILTIN_STUDIES, STUDIES, get_profile
    from .runner import plan_figure, plan_growing, plan_pool, split_twins

    profile = get_profile(profile_name)
    width = profile.parallel_agents
    pool = plan_pool(profile, seed)
    batches = _group_batches("pool", pool, width)
    for study in STUDIES if studies is None else studies:
        if BUILTIN_STUDIES[study] is None:
            for stage in plan_growing(profile, seed, study=study):  # one stage after another
                batches += _group_batches(study, stage, width)
        else:
            # runs recorded from a twin's outcome are not computed
            batches += _group_batches(study, split_twins(plan_figure(study, profile, seed, pool))[0], width)
    return batches


def step_seconds(times: Mapping[int, float], width: int) -> float:
    """Seconds of one vmapped step at ``width``, from ``times`` (measured width -> seconds):
    the time of the narrowest measured width at least as wide (a wider batch is never
    cheaper a step); beyond the widest, that time scaled by the width (linear: no gain
    assumed from width past what was measured)."""
    if not times:
        raise ValueError("no measured step times")
    wider = [k for k in times if k >= width]
    if wider:
        return float(times[min(wider)])
    widest = max(times)
    return float(times[widest]) * width / widest


def wall_seconds(batches: Sequence[Batch], times: Mapping[int, float], mean_length: float = WORST_LENGTH) -> float:
    """Seconds to train ``batches`` one after another at ``mean_length`` steps an episode."""
    return sum(b.episodes * mean_length * step_seconds(times, b.width) for b in batches)


def agent_steps(batches: Sequence[Batch], mean_length: float = WORST_LENGTH) -> float:
    return sum(b.width * b.episodes * mean_length for b in batches)


def size_episodes(budget_s: float, times: Mapping[int, float], widths: Sequence[int], compile_s: float = 0.0,
                  margin: float = 1.3, max_episodes: int = 60, length: float = WORST_LENGTH) -> int:
    """The most episodes (at most ``max_episodes``; 0 if not even one fits) for batches of
    ``widths``, run one after another, to end within ``budget_s`` seconds after
    ``compile_s`` of compilation, every episode ``length`` steps and the time ``margin``
    times the measured one."""
    if not margin >= 1.0:
        raise ValueError(f"margin must be at least 1, got {margin}")
    per_episode = margin * length * sum(step_seconds(times, w) for w in widths)
    if per_episode <= 0:
        raise ValueError("measured step times must be positive")
    return max(0, min(int(max_episodes), math.floor((budget_s - compile_s) / per_episode)))
