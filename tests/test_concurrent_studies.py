"""Several `multiadvisor study` processes on one store at once: every run recorded once, the
rows of the same studies run one after the other (real processes, smoke profile)."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import time

from multiadvisor.experiments.runner import StudyRunner
from multiadvisor.experiments.study_lock import StoreLock


def _rows(db):
    with sqlite3.connect(db) as conn:
        runs = conn.execute("SELECT s.name, r.run_key, r.status, r.member_i, r.member_j, r.seed FROM runs r "
                            "JOIN studies s ON s.id = r.study_id ORDER BY 1, 2").fetchall()
        episodes = conn.execute(
            "SELECT s.name, r.run_key, e.idx, e.return, e.length, e.env_steps, e.bumps, e.fallbacks, "
            "e.correction_fallbacks FROM episodes e JOIN runs r ON r.id = e.run_id "
            "JOIN studies s ON s.id = r.study_id ORDER BY 1, 2, 3").fetchall()
    return runs, episodes


def test_studies_sharing_the_pool_started_together_match_a_sequential_run(tmp_path):
    sequential = tmp_path / "sequential.sqlite"
    with StudyRunner(sequential, "smoke", seed=2, progress=False) as runner:
        runner.run("fig3")
        runner.run("fig5")

    db = tmp_path / "shared.sqlite"
    # fig3 and fig5 share the pool; fig3 twice is the same study twice. The test holds the
    # pool's lock (the pool is every figure study's first study: id 1) until all three wait
    # for it, so that they all start the pool at the same moment.
    names = ["fig3", "fig5", "fig3"]
    logs = [tmp_path / f"stderr-{k}.txt" for k in range(len(names))]
    with StoreLock(db, "study-1", "the test's hold on the pool"):
        processes = [
            subprocess.Popen([sys.executable, "-m", "multiadvisor.cli", "study", name, "--profile", "smoke",
                              "--seed", "2", "--db", str(db), "--out", str(tmp_path / "out"), "--no-progress",
                              *(["--no-report"] if k else [])],
                             env=dict(os.environ), stdout=subprocess.DEVNULL, stderr=log.open("w"))
            for k, (name, log) in enumerate(zip(names, logs))
        ]
        deadline = time.time() + 300
        while not all("waiting for it to finish" in log.read_text() for log in logs):
            assert time.time() < deadline and all(p.poll() is None for p in processes), [l.read_text() for l in logs]
            time.sleep(0.1)
    for process, log in zip(processes, logs):
        assert process.wait(timeout=600) == 0, log.read_text()
        assert "Traceback" not in log.read_text()
    runs, episodes = _rows(db)
    assert len(runs) == len(set((name, key) for name, key, *_ in runs))  # each run once
    assert (runs, episodes) == _rows(sequential)
    assert (tmp_path / "out" / "report.md").stat().st_size > 0
