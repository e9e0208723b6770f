"""Executors: where a study's batches of runs are computed.

The runner plans runs, groups them into ``BatchJob``s and hands the jobs to an executor;
the executor computes them (``run_job``: pure compute, no store, no files) and yields each
``BatchOutcome`` as it finishes; only the runner, in the driver process, writes the
results store. So a study never depends on where its numbers were computed, and a lost
driver loses at most the jobs in flight.

- ``LocalExecutor`` (the default): the jobs one after another in this process.
- ``RayExecutor`` (``multiadvisor.experiments.ray_executor``, ``pip install
  multiadvisor[ray]``): each job a Ray task, on a local or remote cluster.

A job whose computation raises comes back with ``error`` set (a run that fails for its own
reason); the runner then reruns its runs one by one, so only the failing run is recorded as
failed and the study goes on.

An executor's ``run(jobs, on_progress)`` calls ``on_progress(episodes)`` for a job only after
yielding the previous outcome and before yielding that job's own (the local one as the job
trains, Ray's once it ends), so the runner can tell which job the episodes belong to.
"""

from __future__ import annotations

import dataclasses
import functools
import time
import traceback
from typing import Any, Callable, Iterator, Sequence

import numpy as np

ProgressFn = Callable[[int], None]


@dataclasses.dataclass(frozen=True)
class BatchJob:
    """Runs of one family with the same episodes and correction, trained together.

    ``advice`` holds one (num_observations, num_actions) table per spec; ``batch_size`` is
    the vmapped width (specs are padded up to it)."""

    family: Any  # a TaskFamily (pickled with the job on Ray)
    config: Any  # BDPIConfig
    specs: tuple  # RunSpec, ...
    advice: np.ndarray  # float32 (len(specs), num_observations, num_actions)
    batch_size: int

    @property
    def episodes(self) -> int:
        return sum(s.episodes for s in self.specs)


@dataclasses.dataclass
class BatchOutcome:
    """What a job computed: per-run agent states (NumPy pytrees) and episode logs, or the
    error that stopped it."""

    states: list | None
    logs: list | None
    error: str | None
    wall_s: float
    provenance: dict | None = None  # where it was computed (provenance.current()); None: unknown


def run_job(job: BatchJob, on_progress: ProgressFn | None = None) -> BatchOutcome:
    """Compute one job; never raises for a failure of the runs themselves."""
    import jax

    started = time.perf_counter()
    try:
        if job.family.has_jax_core:
            states, logs = execute_batch(job.family, job.config, job.specs, job.advice, job.batch_size, on_progress)
        else:
            states, logs = _execute_generic(job, on_progress)
        states = [jax.device_get(s) for s in states]  # plain NumPy: cheap to ship between processes
    except Exception as error:  # noqa: BLE001 - recorded with the run, the study goes on
        return BatchOutcome(None, None, _describe_error(error), time.perf_counter() - started)
    from .provenance import current

    return BatchOutcome(states, logs, None, time.perf_counter() - started, current())


def _describe_error(error: BaseException) -> str:
    lines = traceback.format_exception(type(error), error, error.__traceback__)
    return "".join(lines[-8:]).strip()


class LocalExecutor:
    """Every job in this process, in order."""

    name = "local"

    def run(self, jobs: Sequence[BatchJob], on_progress: ProgressFn | None = None) -> Iterator[tuple[int, BatchOutcome]]:
        for index, job in enumerate(jobs):
            yield index, run_job(job, on_progress)

    def provenance(self) -> dict:
        """Where the jobs will be computed: this process."""
        from .provenance import current

        return current()

    def close(self) -> None:
        pass


# -- the computations ------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _compiled(trainer, group: int | None = None, devices: int | None = None) -> tuple[Callable, Callable, Callable]:
    import jax

    return (
        jax.jit(jax.vmap(trainer.init)),
        # vmapped in cache-sized groups; the neural fixed shape is part of the cache key
        jax.jit(functools.partial(trainer.run_chunk_batch, group=group, devices=devices), donate_argnums=0),
        jax.jit(jax.vmap(trainer.finished)),
    )


@functools.lru_cache(maxsize=None)
def trainer_for(family, config, episodes: int, correction: bool):
    """The fused-loop trainer of a family's JAX core (cached: one compilation per shape)."""
    from multiadvisor.learner.train import make_trainer

    return make_trainer(config, episodes, env=family.jax_env(), correction=correction)


def learner_for(family, config):
    """The learner of a family's agents (no compilation)."""
    from multiadvisor.learner.bdpi import make_learner

    return make_learner(config, family.num_observations, family.num_actions)


