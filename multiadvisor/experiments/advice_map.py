"""Advice maps: where the advisors of a target agree and where they disagree.

For the first target of a figure, the entropy of the combined advice (Eq. 7) in every cell,
for the curve with the most advisors and for the one with the fewest. Any family whose
observations are grid cells (``TaskFamily.grid_shape``) gets maps, with the target's and the
advisors' ``TaskFamily.marked_cells`` (Five Rooms: their doors).
"""

from __future__ import annotations

import pathlib
import sys

from .analysis import figure_slug
from .definitions import expand_studies


def draw_advice_maps(runner, name: str, out: pathlib.Path) -> list[pathlib.Path]:
    from .figures import plot_advice_map

    family = runner.family
    paths: list[pathlib.Path] = []
    figures = [s for s in expand_studies(name, runner.studies) if runner.studies[s] is not None]
    if not figures or family.grid_shape is None:
        return paths
    pool = runner.plan_pool()
    member_of = {p.run_key: p.member for p in pool}
    stored = runner.store.studies()
    for study in figures:
        own = runner._own_studies({study})  # this runner's profile, family and seed
        slug = figure_slug(own[0], stored) if own else study  # the report's name for its figures
        specs = [s for s in runner.plan_figure(study, pool) if s.advisors and s.run_key.endswith("-000")]
        if not specs:
            continue
        most = max(specs, key=lambda s: len(s.advisors))
        fewest = min(specs, key=lambda s: len(s.advisors))
        for tag, spec in (("many", most), ("few", fewest)):
            advisors = [member_of[k] for k in spec.advisors]
            marks = dict(target_cells=family.marked_cells(spec.member),
                         advisor_cells=[c for m in advisors for c in family.marked_cells(m)],
                         n_advisors=len(advisors))
            path = out / f"{slug}_advice_map_{tag}.png"
            try:
                advice = runner.advice_for(spec)
            except ValueError as error:  # a store copied without its agents (MissingCheckpoint), or one
                # unreadable or of another task: the report goes on without this map
                print(f"multiadvisor: {study}: advice map '{tag}' not drawn: {error}", file=sys.stderr)
                continue
            plot_advice_map(
                advice, family.blocked_cells(spec.member), path,
                title=f"{slug}: advice entropy for target {family.describe(spec.member)}, {spec.curve}",
                **marks,
            )
            paths.append(path)
    return paths
