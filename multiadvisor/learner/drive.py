"""The one driver of the fused loop: a batch of agents trained chunk by chunk until each has
finished its episodes, with the compiled pieces cached once per trainer and shape.

``drive`` is what ``Trainer.train_batch``, the study runner's executors and ``multiadvisor
train`` run. Between chunks it hands each finished agent's state and episode log out,
reports progress, optionally moves the agents still learning to a narrower batch (the study
runner: agents stuck at the step limit then no longer drag finished ones along), and
optionally saves the whole carry to resume from (``learner.resume``; ``multiadvisor train``).

Numbers: on the tabular backend an agent gives the same results in any batch, so the width
and the shrinking change nothing. On the neural backend every chunk runs at the fixed shape
(``Trainer.run_chunk_batch``): the batch is padded to a multiple of ``Trainer.batch_unit``
(devices x group width) and shrinks only to such multiples, so a run's rows do not depend on
its batch-mates, on a retry alone or on a resume.
"""

from __future__ import annotations

import functools
import os
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .config import check_positive
from .equations import check_finite_probabilities
from .episodes import DTYPES, EpisodeLog

# The trainer (``train.Trainer``) is passed in: this module does not import the loop it
# drives, so ``Trainer.train_batch`` can use it. Its carry (``train.Carry``) and agent
# state (``bdpi.AgentState``) are pytrees with a leading agent axis here.
Trainer = Carry = AgentState = Any


class Compiled(NamedTuple):
    """A trainer's jitted pieces for a batch of agents (leading axis of every leaf)."""

    init: Callable  # (keys, env_params, advice_tables) -> Carry
    run_chunk: Callable  # Carry -> Carry (donated: the buffers are updated in place)
    finished: Callable  # Carry -> bool per agent


@functools.lru_cache(maxsize=None)
def compiled(trainer: Trainer, group: int | None = None, devices: int | None = None) -> Compiled:
    """The jitted pieces of ``trainer`` for a batch split over ``devices`` in groups of
    ``group`` (``run_chunk_batch``; None: the defaults, read when a chunk is traced). One
    cache for every driver: equal trainers and shapes compile once per process."""
    return Compiled(
        jax.jit(jax.vmap(trainer.init)),
        jax.jit(functools.partial(trainer.run_chunk_batch, group=group, devices=devices), donate_argnums=0),
        jax.jit(jax.vmap(trainer.finished)),
    )


#: where a container's memory limit is read (cgroup v2, then v1); "max" or a huge value: none
CGROUP_LIMITS = ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes")


def memory_bytes() -> int | None:
    """The memory of one device the batch runs on: an accelerator's limit where JAX reports
    one, else the machine's physical memory or the container's limit (cgroups), the smaller
    (None where none can be read)."""
    stats = getattr(jax.devices()[0], "memory_stats", lambda: None)()
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"])
    found = []
    try:
        found.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        pass
    for path in CGROUP_LIMITS:
        try:
            with open(path) as handle:
                found.append(int(handle.read().strip()))
        except (OSError, ValueError):  # absent, or "max": no limit there
            pass
    return min(found) if found else None


def check_log_fits(agents: int, width: int, num_episodes: int, devices: int | None = None) -> None:
    """The fused loop keeps every agent's whole episode log on the device, and a chunk writes a
    new one beside it: a batch whose logs alone take more than half the memory is refused now,
    with the sizes, and not by an allocator's failure (or the kernel's OOM killer) once
    compiled. ``width``: the batch padded (``agents`` asked for); on accelerators it is split
    over ``devices`` (None: all), each with its own memory; CPU devices share the machine's."""
    need = width * num_episodes * sum(np.dtype(dtype).itemsize for dtype in DTYPES.values())
    if jax.default_backend() != "cpu":
        need //= max(1, min(width, devices or jax.device_count()))
    have = memory_bytes()
    if have is not None and 2 * need > have:
        padded = f" (padded to {width} for the devices)" if width > agents else ""
        raise ValueError(f"{agents} agent(s){padded} x {num_episodes} episodes: their episode logs alone take "
                         f"{need / 2**30:.1f} GiB of a device's {have / 2**30:.1f} GiB, more than half; train "
                         "fewer episodes, or fewer agents at once")


