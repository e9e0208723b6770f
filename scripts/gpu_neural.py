"""The paper's neural configuration on one GPU: step timings, then a pool and fig5 sized to fit.

Run by ``scripts/gpu_neural.sh`` (docs/gpu.md), in two steps:

- ``run``: prints ``jax.devices()``, times the fused training loop of
  ``BDPIConfig(backend="neural")`` (its defaults: the paper's configuration) at K = 64, 2, 32,
  8 and 16 vmapped agents while a time budget for timings lasts (``timing.json``), then
  runs the built-in fig5 with a pool of ``--pool`` agents (advisor counts capped at the
  pool) and ``--runs`` runs a curve, every agent trained the most episodes that fit the time
  left at 500 steps an episode with a safety margin (``plan.json``), into
  ``<work>/gpu-neural.sqlite``. A second ``run`` on the same work folder reuses the timings
  and the plan and resumes the study: every batch finished before a stop is recorded.
- ``collect``: copies the store into ``--out`` (one file, SQLite's backup), with
  ``timing.json``, ``plan.json`` and ``summary.json``, and prints the summary as its last
  line: agent-steps/s, the GPU, and the GPU-hours of the whole ``paper`` profile (pool of
  100 x 60 episodes, fig3/5/7/9 and the growing pool at the paper's run counts, batched as
  the runner batches them) at the measured rates, at 500 steps an episode and at the mean
  episode length measured here.

``--smoke``: a reduced network, a pool of 6, one run a curve and at most 2 episodes, on any
device (the CPU check of the same path).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sqlite3
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

STORE = "gpu-neural.sqlite"
# the study's width first (the sizing needs it), then those the paper profile's batches need
# most (the growing pool's stages of 2 agents, fig9's batches of 20), while the timing budget lasts
WIDTHS = (64, 2, 32, 8, 16)
SMOKE_WIDTHS = (4, 2)
# The smoke run's network: small enough for a CPU (the smoke profile's shape, fewer steps).
SMOKE_CONFIG = {"num_critics": 2, "critic_iterations": 1, "gradient_steps": 1, "hidden_units": 16,
                "batch_size": 32, "buffer_size": 1000}
BATCH = 64  # the paper profile's parallel agents


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("step", choices=("run", "collect"))
    parser.add_argument("--work", type=pathlib.Path, default=ROOT / "out" / "gpu-neural",
                        help="folder of the store, its agents, timing.json and plan.json (kept between runs)")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="collect: where the results go")
    parser.add_argument("--deadline", type=float, default=None,
                        help="run: Unix time by which the study must be done (default: now + 420 s)")
    parser.add_argument("--pool", type=int, default=60, help="pool size (the paper's is 100)")
    parser.add_argument("--runs", type=int, default=10, help="runs of each fig5 curve (the paper's is 20)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes of every run (default: sized)")
    parser.add_argument("--max-episodes", type=int, default=60, help="the sizing's cap (the paper profile's 60)")
    parser.add_argument("--margin", type=float, default=1.3, help="the sizing's safety factor on measured times")
    parser.add_argument("--timing-budget", type=float, default=150.0, help="seconds the timings may take")
    parser.add_argument("--retime", action="store_true", help="run: time again though timing.json exists")
    parser.add_argument("--smoke", action="store_true", help="reduced network and scale, any device")
    parser.add_argument("--allow-cpu", action="store_true", help="run without a GPU (implied by --smoke)")
    args = parser.parse_args(argv)
    if args.smoke:
        args.pool, args.runs, args.max_episodes = min(args.pool, 6), min(args.runs, 1), min(args.max_episodes, 2)
        args.timing_budget = min(args.timing_budget, 40.0)
        args.allow_cpu = True
    for name in ("pool", "runs", "max_episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.episodes is not None and args.episodes < 1:
        parser.error("--episodes must be at least 1")
    return args


def say(text: str) -> None:
    print(f"[gpu_neural {time.strftime('%H:%M:%S')}] {text}", flush=True)


def config_fields(smoke: bool) -> dict:
    return dict(SMOKE_CONFIG) if smoke else {}


# -- the devices and the timings ----------------------------------------------------------------


def describe_devices(allow_cpu: bool) -> dict:
    import jax

    devices = jax.devices()
    print(f"jax.devices(): {devices}", flush=True)
    info = {"platform": devices[0].platform, "device": str(devices[0].device_kind), "device_count": len(devices),
            "jax": jax.__version__}
    try:
        import jaxlib

        info["jaxlib"] = jaxlib.__version__
    except (ImportError, AttributeError):
        pass
    if info["platform"] != "gpu" and not allow_cpu:
        raise SystemExit(f"gpu_neural: JAX sees no GPU (devices: {devices}); this Python's JAX "
                         f"({jax.__version__}) is not a CUDA build or finds no driver. Use a Python "
                         "with JAX's CUDA build (PYTHON=...), or --allow-cpu / --smoke to run on the CPU")
    return info


def time_width(config, width: int, steps: int, chunk: int) -> dict:
    """Seconds per vmapped step of ``width`` agents (each on its own door configuration,
    uniform advice) while they learn, after enough steps to fill a batch; and the seconds
    the loop took to trace and compile."""
    import jax
    import jax.numpy as jnp

    from multiadvisor.families import get_family
    from multiadvisor.learner.train import make_trainer, uniform_advice

    family = get_family("five_rooms")
    trainer = make_trainer(config, 10_000, env=family.jax_env(), chunk_steps=chunk)  # never finishes here
    init = jax.jit(jax.vmap(trainer.init))
    members = [(37 * k + 12) % family.num_members for k in range(width)]
    params = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[family.params(m) for m in members])
    advice = jnp.broadcast_to(uniform_advice(family.num_observations, family.num_actions),
                              (width, family.num_observations, family.num_actions))
    carry = init(jnp.stack([jax.random.key(k) for k in range(width)]), params, advice)
    jax.block_until_ready(carry)
    start = time.perf_counter()
    run_chunk = jax.jit(trainer.run_chunk_batch, donate_argnums=0).lower(carry).compile()
    compile_s = time.perf_counter() - start
    for _ in range(-(-config.batch_size // chunk) + 1):  # until the buffers hold a batch: learning runs
        carry = run_chunk(carry)
    jax.block_until_ready(carry)
    calls = max(1, -(-steps // chunk))
    start = time.perf_counter()
    for _ in range(calls):
        carry = run_chunk(carry)
    jax.block_until_ready(carry)
    per_step = (time.perf_counter() - start) / (calls * chunk)
    return {"width": width, "seconds_per_step": per_step, "agent_steps_per_s": width / per_step,
            "compile_s": compile_s, "timed_steps": calls * chunk}


def run_timings(config, widths, budget_s: float, smoke: bool) -> list[dict]:
    steps, chunk = (40, 20) if smoke else (200, 50)
    results: list[dict] = []
    started = time.perf_counter()
    for width in widths:
        spent = time.perf_counter() - started
        if results:
            last = results[-1]
            guess = last["compile_s"] + (steps + config.batch_size + 2 * chunk) * last["seconds_per_step"] * 1.2
            if spent + guess > budget_s:
                say(f"timing: K = {width} skipped (timing budget {budget_s:.0f} s; {spent:.0f} s spent)")
                continue
        row = time_width(config, width, steps, chunk)
        results.append(row)
        say(f"timing: K = {width:3d}: {row['seconds_per_step'] * 1e3:8.2f} ms a vmapped step, "
            f"{row['agent_steps_per_s']:9.1f} agent-steps/s (compile {row['compile_s']:.1f} s)")
    return results


# -- the study --------------------------------------------------------------------------------


def gpu_profile(pool: int, runs: int, episodes: int, fields: dict):
    """The scale of this run as a profile of the built-in fig5: the pool and every run trained
    ``episodes`` episodes, ``runs`` runs a curve, advisor counts capped at the pool (so the
    store's curves keep fig5's roles and the report's claims read them)."""
    from multiadvisor.experiments.study_file import Profile

    return Profile(f"gpu-p{pool}-e{episodes}" + ("-smoke" if fields else ""), pool_size=pool, pool_episodes=episodes,
                   episodes=episodes, runs_per_curve=runs, growing_start=3, growing_total=8, growing_rhos=(1.0, 0.8),
                   parallel_agents=BATCH, cap_advisors=True, config_overrides=tuple(fields.items()))


def run_study(plan: dict, db: pathlib.Path) -> None:
    """The pool and fig5 at ``plan``'s scale, as ``multiadvisor study fig5`` runs them."""
    from multiadvisor.experiments.runner import StudyRunner, check_study

    profile = gpu_profile(plan["pool"], plan["runs"], plan["episodes"], plan["config"])
    check_study("fig5", profile)
    with StudyRunner(db, profile, 0, "neural", progress=False) as runner:
        runner.check_numerics("fig5")
        runner.run("fig5")


def step_run(args) -> int:
    from multiadvisor.learner.config import BDPIConfig

    from multiadvisor.experiments.definitions import FIGURES
    from multiadvisor.experiments.device_cost import WORST_LENGTH, balanced_widths, size_episodes

    deadline = args.deadline or time.time() + 420.0
    args.work.mkdir(parents=True, exist_ok=True)
    device = describe_devices(args.allow_cpu)
    fields = config_fields(args.smoke)
    config = BDPIConfig(backend="neural", **fields)
    say(f"configuration: {config.to_json()}")
    timing_path = args.work / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.exists() and not args.retime else None
    if timing is not None and (timing["device"] != device or timing["config"] != json.loads(config.to_json())):
        timing = None  # another device or configuration: time again
    if timing is None:
        rows = run_timings(config, SMOKE_WIDTHS if args.smoke else WIDTHS, args.timing_budget, args.smoke)
        timing = {"device": device, "config": json.loads(config.to_json()), "smoke": args.smoke, "widths": rows}
        timing_path.write_text(json.dumps(timing, indent=1) + "\n")
    else:
        rows = timing["widths"]
        say(f"timings of {timing_path} reused (--retime to measure again)")

    plan_path = args.work / "plan.json"
    fig5_runs = len(FIGURES["fig5"]) * args.runs  # 100, 4 and 1 advisors at rho 1.0 and 0.8
    widths = balanced_widths(args.pool, BATCH) + balanced_widths(fig5_runs, BATCH)
    if plan_path.exists():
        plan = json.loads(plan_path.read_text())
        say(f"resuming the plan written before: {plan_path}: {plan}")
    else:
        times = {r["width"]: r["seconds_per_step"] for r in rows}
        compile_s = max(r["compile_s"] for r in rows)
        left = deadline - time.time()
        # the study's own compilation (pool and fig5 share width and trainer), and one for a
        # batch halved once half its agents are done (execute_batch): they finish early only by
        # reaching the goal, which also makes their episodes shorter than the 500 assumed
        episodes = args.episodes or size_episodes(left, times, widths, compile_s=2 * compile_s,
                                                  margin=args.margin, max_episodes=args.max_episodes)
        say(f"sizing: {left:.0f} s left, compile {compile_s:.1f} s; at {WORST_LENGTH} steps an episode, x{args.margin} "
            f"margin: {episodes} episodes for a pool of {args.pool} and fig5 at {args.runs} runs a curve "
            f"(batches of {widths})")
        if episodes < 1:
            say("not even one episode fits: no study is run (the timings are in timing.json)")
            return 0
        plan = {"pool": args.pool, "runs": args.runs, "episodes": episodes, "config": fields}
        plan_path.write_text(json.dumps(plan) + "\n")
    say(f"pool and fig5 ({plan}) into {args.work / STORE}")
    started = time.perf_counter()
    run_study(plan, args.work / STORE)
    say(f"study done in {time.perf_counter() - started:.0f} s")
    return 0


# -- collecting -------------------------------------------------------------------------------


def store_stats(db: pathlib.Path) -> dict:
    """Runs and episodes recorded, per study of the store (read-only)."""
    if not db.exists():
        return {}
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        rows = con.execute(
            "SELECT s.name, COUNT(*), SUM(r.wall_s), SUM(e.n), SUM(e.steps), SUM(e.truncated) FROM studies s "
            "JOIN runs r ON r.study_id = s.id AND r.status = 'done' "
            "JOIN (SELECT run_id, COUNT(*) AS n, SUM(length) AS steps, SUM(length = 500) AS truncated "
            "      FROM episodes GROUP BY run_id) e ON e.run_id = r.id GROUP BY s.name").fetchall()
    finally:
        con.close()
    return {name: {"runs_done": runs, "run_wall_s": round(wall, 1), "episodes": episodes, "env_steps": steps,
                   "mean_length": round(steps / episodes, 1), "share_truncated": round(truncated / episodes, 3)}
            for name, runs, wall, episodes, steps, truncated in rows}


def copy_store(db: pathlib.Path, target: pathlib.Path) -> None:
    """One self-contained file (the write-ahead log folded in), written atomically."""
    partial = target.with_name(target.name + ".partial")
    partial.unlink(missing_ok=True)
    source = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        dest = sqlite3.connect(partial)
        try:
            source.backup(dest)
        finally:
            dest.close()
    finally:
        source.close()
    os.replace(partial, target)


def summary(work: pathlib.Path) -> dict:
    from multiadvisor.experiments.device_cost import WORST_LENGTH, agent_steps, paper_batches, wall_seconds

    timing_path = work / "timing.json"
    if not timing_path.exists():
        return {"error": f"no timings in {timing_path}: the run stopped before they were done"}
    timing = json.loads(timing_path.read_text())
    rows = timing["widths"]
    times = {int(r["width"]): float(r["seconds_per_step"]) for r in rows}
    stats = store_stats(work / STORE)
    episodes = sum(s["episodes"] for s in stats.values())
    measured = (sum(s["env_steps"] for s in stats.values()) / episodes) if episodes else None
    batches = paper_batches("paper")
    paper = {"runs": sum(b.width for b in batches), "batches": len(batches),
             "agent_steps_at_500": agent_steps(batches, WORST_LENGTH),
             "gpu_hours_at_500": wall_seconds(batches, times, WORST_LENGTH) / 3600}
    if measured:
        paper["mean_length_measured"] = measured
        paper["gpu_hours_at_measured_length"] = wall_seconds(batches, times, measured) / 3600
    plan_path = work / "plan.json"
    scale = json.loads(plan_path.read_text()) if plan_path.exists() else None
    if scale is not None:
        scale["config"] = scale["config"] or "paper (BDPIConfig defaults)"
    return {
        "gpu": timing["device"]["device"], "platform": timing["device"]["platform"], "jax": timing["device"]["jax"],
        "smoke": timing["smoke"],
        "agent_steps_per_s": {str(r["width"]): round(r["agent_steps_per_s"], 1) for r in rows},
        "ms_per_vmapped_step": {str(r["width"]): round(r["seconds_per_step"] * 1e3, 3) for r in rows},
        "compile_s": {str(r["width"]): round(r["compile_s"], 1) for r in rows},
        "study_scale": scale, "study": stats, "paper_profile": paper,
        "assumptions": "paper profile: pool 100 x 60 episodes, fig3/5/7/9 and the growing pool at the paper's run "
                       "counts, in the runner's batches of at most 64, one after another, each at the measured time of "
                       "a vmapped step of the narrowest timed width at least as wide; every episode 500 steps "
                       "(the step limit: no goal reached), or the mean length of this run's episodes",
    }


def step_collect(args) -> int:
    out = args.out or pathlib.Path(os.environ.get("OUT") or args.work / "collected")
    out.mkdir(parents=True, exist_ok=True)
    db = args.work / STORE
    if db.exists():
        copy_store(db, out / STORE)
    for name in ("plan.json", "timing.json"):
        if (args.work / name).exists():
            (out / name).write_text((args.work / name).read_text())
    result = summary(args.work)
    (out / "summary.json").write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result), flush=True)
    return 1 if "error" in result else 0  # nothing measured: the caller must see it


def main(argv=None) -> int:
    args = parse_args(argv)
    return step_run(args) if args.step == "run" else step_collect(args)


if __name__ == "__main__":
    sys.exit(main())
