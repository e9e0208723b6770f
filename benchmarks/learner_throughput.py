"""Throughput of the BDPI learner at the paper's configuration (BDPIConfig defaults).

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/learner_throughput.py --quick
    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/learner_throughput.py --repeats 5
    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/learner_throughput.py --quick --library-default

The benchmark opts in to the command line's XLA settings (``multiadvisor.use_all_cores()``:
one CPU device per core, library fusions off); ``--library-default`` measures what a library
user gets without it.

Measured, each after a warm-up call that compiles:

- neural backend: ``bdpi.learn_step`` alone (jitted, one agent, a filled replay buffer), and
  the fused training loop (``Trainer.run_chunk_batch``, environment and acting included)
  for one agent alone (vmap width 1, one device) and for the smallest batch the defaults
  compute, ``batch_unit`` agents (the neural fixed shape: every batch, even of one agent, is
  padded to devices x group width): seconds per environment step, per agent for the batch;
- tabular backend: the fused loop (``Trainer.run_chunk_batch``, the study runner's path: the
  agents split over the XLA devices, one per core, and vmapped in cache-sized groups on each)
  for K = 1, 16 and 64 agents, each on its own door configuration
  (``five_rooms.all_params()`` sliced) with uniform advice, every replay buffer full (20 000
  random transitions: training's steady state from its 20 000th step on): agent-steps per
  second. Also, for K = 64: on one device (no split), as one vmap over all 64 (no split, no
  groups), and the run's first steps from empty buffers (far faster, since a small buffer
  stays in the caches; training spends almost all its steps with a full one).

Every figure is the median over ``--repeats`` timed calls. Timings on a shared machine are
noisy: compare variants measured in the same run. The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import jax
import jax.numpy as jnp

import multiadvisor
from _machine import machine
from multiadvisor.envs import five_rooms
from multiadvisor.learner import bdpi, train
from multiadvisor.learner.buffer import Transitions, buffer_add, buffer_init
from multiadvisor.learner.config import BDPIConfig


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--quick", action="store_true", help="fewer steps per timed call (same measurements)")
    parser.add_argument("--repeats", type=int, default=None, help="timed calls per figure (default 5, --quick 3)")
    parser.add_argument("--skip-neural", action="store_true", help="tabular figures only")
    parser.add_argument("--library-default", action="store_true",
                        help="as a library user who does not call multiadvisor.use_all_cores(): JAX's own "
                             "XLA settings (one CPU device, library fusions on)")
    args = parser.parse_args(argv)
    if args.repeats is None:
        args.repeats = 3 if args.quick else 5
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    return args


NUM_EPISODES = 1_000  # never reached in a benchmark: every agent stays active


#: the process's CPU time over wall time of the last ``_timed`` calls (median): about the
#: device count when the split over the cores ran side by side, about 1 when another job held
#: a core (the figure then measures the machine's load, not the code)
last_cpu_over_wall = float("nan")


def _timed(fn, *args, repeats: int):
    """Median and list of wall-clock seconds of ``fn(*args)`` after one warm-up call (and
    ``last_cpu_over_wall``)."""
    global last_cpu_over_wall
    out = jax.block_until_ready(fn(*args))
    times, ratios = [], []
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
        ratios.append((time.process_time() - cpu) / times[-1])
    last_cpu_over_wall = statistics.median(ratios)
    return statistics.median(times), times, out


def filled_buffer(config: BDPIConfig, key, size: int = 2_000):
    """A replay buffer holding ``size`` random Five Rooms transitions."""
    n_obs, n_act = five_rooms.N_CELLS, five_rooms.N_ACTIONS
    k = jax.random.split(key, 3)
    data = Transitions(
        jax.random.randint(k[0], (size,), 0, n_obs),
        jax.random.randint(k[1], (size,), 0, n_act),
        jnp.full(size, five_rooms.STEP_REWARD, jnp.float32),
        jax.random.randint(k[2], (size,), 0, n_obs),
        jnp.zeros(size, bool),
        jnp.full((size, n_act), 1.0 / n_act, jnp.float32),
    )
    buffer = buffer_init(config.buffer_size, n_act)
    stored = jax.tree_util.tree_map(lambda store, d: store.at[:size].set(d), buffer.data, data)
    return buffer._replace(data=stored, insert=jnp.int32(size), size=jnp.int32(size))


def neural_learn_step(steps: int, repeats: int):
    """Seconds per ``learn_step`` call: one agent, jitted, ``steps`` calls per timed run."""
    config = BDPIConfig(backend="neural")
    learner = bdpi.make_learner(config, five_rooms.N_CELLS, five_rooms.N_ACTIONS)
    buffer = filled_buffer(config, jax.random.key(1), config.buffer_size)  # full, as in training

    @jax.jit
    def run(agent, buffer, key, active):
        def body(a, k):
            return bdpi.learn_step(learner, a, buffer, k, active, True)[0], None

        return jax.lax.scan(body, agent, jax.random.split(key, steps))[0]

    agent = bdpi.init_agent(learner, jax.random.key(0))
    median, times, _ = _timed(run, agent, buffer, jax.random.key(2), jnp.bool_(True), repeats=repeats)
    return median / steps, [t / steps for t in times]


def _fill(buffer, key):
    """``buffer`` full of random Five Rooms transitions (reward -1, not terminated, the
    advice the layout expects), written with ``buffer_add`` as training writes them."""
    capacity = jax.tree_util.tree_leaves(buffer.data)[0].shape[0]
    n_obs, n_act = five_rooms.N_CELLS, five_rooms.N_ACTIONS
    k = jax.random.split(key, 3)
    obs = jax.random.randint(k[0], (capacity,), 0, n_obs)
    action = jax.random.randint(k[1], (capacity,), 0, n_act)
    next_obs = jax.random.randint(k[2], (capacity,), 0, n_obs)
    table = buffer.advice_table if buffer.advice_table is not None else train.uniform_advice(n_obs, n_act)

    def add(b, t):
        return buffer_add(b, Transitions(t[0], t[1], jnp.float32(five_rooms.STEP_REWARD), t[2], jnp.bool_(False),
                                         table[t[0]])), None

    return jax.lax.scan(add, buffer, (obs, action, next_obs))[0]


def _trainer_setup(config: BDPIConfig, k: int, chunk_steps: int, full_buffer: bool = True):
    trainer = train.make_trainer(config, NUM_EPISODES, chunk_steps=chunk_steps)
    params = jax.tree_util.tree_map(lambda x: x[:k], five_rooms.all_params())
    advice = jnp.broadcast_to(
        train.uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS), (k, five_rooms.N_CELLS, five_rooms.N_ACTIONS)
    )
    keys = jax.random.split(jax.random.key(0), k)
    carry = jax.jit(jax.vmap(trainer.init))(keys, params, advice)
    if full_buffer:
        buffers = jax.jit(jax.vmap(_fill))(carry.buffer, jax.random.split(jax.random.key(7), k))
        carry = carry._replace(buffer=buffers)
    return trainer, carry


def fused_loop(config: BDPIConfig, k: int, chunk_steps: int, repeats: int, full_buffer: bool = True,
               group: int | None = None, devices: int | None = None):
    """Seconds per call of ``run_chunk_batch`` over ``k`` agents (``group``, ``devices``: as
    there, ``None`` the defaults, group 0 = one vmap); returns (median, all)."""
    trainer, carry = _trainer_setup(config, k, chunk_steps, full_buffer)
    run = jax.jit(lambda c: trainer.run_chunk_batch(c, group, devices))
    median, times, _ = _timed(run, carry, repeats=repeats)
    return median, times


def _fmt(times, scale=1.0, digits=3):
    return ", ".join(f"{t * scale:.{digits}f}" for t in times)


def main(args) -> None:
    if not args.library_default:
        multiadvisor.use_all_cores()  # the command line's XLA settings, before JAX starts
    repeats = args.repeats
    devices = train.default_devices()
    result = {"repeats": repeats, "quick": args.quick, "device": str(jax.devices()[0]), "devices": devices,
              "tabular_group": train.default_group(), "neural_width": train.fixed_width(train.default_group(fixed_shape=True)),
              "library_default": args.library_default, "xla_flags": os.environ.get("XLA_FLAGS")}
    print(f"device: {jax.devices()[0]} (x{jax.device_count()}); repeats {repeats}; quick {args.quick}")
    print(f"load average before: {os.getloadavg()[0]:.2f}")

    if not args.skip_neural:
        neural = BDPIConfig(backend="neural")
        steps = 2 if args.quick else 5
        s, all_s = neural_learn_step(steps, repeats)
        print(f"neural learn_step, one agent: {s:.4f} s/step (median; {_fmt(all_s, digits=4)})")
        result["neural_learn_step_s"] = s

        # one agent alone (vmap width 1, one device); the defaults would compute batch_unit agents
        chunk1 = 2 if args.quick else 5
        med, times = fused_loop(neural, 1, chunk1, repeats, group=1, devices=1)
        result["neural_s_per_step"] = med / chunk1
        print(
            f"neural fused loop, one agent (group 1, one device), chunk {chunk1}: {med / chunk1:.4f} s/step "
            f"(median; {_fmt([t / chunk1 for t in times], digits=4)})"
        )
        # the defaults' smallest batch: every neural batch is padded to batch_unit agents (the fixed shape)
        unit = train.make_trainer(neural, NUM_EPISODES).batch_unit()
        chunk4 = 1 if args.quick else 3
        med, times = fused_loop(neural, unit, chunk4, repeats)
        result["neural_batch_unit"] = unit
        result["neural_s_per_agent_step_unit"] = med / (unit * chunk4)
        print(
            f"neural fused loop, K={unit} (batch_unit: {train.default_devices()} device(s) x width "
            f"{train.fixed_width(train.default_group(fixed_shape=True))}), chunk {chunk4}: {med / (unit * chunk4):.4f} s/agent-step "
            f"(median; {_fmt([t / (unit * chunk4) for t in times], digits=4)})"
        )

    tabular = BDPIConfig(backend="tabular")
    chunk = 250 if args.quick else 1_000
    print(
        f"tabular: agents split over {devices} device(s) (MULTIADVISOR_DEVICES), vmapped in groups of "
        f"{train.default_group() or 'all'} on each (MULTIADVISOR_AGENT_GROUP)"
    )
    variants = [(f"K={k}, full buffers", f"tabular_agent_steps_per_s_k{k}", k, True, None, None) for k in (1, 16, 64)]
    variants += [
        ("K=64, full buffers, one device", "tabular_agent_steps_per_s_k64_one_device", 64, True, None, 1),
        ("K=64, full buffers, one vmap (one device, no groups)", "tabular_agent_steps_per_s_k64_one_vmap", 64, True, 0, 1),
        ("K=64, from empty buffers", "tabular_agent_steps_per_s_k64_empty_buffers", 64, False, None, None),
    ]
    for label, name, k, full, group, on in variants:
        med, times = fused_loop(tabular, k, chunk, repeats, full_buffer=full, group=group, devices=on)
        rate = k * chunk / med
        result[name] = rate
        result[name + "_cpu_over_wall"] = last_cpu_over_wall
        print(
            f"tabular fused loop, {label}, chunk {chunk}: {rate:,.0f} agent-steps/s "
            f"(median; {_fmt([k * chunk / t for t in times], digits=0)}); CPU time over wall time "
            f"{last_cpu_over_wall:.2f}"
        )
        split = devices if on is None else on
        if k > 1 and split > 1 and last_cpu_over_wall < 0.75 * split:
            print(f"  warning: {split} devices used {last_cpu_over_wall:.2f} cores: another job held part of the "
                  "machine, and this figure is below what the code gives alone", flush=True)
    k64 = result["tabular_agent_steps_per_s_k64"]
    result["tabular_k64_devices_ratio"] = k64 / result["tabular_agent_steps_per_s_k64_one_device"]
    result["tabular_k64_groups_ratio"] = result["tabular_agent_steps_per_s_k64_one_device"] / result[
        "tabular_agent_steps_per_s_k64_one_vmap"]
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    result["machine"] = machine()
    print(json.dumps(result))


if __name__ == "__main__":
    main(parse_args())