def execute_batch(family, config, specs: Sequence, advice: Sequence[np.ndarray], batch_size: int,
                  on_progress: ProgressFn | None = None, min_batch: int = 8):
    """Trains ``specs`` (same episodes and correction) as one vmapped batch, padded to
    ``batch_size`` with copies of the last run. Returns (per-run agent states, per-run logs
    as NumPy dicts).

    A vmapped loop computes every agent until the slowest finishes, so when half the batch
    or more has finished, the agents still learning move to a batch half the size (never
    below ``min_batch``): agents stuck at the step limit no longer drag finished ones
    along. On the tabular backend agents give the same results in any batch, so this
    changes no number. On the neural backend every chunk runs at the fixed shape
    (``Trainer.run_chunk_batch``): the batch is padded to a multiple of
    ``Trainer.batch_unit()`` (devices x group width) and shrinks only to such multiples,
    so a run's rows do not depend on its batch-mates, on a retry alone or on a resume.
    """
    import jax
    import jax.numpy as jnp

    from multiadvisor.learner.train import default_devices, default_group

    (episodes,), (correction,) = {s.episodes for s in specs}, {s.correction for s in specs}
    trainer = trainer_for(family, config, episodes, correction)
    if trainer.fixed_shape:  # resolved here so the compiled chunk is keyed on the shape
        group, devices = default_group(), default_devices()
        unit = trainer.batch_unit(group, devices)
        batch_size = -(-max(batch_size, len(specs)) // unit) * unit
        init, run_chunk, finished = _compiled(trainer, group, devices)
    else:
        unit = 1
        init, run_chunk, finished = _compiled(trainer)
    padded = list(specs) + [specs[-1]] * (batch_size - len(specs))
    tables = list(advice) + [advice[-1]] * (batch_size - len(specs))
    keys = jnp.stack([jax.random.key(s.seed) for s in padded])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[family.params(s.member) for s in padded])
    carry = init(keys, params, jnp.asarray(np.stack(tables), jnp.float32))
    owner = [k if k < len(specs) else -1 for k in range(batch_size)]  # spec of each slot, -1: padding
    results: dict[int, tuple] = {}
    reported = 0
    while True:
        carry = run_chunk(carry)
        done = np.asarray(finished(carry))
        counts = np.minimum(np.asarray(carry.counters.episode), episodes)
        for slot, k in enumerate(owner):
            if k >= 0 and done[slot] and k not in results:
                results[k] = _take(carry, slot)
        alive = [slot for slot, k in enumerate(owner) if k >= 0 and not done[slot]]
        total = episodes * len(results) + int(sum(counts[slot] for slot in alive))
        if on_progress is not None:
            on_progress(total - reported)
        reported = total
        if not alive:
            break
        size = len(owner)
        while size // 2 >= max(min_batch, 1) and len(alive) <= size // 2:
            size //= 2
        size = -(-size // unit) * unit  # neural: whole multiples of the fixed shape
        if size < len(owner):
            pick = np.asarray(alive + [alive[-1]] * (size - len(alive)))
            carry = jax.tree_util.tree_map(lambda x: x[pick], carry)
            owner = [owner[slot] for slot in alive] + [-1] * (size - len(alive))
    return [results[k][0] for k in range(len(specs))], [results[k][1] for k in range(len(specs))]


def _take(carry, slot: int):
    """One agent's final state and episode rows out of a batch."""
    import jax

    from multiadvisor.learner.episodes import as_rows

    state = jax.tree_util.tree_map(lambda x: x[slot], carry.agent)
    return state, as_rows(jax.device_get(jax.tree_util.tree_map(lambda x: x[slot], carry.log)))


def _execute_generic(job: BatchJob, on_progress: ProgressFn | None):
    """A family without a JAX core: each run steps its Gymnasium environment in ``learn``."""
    from multiadvisor.learner.generic import learn

    states, logs = [], []
    for spec, table in zip(job.specs, job.advice):
        env = job.family.make_env(spec.member)
        try:
            # the advice table is already Eq. 7's combination: one 'advisor', rho = 1 keeps it
            agent, log = learn(env, job.config, spec.episodes, spec.seed,
                               advisors=[np.asarray(table)] if spec.advisors else None,
                               rho=1.0, correction=spec.correction)
        finally:
            env.close()
        states.append(agent.state)
        logs.append(log)
        if on_progress is not None:
            on_progress(spec.episodes)
    return states, logs
