"""Agent-steps per second of the reduced neural configurations, through the public API.

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/neural_small.py
    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/neural_small.py --agents 8 --episodes 2 --repeats 5

Times ``make_trainer(config, episodes).train_batch(keys, env_params, advice)`` for K agents on
K door configurations with uniform advice (no advice), as a user of the library calls it,
for the two reduced configurations of ``tests/test_neural_training.py``:

- ``five_rooms``: the one that learns Five Rooms, the ``neural`` study profile's (2 critics x
  1 iteration x 2 Adam steps, 64 hidden units, batch 64, buffer 5 000);
- ``small``: the suite's smallest (2 x 1 x 2, 16 hidden units, batch 32, buffer 512).

Untrained agents rarely reach the goal, so each episode is close to its 500 steps; the
figure is the environment steps of the K agents (their episode lengths, summed) over the
call's wall time, median of ``--repeats`` calls after one that compiles. The neural backend
computes every batch at its fixed shape (``Trainer.batch_unit`` agents, devices x width):
K = 8 is computed as that many, which the summary states. The command line's XLA settings
are used (``multiadvisor.use_all_cores()``). The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import multiadvisor

CONFIGS = {
    "five_rooms": dict(num_critics=2, critic_iterations=1, gradient_steps=2, hidden_units=64, batch_size=64,
                       buffer_size=5000, adam_lr=1e-3, actor_lr=0.02, discount=0.98),
    "small": dict(num_critics=2, critic_iterations=1, gradient_steps=2, hidden_units=16, batch_size=32,
                  buffer_size=512),
}


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--agents", type=int, default=8, help="agents K trained side by side")
    parser.add_argument("--episodes", type=int, default=2, help="episodes per agent per timed call")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls (median reported)")
    parser.add_argument("--configs", default=",".join(CONFIGS), help=f"comma-separated, of {', '.join(CONFIGS)}")
    args = parser.parse_args(argv)
    for name in ("agents", "episodes", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1")
    args.configs = args.configs.split(",")
    unknown = sorted(set(args.configs) - set(CONFIGS))
    if unknown:
        parser.error(f"unknown configurations {unknown}; choose from {', '.join(CONFIGS)}")
    return args


def measure(name: str, k: int, episodes: int, repeats: int) -> dict:
    """Configuration ``name`` through ``train_batch``: K agents, ``episodes`` each, the median
    of ``repeats`` timed calls after one that compiles (call after ``use_all_cores``)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from multiadvisor.envs import five_rooms
    from multiadvisor.learner import train
    from multiadvisor.learner.config import BDPIConfig

    ids = np.linspace(0, 675, k).astype(int)  # K door configurations spread over the 676
    env_params = jax.tree_util.tree_map(lambda x: x[ids], five_rooms.all_params())
    advice = jnp.broadcast_to(train.uniform_advice(five_rooms.N_CELLS, five_rooms.N_ACTIONS),
                              (k, five_rooms.N_CELLS, five_rooms.N_ACTIONS))
    trainer = train.make_trainer(BDPIConfig(backend="neural", **CONFIGS[name]), episodes)
    rates, seconds = [], []
    for call in range(repeats + 1):  # the first compiles
        keys = jax.random.split(jax.random.key(call), k)
        start = time.perf_counter()
        _, log = trainer.train_batch(keys, env_params, advice)
        steps = int(np.asarray(log.lengths).sum())
        elapsed = time.perf_counter() - start
        if call:
            rates.append(steps / elapsed)
            seconds.append(elapsed)
    return {"agent_steps_per_s": statistics.median(rates), "all": rates, "seconds": seconds,
            "batch_unit": trainer.batch_unit(), "config": CONFIGS[name]}


def main(args) -> None:
    multiadvisor.use_all_cores()  # before JAX starts
    from _machine import machine

    k = args.agents
    result = {"agents": k, "episodes": args.episodes, "repeats": args.repeats}
    for name in args.configs:
        figures = measure(name, k, args.episodes, args.repeats)
        unit = figures["batch_unit"]
        print(f"{name}: K={k} (computed as {-(-k // unit) * unit}: batch_unit {unit}), {args.episodes} episodes: "
              f"{figures['agent_steps_per_s']:,.0f} agent-steps/s (median of {args.repeats}; "
              + ", ".join(f"{r:,.0f}" for r in figures["all"]) + ")", flush=True)
        result[name] = figures
    result["machine"] = machine()
    print(json.dumps(result))


if __name__ == "__main__":
    main(parse_args())
