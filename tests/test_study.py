"""The study pipeline on the smoke profile: runs, resume after SIGKILL, report, bad input."""

import os
import random
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from multiadvisor.cli import main
from multiadvisor.experiments.definitions import FIGURES, PROFILES
from multiadvisor.experiments.runner import StudyRunner, plan_figure, plan_pool

SMOKE = PROFILES["smoke"]


def _episode_rows(db):
    with sqlite3.connect(db) as conn:
        return conn.execute(
            "SELECT s.name, r.run_key, e.idx, e.return, e.length, e.env_steps, e.bumps, e.fallbacks "
            "FROM episodes e JOIN runs r ON r.id = e.run_id JOIN studies s ON s.id = r.study_id "
            "ORDER BY s.name, r.run_key, e.idx"
        ).fetchall()


def _run_keys(db):
    with sqlite3.connect(db) as conn:
        return conn.execute(
            "SELECT s.name, r.run_key FROM runs r JOIN studies s ON s.id = r.study_id ORDER BY 1, 2"
        ).fetchall()


@pytest.fixture(scope="module")
def fig3_study(tmp_path_factory):
    """An uninterrupted smoke fig3 study (pool of 6 + 8 advised runs), in-process."""
    folder = tmp_path_factory.mktemp("fig3")
    db = folder / "results.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig3")
        from multiadvisor.commands.study import write_study_report

        write_study_report(runner, "fig3", folder / "out")
    return db, folder / "out"


def test_smoke_study_records_the_planned_runs(fig3_study):
    db, _ = fig3_study
    keys = _run_keys(db)
    assert len(keys) == len(set(keys))  # no duplicates
    pool = [k for s, k in keys if s == "pool"]
    advised = [k for s, k in keys if s == "fig3"]
    assert len(pool) == SMOKE.pool_size
    assert len(advised) == SMOKE.runs_per_curve * len(FIGURES["fig3"])
    rows = _episode_rows(db)
    assert len(rows) == (len(pool) + len(advised)) * SMOKE.episodes
    with sqlite3.connect(db) as conn:
        curves = dict(conn.execute("SELECT curve, COUNT(*) FROM runs WHERE kind = 'advised' GROUP BY curve"))
        assert set(curves) == {"no advice", "6 advisors, rho=1.0", "6 advisors, rho=0.8", "6 advisors, rho=0.7"}
        # advised targets are never a configuration of the pool
        pool_doors = set(conn.execute("SELECT member_i, member_j FROM runs WHERE kind = 'pool'"))
        targets = set(conn.execute("SELECT member_i, member_j FROM runs WHERE kind = 'advised'"))
        assert not pool_doors & targets
        # every run left an agent checkpoint
        assert conn.execute("SELECT COUNT(*) FROM agents").fetchone()[0] == len(keys)


def test_paired_curves_share_targets_and_advisors():
    pool = plan_pool(PROFILES["paper"], seed=0)
    specs = plan_figure("fig5", PROFILES["paper"], 0, pool)
    by_curve = {}
    for spec in specs:
        by_curve.setdefault(spec.curve, []).append(spec)
    assert set(by_curve) == {c.role for c in FIGURES["fig5"]}
    first = [s.member for s in by_curve["100 advisors, rho=1.0"]]
    for runs in by_curve.values():
        assert [s.member for s in runs] == first
    assert [s.advisors for s in by_curve["4 advisors, rho=1.0"]] == [s.advisors for s in by_curve["4 advisors, rho=0.8"]]
    assert all(len(s.advisors) == 100 for s in by_curve["100 advisors, rho=0.8"])
    pool_members = {p.member for p in pool}
    assert not pool_members & set(first)


def test_completed_study_is_a_no_op(fig3_study):
    db, _ = fig3_study
    before = _episode_rows(db)
    started = time.perf_counter()
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig3")
    assert _episode_rows(db) == before
    assert time.perf_counter() - started < 10  # nothing was trained


def test_report_and_figures_are_written(fig3_study):
    _, out = fig3_study
    text = (out / "report.md").read_text()
    assert "## Claim 1" in text and "## Claim 2" in text
    assert (out / "fig3_return.png").stat().st_size > 0
    assert (out / "fig3_advice_map_many.png").stat().st_size > 0
    assert "fig3_return.png" in text


