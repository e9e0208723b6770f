"""What the networks of a `multiadvisor horizon` run look like at its last save.

    .venv/bin/python scripts/horizon_state.py out/neural-horizon-agents/neural-horizon-paper/doors-12-12-seed0.resume.npz

Reads a run's training state (``<run>.resume.npz``, without pickles) and prints,
over the free cells of the run's door configuration: how many cells the replay buffer
holds and whether it holds the goal; for the critics (Q^A and Q^B of each of the N_c
critics) the share of hidden pre-activations past |3| (saturated tanh units), the mean Q,
the spread over cells of max_a Q and the share of cells whose greedy action is the critic's
most common one; for the actor the same saturation, its per-cell entropy and largest and
smallest probabilities, and how often each action is its most probable one.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from multiadvisor.envs import five_rooms
from multiadvisor.envs.grid import ACTION_NAMES
from multiadvisor.learner.buffer import PackedTransitions, ReplayBuffer, buffer_contents


def _network(arrays, prefix: str, index=None):
    return {k: arrays[f"{prefix}/{k}"] if index is None else arrays[f"{prefix}/{k}"][index]
            for k in ("w1", "b1", "w2", "b2")}


def _forward(params, cells):
    pre = params["w1"][cells] + params["b1"]
    return pre, np.tanh(pre) @ params["w2"] + params["b2"]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("state", help="a run's .resume.npz")
    args = parser.parse_args(argv)
    arrays = np.load(args.state, allow_pickle=False)
    member = json.loads(str(arrays["fingerprint_json"]))["member"]
    doors = tuple(member) if isinstance(member, list) else five_rooms.doors_from_id(member)
    cells = np.flatnonzero(~five_rooms.wall_mask(doors).reshape(-1))
    size = int(arrays["carry/buffer/size"])
    packed = PackedTransitions(arrays["carry/buffer/data/code"], arrays["carry/buffer/data/reward"])
    stored = buffer_contents(ReplayBuffer(packed, arrays["carry/buffer/insert"], arrays["carry/buffer/size"],
                                          arrays["carry/buffer/advice_table"]))
    obs, next_obs = np.asarray(stored.obs)[:size], np.asarray(stored.next_obs)[:size]
    print(f"doors {doors}: environment step {int(arrays['carry/counters/env_steps'])}, episode "
          f"{int(arrays['carry/counters/episode'])}; {len(cells)} free cells, {len(np.unique(obs))} of them in the "
          f"buffer ({size} transitions); the goal in the buffer: {bool((next_obs == five_rooms.GOAL_CELL).any())}")
    critics = arrays["carry/agent/critics/q_a/b1"].shape[0]
    for name in ("q_a", "q_b"):
        saturated, mean_q, spread, agreement = [], [], [], []
        for c in range(critics):
            pre, q = _forward(_network(arrays, f"carry/agent/critics/{name}", c), cells)
            saturated.append(np.mean(np.abs(pre) > 3))
            mean_q.append(q.mean())
            spread.append(np.std(q.max(axis=1)))
            agreement.append(np.bincount(q.argmax(axis=1), minlength=q.shape[1]).max() / len(cells))
        print(f"critics {name}: units past |3| {np.mean(saturated):.3f}; mean Q {np.mean(mean_q):.1f} "
              f"({np.min(mean_q):.1f} to {np.max(mean_q):.1f}); std over cells of max_a Q {np.mean(spread):.2f}; "
              f"cells with the critic's most common greedy action {np.mean(agreement):.2f}")
    pre, out = _forward(_network(arrays, "carry/agent/actor"), cells)
    pi = np.exp(out - out.max(axis=1, keepdims=True))
    pi /= pi.sum(axis=1, keepdims=True)
    entropy = -(pi * np.log2(pi)).sum(axis=1)
    share = np.bincount(pi.argmax(axis=1), minlength=pi.shape[1]) / len(cells)
    print(f"actor: units past |3| {np.mean(np.abs(pre) > 3):.3f}; entropy median {np.median(entropy):.3f} bits "
          f"(min {entropy.min():.3f}); largest probability median {np.median(pi.max(axis=1)):.3f}, smallest "
          f"median {np.median(pi.min(axis=1)):.4f}; most probable action: "
          + ", ".join(f"{n} {s:.2f}" for n, s in zip(ACTION_NAMES, share)))


if __name__ == "__main__":
    main()
