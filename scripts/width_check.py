"""Whether the neural fixed shape's vmap width changes any number on this CPU.

    JAX_PLATFORMS=cpu .venv/bin/python scripts/width_check.py
    JAX_PLATFORMS=cpu .venv/bin/python scripts/width_check.py --episodes 5

Trains the same 8 agents (8 door configurations, no advice, the `neural` profile's
configuration) through `make_trainer(...).train_batch` on the command line's devices at each
vmap width of `--widths` (the `group` of `train_batch`), and compares every width's episode
rows and final actors with the first width's, bit for bit. Prints one line a width; exit
status 0 when every width gave the first one's bits.
"""

from __future__ import annotations

import argparse
import sys

import multiadvisor


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--episodes", type=int, default=3, help="episodes per agent")
    parser.add_argument("--widths", default="4,1,2,8", help="vmap widths, comma-separated; compared to the first")
    args = parser.parse_args(argv)
    try:
        widths = [int(w) for w in args.widths.split(",")]
    except ValueError:
        parser.error(f"--widths must be comma-separated integers, got {args.widths!r}")
    if args.episodes < 1 or len(widths) < 2 or min(widths) < 1:
        parser.error("--episodes must be at least 1 and --widths name two widths of at least 1")
    multiadvisor.use_all_cores()  # the command line's devices, before JAX starts
    import jax
    import jax.numpy as jnp
    import numpy as np

    from multiadvisor import envs
    from multiadvisor.experiments.definitions import get_profile
    from multiadvisor.learner.config import BDPIConfig

    config = BDPIConfig(backend="neural", **dict(get_profile("neural").config_overrides))
    trainer = multiadvisor.make_trainer(config, args.episodes)
    doors = [(i, (3 * i) % 26) for i in range(8)]
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *(envs.make_params(d) for d in doors))
    keys = jax.random.split(jax.random.PRNGKey(0), len(doors))
    advice = jnp.full((len(doors), envs.N_CELLS, envs.N_ACTIONS), 0.25)
    results = {}
    for width in widths:
        agents, log = trainer.train_batch(keys, params, advice, group=width)
        results[width] = ([np.asarray(x) for x in (log.returns, log.lengths, log.bumps)],
                          [np.asarray(x) for x in jax.tree_util.tree_leaves(agents.actor)])
    first = widths[0]
    same = True
    for width in widths[1:]:
        rows = all(np.array_equal(a, b) for a, b in zip(results[width][0], results[first][0]))
        bits = all(np.array_equal(a, b) for a, b in zip(results[width][1], results[first][1]))
        largest = max(float(np.max(np.abs(a - b))) for a, b in zip(results[width][1], results[first][1]))
        same &= rows and bits
        print(f"width {width} against {first}: episode rows {'equal' if rows else 'differ'}, final actors "
              f"{'bit for bit' if bits else f'differ (largest {largest:.3g})'}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
