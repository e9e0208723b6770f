"""Does the initialisation change early exploration? The paper's neural configuration with
Glorot weights and zero biases (the project's default) against PyTorch nn.Linear's default
(``BDPIConfig(init="torch")``, the original BDPI's): the initial actor's per-cell entropy and
smallest probability over many seeds, the spread of the initial critics' Q-values, and the
first episodes (returns, wall bumps, distinct cells visited) of a few seeds, no advice, on the original doors (12, 12).

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/neural_init.py --seeds 3 --episodes 2

The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

import multiadvisor
from _machine import machine
from multiadvisor.experiments.entropy import advisor_entropy, free_cells
from multiadvisor.families import get_family
from multiadvisor.learner import bdpi
from multiadvisor.learner.buffer import buffer_contents
from multiadvisor.learner.config import BDPIConfig
from multiadvisor.learner.train import make_trainer, uniform_advice


def initial_actors(init: str, seeds: int, cells: np.ndarray) -> dict:
    config = BDPIConfig(backend="neural", init=init)
    learner = bdpi.make_learner(config, 812, 4)
    entropy, smallest, q_spread, agreement = [], [], [], []
    for seed in range(seeds):
        agent = bdpi.init_agent(learner, jax.random.key(seed))
        table = np.asarray(learner.actor_probabilities(agent, jnp.arange(812)))
        stats = advisor_entropy(table, cells)
        entropy.append(stats.entropy_bits[3])
        smallest.append(stats.min_prob[3])
        q = np.asarray(jax.vmap(learner.critic.apply, in_axes=(0, None))(agent.critics.q_a, jnp.asarray(cells)))
        q_spread.append(float(np.median(q.max(-1) - q.min(-1))))  # per critic and cell: best - worst action
        greedy = q.argmax(-1)  # (critics, cells): the actor's first targets
        agreement.append(float(np.mean([np.bincount(g, minlength=4).max() / g.size for g in greedy])))
    return {"median_entropy_bits": [float(np.min(entropy)), float(np.median(entropy)), float(np.max(entropy))],
            "median_smallest_probability": [float(np.min(smallest)), float(np.median(smallest)), float(np.max(smallest))],
            "median_q_spread": float(np.median(q_spread)),
            # share of a critic's cells whose greedy action is that critic's most common one (0.25: unrelated)
            "greedy_agreement": [float(np.min(agreement)), float(np.median(agreement)), float(np.max(agreement))]}


def first_episodes(init: str, seeds: int, episodes: int, member: int) -> dict:
    """Returns, bumps and distinct cells visited in the first ``episodes`` episodes of ``seeds`` agents."""
    family = get_family("five_rooms")
    trainer = make_trainer(BDPIConfig(backend="neural", init=init), episodes, env=family.jax_env())
    keys = jnp.stack([jax.random.key(100 + s) for s in range(seeds)])
    params = jax.tree_util.tree_map(lambda x: jnp.stack([x] * seeds), family.params(member))
    advice = jnp.broadcast_to(uniform_advice(812, 4), (seeds, 812, 4))
    carry = jax.jit(jax.vmap(trainer.init))(keys, params, advice)
    chunk = jax.jit(jax.vmap(trainer.run_chunk))
    while not bool(jnp.all(trainer.finished(carry))):
        carry = chunk(carry)
    obs, filled = np.asarray(jax.vmap(buffer_contents)(carry.buffer).obs), np.asarray(carry.buffer.size)
    return {"returns": np.asarray(carry.log.returns).tolist(), "bumps": np.asarray(carry.log.bumps).tolist(),
            "distinct_cells": [int(np.unique(o[:n]).size) for o, n in zip(obs, filled)]}


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--actor-seeds", type=int, default=20, help="seeds of the initial-actor statistics")
    parser.add_argument("--seeds", type=int, default=3, help="seeds trained for --episodes")
    parser.add_argument("--episodes", type=int, default=2)
    args = parser.parse_args()
    for name in ("actor_seeds", "seeds", "episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    family = get_family("five_rooms")
    member = family.member((12, 12))
    cells = free_cells(family, member)
    out = {}
    for init in ("glorot", "torch"):
        out[init] = initial_actors(init, args.actor_seeds, cells)
        print(init, "initial actors:", out[init], flush=True)
    for init in ("glorot", "torch"):
        if args.seeds and args.episodes:
            out[init]["first_episodes"] = first_episodes(init, args.seeds, args.episodes, member)
            print(init, "first episodes:", out[init]["first_episodes"], flush=True)
    out["machine"] = machine()
    print(json.dumps(out))


if __name__ == "__main__":
    multiadvisor.use_all_cores()  # the command line's settings, before JAX starts
    main()