class Checkpoints(NamedTuple):
    """Where and how often ``drive`` saves the carry to resume from (``learner.resume``)."""

    path: str | os.PathLike
    fingerprint: dict  # what the run was started with: a checkpoint of another run is refused
    every_s: float  # seconds between saves, at chunk boundaries (0: every chunk)


def drive(
    trainer: Trainer,
    keys: jax.Array,
    env_params: Any,
    advice_tables: jax.Array,
    width: int | None = None,
    group: int | None = None,
    devices: int | None = None,
    min_width: int | None = None,
    on_progress: Callable[[int], None] | None = None,
    on_chunk: Callable[[Carry], None] | None = None,
    checkpoints: Checkpoints | None = None,
) -> list[tuple[AgentState, EpisodeLog]]:
    """Trains a batch of agents (one key, parameter set and advice table each, stacked on a
    leading axis) and returns each agent's (state, episode log), in the batch's order.

    ``width``: the batch is padded to at least this many agents with copies of the last
    (None: the batch's size), and always up to ``trainer.even_width`` (on the neural
    backend a multiple of ``trainer.batch_unit``; on the tabular one of the devices, unless
    the batch is smaller than their count).
    ``group``, ``devices``: ``run_chunk_batch``'s split (None: the
    defaults; for the neural fixed shape they are resolved here, so the compiled chunk is
    keyed on the shape). ``min_width``: when half the batch or more has finished, the
    agents still learning move to a batch half the size, never below ``min_width`` (None:
    the batch keeps its width). ``on_progress(episodes)``: after each chunk, the episodes
    completed since the last call. ``on_chunk(carry)``: after each chunk, the whole carry.
    ``checkpoints``: save the carry there and resume from it (not with ``min_width``; the
    caller removes the file once it has stored the results)."""
    from .resume import run_resumable

    if checkpoints is not None and min_width is not None:
        raise ValueError("a shrinking batch cannot be checkpointed: give min_width or checkpoints, not both")
    width, devices, min_width = (None if value is None else check_positive(value, name) for value, name in
                                 ((width, "width"), (devices, "devices"), (min_width, "min_width")))
    if group is not None and group != 0:  # 0: one vmap a device (no grouping)
        group = check_positive(group, "group (0 for one vmap, or a positive count)")
    leaves = jax.tree_util.tree_leaves(keys)
    if not leaves or not hasattr(leaves[0], "dtype"):
        raise TypeError(f"keys: one key per agent, stacked (jax.random.split(key, K)); got {type(keys).__name__} {keys!r:.60}")
    leaf = leaves[0]
    raw_key = not jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key)
    if leaf.ndim < (2 if raw_key else 1):  # one PRNGKey: (2,) uint32, or a typed key of shape ()
        raise ValueError(f"keys: one key per agent, stacked (jax.random.split(key, K)); got one key of shape "
                         f"{tuple(leaf.shape)}")
    size = int(leaf.shape[0])
    if size == 0:
        raise ValueError("keys: no agents to train (a batch of 0 keys)")
    tables = np.asarray(advice_tables, np.float32)  # read once on the host: checked here, padded below
    # one parameter set and advice table per key: a shorter batch would be padded silently
    leading = {"env_params": {np.shape(leaf)[0] if np.ndim(leaf) else None for leaf in jax.tree_util.tree_leaves(env_params)},
               "advice_tables": {tables.shape[0] if tables.ndim else None}}
    for name, found in leading.items():
        if found != {size}:
            sizes = ", ".join("none" if n is None else str(n) for n in sorted(found, key=lambda n: -1 if n is None else n))
            raise ValueError(f"{name}: every leaf needs a leading axis of {size}, one entry per key; found leading "
                             f"sizes {sizes} (stack one per agent)")
    check_finite_probabilities(tables, "advice_tables")  # NaN advice would train on NaN
    group, devices = trainer.resolve_shape(group, devices)
    total = trainer.even_width(max(width or size, size), group, devices)
    check_log_fits(size, total, trainer.num_episodes, devices)
    pieces = compiled(trainer, group, devices)
    pick = np.minimum(np.arange(total), size - 1)  # padding: copies of the last agent
    inputs = jax.tree_util.tree_map(lambda x: x[pick], (keys, env_params, jnp.asarray(tables)))

    owner = [k if k < size else -1 for k in range(total)]  # agent of each slot, -1: padding
    results: dict[int, tuple[AgentState, EpisodeLog]] = {}
    reported = [0]

    def after_chunk(carry: Carry) -> Carry:
        nonlocal owner
        done = np.asarray(pieces.finished(carry))
        counts = np.minimum(np.asarray(carry.counters.episode), trainer.num_episodes)
        for slot, k in enumerate(owner):
            if k >= 0 and done[slot] and k not in results:
                results[k] = jax.tree_util.tree_map(lambda x: row(x, slot), trainer.result(carry))
        alive = [slot for slot, k in enumerate(owner) if k >= 0 and not done[slot]]
        if on_progress is not None:
            episodes = trainer.num_episodes * len(results) + int(sum(counts[slot] for slot in alive))
            on_progress(episodes - reported[0])
            reported[0] = episodes
        if min_width is None or not alive:
            return carry
        width = len(owner)
        while width // 2 >= max(min_width, 1) and len(alive) <= width // 2:
            width //= 2
        width = trainer.even_width(width, group, devices)  # whole multiples of the shape or the devices
        if width < len(owner):
            keep = np.asarray(alive + [alive[-1]] * (width - len(alive)))
            carry = jax.tree_util.tree_map(lambda x: rows(x, keep), carry)
            owner = [owner[slot] for slot in alive] + [-1] * (width - len(alive))
        return carry

    def run_chunk(carry: Carry) -> Carry:
        return after_chunk(pieces.run_chunk(carry))

    path, fingerprint, every_s = checkpoints if checkpoints is not None else (None, {}, 0.0)
    carry, _ = run_resumable(lambda: pieces.init(*inputs), run_chunk, lambda c: len(results) == size,
                             path, fingerprint, every_s, on_chunk=on_chunk)
    if len(results) < size:  # resumed from a checkpoint of a finished run: nothing ran
        after_chunk(carry)
    return [results[k] for k in range(size)]


