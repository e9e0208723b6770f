"""Throughput of Five Rooms: the JAX core vmapped over all 676 configurations, and the
Gymnasium class stepped in a Python loop.

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/env_throughput.py --steps 20000 --repeats 5

The last line printed is one JSON object (``vmapped_steps_per_s``, ``gym_steps_per_s``, ...).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import multiadvisor

multiadvisor.use_all_cores()  # the command line's XLA settings, before JAX starts

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from _machine import machine  # noqa: E402
from multiadvisor.envs import N_ACTIONS, N_CONFIGURATIONS, FiveRooms, all_params, five_rooms  # noqa: E402


def make_rollout(steps: int, chunk: int):
    """A jitted rollout of ``steps`` time-steps on every configuration at once, random
    actions, auto-reset by ``jnp.where``. Actions are drawn once per chunk of time-steps,
    so the inner scan body is one gather and a few element-wise ops."""
    params = all_params()
    reset_batch = jax.vmap(five_rooms.reset, in_axes=(None, 0))
    step_batch = jax.vmap(five_rooms.step, in_axes=(None, 0, 0, 0))
    key_unused = jax.random.key(0)  # the dynamics are deterministic: one key for all steps
    n_chunks = steps // chunk

    def inner(carry, actions):
        state, total_reward, episodes = carry
        _, state, reward, terminated, truncated = step_batch(key_unused, state, actions, params)
        done = terminated | truncated
        state = five_rooms.EnvState(
            cell=jnp.where(done, five_rooms.START_CELL, state.cell),
            time=jnp.where(done, 0, state.time),
        )
        return (state, total_reward + reward, episodes + done), None

    def outer(carry, key):
        actions = jax.random.randint(key, (chunk, N_CONFIGURATIONS), 0, N_ACTIONS, dtype=jnp.int32)
        carry, _ = jax.lax.scan(inner, carry, actions)
        return carry, None

    @jax.jit
    def rollout(key):
        _, state = reset_batch(key, params)
        carry = (state, jnp.zeros(N_CONFIGURATIONS, jnp.float32), jnp.zeros(N_CONFIGURATIONS, jnp.int32))
        carry, _ = jax.lax.scan(outer, carry, jax.random.split(key, n_chunks))
        _, total_reward, episodes = carry
        return total_reward.sum(), episodes.sum()

    return rollout, n_chunks * chunk * N_CONFIGURATIONS


def time_vmapped(steps: int, repeats: int, chunk: int) -> tuple[float, list[float]]:
    rollout, env_steps = make_rollout(steps, chunk)
    jax.block_until_ready(rollout(jax.random.key(0)))  # warm-up: compile
    rates = []
    for r in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(rollout(jax.random.key(r + 1)))
        rates.append(env_steps / (time.perf_counter() - start))
    return statistics.median(rates), rates


def time_gym(steps: int, repeats: int) -> tuple[float, list[float]]:
    env = FiveRooms(doors=(12, 12))
    rng = np.random.default_rng(0)
    rates = []
    for _ in range(repeats):
        actions = rng.integers(0, N_ACTIONS, size=steps).tolist()
        env.reset(seed=0)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates), rates


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--steps", type=int, default=20_000, help="time-steps per configuration per repeat (vmapped)")
    parser.add_argument("--chunk", type=int, default=1_000, help="time-steps whose actions are drawn at once")
    parser.add_argument("--gym-steps", type=int, default=200_000, help="steps per repeat of the Gymnasium loop")
    parser.add_argument("--repeats", type=int, default=5, help="timed repeats (median reported), after one warm-up")
    args = parser.parse_args()
    for name in ("steps", "chunk", "gym_steps", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.steps < args.chunk or args.steps % args.chunk:
        parser.error("--steps must be a positive multiple of --chunk")

    vmapped, vmapped_all = time_vmapped(args.steps, args.repeats, args.chunk)
    gym, gym_all = time_gym(args.gym_steps, args.repeats)
    print(f"device: {jax.devices()[0]}")
    print(
        f"JAX core, vmapped over {N_CONFIGURATIONS} configurations x {args.steps} steps: "
        f"{vmapped / 1e6:.2f} M steps/s (median of {args.repeats}; "
        f"{', '.join(f'{r / 1e6:.2f}' for r in vmapped_all)})"
    )
    print(
        f"Gymnasium class, Python loop of {args.gym_steps} steps: {gym / 1e3:.0f} k steps/s "
        f"(median of {args.repeats}; {', '.join(f'{r / 1e3:.0f}' for r in gym_all)})"
    )
    print(
        json.dumps(
            {
                "vmapped_steps_per_s": vmapped,
                "gym_steps_per_s": gym,
                "repeats": args.repeats,
                "steps": args.steps,
                "chunk": args.chunk,
                "gym_steps": args.gym_steps,
                "configurations": N_CONFIGURATIONS,
                "device": str(jax.devices()[0]),
                "machine": machine(),
            }
        )
    )


if __name__ == "__main__":
    main()