def test_sigkill_then_resume_gives_the_uninterrupted_rows(fig3_study, tmp_path):
    reference, _ = fig3_study
    db = tmp_path / "killed.sqlite"
    command = [sys.executable, "-m", "multiadvisor.cli", "study", "fig3", "--profile", "smoke",
               "--db", str(db), "--out", str(tmp_path / "out"), "--no-progress", "--no-report"]
    env = dict(os.environ)
    delay = random.Random().uniform(0.0, 1.5)  # a new moment each time the suite runs
    stderr = open(tmp_path / "stderr.txt", "w")  # a file, not a pipe nobody reads: it cannot fill and block
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=stderr)
    # wait until the first batch is recorded, then kill at a random moment after it
    deadline = time.time() + 240
    while time.time() < deadline and process.poll() is None:
        if db.exists():
            try:
                with sqlite3.connect(db, timeout=1) as conn:
                    if conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0] > 0:
                        break
            except sqlite3.OperationalError:
                pass
        time.sleep(0.05)
    time.sleep(delay)
    process.send_signal(signal.SIGKILL)
    process.wait()
    stderr.close()
    partial = _run_keys(db)
    if process.returncode == 0 or len(partial) == len(_run_keys(reference)):
        pytest.skip("the study recorded all its runs before it could be killed")
    said = f"killed {delay:.2f} s after its first run; stderr: {(tmp_path / 'stderr.txt').read_text()[-2000:]}"
    assert process.returncode == -signal.SIGKILL and len(partial) > 0, said  # killed after its first batch
    # resume: only what is missing runs
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert _run_keys(db) == _run_keys(reference)
    assert _episode_rows(db) == _episode_rows(reference)


def test_bad_study_profile_and_pool_size_write_nothing(tmp_path, capsys):
    db = tmp_path / "nothing.sqlite"
    assert main(["study", "fig4", "--db", str(db)]) == 2
    assert "unknown study 'fig4'" in capsys.readouterr().err
    assert main(["study", "fig5", "--profile", "huge", "--db", str(db)]) == 2
    assert "unknown profile 'huge'" in capsys.readouterr().err
    assert main(["study", "fig5", "--profile", "paper", "--pool-size", "10", "--db", str(db)]) == 2
    assert "too small" in capsys.readouterr().err
    assert main(["study", "fig5", "--backend", "gpu", "--db", str(db)]) == 2
    assert "backend" in capsys.readouterr().err
    assert not db.exists()


def test_the_pool_command_trains_the_pool_the_profiles_studies_advise_with(tmp_path, capsys):
    """Without --size and --episodes, ``multiadvisor pool`` trains the profile's pool: the one its
    figure studies plan, so a study's runner finds it stored (a pool of other episodes is refused
    as another definition) and trains none of it again."""
    db = tmp_path / "p.sqlite"
    assert main(["pool", "--profile", "smoke", "--db", str(db), "--no-progress"]) == 0
    profile = PROFILES["smoke"]
    assert f"pool of {profile.pool_size} agents ({profile.pool_episodes} episodes each)" in capsys.readouterr().out

    def runs():
        with sqlite3.connect(db) as conn:
            return conn.execute("SELECT id, run_key, episodes, created_at FROM runs").fetchall()

    before = runs()
    assert len(before) == profile.pool_size and {r[2] for r in before} == {profile.pool_episodes}
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run_pool()  # the figure studies' own pool
    assert runs() == before
    other = tmp_path / "other.sqlite"
    assert main(["pool", "--profile", "smoke", "--episodes", "3", "--db", str(other), "--no-progress"]) == 0
    assert main(["study", "fig5", "--profile", "smoke", "--db", str(other), "--no-progress"]) == 2
    assert "different definition (episodes: stored 3, given 4)" in capsys.readouterr().err


def test_a_pool_that_makes_curves_alike_says_so(tmp_path, capsys):
    """--pool-size 2 caps fig5's 100 and 4 advisors at 2 each, at both rho: the command notes
    it; the profile's own pool (6) caps 100 at 6 only, and no note is printed."""
    args = ["study", "fig5", "--profile", "smoke", "--no-progress", "--no-report"]
    assert main(args + ["--pool-size", "2", "--db", str(tmp_path / "two.sqlite")]) == 0
    err = capsys.readouterr().err
    assert ("note: fig5: a pool of 2 advisors caps the curves 100 advisors, rho=1.0 and 4 advisors, rho=1.0 at 2 "
            "advisors each (and 1 more such group): comparisons between them compare the same runs") in err
    assert main(args + ["--db", str(tmp_path / "six.sqlite")]) == 0
    assert "note:" not in capsys.readouterr().err


