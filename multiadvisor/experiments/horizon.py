"""The neural horizon: no-advice learning curves of the paper's neural configuration.

``BDPIConfig(backend="neural")`` with its defaults (section 5.2: 256 tanh units, Adam 1e-4,
8 critics x 4 Clipped-DQN iterations x 10 Adam steps) learning Five Rooms from scratch:
three seeds on the original doors (12, 12) and one seed on each of two other door
configurations, 100 episodes each. At about 0.1 s a step on 2 cores a run takes hours, so
every run is resumable (``learner.resume``): its whole training state is saved every few
minutes beside the store, and a restart with the same arguments continues each run where
it stopped. Runs go one after another; a finished run is recorded in the results store
(study ``neural-horizon``) with its agent and advisor-entropy row, and while a run is in
flight its episodes so far are written, at every save, to
``<store>-partial/neural-horizon-<profile>/<run>.csv``. A recorded run's ``wall_s`` is the sum
of the times of the processes that computed it, and its ``code_version`` names each of their
codes in turn (``learner.resume``'s history; "unknown" for a process whose checkpoint did not
record it).
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time
from typing import Callable, Sequence

STUDY = "neural-horizon"
RUNS: tuple[tuple[tuple[int, int], int], ...] = (
    ((12, 12), 0), ((12, 12), 1), ((12, 12), 2), ((3, 20), 0), ((20, 3), 0),
)


@dataclasses.dataclass(frozen=True)
class HorizonRun:
    doors: tuple[int, int]
    seed: int

    @property
    def run_key(self) -> str:
        return f"doors-{self.doors[0]}-{self.doors[1]}-seed{self.seed}"


def plan(runs: Sequence[tuple[tuple[int, int], int]] = RUNS) -> list[HorizonRun]:
    return [HorizonRun(tuple(doors), int(seed)) for doors, seed in runs]


def select(run_keys: Sequence[str]) -> list[HorizonRun]:
    """The runs of the plan named by ``run_keys``, in the plan's order (all when empty)."""
    runs = plan()
    known = [r.run_key for r in runs]
    unknown = [k for k in run_keys if k not in known]
    if unknown:
        raise ValueError(f"unknown horizon run(s) {', '.join(map(repr, unknown))}: the runs are {', '.join(known)}")
    return [r for r in runs if not run_keys or r.run_key in run_keys]


#: the paper configuration's variants: BDPIConfig fields and their defaults
VARIANTS = {"init": "glorot", "truncation": "bootstrap", "actor_adam_scale": 1.0}


def config_for(variant: dict | None = None, **overrides):
    """``BDPIConfig(backend="neural")`` with a variant's fields (``VARIANTS``) and overrides."""
    from multiadvisor.learner.config import BDPIConfig

    return BDPIConfig(backend="neural", **(variant or {}), **overrides)


def changed(variant: dict | None) -> dict:
    """The fields of a variant that differ from the defaults, in ``VARIANTS``' order."""
    variant = variant or {}
    unknown = set(variant) - set(VARIANTS)
    if unknown:
        raise ValueError(f"unknown horizon variant field(s) {sorted(unknown)}: the variants are {list(VARIANTS)}")
    # a float field as a float: 2 and 2.0 name one profile and give one config JSON
    typed = {k: float(v) if isinstance(VARIANTS[k], float) else v for k, v in variant.items()}
    return {k: typed[k] for k in VARIANTS if k in typed and typed[k] != VARIANTS[k]}


def profile_name(variant: dict | None = None, reduced: bool = False) -> str:
    """The study profile of a variant: 'paper' for the defaults, with a suffix per field
    changed from them ('paper-init-torch', 'paper-truncation-terminal', 'paper-actor-adam-scale-0.1')."""
    suffix = "".join(f"-{k.replace('_', '-')}-{v}" for k, v in changed(variant).items())
    return ("reduced" if reduced else "paper") + suffix


def _paths(db: pathlib.Path, run: HorizonRun, profile: str) -> tuple[pathlib.Path, pathlib.Path, pathlib.Path]:
    agents = db.parent / f"{db.stem}-agents" / f"{STUDY}-{profile}"
    partial = db.parent / f"{db.stem}-partial" / f"{STUDY}-{profile}"
    return agents / f"{run.run_key}.npz", agents / f"{run.run_key}.resume.npz", partial / f"{run.run_key}.csv"


def _set_aside(path: pathlib.Path) -> pathlib.Path:
    """Rename a partial CSV that a run starting from its first step would overwrite (its
    training state was deleted) to ``<run>.previous.csv`` (``.previous-2.csv``, ...): a
    curve already written is never lost."""
    for n in range(1, 10_000):
        target = path.with_name(f"{path.stem}.previous{'' if n == 1 else f'-{n}'}{path.suffix}")
        if not target.exists():
            path.rename(target)
            return target
    raise ValueError(f"{path}: too many earlier partial curves beside it; move them away")


