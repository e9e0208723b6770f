"""``multiadvisor train``: train one (advised) BDPI agent on a Five Rooms configuration (or a
member of another task family) with the fused JAX loop, and write its checkpoint and
per-episode log.

    multiadvisor train --doors 3,20 --episodes 200 --out agent.npz --log episodes.csv
    multiadvisor train --doors 5,5 --advisors a.npz,b.npz --rho 0.8 --out advised.npz
    multiadvisor train --family offices --member 24 --episodes 40 --out office24.npz
    multiadvisor train --backend neural --doors 12,12 --truncation terminal --actor-adam-scale 0.1 --out n.npz

A run saves its whole training state (agent, replay buffer, key, environment, episode log)
beside --out every --checkpoint-every seconds; started again with the same arguments after
an interruption, it resumes from there and ends with the rows of a run never interrupted.
"""

from __future__ import annotations

import csv
import dataclasses
import pathlib
import sys
import time
from typing import Annotated

from multiadvisor.commands._common import (
    OWN_DEFAULT,
    advisor_paths,
    check_checkpoint_files,
    check_csv_replaceable,
    load_checked,
    target_task,
)


@dataclasses.dataclass(frozen=True)
class Args:
    out: pathlib.Path
    """where to write the agent checkpoint (.npz; written atomically, folders created)"""
    doors: str | None = None
    """Five Rooms: the target configuration 'i,j', each in 0..25 (the original is 12,12)"""
    family: str = "five_rooms"
    """task family: five_rooms, offices, or package.module:ClassName (one with a JAX core)"""
    member: int | None = None
    """the target member of the family (Five Rooms: 26 i + j; give --doors or --member)"""
    log: pathlib.Path | None = None
    """where to write the per-episode CSV: episode,return,length,env_steps,bumps,fallbacks,correction_fallbacks"""
    episodes: int = 100
    """episodes to train for (Five Rooms: each at most 500 steps)"""
    backend: str = "tabular"
    """function approximator: 'tabular' or 'neural' (the paper's networks)"""
    init: str = "glorot"
    """neural backend: initial weights, glorot (the project's default) or torch (PyTorch nn.Linear's, as the original BDPI)"""
    truncation: str = "bootstrap"
    """an episode cut off at the step limit (500): bootstrap through its last step (the project's default) or terminal (V(s') = 0, as the original BDPI)"""
    actor_adam_scale: float = 1.0
    """neural backend: the actor's Adam rate is the critics' times this, 1 (the paper's) or 0.1 (the original BDPI code's)"""
    network_biases: bool = True
    """neural backend: the networks' biases b1 and b2 learn (--no-network-biases: held at 0)"""
    seed: int = 0
    """seed of the agent's initialisation, acting and batches"""
    advisors: str | None = None
    """comma-separated advisor checkpoints (.npz written by this command); none: plain BDPI"""
    rho: Annotated[float, OWN_DEFAULT] = 0.99
    ("Eq. 7's rho in [0, 1]: 1 averages the advisors, lower values raise the advice's entropy "
     "(default 0.99: advice then never forbids an action; docs/advice-defaults.md)")
    correction: bool = True
    """apply the learning correction of Eq. 6 to the actor update (--no-correction: off)"""
    save_critics: bool = False
    """also save the critics and optimiser states (about 40 MB for the neural backend)"""
    progress: bool = True
    """show a progress bar on stderr"""
    checkpoint: Annotated[pathlib.Path | None, OWN_DEFAULT] = None
    """the resumable training state (default: beside --out, NAME.resume.npz); removed when the run ends"""
    checkpoint_every: float = 300.0
    """seconds between saves of the training state (at the first chunk boundary after each; 0: every chunk)"""
    resume: bool = True
    """save the training state and resume from it (--no-resume: neither)"""