def test_foreign_database_is_refused_and_left_alone(tmp_path, capsys):
    db = tmp_path / "foreign.sqlite"
    with sqlite3.connect(db) as conn:
        conn.execute("CREATE TABLE customers (id INTEGER)")
    before = db.read_bytes()
    assert main(["study", "fig3", "--profile", "smoke", "--db", str(db), "--no-progress"]) == 2
    assert "multiadvisor" in capsys.readouterr().err
    assert db.read_bytes() == before


def test_growing_pool_is_advised_by_all_earlier_agents(tmp_path):
    db = tmp_path / "growing.sqlite"
    with StudyRunner(db, "smoke", seed=1, progress=False) as runner:
        runner.run("growing")
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT run_key, advisor_ids_json, rho FROM runs ORDER BY run_key LIKE 'scratch%' DESC, run_key").fetchall()
    assert len(rows) == SMOKE.growing_total
    advisors = [len(__import__("json").loads(a)) for _, a, _ in rows]
    start = SMOKE.growing_start  # the first agents learn from scratch
    assert advisors == [0] * start + list(range(start, SMOKE.growing_total))
    assert rows[0][2] is None and rows[-1][2] == pytest.approx(0.8)


def test_shrinking_batches_change_no_result():
    """execute_batch moves the agents still learning to smaller batches: same numbers."""

    from multiadvisor.envs import paths
    from multiadvisor.experiments.executors import execute_batch
    from multiadvisor.experiments.runner import RunSpec, bdpi_config
    from multiadvisor.families import get_family
    from multiadvisor.learner.train import uniform_advice

    family = get_family("five_rooms")
    config = bdpi_config(SMOKE, "tabular")
    doors = [(12, 12), (3, 20), (20, 3), (7, 7)]
    specs = [RunSpec(f"r{k}", "advised", "c", "c", family.member(d), (), None, True, 3, 100 + k)
             for k, d in enumerate(doors)]
    oracle = lambda d: 0.9 * paths.optimal_policy(d) + 0.025  # noqa: E731
    advice = [np.asarray(uniform_advice(812, 4))] + [oracle(d) for d in doors[1:]]
    shrunk_states, shrunk_logs = execute_batch(family, config, specs, advice, 4, min_parallel=1)
    states, logs = execute_batch(family, config, specs, advice, 4, min_parallel=4)
    for a, b in zip(shrunk_logs, logs):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    for a, b in zip(shrunk_states, states):
        np.testing.assert_array_equal(np.asarray(a.actor), np.asarray(b.actor))
    # the three oracle-advised agents finished before the unadvised one: the batch did shrink
    assert logs[0]["env_steps"][-1] > max(log["env_steps"][-1] for log in logs[1:])


