"""What the networks of a `multiadvisor horizon` run look like at its last save.

    .venv/bin/python scripts/horizon_state.py out/neural-horizon-agents/neural-horizon-paper/doors-12-12-seed0.resume.npz

Reads a run's training state (``<run>.resume.npz``, without pickles) and prints,
over the free cells of the run's door configuration: how many cells the replay buffer
holds and whether it holds the goal; for the critics (Q^A and Q^B of each of the N_c
critics) the share of hidden pre-activations past |3| (saturated tanh units), the mean Q,
the spread over cells of max_a Q and the share of cells whose greedy action is the critic's
most common one; for the actor the same saturation, its per-cell entropy and largest and
smallest probabilities, and how often each action is its most probable one.

Where the critics lead and where their level moves (docs/results/neural-horizon):

- max_a Q^A against the distance to the goal (their correlation, the mean near and far), and
  how often Q^A's greedy action is on a shortest path: in the goal's neighbours, within 10
  steps, everywhere (against a uniform choice's share);
- over the replay buffer, each Q^A's mean temporal-difference error of Eq. 1,
  r + gamma V(s') - Q^A(s, a), apart for the transitions into the goal and the others, with
  the share of the others that pull up (error > 0), the margin of V(s') over the mean of
  Q^A(s', .) and how much Clipped DQN's minimum with Q^B took off V(s'): at one level L in
  every cell and action a step's error is -1 - (1 - gamma) L, so a mean error near zero or
  above it at a level far above the goal's reward is the maximum in V(s') lifting the
  level, not the goal; and the others' mean error were the run's cut-off steps (an episode's
  500th step without the goal) ends with V(s') = 0, as the original BDPI code stores them;
- ``--step``: one learning step (``bdpi.learn_step``, the run's configuration, a fixed key)
  from the saved agent, and for each Q^A how far it moved its cells inside its batch and
  outside it, and how much of the move outside comes from the parameters every cell shares
  (b1, w2 and b2 new, w1 old).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from multiadvisor.envs import five_rooms
from multiadvisor.envs.paths import distances_to_goal, optimal_policy
from multiadvisor.envs.grid import ACTION_NAMES
from multiadvisor.learner.buffer import PackedTransitions, ReplayBuffer, buffer_contents


def _network(arrays, prefix: str, index=None):
    return {k: arrays[f"{prefix}/{k}"] if index is None else arrays[f"{prefix}/{k}"][index]
            for k in ("w1", "b1", "w2", "b2")}


def _forward(params, cells):
    pre = params["w1"][cells] + params["b1"]
    return pre, np.tanh(pre) @ params["w2"] + params["b2"]


def _cut_off(arrays, size: int):
    """Which of the buffer's transitions ended an episode by truncation (its 500th step, the
    goal not reached), from the episode log: the buffer holds the last ``size`` steps."""
    steps, capacity = int(arrays["carry/counters/env_steps"]), arrays["carry/buffer/data/code"].shape[0]
    done = int(arrays["carry/counters/episode"])
    ends, lengths = arrays["carry/log/env_steps"][:done], arrays["carry/log/lengths"][:done]
    returns = arrays["carry/log/returns"][:done]
    last = ends[(lengths == five_rooms.MAX_STEPS) & (returns == -five_rooms.MAX_STEPS)] - 1  # 0-based step
    mask = np.zeros(capacity, bool)
    mask[last[last >= steps - size] % capacity] = True
    return mask[:size]


def _td_errors(arrays, c: int, stored, size: int, discount: float, goal_cell: int):
    """Q^A's Eq. 1 errors over the buffer (critic c): (errors, into the goal, margin of V(s') over
    the mean of Q^A(s', .), how much the minimum with Q^B lowers V(s'), the last two where not
    terminated, and gamma V(s'), 0 where terminated: what an end there would take off)."""
    obs, action = np.asarray(stored.obs)[:size], np.asarray(stored.action)[:size]
    reward, next_obs = np.asarray(stored.reward)[:size], np.asarray(stored.next_obs)[:size]
    terminated = np.asarray(stored.terminated)[:size].astype(bool)
    _, q_a = _forward(_network(arrays, "carry/agent/critics/q_a", c), obs)
    _, a_next = _forward(_network(arrays, "carry/agent/critics/q_a", c), next_obs)
    _, b_next = _forward(_network(arrays, "carry/agent/critics/q_b", c), next_obs)
    best = a_next.argmax(axis=1)
    rows = np.arange(size)
    value = np.minimum(a_next[rows, best], b_next[rows, best])
    margin = value - a_next.mean(axis=1)
    clip = a_next[rows, best] - value
    value = np.where(terminated, 0.0, value)
    bootstrapped = discount * value
    errors = reward + bootstrapped - q_a[rows, action]
    return errors, next_obs == goal_cell, margin[~terminated], clip[~terminated], bootstrapped


def _step_probe(path: str, arrays, cells) -> None:
    """One learning step from the saved agent: how each Q^A moves inside and outside its batch."""
    import jax

    from multiadvisor.families import get_family
    from multiadvisor.learner.bdpi import learn_step
    from multiadvisor.learner.buffer import buffer_sample
    from multiadvisor.learner.config import BDPIConfig
    from multiadvisor.learner.resume import load_carry
    from multiadvisor.learner.train import make_trainer, uniform_advice

    fingerprint = json.loads(str(arrays["fingerprint_json"]))
    config = BDPIConfig.from_json(fingerprint["config"])
    family = get_family("five_rooms")
    trainer = make_trainer(config, fingerprint["episodes"], env=family.jax_env())
    advice = uniform_advice(family.num_observations, family.num_actions)
    template = jax.eval_shape(lambda: trainer.init(jax.random.key(0), family.params(fingerprint["member"]), advice))
    carry = load_carry(path, template, fingerprint)
    key = jax.random.key(12345)
    agent, _ = jax.jit(lambda a, b, k: learn_step(trainer.learner, a, b, k, True, trainer.correction))(
        carry.agent, carry.buffer, key)
    batch_obs = np.asarray(buffer_sample(carry.buffer, key, (config.num_critics, config.batch_size)).obs)
    # Each iteration swaps Q^A and Q^B: after an odd number the new Q^A is the old Q^B, fitted.
    critics = jax.device_get(carry.agent.critics)
    old = critics.q_a if config.critic_iterations % 2 == 0 else critics.q_b
    new = jax.device_get(agent.critics.q_a)
    inside, outside, shared = [], [], []
    for c in range(config.num_critics):
        before = {k: np.asarray(v[c]) for k, v in old.items()}
        after = {k: np.asarray(v[c]) for k, v in new.items()}
        delta = _forward(after, cells)[1] - _forward(before, cells)[1]
        own = np.isin(cells, batch_obs[c])
        inside.append(delta[own].mean())
        outside.append(delta[~own].mean())
        shared.append((_forward(dict(after, w1=before["w1"]), cells)[1] - _forward(before, cells)[1])[~own].mean())
    print(f"one learning step (key 12345): mean change of Q^A over the cells of its batch {np.mean(inside):+.3f}, "
          f"over the other cells {np.mean(outside):+.3f}, of which the shared parameters {np.mean(shared):+.3f} "
          f"(critics from {np.min(outside):+.3f} to {np.max(outside):+.3f} outside); cells in a batch "
          f"{np.mean([np.isin(cells, b).sum() for b in batch_obs]):.0f} of {len(cells)}")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("state", help="a run's .resume.npz")
    parser.add_argument("--step", action="store_true", help="also take one learning step and show where it moves Q")
    args = parser.parse_args(argv)
    try:
        arrays = np.load(args.state, allow_pickle=False)
    except (OSError, ValueError) as error:
        parser.error(f"{args.state}: cannot be read as an .npz: {error}")
    if "fingerprint_json" not in arrays.files or "carry/buffer/size" not in arrays.files:
        parser.error(f"{args.state}: not a training state of `multiadvisor horizon` (a <run>.resume.npz; "
                     "a recorded run's agent <run>.npz holds no buffer)")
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
    levels, best, greedy, q_neighbours = {}, [], [], []
    distance = np.asarray(distances_to_goal(doors)).reshape(-1)[cells]
    for name in ("q_a", "q_b"):
        saturated, mean_q, spread, agreement = [], [], [], []
        for c in range(critics):
            pre, q = _forward(_network(arrays, f"carry/agent/critics/{name}", c), cells)
            saturated.append(np.mean(np.abs(pre) > 3))
            mean_q.append(q.mean())
            if name == "q_a":
                best.append(q.max(axis=1))
                greedy.append(q.argmax(axis=1))
                q_neighbours.append(q[distance == 1])
            spread.append(np.std(q.max(axis=1)))
            agreement.append(np.bincount(q.argmax(axis=1), minlength=q.shape[1]).max() / len(cells))
        levels[name] = np.mean(mean_q)
        print(f"critics {name}: units past |3| {np.mean(saturated):.3f}; mean Q {np.mean(mean_q):.1f} "
              f"({np.min(mean_q):.1f} to {np.max(mean_q):.1f}); std over cells of max_a Q {np.mean(spread):.2f}; "
              f"cells with the critic's most common greedy action {np.mean(agreement):.2f}")
    # A greedy policy finds the goal where max_a Q grows toward it.
    value = np.mean(best, axis=0)
    away = distance > 0  # the goal itself ends the episode: every action there is "optimal", its Q untrained
    near, far = value[away & (distance <= 10)].mean(), value[distance >= 50].mean()
    on_path = optimal_policy(doors)[cells] > 0  # (cells, actions)
    uniform = np.mean(on_path[away])  # the share of a cell's actions on a shortest path
    optimal = np.take_along_axis(on_path, np.asarray(greedy).T, axis=1)  # (cells, critics)
    neighbours = distance == 1
    q_near = np.asarray(q_neighbours)  # (critics, neighbours, actions)
    into = np.where(on_path[neighbours], q_near, -np.inf).max(axis=2).mean()
    other = np.where(on_path[neighbours], -np.inf, q_near).max(axis=2).mean()
    print(f"max_a Q^A against the distance to the goal (mean over the critics): correlation "
          f"{np.corrcoef(distance, value)[0, 1]:+.2f}; mean within 10 steps of the goal {near:.1f}, "
          f"50 or more steps away {far:.1f}; greedy action of Q^A on a shortest path in "
          f"{optimal[neighbours].mean():.2f} of the goal's neighbours, {optimal[away & (distance <= 10)].mean():.2f} "
          f"of the cells within 10 steps, {optimal[away].mean():.2f} of all (a uniform choice: {uniform:.2f}); "
          f"in the goal's neighbours Q^A into the goal {into:.1f}, the best other action {other:.1f}")
    discount = json.loads(json.loads(str(arrays["fingerprint_json"]))["config"])["discount"]
    into_goal, other, up, margins, clips, ended = [], [], [], [], [], []
    # a run with truncation="terminal" stored its cut-off steps as ends already (0 here)
    cut = _cut_off(arrays, size) & ~np.asarray(stored.terminated)[:size].astype(bool)
    for c in range(critics):
        errors, goal, margin, clip, bootstrapped = _td_errors(arrays, c, stored, size, discount, five_rooms.GOAL_CELL)
        ended.append((errors - np.where(cut, bootstrapped, 0.0))[~goal].mean())
        into_goal.append(errors[goal].mean() if goal.any() else 0.0)
        other.append(errors[~goal].mean())
        up.append(np.mean(errors[~goal] > 0))
        margins.append(margin.mean())
        clips.append(clip.mean())
    goal_part = f"{np.mean(into_goal):+.2f} ({int(goal.sum())} transitions)" if goal.any() else "none"
    print(f"Eq. 1 errors of Q^A over the buffer: into the goal {goal_part}, the others {np.mean(other):+.3f} ({np.min(other):+.3f} to "
          f"{np.max(other):+.3f}; {np.mean(up):.2f} of them > 0); V(s') - mean_a Q^A(s', a) {np.mean(margins):+.2f}, "
          f"lowered by the minimum with Q^B by {np.mean(clips):.2f}; "
          f"at one level the others would be {-1 - (1 - discount) * levels['q_a']:+.3f}; with the cut-off steps "
          f"(500th, no goal; {int(cut.sum())} in the buffer) as ends, V(s') = 0, as the original BDPI stores them: "
          f"the others {np.mean(ended):+.3f}")
    pre, out = _forward(_network(arrays, "carry/agent/actor"), cells)
    pi = np.exp(out - out.max(axis=1, keepdims=True))
    pi /= pi.sum(axis=1, keepdims=True)
    entropy = -(pi * np.log2(pi)).sum(axis=1)
    share = np.bincount(pi.argmax(axis=1), minlength=pi.shape[1]) / len(cells)
    print(f"actor: units past |3| {np.mean(np.abs(pre) > 3):.3f}; entropy median {np.median(entropy):.3f} bits "
          f"(min {entropy.min():.3f}); largest probability median {np.median(pi.max(axis=1)):.3f}, smallest "
          f"median {np.median(pi.min(axis=1)):.4f}; most probable action: "
          + ", ".join(f"{n} {s:.2f}" for n, s in zip(ACTION_NAMES, share)))
    if args.step:
        _step_probe(args.state, arrays, cells)


if __name__ == "__main__":
    main()
