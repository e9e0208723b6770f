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


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interrupt where an executor's library would end the process from a
    handler of its own (Ray prints a crash report and exits 1, the status of failed runs): the
    command stops as on Ctrl-C, what was recorded stays, and it exits with ``exit_status``.
    ``received`` stays set once the signal came: Ray's wait for its tasks turns an exception a
    signal handler raises into a plain KeyboardInterrupt."""

    exit_status = 128 + 15
    received = False


def raise_terminated(signum, frame) -> None:
    """A SIGTERM handler: raise ``Terminated`` in the main thread."""
    Terminated.received = True
    raise Terminated()


@dataclasses.dataclass(frozen=True)
class BatchJob:
    """Runs of one family with the same episodes and correction, trained together.

    ``advice`` holds one (num_observations, num_actions) table per spec; ``parallel_agents``
    is the vmapped width (specs are padded up to it)."""

    family: Any  # a TaskFamily (pickled with the job on Ray)
    config: Any  # BDPIConfig
    specs: tuple  # RunSpec, ...
    advice: np.ndarray  # float32 (len(specs), num_observations, num_actions)
    parallel_agents: int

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
            states, logs = execute_batch(job.family, job.config, job.specs, job.advice, job.parallel_agents,
                                         on_progress)
        else:
            states, logs = _execute_generic(job, on_progress)
        states = [jax.device_get(s) for s in states]  # plain NumPy: cheap to ship between processes
    except Exception as error:  # noqa: BLE001 - recorded with the run, the study goes on
        return BatchOutcome(None, None, _describe_error(error), time.perf_counter() - started)
    from .provenance import current

    return BatchOutcome(states, logs, None, time.perf_counter() - started, current())


def _describe_error(error: BaseException) -> str:
    """The traceback's last lines, ending with the exception's own line: notes printed after
    it (JAX's on its filtered frames) would otherwise be the line a failed run is summarised by."""
    lines = traceback.format_exception(type(error), error, error.__traceback__)
    text = "".join(lines[-8:]).strip()
    message = str(error).strip().splitlines()
    summary = type(error).__name__ + (f": {message[0]}" if message else "")
    return text if text.splitlines()[-1] == summary else f"{text}\n{summary}"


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
def trainer_for(family, config, episodes: int, correction: bool):
    """The fused-loop trainer of a family's JAX core (cached: one compilation per shape)."""
    from multiadvisor.learner.train import make_trainer

    return make_trainer(config, episodes, env=family.jax_env(), correction=correction)


def learner_for(family, config):
    """The learner of a family's agents (no compilation)."""
    from multiadvisor.learner.bdpi import make_learner

    return make_learner(config, family.num_observations, family.num_actions)


def execute_batch(family, config, specs: Sequence, advice: Sequence[np.ndarray], parallel_agents: int,
                  on_progress: ProgressFn | None = None, min_parallel: int = 8):
    """Trains ``specs`` (same episodes and correction) as one vmapped batch of at least
    ``parallel_agents`` agents (``learner.drive.drive``: padded with copies of the last run,
    and moved to batches half the size, never below ``min_parallel``, as agents finish). Returns
    (per-run agent states, per-run episode rows as NumPy dicts). On the tabular backend no
    number depends on the batch; on the neural one every chunk runs at the fixed shape, so a
    run's rows do not depend on its batch-mates, on a retry alone or on a resume."""
    import jax
    import jax.numpy as jnp

    from multiadvisor.learner.drive import drive
    from multiadvisor.learner.episodes import as_rows

    (episodes,), (correction,) = {s.episodes for s in specs}, {s.correction for s in specs}
    trainer = trainer_for(family, config, episodes, correction)
    keys = jnp.stack([jax.random.key(s.seed) for s in specs])
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[family.params(s.member) for s in specs])
    results = drive(trainer, keys, params, np.stack(list(advice)), width=parallel_agents, min_width=min_parallel,
                    on_progress=on_progress)
    return [state for state, _ in results], [as_rows(jax.device_get(log)) for _, log in results]


def _execute_generic(job: BatchJob, on_progress: ProgressFn | None):
    """A family without a JAX core: each run steps its Gymnasium environment in ``learn``."""
    from multiadvisor.learner.generic import learn

    states, logs = [], []
    for spec, table in zip(job.specs, job.advice):
        env = job.family.make_env(spec.member)
        try:
            # the advice table is already Eq. 7's combination: one 'advisor', rho = 1 keeps it
            advice = {"advisors": [np.asarray(table)], "rho": 1.0} if spec.advisors else {}
            agent, log = learn(env, job.config, spec.episodes, spec.seed, correction=spec.correction, **advice)
        finally:
            env.close()
        states.append(agent.state)
        logs.append(log)
        if on_progress is not None:
            on_progress(spec.episodes)
    return states, logs
