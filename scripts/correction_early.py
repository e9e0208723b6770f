"""What makes the learning correction's agents bump into walls more in their first episodes.

    .venv/bin/python scripts/correction_early.py out/nnb/neural-no-biases.sqlite \
        --study neural-no-biases-early --advisors 30 --rho 1.0 --windows 2 --windows 10

Two curves of one study that differ only in the correction (Eq. 6; the same advisors, rho,
targets and seeds, run r of each a pair, as in ``correction_effect.py``) are trained again
for their episodes (or ``--episodes``), each curve's runs in one vmapped batch, each on its
own target with its own JAX key and its advisors' advice (Eq. 7 of their stored actors).
Before each step the script reads the agent at the state it is in: its actor pi_L(s), its
critics' Q^A(s, .) and the advice pi_E(s). From these it measures, per run and window of episodes, means over the
steps taken:

- the expected bumps a step: the probability that the executed policy (Eq. 4) gives the
  actions that leave the agent where it is (a wall or the grid's edge). It is what the bumps
  a step are made of, without the noise of the draw;
- that probability under the actor alone and under the advice alone, at the states visited.
  The advice is the same table in both curves, so a difference there comes from where the
  agents go;
- the share of the critics whose greedy action g (argmax Q^A(s, .)) bumps, and the mass that
  Gamma, the greedy target of Eq. 2, gives the actions that bump, over the critics: corrected
  by Eq. 6, Gamma(Q^A(s)) * (pi_L(s) . pi_E(s)) / (pi_E(s) + eps) (the plain Gamma where
  pi_L . pi_E = 0, the learner's fallback), in both curves (without the correction: what it
  would give), and as each curve uses it (corrected with the correction, plain without).
  These are read at the visited state with the agent of before the step: the learner fits
  on batches replayed from the buffer those states fill, with its critics after their
  update, and regresses its actor on (1 - lambda) pi_L + lambda Gamma, which does not sum to
  1 when Gamma is corrected;
- the advice's probability of the critics' greedy action (uniform advice: 0.25) and its
  Eq. 6 weight, (pi_L . pi_E) / (pi_E(g) + eps);
- what the run has tried: the share of the critics whose greedy action bumps split by
  whether the run took that action at that state at an earlier step (the actions taken are
  read from its replay buffer after each chunk), how many times it took such a greedy action
  there before (over the critics' greedy actions into walls it had taken), the share of the
  state's actions into walls it has taken there before and how many times on average, and
  the critics' mean Q^A of the actions into walls less that of the actions that move, at
  states with both.

The batch is vmapped, not run at the study's fixed shape, so on the neural backend its float
roundings can differ from the stored runs' and their trajectories part: the script prints
how many leading episodes of each run equal the store's rows, and the bumps a step of both
over the episodes trained. It stops if the steps it read of a run are not its episodes'
steps. It prints each curve's means and the paired difference (with the correction minus
without) with its percentile-bootstrap interval (95 %, seed 0). The store is opened
read-only; the advisors' checkpoints must be where its agents table points. Run it as a
script: it splits the batch over the cores, which must be set before JAX starts. The last
line printed is one JSON object.
"""

from __future__ import annotations

import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

from correction_effect import bump_actions, pair_arguments, paired_summary, paired_text, pairs
from multiadvisor.experiments.checkpoints import checkpoint_paths, load_run_agent
from multiadvisor.experiments.executors import trainer_for
from multiadvisor.experiments.store import ResultsStore
from multiadvisor.families import get_family
from multiadvisor.learner import equations
from multiadvisor.learner.buffer import buffer_contents
from multiadvisor.learner.config import BDPIConfig
from multiadvisor.learner.episodes import as_rows

MEASURES = ("bumps a step", "expected bumps a step", "actor into walls", "advice into walls",
            "greedy into walls", "greedy into walls, tried there", "greedy into walls, never tried there",
            "actions into walls tried there", "times taken there, greedy into walls tried",
            "times taken there, actions into walls", "Q^A into walls less moves",
            "corrected Gamma into walls", "Gamma into walls, as learned", "advice of the greedy action",
            "Eq. 6 weight of the greedy action", "Eq. 6 weight, greedy bumps", "Eq. 6 weight, greedy moves")


