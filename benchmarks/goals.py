"""Five of the CPU speed goals of docs/performance.md's summary, measured in one command.

    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/goals.py
    JAX_PLATFORMS=cpu .venv/bin/python benchmarks/goals.py --skip-original   # without PyTorch

Runs, one after the other and each in its own process (as its own command would), the
benchmarks of the summary's goals that take minutes, not hours (the studies' costs are left
out), and prints each figure against its goal:

- ``env_throughput.py --steps 20000 --repeats 5``: the Five Rooms core vmapped over the 676
  configurations (>= 5 M steps/s);
- ``against_original.py --repeats 3``: the neural paper configuration's learning step
  against a PyTorch implementation of the original BDPI's computation (>= 10x), and the
  step itself (<= 0.1 s); ``--skip-original`` leaves out both (it needs PyTorch);
- ``learner_throughput.py --quick --skip-neural``: the tabular fused loop, K = 64 agents,
  full buffers (>= 20 000 agent-steps/s);
- ``neural_small.py --configs small``: the suite's smallest neural configuration, K = 8
  agents through ``make_trainer(...).train_batch`` (>= 5 000 agent-steps/s).

Figures on a shared machine move by +-20-30 % between runs: run it with nothing else
running, and more than once before concluding. The last line printed is one JSON object:
each goal with its figure and whether it is met, the load average before and after, the
machine (``benchmarks/_machine.py``, as the first benchmark's summary gives it) and each
benchmark's own summary; goals left out by ``--skip-original`` are listed ``skipped``. A
benchmark that fails (an error, no JSON summary last, or a summary without the figure) is
reported there, its goals ``failed`` and not met, and the others still run; the command then
exits with an error that names it. An unmet goal exits 0 (the figures are the output), or 1
with ``--strict``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys

HERE = pathlib.Path(__file__).resolve().parent

#: (name, what, benchmark and its arguments, how to read the figure from its summary, goal, "at least"/"at most")
GOALS = (
    ("env_vmapped", "Five Rooms core, vmapped over the 676 configurations: steps/s",
     ("env_throughput.py", "--steps", "20000", "--repeats", "5"), lambda s: s["vmapped_steps_per_s"], 5e6,
     "at least"),
    ("neural_vs_original", "neural paper configuration, one agent: speedup over the PyTorch reference",
     ("against_original.py", "--repeats", "3"), lambda s: s["speedup"], 10.0, "at least"),
    ("neural_paper_s_per_step", "neural paper configuration, one agent: bdpi.learn_step, s/step",
     ("against_original.py", "--repeats", "3"), lambda s: s["project_s_per_step"], 0.1, "at most"),
    ("tabular_k64", "tabular, K = 64, full buffers: agent-steps/s",
     ("learner_throughput.py", "--quick", "--skip-neural"), lambda s: s["tabular_agent_steps_per_s_k64"],
     20_000.0, "at least"),
    ("neural_small_k8", "the suite's smallest neural configuration, K = 8, train_batch: agent-steps/s",
     ("neural_small.py", "--configs", "small"), lambda s: s["small"]["agent_steps_per_s"], 5_000.0, "at least"),
)


def _fmt(x: float) -> str:
    return f"{x:,.0f}" if abs(x) >= 100 else f"{x:.3g}"


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--skip-original", action="store_true",
                        help="leave out against_original.py (it needs PyTorch: the bench extra)")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a goal is not met")
    return parser.parse_args(argv)


class BenchmarkFailed(Exception):
    """A benchmark exited with an error or printed no JSON summary last."""


def run_benchmark(arguments: tuple[str, ...]) -> dict:
    """Run one benchmark in its own process, its output shown as it comes; returns its JSON
    summary (``BenchmarkFailed`` when it has none)."""
    command = [sys.executable, str(HERE / arguments[0]), *arguments[1:]]
    print(f"$ {' '.join(['python', 'benchmarks/' + arguments[0], *arguments[1:]])}", flush=True)
    env = dict(os.environ, JAX_PLATFORMS=os.environ.get("JAX_PLATFORMS", "cpu"), PYTHONUNBUFFERED="1")
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env)
    last = ""
    for line in process.stdout:
        print(f"  {line}", end="", flush=True)
        if line.strip():
            last = line
    if process.wait() != 0:
        raise BenchmarkFailed(f"benchmarks/{arguments[0]} failed (exit status {process.returncode})")
    try:
        return json.loads(last)
    except json.JSONDecodeError:
        raise BenchmarkFailed(f"benchmarks/{arguments[0]} printed no JSON summary last") from None


def main(argv=None) -> None:
    args = parse_args(argv)
    if not args.skip_original:
        try:
            import torch  # noqa: F401  (only to fail early, naming the extra)
        except ImportError:
            raise SystemExit("goals: against_original.py needs PyTorch (the bench extra, docs/dependencies.md); "
                             "or pass --skip-original") from None
    load_before = os.getloadavg()[0]
    summaries: dict[str, dict] = {}
    failures: dict[str, str] = {}  # a failed benchmark's goals are reported as failed; the others still run
    goals = {}
    for name, what, arguments, read, goal, sense in GOALS:
        if args.skip_original and arguments[0] == "against_original.py":
            goals[name] = {"what": what, "figure": None, "goal": goal, "sense": sense, "met": None,
                           "command": f"python benchmarks/{' '.join(arguments)}", "skipped": "--skip-original"}
            continue
        key = " ".join(arguments)
        if key not in summaries and key not in failures:
            try:
                summaries[key] = run_benchmark(arguments)
            except BenchmarkFailed as error:
                failures[key] = str(error)
                print(f"goals: {error}; going on with the others", flush=True)
        if key in failures:
            goals[name] = {"what": what, "figure": None, "goal": goal, "sense": sense, "met": False,
                           "command": f"python benchmarks/{key}", "failed": failures[key]}
            continue
        try:
            figure = float(read(summaries[key]))
        except (KeyError, TypeError, ValueError) as error:  # a summary without the figure
            failures[key + f" ({name})"] = f"benchmarks/{key}: its summary holds no figure for {name} ({error!r})"
            goals[name] = {"what": what, "figure": None, "goal": goal, "sense": sense, "met": False,
                           "command": f"python benchmarks/{key}", "failed": failures[key + f" ({name})"]}
            continue
        met = figure >= goal if sense == "at least" else figure <= goal
        goals[name] = {"what": what, "figure": figure, "goal": goal, "sense": sense, "met": met,
                       "command": f"python benchmarks/{key}"}
    load_after = os.getloadavg()[0]

    # as the benchmarks' processes saw it
    where = next(iter(summaries.values())).get("machine", {}) if summaries else {}
    print(f"\n{where.get('cpu')} ({where.get('cpu_family_model')}, {where.get('usable_cores')} usable cores), load average {load_before:.2f} before, "
          f"{load_after:.2f} after")
    width = max(len(g["what"]) for g in goals.values())
    for g in goals.values():
        figure = ("skipped" if "skipped" in g else "failed") if g["figure"] is None else _fmt(g["figure"])
        verdict = "skipped" if "skipped" in g else "met" if g["met"] else "NOT met"
        print(f"{g['what']:<{width}}  {figure:>10}  goal {g['sense']} {_fmt(g['goal'])}: {verdict}")
    print(json.dumps({"goals": goals, "load_before": load_before, "load_after": load_after,
                      "machine": where, "benchmarks": summaries, "failed": failures}))
    if failures:
        raise SystemExit(f"goals: {len(failures)} benchmark(s) failed: {'; '.join(failures.values())}")
    unmet = [name for name, g in goals.items() if g["met"] is False]
    if args.strict and unmet:
        raise SystemExit(f"goals: not met: {', '.join(unmet)}")


if __name__ == "__main__":
    main()