def _provenance_of(history: list[dict]) -> tuple[str, float]:
    """(code_version, wall_s) of a run from its processes' history: every code in the order
    it computed the run, "unknown" where a checkpoint did not say, and the seconds that were
    recorded (a process before histories were kept adds none)."""
    versions: list[str] = []
    for entry in history:
        version = entry.get("code_version") or "unknown"
        if not versions or versions[-1] != version:
            versions.append(version)
    return ", ".join(versions), float(sum(e["seconds"] for e in history if e.get("seconds") is not None))


def _write_partial(path: pathlib.Path, log, episodes: int) -> None:
    import csv

    from multiadvisor._paths import atomic_write
    from multiadvisor.learner.episodes import CSV_COLUMNS, as_rows, csv_row

    rows = as_rows(log, episodes)
    with atomic_write(path, "x", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for k in range(episodes):
            writer.writerow(csv_row(k + 1, rows, k))


def run_horizon(db: str | pathlib.Path, episodes: int = 100, variant: dict | None = None, every_s: float = 300.0,
                runs: Sequence[HorizonRun] | None = None, progress: bool = True,
                say: Callable[[str], None] = print, stop_after_chunks: int | None = None,
                overrides: dict | None = None) -> int:
    """Runs what the store lacks of the measurement; returns the number of runs recorded now.
    ``stop_after_chunks``: stop the run in flight after that many chunks; ``overrides``:
    BDPIConfig fields changed from the defaults (tests run a reduced network); ``variant``:
    fields of ``VARIANTS`` (the paper configuration's variants), each its own study profile."""
    import jax
    import numpy as np
    from tqdm.auto import tqdm

    from multiadvisor.families import get_family
    from multiadvisor.learner.agent import Agent
    from multiadvisor.learner.episodes import as_rows
    from multiadvisor.learner.resume import NUMERICS_KEY, digest, run_resumable
    from multiadvisor.learner.train import make_trainer, uniform_advice

    from .entropy import measure
    from .provenance import carry_numerics, current, for_runs
    from .runner import code_version
    from .store import ResultsStore

    db = pathlib.Path(db)
    runs = plan() if runs is None else list(runs)
    variant = changed(variant)
    config = config_for(variant, **(overrides or {}))
    profile = profile_name(variant, reduced=bool(overrides))
    family = get_family("five_rooms")
    trainer = make_trainer(config, episodes, env=family.jax_env())
    init_fn, chunk = jax.jit(trainer.init), jax.jit(trainer.run_chunk, donate_argnums=0)
    advice = uniform_advice(family.num_observations, family.num_actions)
    # The study is the whole plan whichever of its runs this process computes (``select``), so
    # processes that share a store agree on its definition.
    planned = plan()
    measured = planned if {r.run_key for r in runs} <= {r.run_key for r in planned} else runs
    definition = {"config": config.to_json(), "episodes": episodes, "backend": "neural",
                  "runs": [[list(r.doors), r.seed] for r in measured], "chunk_steps": trainer.chunk_steps}
    recorded = 0
    with ResultsStore(db) as store:
        try:
            study_id = store.ensure_study(STUDY, profile, family.name, 0, definition)
        except ValueError as error:  # the profile follows from the variant flags, the seed is fixed
            raise ValueError(f"{error} (here: give another --db, or the --episodes and variant flags "
                             "the store was made with)") from None
        for run in runs:
            agent_path, state_path, partial_path = _paths(db, run, profile)
            # read for each run (another process may share the store); a run found here left a
            # state behind by a stop between recording and clean-up
            if run.run_key in store.completed_run_keys(study_id):
                state_path.unlink(missing_ok=True)
                partial_path.unlink(missing_ok=True)
                continue
            member = family.member(run.doors)
            fingerprint = {"study": STUDY, "config": config.to_json(), "member": member, "seed": run.seed,
                           "episodes": episodes, "chunk_steps": trainer.chunk_steps, "advice": digest(advice),
                           "jax": jax.__version__, NUMERICS_KEY: carry_numerics(fixed_shape=False, neural=True)}
            say(f"{run.run_key}: {'resuming from ' + str(state_path) if state_path.exists() else 'starting'}")
            if not state_path.exists() and partial_path.exists():  # a restart from the first step
                say(f"{run.run_key}: the partial curve {partial_path} of an earlier start is kept as "
                    f"{_set_aside(partial_path)}")
            history: list[dict] = []
            with tqdm(total=episodes, disable=not progress, unit="episode", desc=run.run_key) as bar:

                def show(carry):
                    n = min(int(carry.counters.episode), episodes)
                    bar.set_postfix({"steps": int(carry.counters.env_steps)})
                    bar.update(n - bar.n)

                def save_partial(carry):
                    n = min(int(carry.counters.episode), episodes)
                    if n:
                        _write_partial(partial_path, carry.log, n)

                carry, finished = run_resumable(
                    lambda: init_fn(jax.random.key(run.seed), family.params(member), advice), chunk,
                    lambda c: bool(trainer.finished(c)), state_path, fingerprint, every_s, on_chunk=show,
                    on_save=save_partial, stop_after_chunks=stop_after_chunks, history=history,
                    code_version=code_version())
            if not finished:
                say(f"{run.run_key}: stopped at step {int(carry.counters.env_steps)}; state saved in {state_path}")
                return recorded
            state, log = trainer.result(carry)
            state = jax.device_get(state)
            log = as_rows(jax.device_get(log))
            agent = Agent.from_training(trainer.learner, state, doors=run.doors, seed=run.seed, episodes=episodes,
                                        family=family.name, member=member)
            agent.save(agent_path)
            version, wall_s = _provenance_of(history)
            i, j = run.doors
            store.record_run(study_id, {
                "run_key": run.run_key, "kind": "pool", "curve": "no advice (paper neural configuration)",
                "curve_json": {"role": "no advice", "n_advisors": 0, "rho": None, "correction": True,
                               "member": member, "init": VARIANTS["init"], **variant},
                "backend": "neural", "config_json": config.to_json(), "seed": run.seed, "member_i": i, "member_j": j,
                "episodes": episodes, "code_version": version, "wall_s": wall_s,
                "env_steps": int(log["env_steps"][-1]),
            }, log, agent_path=str(agent_path.relative_to(db.parent)),
                provenance=for_runs(current(), fixed_shape=False, neural=True),  # one agent alone: no batch shape
                advisor_entropy=measure(family, member, agent.advice_table()).as_row())
            state_path.unlink(missing_ok=True)
            partial_path.unlink(missing_ok=True)
            recorded += 1
            last = log["return"][-10:]
            say(f"{run.run_key}: recorded, {int(log['env_steps'][-1])} steps, mean return of the last "
                f"{'episode' if len(last) == 1 else f'{len(last)} episodes'} {float(np.mean(last)):.1f}")
    return recorded


def time_steps(steps: int = 300, variant: dict | None = None, doors=(12, 12), seed: int = 0,
               say: Callable[[str], None] | None = None, progress: bool = False) -> float:
    """Seconds per environment step of one run while it learns, measured over ``steps``
    steps rounded up to whole chunks of 100, after compiled warm-up chunks that fill the
    buffer past one batch (learning runs from then on). ``say``: told what is computed
    first; ``progress``: a bar over the warm-up and timed chunks."""
    import jax
    from tqdm.auto import tqdm

    from multiadvisor.families import get_family
    from multiadvisor.learner.train import make_trainer, uniform_advice

    family = get_family("five_rooms")
    config = config_for(changed(variant))
    warm = -(-config.batch_size // 100) + 1  # chunks until learning runs, plus one
    timed = -(-steps // 100)
    if say is not None:
        say(f"compiling, then {warm} warm-up chunks of 100 steps (the buffer fills past a batch of "
            f"{config.batch_size}) and {timed} timed chunk{'s' if timed != 1 else ''}")
    trainer = make_trainer(config, 100, env=family.jax_env(), chunk_steps=100)
    chunk = jax.jit(trainer.run_chunk, donate_argnums=0)
    carry = jax.jit(trainer.init)(jax.random.key(seed), family.params(family.member(doors)),
                                  uniform_advice(family.num_observations, family.num_actions))
    with tqdm(total=warm + timed, disable=not progress, unit="chunk", desc="estimate") as bar:
        for _ in range(warm):
            carry = jax.block_until_ready(chunk(carry))
            bar.update()
        start = time.perf_counter()
        for _ in range(timed):  # a chunk is seconds of work: waiting for each costs nothing
            carry = jax.block_until_ready(chunk(carry))
            bar.update()
        seconds = time.perf_counter() - start
    return seconds / (100 * timed)


def main_estimate(steps: int, variant: dict | None, episodes: int, say=print, runs: int = len(RUNS),
                  progress: bool = False) -> float:
    """Times ``steps`` learning steps (whole chunks of 100) and says the hours ``runs`` runs of
    ``episodes`` would take at most."""
    per_step = time_steps(steps, variant, say=say, progress=progress)
    worst = runs * episodes * 500 * per_step
    said = f"{worst / 3600:.1f} h" if worst >= 360 else f"{worst / 60:.1f} min"  # not "0.0 h" for a short run
    say(f"{per_step:.3f} s per learning step; {runs} run{'s' if runs != 1 else ''} x {episodes} episodes x at most "
        f"500 steps: at most {said} (less for every episode that reaches the goal)")
    return per_step


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use: multiadvisor horizon")
