"""The device cost model (experiments/device_cost.py): the runner's batches of the paper
profile, counted by hand from the figures' study files, and the pricing and sizing rules."""

import dataclasses

import pytest

from multiadvisor.experiments import device_cost as dc
from multiadvisor.experiments.definitions import FIGURES, PROFILES


def test_balanced_widths_split_as_the_runner_does(tmp_path):
    assert dc.balanced_widths(100, 64) == [50, 50]
    assert dc.balanced_widths(64, 64) == [64]
    assert dc.balanced_widths(65, 64) == [33, 32]
    assert dc.balanced_widths(5, 64) == [5]
    with pytest.raises(ValueError, match="runs and width must be positive, got 0 and 64"):
        dc.balanced_widths(0, 64)
    # the runner's own split of a pool of 100 (pool runs need no advisors, so no training)
    from multiadvisor.experiments.runner import StudyRunner

    profile = dataclasses.replace(PROFILES["paper"], name="widths")
    with StudyRunner(tmp_path / "s.sqlite", profile) as runner:
        jobs = runner._jobs(runner.plan_pool())
    assert [len(job.specs) for job in jobs] == dc.balanced_widths(100, 64)


def test_paper_batches_hold_every_run_of_the_paper_profile():
    batches = dc.paper_batches("paper")
    runs = {}
    for b in batches:
        runs[b.study] = runs.get(b.study, 0) + b.width
        assert b.episodes == 60 and b.width <= 64
    # by hand: the pool, each figure's curves at their paper run counts, the growing pool
    # (5 from scratch together, then 25 stages of one agent per rho in (1.0, 0.8))
    assert runs["pool"] == 100
    for study in ("fig3", "fig5", "fig7", "fig9"):
        assert runs[study] == sum(c.paper_runs for c in FIGURES[study])
    # fig3: the no-advice curve's 100 runs and three curves of 25; fig5 and fig7: six curves
    # of 20; fig9: four curves of 10
    assert (runs["fig3"], runs["fig5"], runs["fig7"], runs["fig9"]) == (100 + 3 * 25, 6 * 20, 6 * 20, 4 * 10)
    assert runs["growing"] == 5 + 25 * 2
    growing = [b for b in batches if b.study == "growing"]
    assert [b.width for b in growing] == [5] + [2] * 25  # the agents from scratch together, then one stage a k
    assert [b.width for b in batches if b.study == "pool"] == [50, 50]
    assert dc.agent_steps(batches) == sum(runs.values()) * 60 * 500


def test_step_seconds_take_the_next_wider_measurement_or_scale_linearly():
    times = {1: 0.010, 8: 0.012, 64: 0.040}
    assert dc.step_seconds(times, 1) == 0.010
    assert dc.step_seconds(times, 2) == 0.012  # between 1 and 8: the time at 8
    assert dc.step_seconds(times, 50) == 0.040
    assert dc.step_seconds(times, 128) == pytest.approx(0.080)  # twice the widest
    with pytest.raises(ValueError, match="no measured step times"):
        dc.step_seconds({}, 4)


def test_wall_seconds_by_hand():
    times = {1: 0.01, 64: 0.02}
    batches = [dc.Batch("pool", 50, 60), dc.Batch("growing", 1, 60), dc.Batch("growing", 2, 60)]
    # 60 episodes x 500 steps at 0.02 s, 0.01 s and (width 2: the time at 64) 0.02 s
    assert dc.wall_seconds(batches, times) == pytest.approx(30_000 * (0.02 + 0.01 + 0.02))
    assert dc.wall_seconds(batches, times, mean_length=100) == pytest.approx(6_000 * 0.05)


def test_size_episodes_fits_the_budget():
    times = {64: 0.01}
    # two batches of 60: an episode of each costs 500 x 0.01 s = 5 s, 10 s for both
    assert dc.size_episodes(100, times, [60, 60], margin=1.0) == 10
    assert dc.size_episodes(100, times, [60, 60], compile_s=15, margin=1.0) == 8
    assert dc.size_episodes(100, times, [60, 60], margin=1.25) == 8  # 12.5 s an episode
    assert dc.size_episodes(10_000, times, [60, 60], max_episodes=60) == 60
    assert dc.size_episodes(5, times, [60, 60]) == 0
    with pytest.raises(ValueError, match="margin must be at least 1, got 0.5"):
        dc.size_episodes(100, times, [60], margin=0.5)


@pytest.mark.slow
def test_gpu_script_smoke_mode_writes_a_normal_store(tmp_path):
    """scripts/gpu_neural.sh on the CPU (GPU_NEURAL_SMOKE=1): timings, a pool and fig5 in a
    store the project reads, and the summary as the last line."""
    import json
    import os
    import pathlib
    import subprocess
    import sys

    from multiadvisor.experiments.store import ResultsStore

    root = pathlib.Path(__file__).resolve().parents[1]
    out = tmp_path / "out"
    # the script's own compilation cache (the suite's JAX_COMPILATION_CACHE_DIR would win over it)
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_COMPILATION_CACHE_DIR")}
    # the smoke default budget, 270 s, leaves a loaded machine time for the pool after its compiles
    # (the run ends when done, not at the budget)
    env.pop("GPU_NEURAL_BUDGET_S", None)
    env.update(GPU_NEURAL_SMOKE="1", GPU_NEURAL_WORK=str(tmp_path / "work"), OUT=str(out), PYTHON=sys.executable,
               JAX_PLATFORMS="cpu", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    done = subprocess.run(["bash", str(root / "scripts" / "gpu_neural.sh")], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["smoke"] and summary["platform"] == "cpu"
    # the study's width is always timed; the next only while the 40 s budget lasts (a loaded
    # machine compiles slower), and a width it skips is named in the log
    assert "4" in summary["agent_steps_per_s"]
    assert set(summary["agent_steps_per_s"]) == {"2", "4"} or "timing: K = 2 skipped" in done.stdout + done.stderr
    assert summary["paper_profile"]["runs"] == 610
    assert summary["study"]["pool"]["runs_done"] == 6 and summary["study"]["fig5"]["runs_done"] == 6
    assert json.loads((out / "summary.json").read_text()) == summary
    assert (tmp_path / "work" / "jax-cache").is_dir()  # an absolute work folder holds its cache, not the checkout
    with ResultsStore.open_existing(out / "gpu-neural.sqlite") as store:
        studies = {s["name"]: s for s in store.studies()}
        assert set(studies) == {"pool", "fig5"}
        runs = store.runs(study_id=studies["fig5"]["id"])
        assert len(runs) == 6 and {r["backend"] for r in runs} == {"neural"}
        assert {r["status"] for r in runs} == {"done"}
        # fig5's roles, advisor counts capped at the pool of 6
        assert {r["curve_json"]["role"] for r in runs} == {
            f"{n} advisor{'s' * (n > 1)}, rho={rho}" for n in (100, 4, 1) for rho in (1.0, 0.8)}