def parse_args(argv=None):
    parser = pair_arguments(__doc__)
    parser.add_argument("--episodes", type=int, default=None, help="episodes a run (default: the runs')")
    parser.add_argument("--windows", type=int, action="append",
                        help="equal windows of the episodes (default 2); given again, each set is measured")
    args = parser.parse_args(argv)
    args.windows = args.windows or [2]
    for name, values in (("episodes", [args.episodes]), ("windows", args.windows), ("n-boot", [args.n_boot])):
        if any(v is not None and v < 1 for v in values):
            parser.error(f"--{name} must be at least 1")
    return args


def traced_training(trainer, keys, params, advice) -> tuple[dict, dict]:
    """Trains the batch to its last episode; returns (per-step probes, each leaf (steps, runs,
    ...): the state, the actor and critics there, the episode and the action taken; the episode
    rows, each (runs, episodes), named as in the store)."""
    learner = trainer.learner
    if trainer.chunk_steps > learner.config.buffer_size:
        raise SystemExit(f"chunks of {trainer.chunk_steps} steps outrun the replay buffer's "
                         f"{learner.config.buffer_size} slots the actions taken are read from")

    def probe(carry) -> dict:
        obs = carry.obs
        q = jax.vmap(lambda p: learner.critic.apply(p, obs[None])[0])(carry.agent.critics.q_a)
        return {"obs": obs, "actor": learner.actor_probabilities(carry.agent, obs[None])[0], "q": q,
                "episode": carry.counters.episode, "slot": carry.buffer.insert}  # where the step stores its action

    def one(carry):
        return trainer.step(carry), probe(carry)

    chunk = jax.jit(lambda c: jax.lax.scan(lambda c, _: jax.vmap(one)(c), c, None, length=trainer.chunk_steps))
    carry = jax.jit(jax.vmap(trainer.init))(keys, params, advice)
    probes = []
    while not bool(jnp.all(jax.vmap(trainer.finished)(carry))):
        carry, p = chunk(carry)
        p = jax.device_get(p)
        stored = np.asarray(jax.vmap(buffer_contents)(carry.buffer).action)  # (runs, slots), the chunk's steps last
        p["action"] = stored[np.arange(stored.shape[0]), p.pop("slot")]  # an inactive step's: not its own, unused
        probes.append(p)
    joined = {k: np.concatenate([p[k] for p in probes]) for k in probes[0]}
    return joined, as_rows(jax.device_get(carry.log))


def taken_before(obs: np.ndarray, action: np.ndarray, live: np.ndarray, num_actions: int) -> np.ndarray:
    """(steps, actions): how many times the run took action a at step t's state at earlier live
    steps (``live``: the steps of its episodes, not those after its last)."""
    steps = np.arange(obs.size)
    # each live (state, action) as one number, then its step: sorted, a count of earlier takes is a search
    taken = np.sort((obs[live] * num_actions + action[live]) * obs.size + steps[live])
    pair = (obs[:, None] * num_actions + np.arange(num_actions)) * obs.size
    return np.searchsorted(taken, pair + steps[:, None]) - np.searchsorted(taken, pair)