def test_progress_bar_ends_at_its_total_when_a_batch_fails(tmp_path, monkeypatch):
    """A batch that fails halfway is rerun one run at a time: the bar counts the rerun as
    more work (its total grows by what the failed attempt reported) and ends exactly full."""
    from multiadvisor.experiments import runner as runner_module
    from multiadvisor.experiments.executors import BatchOutcome, LocalExecutor

    class Bar:
        def __init__(self, total):
            self.total, self.n, self.closed = total, 0, False

        def update(self, n):
            self.n += n

        def refresh(self):
            pass

        def close(self):
            self.closed = True

    bars = []
    monkeypatch.setattr(runner_module, "_progress_bar", lambda enabled, total, desc: bars.append(Bar(total)) or bars[-1])

    class HalfwayFailing(LocalExecutor):
        def run(self, jobs, on_progress=None):
            for index, job in enumerate(jobs):
                if len(job.specs) > 1:
                    on_progress(job.episodes // 2)
                    yield index, BatchOutcome(None, None, "RuntimeError: lost halfway", 0.0)
                else:
                    yield from ((index, o) for _, o in super().run([job], on_progress))

    with StudyRunner(tmp_path / "bar.sqlite", "smoke", seed=4, progress=True, executor=HalfwayFailing()) as runner:
        runner.run_pool()
    (bar,) = bars
    planned = SMOKE.pool_size * SMOKE.pool_episodes
    assert bar.closed and bar.n == bar.total == planned + planned // 2
    with sqlite3.connect(tmp_path / "bar.sqlite") as conn:
        assert {s for (s,) in conn.execute("SELECT status FROM runs")} == {"done"}


def test_runs_advised_by_a_failed_advisor_are_recorded_failed_and_the_study_goes_on(tmp_path):
    """A pool run that fails: every run it would advise is recorded as failed, naming it (its
    advice would not be the study's), the other runs are computed; --retry-failed's discard
    then computes the advisor and those runs."""
    from multiadvisor.experiments.executors import BatchOutcome, LocalExecutor

    class FailingAdvisor(LocalExecutor):
        def run(self, jobs, on_progress=None):
            for index, job in enumerate(jobs):
                if any(s.run_key == "pool-001" for s in job.specs):
                    yield index, BatchOutcome(None, None, "Traceback ...\nRuntimeError: lost", 0.0)
                else:
                    yield from ((index, o) for _, o in super().run([job], on_progress))

    db = tmp_path / "r.sqlite"
    with StudyRunner(db, "smoke", seed=5, progress=False, executor=FailingAdvisor()) as runner:
        runner.run("fig3")
        specs = runner.plan_figure("fig3", runner.plan_pool())
        runs = {r["run_key"]: r for r in runner.store.runs(status=None)}
        with pytest.raises(ValueError, match=r"advisor run 'pool-001' of study 'pool' failed \(RuntimeError: lost\); "
                                             r".*--retry-failed"):
            runner._table("pool", "pool-001")  # its advice, asked for anyway: why there is none
    blocked = [s.run_key for s in specs if "pool-001" in s.advisors]
    assert blocked and len(blocked) < len(specs)  # the smoke fig3 has curves with and without it
    assert runs["pool-001"]["status"] == "failed"
    for spec in specs:
        run = runs[spec.run_key]
        if spec.run_key in blocked:
            assert run["status"] == "failed" and run["env_steps"] == 0
            assert run["error"].startswith("not computed: its advisor run 'pool-001' of study 'pool' failed "
                                           "(RuntimeError: lost)") and "--retry-failed on this run's study" in run["error"]
            assert runs["pool-001"]["id"] in run["advisor_ids_json"]
        else:
            assert run["status"] == "done"
    with StudyRunner(db, "smoke", seed=5, progress=False) as runner:
        assert runner.discard_failed("fig3") == len(blocked) + 1
        runner.run("fig3")
        assert {r["status"] for r in runner.store.runs(status=None)} == {"done"}


def test_a_run_whose_actor_diverged_is_recorded_failed_and_the_study_goes_on(tmp_path):
    """An actor that came back NaN is no agent to keep (Agent.from_training refuses it): that
    run is recorded as failed with the reason, and the other runs of its batch are recorded."""
    import dataclasses

    from multiadvisor.experiments.executors import LocalExecutor

    class Diverging(LocalExecutor):
        def run(self, jobs, on_progress=None):
            for index, outcome in super().run(jobs, on_progress):
                keys = [s.run_key for s in jobs[index].specs]
                if "pool-002" in keys:
                    k = keys.index("pool-002")
                    states = list(outcome.states)
                    states[k] = states[k]._replace(actor=np.full_like(np.asarray(states[k].actor), np.nan))
                    outcome = dataclasses.replace(outcome, states=states)
                yield index, outcome

    with StudyRunner(tmp_path / "d.sqlite", "smoke", seed=7, progress=False, executor=Diverging()) as runner:
        runner.run_pool()
        runs = {r["run_key"]: r for r in runner.store.runs(status=None)}
    assert runs["pool-002"]["status"] == "failed"
    assert runs["pool-002"]["error"].startswith("the trained agent cannot be kept: Agent.from_training: its actor must hold")
    assert {r["status"] for key, r in runs.items() if key != "pool-002"} == {"done"} and len(runs) == SMOKE.pool_size


def test_an_agents_folder_of_another_store_or_study_is_refused(tmp_path):
    """Agents folders carry an owner file: a second store whose folder name coincides
    (results.sqlite and results.db share results-agents/) is refused before it writes."""
    with StudyRunner(tmp_path / "results.sqlite", "smoke", seed=6, progress=False) as runner:
        runner.run_pool(size=1, episodes=1)
        folder = runner.agents_dir("pool")
    owner = (folder / ".owner.json").read_text()
    checkpoints = sorted(p.name for p in folder.glob("*.npz"))
    assert checkpoints == ["pool-000.npz"] and '"store": "results.sqlite"' in owner
    with StudyRunner(tmp_path / "results.db", "smoke", seed=6, progress=False) as runner:
        assert runner.agents_dir("pool") == folder
        with pytest.raises(ValueError, match="holds the agents of .*results.sqlite.*would be overwritten"):
            runner.run_pool(size=1, episodes=1)
    assert sorted(p.name for p in folder.glob("*.npz")) == checkpoints and (folder / ".owner.json").read_text() == owner
    # a folder written before owner files: claimed by the store whose checkpoints it holds only
    (folder / ".owner.json").unlink()
    with StudyRunner(tmp_path / "results.db", "smoke", seed=6, progress=False) as runner:
        with pytest.raises(ValueError, match="holds checkpoints of another store or study"):
            runner.run_pool(size=1, episodes=1)
    assert not (folder / ".owner.json").exists()
    with StudyRunner(tmp_path / "results.sqlite", "smoke", seed=6, progress=False) as runner:
        assert runner._claim(folder, "pool") == folder  # its own checkpoints: claimed again
    assert (folder / ".owner.json").read_text() == owner
    assert [p.name for p in folder.iterdir() if p.name.endswith(".tmp")] == []


def test_curves_made_alike_by_capped_counts_are_computed_once(tmp_path, monkeypatch):
    """The smoke pool of 6 caps 16 and 50 advisors at 6: the two curves' runs have the same
    target, advisors and seed, so each is computed once and recorded for both, its twin at no
    wall time, with the rows a study of the 50-advisor curve alone computes."""
    from multiadvisor.experiments import runner as runner_module
    from multiadvisor.experiments.executors import LocalExecutor
    from multiadvisor.experiments.study_file import Curve
    from multiadvisor.learner.agent import load_agent

    computed = []

    class Counting(LocalExecutor):
        def run(self, jobs, on_progress=None):
            computed.extend(spec.run_key for job in jobs for spec in job.specs)
            yield from super().run(jobs, on_progress)

    class Bar:
        def __init__(self, total):
            self.total, self.n = total, 0

        def update(self, n):
            self.n += n

        def refresh(self):
            pass

        def close(self):
            pass

    bars = []
    monkeypatch.setattr(runner_module, "_progress_bar", lambda enabled, total, desc: bars.append(Bar(total)) or bars[-1])
    curves = (Curve(0, None), Curve(4, 0.9), Curve(16, 0.9), Curve(50, 0.9))
    db = tmp_path / "twins.sqlite"
    with StudyRunner(db, "smoke", seed=3, executor=Counting(), studies={"twins": curves}) as runner:
        runner.run("twins")
    assert all(bar.n == bar.total for bar in bars) and bars[-1].total == 4 * 2 * SMOKE.episodes
    assert sorted(k for k in computed if not k.startswith("pool")) == [
        "16-advisors--rho=0.9-000", "16-advisors--rho=0.9-001", "4-advisors--rho=0.9-000", "4-advisors--rho=0.9-001",
        "no-advice-000", "no-advice-001"]
    with sqlite3.connect(db) as conn:
        runs = {key: (curve, wall, status, path) for key, curve, wall, status, path in conn.execute(
            "SELECT r.run_key, r.curve, r.wall_s, r.status, a.path FROM runs r JOIN studies s ON s.id = r.study_id "
            "LEFT JOIN agents a ON a.run_id = r.id WHERE s.name = 'twins'")}
    assert len(runs) == 8 and {r[2] for r in runs.values()} == {"done"}
    for r in range(2):
        first, twin = runs[f"16-advisors--rho=0.9-{r:03d}"], runs[f"50-advisors--rho=0.9-{r:03d}"]
        assert (first[0], twin[0]) == ("6 advisors, rho=0.9 (as 16 advisors, rho=0.9)",
                                       "6 advisors, rho=0.9 (as 50 advisors, rho=0.9)")
        assert first[1] > 0 and twin[1] == 0.0 and first[3] != twin[3]
        np.testing.assert_array_equal(load_agent(db.parent / first[3]).advice_table(),
                                      load_agent(db.parent / twin[3]).advice_table())
    alone = tmp_path / "alone.sqlite"
    with StudyRunner(alone, "smoke", seed=3, progress=False, studies={"twins": (Curve(50, 0.9),)}) as runner:
        runner.run("twins")
    rows = {(s, k, i): row for s, k, i, *row in _episode_rows(db)}
    alone_rows = [((s, k, i), row) for s, k, i, *row in _episode_rows(alone) if s == "twins"]
    assert len(alone_rows) == 2 * SMOKE.episodes
    assert all(rows[key] == row for key, row in alone_rows)


def test_a_study_of_two_seeds_in_one_store_keeps_each_seeds_advice_maps(tmp_path):
    """The maps were named by the study's name alone: the second seed's replaced the first's,
    and the report showed one pair for two studies."""
    from multiadvisor.cli import main

    args = ["study", "fig5", "--profile", "smoke", "--db", str(tmp_path / "two.sqlite"), "--out", str(tmp_path / "out"),
            "--no-progress", "--no-zero-shot"]
    assert main(args + ["--seed", "0"]) == 0
    assert (tmp_path / "out" / "fig5_advice_map_many.png").exists()  # one fig5 in the store: its name alone
    assert main(args + ["--seed", "1"]) == 0
    assert main(args + ["--seed", "0"]) == 0  # done: its report and maps drawn again under the long name
    text = (tmp_path / "out" / "report.md").read_text()
    for seed in (0, 1):
        for tag in ("few", "many"):
            name = f"fig5-smoke-five_rooms-seed{seed}_advice_map_{tag}.png"
            assert (tmp_path / "out" / name).stat().st_size > 0 and f"]({name})" in text
    assert "](fig5_advice_map_many.png)" not in text


def test_a_pool_checkpoint_of_another_task_or_backend_is_refused_before_it_advises(fig3_study, tmp_path):
    """An advisor's checkpoint is checked against its run before its advice is used: another
    member's agent in pool-000.npz's place is refused, naming the file, and the study stores
    nothing; an agent of another backend than its run's is refused the same way."""
    import shutil

    from multiadvisor.experiments.checkpoints import load_run_agent
    from multiadvisor.experiments.store import ResultsStore
    from multiadvisor.families import get_family

    db, _ = fig3_study
    shutil.copy(db, tmp_path / db.name)
    shutil.copytree(db.parent / "results-agents", tmp_path / "results-agents")
    pool = tmp_path / "results-agents" / "pool-smoke-tabular-seed0"
    assert (pool / "pool-000.npz").exists() and (pool / "pool-001.npz").exists()
    shutil.copy(pool / "pool-001.npz", pool / "pool-000.npz")  # another target's agent in its place
    before = _run_keys(tmp_path / db.name)
    with StudyRunner(tmp_path / db.name, "smoke", seed=0, progress=False) as runner:
        with pytest.raises(ValueError, match=r"pool-000\.npz: the checkpoint of run \d+ \(pool-000\).*not an agent of "
                                             r"the five_rooms family, member \d+"):
            runner.run("fig5")
    assert _run_keys(tmp_path / db.name) == before
    with ResultsStore(tmp_path / db.name) as store:
        (run,) = [r for r in store.runs(kind="pool") if r["run_key"] == "pool-001"]
        family = get_family("five_rooms")
        assert load_run_agent(store, run, pool / "pool-001.npz", family).config.backend == "tabular"
        with pytest.raises(ValueError, match="it is a tabular agent, where the run is neural"):
            load_run_agent(store, {**run, "backend": "neural"}, pool / "pool-001.npz", family)


def test_an_agents_folder_that_cannot_be_written_is_named_before_anything_is_computed(tmp_path, monkeypatch):
    """A read-only or full agents folder: the message says which folder it is and why, not a
    bare errno and a temporary file's name."""
    import errno
    import pathlib

    real = pathlib.Path.write_text

    def read_only(self, *args, **kwargs):
        if self.name.startswith(".") and self.name.endswith(".tmp"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", read_only)
    with StudyRunner(tmp_path / "results.sqlite", "smoke", seed=6, progress=False) as runner:
        with pytest.raises(ValueError, match=r"results-agents.*: the agents folder beside results\.sqlite, where the "
                                             r"study's checkpoints go, cannot be written \(Read-only file system\)"):
            runner.run_pool(size=1, episodes=1)
    with sqlite3.connect(tmp_path / "results.sqlite") as conn:
        assert conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 0
