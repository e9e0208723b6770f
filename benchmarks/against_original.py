"""The neural learning step against a PyTorch implementation of the original BDPI's computation.

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/against_original.py
    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/against_original.py --repeats 9

Needs PyTorch (the ``bench`` extra, a CPU build: docs/dependencies.md). Not part of the test
suite. Both sides run the paper's configuration (``BDPIConfig(backend="neural")``: 8 critics
x 4 Clipped-DQN iterations x 10 Adam steps on a batch of 256 from a full buffer of 20 000
transitions, then the actor's 8 fits of 10 steps, networks 812 -> 256 tanh -> 4, Adam lr
1e-4), one agent, in one process:

- the project: ``bdpi.learn_step``, jitted, ``--steps`` steps per timed call (as
  ``benchmarks/learner_throughput.py``), with the command line's XLA settings
  (``multiadvisor.use_all_cores()``);
- the reference (``OriginalBDPI`` below, written from the paper's description of BDPI):
  the way the original BDPI computes a step, in PyTorch: one-hot float observations through
  ``nn.Linear`` layers, each Clipped-DQN target computed from the critic's two networks, then
  10 gradient steps of ``torch.optim.Adam`` on the MSE loss, dense over every parameter; the
  actor (softmax output) fitted toward the BDPI target (Eq. 2 with the learning correction,
  Eq. 6, uniform advice) on each critic's batch in turn. PyTorch is limited to the threads
  XLA's CPU thread pool uses, the cores this process may use (``torch.set_num_threads``),
  and timed on one thread as well (``--torch-threads``): on a loaded machine its OpenMP
  threads wait on each other, and one thread can be the faster.

Timed calls alternate between the sides, in alternating order (each repeat then times a
memory-bandwidth probe and the step's zero-gradient passes alone), so the machine's load affects all alike; each figure is the median of ``--repeats``
calls after a warm-up, and ``speedup`` is the faster reference's median over the project's
(``speedup_by_threads`` for each thread count).

Adam memory traffic: the bytes of parameters and Adam moments a project step reads and
writes (``NeuralNetwork.fit``, backends.py: per fit, the zero-gradient pass
``adam.zero_gradient_steps`` reads and writes all of ``w1`` and its two moments, the batch
rows of ``w1``, ``mu`` and ``nu`` are gathered and scattered back, the small parameters read
and written once; 40 fits a step), against the bandwidth measured in the same process by a
jitted element-wise update of a large float32 array in place (donated, on the step's XLA
device and threads, read and write counted: how the step's passes move ``w1`` and its
moments): ``adam_floor_s`` is that traffic over this bandwidth, the least time a step could
take if it did nothing but move its Adam state. A numpy copy on one thread is timed beside it
(``copy_bytes_per_s``, ``adam_floor_s_numpy_copy``): one thread reaches less of the memory
system than XLA's pool, and a copy into another array also reads each destination line before
writing it. The
reference's dense Adam touches every parameter at each of its 400 gradient steps (read p, g,
mu, nu; write p, mu, nu). The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

import multiadvisor

F32 = 4  # bytes


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--repeats", type=int, default=5, help="timed calls of each (median reported)")
    parser.add_argument("--steps", type=int, default=3, help="project learning steps per timed call")
    parser.add_argument("--torch-steps", type=int, default=1, help="reference learning steps per timed call")
    parser.add_argument("--torch-threads", default=None,
                        help="PyTorch thread counts to time the reference with, comma-separated (default: the "
                             "cores this process may use, which XLA's thread pool uses, and 1)")
    parser.add_argument("--copy-mib", type=int, default=256, help="size of the bandwidth probes' arrays (MiB in all)")
    args = parser.parse_args(argv)
    for name in ("repeats", "steps", "torch_steps", "copy_mib"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.torch_threads is None:
        cores = len(os.sched_getaffinity(0))
        args.torch_threads = [cores] if cores == 1 else [cores, 1]
    else:
        try:
            args.torch_threads = [int(t) for t in args.torch_threads.split(",")]
        except ValueError:
            parser.error(f"--torch-threads must be comma-separated integers, got {args.torch_threads!r}")
        if not args.torch_threads or min(args.torch_threads) < 1 or len(set(args.torch_threads)) < len(args.torch_threads):
            parser.error("--torch-threads must be distinct thread counts of at least 1")
    return args


# --- the project -----------------------------------------------------------------------


def project_step(config, steps: int):
    """A jitted call of ``steps`` ``bdpi.learn_step``s of one agent on a full buffer, and its inputs."""
    import jax
    import jax.numpy as jnp

    from multiadvisor.envs import five_rooms
    from multiadvisor.learner import bdpi
    from learner_throughput import filled_buffer

    learner = bdpi.make_learner(config, five_rooms.N_CELLS, five_rooms.N_ACTIONS)
    buffer = filled_buffer(config, jax.random.key(1), config.buffer_size)  # full: 20 000 random transitions

    @jax.jit
    def run(agent, buffer, key):
        def body(a, k):
            return bdpi.learn_step(learner, a, buffer, k, jnp.bool_(True), True)[0], None

        return jax.lax.scan(body, agent, jax.random.split(key, steps))[0]

    agent = bdpi.init_agent(learner, jax.random.key(0))
    state = {"agent": agent, "key": jax.random.key(2)}

    def call():
        state["key"], key = jax.random.split(state["key"])
        state["agent"] = jax.block_until_ready(run(state["agent"], buffer, key))

    return call


def zero_gradient_passes(config, n_obs: int, steps: int):
    """A jitted call of ``steps`` steps' zero-gradient passes alone (``adam.zero_gradient_steps``
    at the step's shapes: each of the critic iterations one pass over the vmapped critics'
    ``w1``, then one pass over the actor's ``w1`` per critic: ``adam_traffic``'s fits)."""
    import jax
    import jax.numpy as jnp

    from multiadvisor.learner import adam

    n, h, k = config.num_critics, config.hidden_units, config.gradient_steps
    lr, eps = config.adam_lr, config.adam_eps

    def passes(arrays, count):
        def pass_(p, mu, nu):
            return adam.zero_gradient_steps(p, mu, nu, count, k, lr, eps)

        critics, actor = arrays  # loops, not a Python chain: one 10-step fusion a pass, as in the step
        critics = jax.lax.fori_loop(0, config.critic_iterations, lambda _, c: jax.vmap(pass_)(*c), critics)
        actor = jax.lax.fori_loop(0, n, lambda _, a: pass_(*a), actor)
        return (critics, actor), count + k

    @jax.jit
    def run(arrays, count):
        return jax.lax.fori_loop(0, steps, lambda _, c: passes(*c), (arrays, count))

    key = jax.random.key(3)
    w = lambda *shape: 0.01 * jax.random.normal(key, shape, jnp.float32) ** 2  # noqa: E731 (nu >= 0)
    state = {"carry": (((w(n, n_obs, h), w(n, n_obs, h), w(n, n_obs, h)),
                        (w(n_obs, h), w(n_obs, h), w(n_obs, h))), jnp.int32(1))}

    def call():
        state["carry"] = jax.block_until_ready(run(*state["carry"]))

    return call


def adam_traffic(config, n_obs: int, n_act: int) -> dict:
    """Bytes of parameters and Adam moments one learning step reads and writes, both sides."""
    h, b = config.hidden_units, config.batch_size
    fits = config.num_critics * config.critic_iterations + config.num_critics  # critics, then the actor
    w1 = n_obs * h
    small = h + h * n_act + n_act  # b1, w2, b2
    # per fit: (params, mu, nu) read and written: all of w1 (the zero-gradient pass), the
    # batch rows of w1 (gathered, scattered back; B rows at most) and the small parameters
    zero_pass = fits * 2 * 3 * w1 * F32
    block = fits * 2 * 3 * (b * h + small) * F32
    params = w1 + small
    dense_steps = fits * config.gradient_steps
    return {
        "fits_per_step": fits,
        "params_per_network": params,
        "zero_gradient_pass_bytes_per_step": zero_pass,
        "adam_bytes_per_step": zero_pass + block,
        # torch.optim.Adam: read p, grad, exp_avg, exp_avg_sq; write p, exp_avg, exp_avg_sq
        "original_adam_bytes_per_step": dense_steps * 7 * params * F32,
    }


# --- the reference: the original BDPI's computation in PyTorch ----------------------------


class OriginalBDPI:
    """One BDPI agent computed as the original code computes it: dense one-hot inputs,
    ``nn.Linear`` networks, ``torch.optim.Adam`` and an MSE loss per fit.

    Per learning step: a batch for each critic; for each critic, ``iterations`` times: swap
    Q^A and Q^B, compute the Clipped-DQN targets (Eq. 1: Q^A(s, a) moved by alpha toward
    r + gamma min_l Q^l(s', argmax_a' Q^A(s', a')), the other actions' current values kept),
    then ``epochs`` Adam steps of Q^A toward them; then for each critic in turn the actor's
    target (1 - lambda) pi(s) + lambda Gamma(Q^A(s)) (Eq. 2, Gamma corrected by Eq. 6) and
    ``epochs`` Adam steps of the actor toward it."""

    def __init__(self, config, n_obs: int, n_act: int, seed: int = 0):
        import torch
        from torch import nn

        self.torch, self.nn = torch, nn
        self.config, self.n_obs, self.n_act = config, n_obs, n_act
        torch.manual_seed(seed)

        def network(softmax: bool):
            layers = [nn.Linear(n_obs, config.hidden_units), nn.Tanh(), nn.Linear(config.hidden_units, n_act)]
            if softmax:
                layers.append(nn.Softmax(dim=1))
            net = nn.Sequential(*layers)
            return net, torch.optim.Adam(net.parameters(), lr=config.adam_lr, eps=config.adam_eps)

        self.critics = [[*network(False), *network(False)] for _ in range(config.num_critics)]  # qa, opt_a, qb, opt_b
        self.actor, self.actor_opt = network(True)
        size = config.buffer_size
        self.obs = torch.randint(0, n_obs, (size,))
        self.action = torch.randint(0, n_act, (size,))
        self.reward = torch.full((size,), -1.0)
        self.next_obs = torch.randint(0, n_obs, (size,))
        self.terminated = torch.zeros(size, dtype=torch.bool)
        self.advice = torch.full((size, n_act), 1.0 / n_act)

    def _one_hot(self, index):
        return self.nn.functional.one_hot(index, self.n_obs).float()

    def _fit(self, net, opt, inputs, targets):
        for _ in range(self.config.gradient_steps):
            opt.zero_grad()
            loss = self.nn.functional.mse_loss(net(inputs), targets)
            loss.backward()
            opt.step()

    def learn_step(self):
        torch, cfg = self.torch, self.config
        rows = torch.arange(cfg.batch_size)
        batches = [torch.randint(0, cfg.buffer_size, (cfg.batch_size,)) for _ in range(cfg.num_critics)]
        for critic, idx in zip(self.critics, batches):
            s, s_next = self._one_hot(self.obs[idx]), self._one_hot(self.next_obs[idx])
            a, r, done = self.action[idx], self.reward[idx], self.terminated[idx]
            qa, opt_a, qb, opt_b = critic
            for _ in range(cfg.critic_iterations):
                qa, opt_a, qb, opt_b = qb, opt_b, qa, opt_a
                with torch.no_grad():
                    qa_next, qb_next = qa(s_next), qb(s_next)
                    best = qa_next.argmax(dim=1, keepdim=True)
                    value = torch.minimum(qa_next.gather(1, best), qb_next.gather(1, best)).squeeze(1)
                    value = torch.where(done, 0.0, value)
                    targets = qa(s)
                    q_sa = targets[rows, a]
                    targets[rows, a] = q_sa + cfg.critic_lr * (r + cfg.discount * value - q_sa)
                self._fit(qa, opt_a, s, targets)
            critic[:] = [qa, opt_a, qb, opt_b]
        for (qa, _, _, _), idx in zip(self.critics, batches):
            s, advice = self._one_hot(self.obs[idx]), self.advice[idx]
            with torch.no_grad():
                greedy = self.nn.functional.one_hot(qa(s).argmax(dim=1), self.n_act).float()
                pi = self.actor(s)
                agreement = (pi * advice).sum(dim=1, keepdim=True)
                greedy = torch.where(agreement > 0, greedy * agreement / (advice + cfg.correction_eps), greedy)
                targets = (1.0 - cfg.actor_lr) * pi + cfg.actor_lr * greedy
            self._fit(self.actor, self.actor_opt, s, targets)


# --- the bandwidth probe ---------------------------------------------------------------


def copy_probe(mib: int):
    """A call that copies ``mib`` MiB with numpy (one thread) and returns bytes moved per second
    (read and write counted)."""
    src = np.ones(mib * 2**20 // F32, np.float32)
    dst = np.empty_like(src)
    np.copyto(dst, src)

    def call():
        start = time.perf_counter()
        np.copyto(dst, src)
        return 2 * src.nbytes / (time.perf_counter() - start)

    return call


def update_probe(mib: int):
    """A call that scales one float32 array of ``mib`` MiB in place, jitted and donated on XLA's
    first device (its threads, as the step's passes run), and returns bytes moved per second
    (read and write counted). One array: XLA's CPU backend emits no multi-output fusion, so an
    update of three arrays at once would be three passes, one of them re-reading another's
    input, and would measure that rather than the memory."""
    import jax
    import jax.numpy as jnp

    n = mib * 2**20 // F32
    update = jax.jit(lambda x: x * jnp.float32(0.999), donate_argnums=0)
    state = {"array": jax.block_until_ready(update(jnp.ones(n, jnp.float32)))}

    def call():
        start = time.perf_counter()
        state["array"] = jax.block_until_ready(update(state["array"]))
        return 2 * n * F32 / (time.perf_counter() - start)

    return call


def _timed(call) -> float:
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def main(args) -> None:
    multiadvisor.use_all_cores()  # the command line's XLA settings, before JAX starts
    import jax

    try:
        import torch
    except ImportError:
        raise SystemExit("against_original.py needs PyTorch, the bench extra's CPU build (docs/dependencies.md): "
                         ".venv/bin/python -m pip install torch==2.13.0 --index-url "
                         "https://download.pytorch.org/whl/cpu") from None

    from _machine import machine
    from multiadvisor.envs import five_rooms
    from multiadvisor.learner.config import BDPIConfig

    config = BDPIConfig(backend="neural")
    n_obs, n_act = five_rooms.N_CELLS, five_rooms.N_ACTIONS
    print(f"device: {jax.devices()[0]} (x{jax.device_count()}); torch {torch.__version__}, thread counts "
          f"{args.torch_threads}; repeats {args.repeats}; load average before: {os.getloadavg()[0]:.2f}", flush=True)

    ours = project_step(config, args.steps)
    passes = zero_gradient_passes(config, n_obs, args.steps)
    reference = OriginalBDPI(config, n_obs, n_act)
    bandwidth = copy_probe(args.copy_mib)
    in_place = update_probe(args.copy_mib)

    def original(threads):
        torch.set_num_threads(threads)
        for _ in range(args.torch_steps):
            reference.learn_step()

    ours()  # compiles
    passes()
    for threads in args.torch_threads:
        original(threads)
    sides = ["project"] + args.torch_threads
    project_s, original_s, bandwidths, passes_s = [], {t: [] for t in args.torch_threads}, [], []
    in_place_bandwidths = []
    for repeat in range(args.repeats):
        for side in sides if repeat % 2 == 0 else sides[::-1]:
            if side == "project":
                project_s.append(_timed(ours) / args.steps)
            else:
                original_s[side].append(_timed(lambda: original(side)) / args.torch_steps)
        bandwidths.append(bandwidth())
        in_place_bandwidths.append(in_place())
        passes_s.append(_timed(passes) / args.steps)
        print(f"repeat {repeat + 1}: project {project_s[-1]:.4f} s/step, original "
              + ", ".join(f"{original_s[t][-1]:.4f} ({t} thread(s))" for t in args.torch_threads)
              + f" s/step, in-place update {in_place_bandwidths[-1] / 1e9:.1f} GB/s, numpy copy "
              f"{bandwidths[-1] / 1e9:.1f} GB/s, "
              f"zero-gradient passes alone {passes_s[-1]:.4f} s/step", flush=True)

    project, bytes_per_s = statistics.median(project_s), statistics.median(bandwidths)
    update_bytes_per_s = statistics.median(in_place_bandwidths)
    pass_s = statistics.median(passes_s)
    by_threads = {t: statistics.median(times) for t, times in original_s.items()}
    best = min(by_threads, key=by_threads.get)  # the reference at its fastest thread count
    orig = by_threads[best]
    traffic = adam_traffic(config, n_obs, n_act)
    # the passes' element-steps, one square root and one division each
    pass_element_steps = traffic["fits_per_step"] * config.gradient_steps * n_obs * config.hidden_units
    floor = traffic["adam_bytes_per_step"] / update_bytes_per_s
    copy_floor = traffic["adam_bytes_per_step"] / bytes_per_s
    print(f"project learn_step: {project:.4f} s/step (median of {args.repeats})")
    for t, median in by_threads.items():
        print(f"original computation (PyTorch, {t} thread(s)): {median:.4f} s/step (median of {args.repeats}), "
              f"{median / project:.2f}x the project's time")
    print(f"speedup against the faster reference ({best} thread(s)): {orig / project:.2f}x")
    print(f"Adam traffic: {traffic['adam_bytes_per_step'] / 1e6:.1f} MB a step "
          f"({traffic['zero_gradient_pass_bytes_per_step'] / 1e6:.1f} MB of it the zero-gradient passes); "
          f"in-place update bandwidth {update_bytes_per_s / 1e9:.1f} GB/s: floor {floor:.4f} s/step, "
          f"measured {project / floor:.1f}x the floor (numpy copy on one thread {bytes_per_s / 1e9:.1f} GB/s: "
          f"floor {copy_floor:.4f} s/step, {project / copy_floor:.1f}x)")
    print(f"the step's zero-gradient passes alone: {pass_s:.4f} s/step ({pass_s / project:.0%} of the step's time), "
          f"{pass_s / pass_element_steps * 1e9:.3f} ns per element and Adam step "
          f"({pass_element_steps / 1e6:.1f} M a step, a square root and a division each)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    result = {
        "project_s_per_step": project,
        "original_s_per_step": orig,
        "original_threads": best,
        "speedup": orig / project,
        "original_s_per_step_by_threads": {str(t): m for t, m in by_threads.items()},
        "speedup_by_threads": {str(t): m / project for t, m in by_threads.items()},
        "project_s_all": project_s,
        "original_s_all": {str(t): times for t, times in original_s.items()},
        "repeats": args.repeats,
        "steps": args.steps,
        "torch_steps": args.torch_steps,
        "torch": torch.__version__,
        **traffic,
        "update_bytes_per_s": update_bytes_per_s,
        "update_bytes_per_s_all": in_place_bandwidths,
        "copy_bytes_per_s": bytes_per_s,
        "copy_mib": args.copy_mib,
        "adam_floor_s": floor,
        "project_over_floor": project / floor,
        "adam_floor_s_numpy_copy": copy_floor,
        "project_over_numpy_copy_floor": project / copy_floor,
        "zero_gradient_passes_s": pass_s,
        "zero_gradient_passes_s_all": passes_s,
        "zero_gradient_element_steps": pass_element_steps,
        "zero_gradient_ns_per_element_step": pass_s / pass_element_steps * 1e9,
        "xla_flags": os.environ.get("XLA_FLAGS"),
        "machine": machine(),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main(parse_args())