def step_measures(probes: dict, run: int, advice: np.ndarray, doors, eps: float, correction: bool,
                  episodes: int) -> dict[str, tuple]:
    """Per step of run ``run`` (every step, the finished ones too): each of the module
    docstring's measures as (sum, count) over the step's critics or the step itself, and the
    episode the step is in. The weights of greedy actions that bump and that move are pooled
    over the (step, critic) entries of their kind, the share of actions into walls tried over
    the state's actions into walls, and the Q^A gap over the steps at states with both kinds."""
    obs = probes["obs"][:, run]
    wall, pi_l, pi_e = bump_actions(doors)[obs], probes["actor"][:, run], advice[obs]
    executed = np.asarray(equations.shape_policy(pi_l, pi_e))
    greedy = probes["q"][:, run].argmax(axis=-1)  # (steps, critics)
    agreement = np.sum(pi_l * pi_e, axis=-1, keepdims=True)
    advice_of_greedy = np.take_along_axis(pi_e, greedy, axis=-1)
    weight = np.where(agreement > 0.0, agreement / (advice_of_greedy + eps), 1.0)  # Eq. 6, its fallback
    greedy_bumps = np.take_along_axis(wall, greedy, axis=-1)
    taken = taken_before(obs, probes["action"][:, run], probes["episode"][:, run] < episodes, wall.shape[-1])
    tried = taken > 0
    greedy_taken = np.take_along_axis(taken, greedy, axis=-1)
    greedy_tried = greedy_taken > 0
    q, kinds = probes["q"][:, run], wall[:, None, :]  # (steps, critics, actions), (steps, 1, actions)
    q_gap = (np.where(kinds, q, 0.0).sum(-1) / np.maximum(1, kinds.sum(-1))
             - np.where(kinds, 0.0, q).sum(-1) / np.maximum(1, (~kinds).sum(-1))).mean(axis=-1)
    both = wall.any(-1) & ~wall.all(-1)  # a state with actions of both kinds
    one = np.ones(obs.shape)
    return {
        "episode": probes["episode"][:, run],
        "expected bumps a step": (np.sum(np.where(wall, executed, 0.0), axis=-1), one),
        "actor into walls": (np.sum(np.where(wall, pi_l, 0.0), axis=-1), one),
        "advice into walls": (np.sum(np.where(wall, pi_e, 0.0), axis=-1), one),
        "greedy into walls": (greedy_bumps.mean(axis=-1), one),
        "greedy into walls, tried there": ((greedy_bumps & greedy_tried).mean(axis=-1), one),
        "greedy into walls, never tried there": ((greedy_bumps & ~greedy_tried).mean(axis=-1), one),
        "actions into walls tried there": (np.sum(wall & tried, axis=-1), wall.sum(-1)),
        "times taken there, greedy into walls tried": (np.where(greedy_bumps & greedy_tried, greedy_taken, 0).sum(-1),
                                                       (greedy_bumps & greedy_tried).sum(-1)),
        "times taken there, actions into walls": (np.where(wall, taken, 0).sum(-1), wall.sum(-1)),
        "Q^A into walls less moves": (np.where(both, q_gap, 0.0), both.astype(float)),
        "corrected Gamma into walls": (np.where(greedy_bumps, weight, 0.0).mean(axis=-1), one),
        "Gamma into walls, as learned": (np.where(greedy_bumps, weight if correction else 1.0, 0.0).mean(axis=-1), one),
        "advice of the greedy action": (advice_of_greedy.mean(axis=-1), one),
        "Eq. 6 weight of the greedy action": (weight.mean(axis=-1), one),
        "Eq. 6 weight, greedy bumps": (np.where(greedy_bumps, weight, 0.0).sum(-1), greedy_bumps.sum(-1)),
        "Eq. 6 weight, greedy moves": (np.where(greedy_bumps, 0.0, weight).sum(-1), (~greedy_bumps).sum(-1)),
    }


def check_steps(episode: np.ndarray, log: dict, run: int) -> None:
    """Stops unless the steps read of run ``run`` (their episodes, ``episode``) are the
    episodes' steps of its log: each episode's count its length."""
    lengths = np.asarray(log["length"][run])
    counts = np.bincount(episode[episode < lengths.size], minlength=lengths.size)
    if not np.array_equal(counts, lengths):
        raise SystemExit(f"run {run} of a batch: {counts.tolist()} steps read an episode, but its episodes are "
                         f"{lengths.tolist()} steps long")


def windowed(per_step: dict, log: dict, run: int, edges: np.ndarray) -> dict[str, list[float]]:
    """Each measure's mean over the steps of each window of episodes; the bumps a step from the
    episode log (its bumps over its steps)."""
    out = {name: [] for name in MEASURES}
    for lo, hi in zip(edges[:-1], edges[1:]):
        steps = (per_step["episode"] >= lo) & (per_step["episode"] < hi)
        for name in MEASURES[1:]:
            total, count = (x[steps].sum() for x in per_step[name])
            out[name].append(float(total / count) if count else float("nan"))
        out["bumps a step"].append(float(log["bumps"][run, lo:hi].sum() / max(1, log["length"][run, lo:hi].sum())))
    return out


def leading_equal(log: dict, run: int, stored: dict) -> int:
    """How many of the first episodes of run ``run`` of the batch's rows ``log`` equal the
    stored rows ``stored`` (field -> that run's episodes) in every field."""
    equal = np.all([np.asarray(log[field][run, :column.size]).astype(column.dtype) == column
                    for field, column in stored.items()], axis=0)
    return int(equal.size if equal.all() else np.argmin(equal))


