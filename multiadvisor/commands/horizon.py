"""``multiadvisor horizon``: no-advice learning curves of the paper's neural configuration.

Three seeds on the original doors (12, 12) and one seed on (3, 20) and on (20, 3), 100
episodes each, with ``BDPIConfig(backend="neural")``'s defaults, into a results store
(study ``neural-horizon``). Hours on a CPU: every run saves its training state every
--checkpoint-every seconds and a restart with the same arguments resumes it; the episodes
of the run in flight are written to ``<store>-partial/`` at each save.

    multiadvisor horizon --db docs/results/neural-horizon.sqlite
    multiadvisor horizon --estimate            # time 300 learning steps, print the expected hours
    multiadvisor horizon --init torch --db out/horizon-torch.sqlite
    multiadvisor horizon --truncation terminal     # the 500th step an end, as the original BDPI
    multiadvisor horizon --actor-adam-scale 0.1    # the actor's Adam rate a tenth, as the original BDPI
    multiadvisor horizon --runs doors-12-12-seed1 doors-3-20-seed0   # only these runs

Several processes may share one store, each computing its own runs (``--runs``): the store
takes their writes one at a time. Their selections must not overlap: two processes on one
run would share its training state file.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated

import tyro

from multiadvisor.experiments.horizon import VARIANTS  # light: no JAX
from multiadvisor.learner.config import check_positive


@dataclasses.dataclass(frozen=True)
class Args:
    db: pathlib.Path = pathlib.Path("out/neural-horizon.sqlite")
    """the results store (agents and training states go beside it)"""
    episodes: int = 100
    """episodes per run"""
    init: str = VARIANTS["init"]
    """initial weights: glorot (the project's default) or torch (PyTorch nn.Linear's, as the original BDPI)"""
    truncation: str = VARIANTS["truncation"]
    """after an episode's 500th step: bootstrap (the project's default) or terminal (V(s') = 0, as the original BDPI)"""
    actor_adam_scale: float = VARIANTS["actor_adam_scale"]
    """the actor's Adam rate is the critics' (1e-4) times this: 1 (the paper's) or 0.1 (the original BDPI code's)"""
    checkpoint_every: float = 300.0
    """seconds between saves of the run in flight"""
    estimate: bool = False
    """only time a few hundred learning steps and print the expected hours; nothing is written"""
    estimate_steps: int = 300
    """learning steps timed by --estimate, rounded up to whole chunks of 100 (after warm-up chunks that fill the buffer)"""
    progress: bool = True
    """show a progress bar (--no-progress to hide)"""
    runs: Annotated[tuple[str, ...], tyro.conf.arg(help_behavior_hint="(default: all)")] = ()
    """run keys to compute, of doors-12-12-seed0, -seed1, -seed2, doors-3-20-seed0, doors-20-3-seed0"""


def run(args: Args) -> int:
    from multiadvisor.experiments import horizon

    variant = {"init": args.init, "truncation": args.truncation, "actor_adam_scale": args.actor_adam_scale}
    horizon.config_for(horizon.changed(variant))  # BDPIConfig's checks: a ValueError naming the field
    check_positive(args.episodes, "--episodes")
    if not args.checkpoint_every >= 0:
        raise ValueError(f"--checkpoint-every must be >= 0 seconds, got {args.checkpoint_every}")
    if args.estimate_steps < 1:
        raise ValueError(f"--estimate-steps must be at least 1, got {args.estimate_steps}")
    runs = horizon.select(args.runs)
    if args.estimate:
        horizon.main_estimate(args.estimate_steps, variant, args.episodes, runs=len(runs), progress=args.progress)
        return 0
    recorded = horizon.run_horizon(args.db, args.episodes, variant, args.checkpoint_every, runs=runs,
                                   progress=args.progress)
    print(f"{recorded} run{'s' if recorded != 1 else ''} recorded in {args.db} (study {horizon.STUDY})")
    return 0