# -- reading rows of a batch split over devices ---------------------------------------------
# Indexing an array split over devices compiles to a program on all of them (a gather, then
# all-reduces). jaxlib 0.10 runs the devices' programs and the launches queued before them on
# one thread pool of as many threads as cores, so a burst of such little programs (one per
# leaf of a carry) can leave one device waiting at an all-reduce for a peer that gets no
# thread: on a loaded 2-core machine a neural study hangs there, or XLA ends it after 40 s
# ("Termination timeout for `all reduce ...`"). A chunk of a batch that its
# devices split evenly has no cross-device step (``Trainer.even_width``); reading rows as
# below keeps every other program on one device.


def row(x: jax.Array, slot: int) -> jax.Array:
    """Row ``slot`` of a batch array split over devices along its first axis, read on the
    device that holds it and copied to the first device (where ``rows`` puts its result);
    any other array indexed by JAX."""
    shards = getattr(x, "addressable_shards", None)
    if shards is None or len(shards) == 1:
        return x[slot]
    for shard in shards:
        if shard.data.shape[1:] != x.shape[1:]:  # split along another axis
            break
        start, stop, _ = (shard.index[0] if shard.index else slice(None)).indices(x.shape[0])
        if start <= slot < stop:
            return jax.device_put(shard.data[slot - start], jax.devices()[0])
    return x[slot]  # held by another process: JAX's own gather


def rows(x: jax.Array, slots: np.ndarray) -> jax.Array:
    """Rows ``slots`` of a batch array, as one array on one device: gathered on the host
    when the array is split over devices."""
    sharding = getattr(x, "sharding", None)
    if sharding is None or len(sharding.device_set) <= 1 or not x.is_fully_addressable:
        return x[slots]
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(rows(jax.random.key_data(x), slots), impl=jax.random.key_impl(x))
    return jnp.asarray(np.asarray(x)[slots])


def stack(results: Sequence[tuple[AgentState, EpisodeLog]]) -> tuple[AgentState, EpisodeLog]:
    """Per-agent (state, log) pairs as one pytree with a leading agent axis."""
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *results)