def main(argv=None) -> int:
    args = parse_args(argv)
    import multiadvisor

    multiadvisor.use_all_cores()
    family = get_family("five_rooms")
    with ResultsStore.open_existing(args.db) as store:
        found = pairs(store, args.study, args.advisors, args.rho)
        runs = [r for pair in found for r in pair]  # with, without, with, without, ...
        by_id, paths, tables = {r["id"]: r for r in store.runs(status="done")}, checkpoint_paths(store), {}

        def table(run_id: int) -> np.ndarray:
            if run_id not in tables:
                if run_id not in paths or not paths[run_id].exists():
                    raise SystemExit(f"{args.db}: the checkpoint of advisor run {run_id} is missing; agents are "
                                     "not committed with stores")
                tables[run_id] = np.asarray(load_run_agent(store, by_id[run_id], paths[run_id], family).advice_table())
            return tables[run_id]

        advice = np.stack([np.asarray(equations.combine_advisors(np.stack([table(i) for i in r["advisor_ids_json"]]),
                                                                 r["rho"])) for r in runs]).astype(np.float32)
        stored = store.episode_table([r["id"] for r in runs])
    (config_json,) = {json.dumps(r["config_json"], sort_keys=True) for r in runs}
    config = BDPIConfig.from_json(config_json)
    episodes = int(runs[0]["episodes"]) if args.episodes is None else args.episodes
    if episodes < max(args.windows):
        raise SystemExit(f"{episodes} episodes a run cannot make {max(args.windows)} windows")
    keys = jnp.stack([jax.random.key(int(r["seed"])) for r in runs])
    members = [family.member_from_columns(r["member_i"], r["member_j"]) for r in runs]
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[family.params(m) for m in members])
    traced = {}  # run index -> (its per-step measures, its batch's episode log, its place in the batch)
    for correction in (True, False):  # a trainer is of one correction: each curve in its own batch
        index = [i for i, r in enumerate(runs) if bool(r["correction"]) == correction]
        probes, log = traced_training(trainer_for(family, config, episodes, correction), keys[np.array(index)],
                                      jax.tree_util.tree_map(lambda x: x[np.array(index)], params), advice[index])
        for j, i in enumerate(index):
            doors = (runs[i]["member_i"], runs[i]["member_j"])
            per_step = step_measures(probes, j, advice[i], doors, config.correction_eps, correction, episodes)
            check_steps(per_step["episode"], log, j)
            traced[i] = (per_step, log, j)
    n = len(found)
    first = min(episodes, stored["bumps"].shape[1])
    same = [leading_equal(traced[i][1], traced[i][2], {k: v[i, :first] for k, v in stored.items()}) for i in range(2 * n)]
    stored_bumps = stored["bumps"][:, :first].sum(1) / np.maximum(1, stored["length"][:, :first].sum(1))
    print(f"{args.study}: {n} pairs, {args.advisors} advisors, rho = {args.rho}, {episodes} episodes trained again; "
          f"the store's bumps a step over episodes 1-{first}: {stored_bumps[0::2].mean():.3f} with the correction, "
          f"{stored_bumps[1::2].mean():.3f} without")
    print(f"episode rows equal to the store's in every field: all {first} in {sum(k == first for k in same)} of "
          f"{2 * n} runs; the leading ones equal, median {np.median(same):.0f} ({min(same)} to {max(same)})")
    print(f"{'measure':34s} {'episodes':>9s} {'with':>8s} {'without':>8s}  with - without [95% CI]")
    summary = {name: [] for name in MEASURES}
    for windows in args.windows:
        edges = np.linspace(0, episodes, windows + 1).round().astype(int)
        measured = {i: windowed(*traced[i], edges) for i in traced}
        for name in MEASURES:
            for w, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
                # NaN: a run whose critics never chose an action of that kind in the window
                line = paired_summary(np.array([measured[2 * p][name][w] for p in range(n)]),
                                      np.array([measured[2 * p + 1][name][w] for p in range(n)]), args.n_boot)
                summary[name].append({"episodes": [int(lo) + 1, int(hi)]} | line)
                print(f"{name:34s} {f'{lo + 1}-{hi}':>9s} "
                      + (paired_text(line, n) if line["pairs"] else " no pair has such steps"))
    print(json.dumps({"study": args.study, "advisors": args.advisors, "rho": args.rho, "pairs": n, "episodes": episodes,
                      "stored bumps a step": {"with": float(stored_bumps[0::2].mean()),
                                              "without": float(stored_bumps[1::2].mean())},
                      "leading episodes equal to the store's": same, "measures": summary}))
    return 0

if __name__ == "__main__":
    sys.exit(main())