def run(args: Args) -> int:
    from multiadvisor.learner.config import check_positive, check_rho, check_seed

    family, member, label = target_task(args)
    doors = family.door_pair(member)
    check_positive(args.episodes, "--episodes")
    if not args.checkpoint_every >= 0:
        raise ValueError(f"--checkpoint-every must be >= 0 seconds, got {args.checkpoint_every}")
    from multiadvisor._paths import check_output_files
    from multiadvisor.learner import BDPIConfig

    check_rho(args.rho, "--rho")
    check_seed(args.seed, "--seed")

    state_path = checkpoint_path(args)
    resume_label = ("--checkpoint" if args.checkpoint is not None
                    else "the resume checkpoint beside --out (set --checkpoint or --no-resume)")
    if args.checkpoint is not None and not args.resume:
        raise ValueError("--checkpoint names the resumable state, which --no-resume turns off: give one of them")
    paths = advisor_paths(args.advisors)
    if not paths and args.rho != Args.rho:
        print(f"multiadvisor train: warning: --rho {args.rho} has no effect without --advisors (plain BDPI)",
              file=sys.stderr)
    if not paths and not args.correction:
        print("multiadvisor train: warning: --no-correction has no effect without --advisors (plain BDPI)",
              file=sys.stderr)
    check_output_files({"--out": args.out, "--log": args.log, resume_label: state_path},  # before training
                       inputs={f"advisor {path}": path for path in paths})  # writing one would destroy it
    _check_replaceable(args.out, args.log, family.name, member, doors)

    config = BDPIConfig(backend=args.backend, init=args.init, truncation=args.truncation,
                        actor_adam_scale=args.actor_adam_scale,
                        network_biases=args.network_biases)  # a ValueError naming the field
    if config.backend == "tabular":  # options of the networks, which a table would record and ignore
        for flag, value, default in (("--init", args.init, Args.init),
                                     ("--actor-adam-scale", args.actor_adam_scale, Args.actor_adam_scale),
                                     ("--no-network-biases", args.network_biases, Args.network_biases)):
            if value != default:
                raise ValueError(f"{flag} applies to the neural backend only (give --backend neural)")
    check_checkpoint_files([("advisor", path) for path in paths])

    import jax
    import jax.numpy as jnp
    import numpy as np
    from tqdm.auto import tqdm

    from multiadvisor.learner import Agent, advice_table, make_trainer
    from multiadvisor.learner.drive import Checkpoints, drive
    from multiadvisor.experiments.provenance import carry_numerics
    from multiadvisor.learner.resume import NUMERICS_KEY, digest
    from multiadvisor.learner.train import uniform_advice

    advisors = load_checked(paths, family)
    shape = (family.num_observations, family.num_actions)
    for path, advisor in zip(paths, advisors):
        if (advisor.member is not None and advisor.member == member) or (doors is not None and advisor.doors == doors):
            print(f"multiadvisor train: warning: advisor {path} was trained on the target task ({label})", file=sys.stderr)
    # NaN, inf or negative actor values are refused naming the file
    table = advice_table(advisors, args.rho, names=[f"advisor {p}" for p in paths]) if advisors else uniform_advice(*shape)

    trainer = make_trainer(config, args.episodes, env=family.jax_env(), correction=args.correction)
    fingerprint = {"command": "train", "config": config.to_json(), "family": family.name, "member": member,
                   "episodes": args.episodes, "seed": args.seed, "rho": args.rho if paths else None,
                   "correction": args.correction, "chunk_steps": trainer.chunk_steps, "advice": digest(table),
                   "agents": 1, "jax": jax.__version__,
                   # one agent alone: no batch shape
                   NUMERICS_KEY: carry_numerics(fixed_shape=False, neural=args.backend == "neural")}
    if state_path is not None and state_path.exists():
        print(f"multiadvisor train: found the training state {state_path}; resuming from it once it "
              "is checked to be this run's", file=sys.stderr)
    started, first = time.perf_counter(), [None]
    with tqdm(total=args.episodes, disable=not args.progress, unit="episode", desc=f"train {doors or label}") as bar:

        def show(carry):  # after every chunk: a neural chunk can take a minute, and an episode several
            done = min(int(carry.counters.episode[0]), args.episodes)
            steps = int(carry.counters.env_steps[0])
            first[0] = steps if first[0] is None else first[0]
            shown = {"steps": steps}
            if done:
                shown["return"] = f"{float(carry.log.returns[0, done - 1]):.0f}"
            if steps > first[0]:
                shown["steps/s"] = f"{(steps - first[0]) / (time.perf_counter() - started):.0f}"
            bar.set_postfix(shown, refresh=False)
            bar.update(done - bar.n)
            bar.refresh()

        bar.set_postfix_str("compiling")

        # one agent on one device, vmapped alone: on the neural backend the fixed shape of
        # MULTIADVISOR_DEVICES=1 MULTIADVISOR_AGENT_GROUP=1, at the cost of one agent
        checkpoints = None if state_path is None else Checkpoints(state_path, fingerprint, args.checkpoint_every)
        ((agent_state, log),) = drive(trainer, jax.random.PRNGKey(args.seed)[None],
                                      jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], family.params(member)),
                                      jnp.asarray(table)[None], group=1, devices=1, on_chunk=show,
                                      checkpoints=checkpoints)
    log = jax.device_get(log)

    agent = Agent.from_training(trainer.learner, agent_state, doors=doors, seed=args.seed, episodes=args.episodes,
                                family=family.name, member=member)
    out = agent.save(args.out, include_critics=args.save_critics)
    if args.log is not None:
        _write_csv(args.log, log)
    last = log.returns[-min(10, args.episodes):]
    written = f"{out}" + (f" and {args.log}" if args.log is not None else "")
    plural = "s" if args.episodes != 1 else ""
    if state_path is not None:
        state_path.unlink(missing_ok=True)  # the results are written: nothing left to resume
    print(f"wrote {written}: {args.episodes} episode{plural}, mean return of the last {len(last)}: {float(np.mean(last)):.1f}")
    return 0


def checkpoint_path(args: Args) -> pathlib.Path | None:
    """Where the run's resumable state lives (None with --no-resume)."""
    if not args.resume:
        return None
    if args.checkpoint is not None:
        return args.checkpoint
    name = args.out.name[:-4] if args.out.name.endswith(".npz") else args.out.name
    return args.out.with_name(f"{name}.resume.npz")


def _check_replaceable(out: pathlib.Path, log: pathlib.Path | None, family: str, member: int, doors) -> None:
    """An existing --out is replaced only if it is an agent checkpoint of this run's task, an
    existing --log only if it is an episode CSV (a run started again replaces its own files),
    either if it is empty; any other file (a results store, another task's agent: an advisor,
    say, a CSV of something else) is refused."""
    from multiadvisor.learner.checkpoint import read_checkpoint
    from multiadvisor.learner.episodes import CSV_COLUMNS

    if out.is_file() and out.stat().st_size > 0:  # an empty file made beforehand holds nothing to lose
        try:
            _, meta, _ = read_checkpoint(out)
        except ValueError as error:
            why = str(error).removeprefix(f"{out}: ")
            raise ValueError(f"--out {out} exists and cannot be read as an agent checkpoint ({why}); train would "
                             "replace it: give another --out or remove it") from None
        theirs = meta.get("family", "five_rooms"), meta.get("member"), meta.get("doors")
        same = theirs[0] == family and (theirs[1] == member if theirs[1] is not None
                                        else doors is not None and theirs[2] is not None and tuple(theirs[2]) == doors)
        if not same:
            task = f"{theirs[0]} member {theirs[1]}" + (f", doors {tuple(theirs[2])}" if theirs[2] is not None else "")
            raise ValueError(f"--out {out} holds an agent of another task ({task}); train would replace it: give "
                             "another --out or remove it")
    if log is not None:
        check_csv_replaceable(log, CSV_COLUMNS, "train")


def _write_csv(path: pathlib.Path, log) -> None:
    """The per-episode CSV, written atomically like the checkpoint."""
    from multiadvisor._paths import atomic_write
    from multiadvisor.learner.episodes import CSV_COLUMNS, as_rows, csv_row

    rows = as_rows(log)
    with atomic_write(path, "x", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for k in range(len(rows["return"])):
            writer.writerow(csv_row(k + 1, rows, k))
