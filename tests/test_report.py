"""The claims report on synthetic stores: verdicts, numbers recomputed from the rows, gaps."""

from __future__ import annotations

import json
import os
import sqlite3

import numpy as np
import pytest

from multiadvisor.commands.report import Args, run
from multiadvisor.experiments.claims import CLAIMS, curve_label
from multiadvisor.experiments.report import write_report
from multiadvisor.experiments.store import ResultsStore
from multiadvisor.families import get_family

WITH = curve_label(100, 1.0)
WITHOUT = curve_label(100, 1.0, correction=False)
N_EPISODES = 40


def add_curve(store, study_id, label, returns, rho=1.0, correction=True, n_advisors=100, kind="advised",
              seed_offset=0, length=120, backend="tabular", bumps=None):
    """One run per row of ``returns`` (runs, episodes), with made-up but consistent logs. Run k
    is keyed ``...-00k`` and has doors (k % 26, 3k % 26) and seed k + seed_offset, as the
    planner pairs the runs of one figure; it bumps 7 + k times an episode, or row k of
    ``bumps``, in episodes of ``length`` steps (or row k of it)."""
    slug = "".join(ch if ch.isalnum() else "-" for ch in label)
    lengths = length
    for k, row in enumerate(np.asarray(returns, dtype=float)):
        n = row.size
        length = np.full(n, lengths) if np.ndim(lengths) == 0 else np.asarray(lengths[k])
        run = {
            "run_key": f"{slug}-{k:03d}", "kind": kind, "curve": label, "backend": backend,
            "config_json": {"lr": 0.2}, "seed": k + seed_offset, "member_i": k % 26, "member_j": (3 * k) % 26,
            "advisor_ids_json": list(range(n_advisors)), "rho": rho if n_advisors else None,
            "correction": correction, "episodes": n, "code_version": "v-test", "wall_s": 2.0 + k,
        }
        store.record_run(study_id, run, {
            "return": row, "length": length, "env_steps": np.cumsum(length),
            "bumps": np.full(n, 7 + k) if bumps is None else np.asarray(bumps[k]), "fallbacks": (np.arange(n) % 4 == 0).astype(int),
            "correction_fallbacks": np.full(n, k % 2),
        })


def fig9_store(path, mean_with, mean_without, same_noise=False, runs=8, seed_offset=0, backend="tabular"):
    rng = np.random.default_rng(0)
    noise_a = rng.normal(0, 10, size=(runs, N_EPISODES))
    noise_b = noise_a.copy() if same_noise else rng.normal(0, 10, size=(runs, N_EPISODES))
    with ResultsStore(path) as store:
        sid = store.ensure_study("fig9", "smoke", "five_rooms", 0, {"episodes": N_EPISODES, "backend": backend})
        add_curve(store, sid, WITH, mean_with + noise_a, backend=backend)
        add_curve(store, sid, WITHOUT, mean_without + noise_b, correction=False, seed_offset=seed_offset,
                  backend=backend)
    return path


def claim(report: dict, number: int) -> dict:
    return next(c for c in report["claims"] if c["number"] == number)


@pytest.mark.parametrize(
    "mean_with, mean_without, same_noise, verdict",
    [(-100.0, -300.0, False, "holds"), (-300.0, -100.0, False, "contradicted"), (-200.0, -200.0, True, "not shown")],
)
def test_verdicts(tmp_path, mean_with, mean_without, same_noise, verdict):
    db = fig9_store(tmp_path / "r.db", mean_with, mean_without, same_noise)
    md = write_report(db, tmp_path / "out", n_boot=500).read_text()
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert claim(report, 5)["verdict"] == verdict
    assert f"**{verdict}**" in md
    # the other studies are absent: a note, not a crash
    for number in (1, 2, 3, 4):
        assert claim(report, number)["verdict"] == "not run"
    assert "**Not run**: study 'fig3' is not in this results store" in md


def test_a_store_without_the_papers_studies_says_so_in_one_line(tmp_path):
    """Five empty claim sections would say nothing: one line, ended by what follows it."""
    with ResultsStore(tmp_path / "other.db") as store:
        sid = store.ensure_study("mine", "smoke", "five_rooms", 0, {"episodes": N_EPISODES})
        add_curve(store, sid, WITH, np.full((2, N_EPISODES), -100.0))
    with ResultsStore(tmp_path / "empty.db"):
        pass
    for name, ending in (("other", "is in this results store."), ("empty", "is in this results store.")):
        md = write_report(tmp_path / f"{name}.db", tmp_path / name, n_boot=200).read_text()
        assert f"Not run: none of their studies (fig3, fig5, fig7, fig9) {ending}" in md, name
        assert "## Claim" not in md and "**Not run**" not in md, name
    assert "The store holds no studies." in (tmp_path / "empty" / "report.md").read_text()


def test_report_numbers_match_an_independent_computation(tmp_path):
    db = fig9_store(tmp_path / "r.db", -100.0, -300.0)
    write_report(db, tmp_path / "out", n_boot=800, seed=7)
    report = json.loads((tmp_path / "out" / "report.json").read_text())

    conn = sqlite3.connect(db)
    def per_run_auc(label):
        ids = [r[0] for r in conn.execute("SELECT id FROM runs WHERE curve = ? ORDER BY id", (label,))]
        return np.array([
            np.mean([r[0] for r in conn.execute('SELECT "return" FROM episodes WHERE run_id = ? ORDER BY idx', (i,))])
            for i in ids
        ])
    a, b = per_run_auc(WITH), per_run_auc(WITHOUT)
    (comp,) = claim(report, 5)["results"][0]["comparisons"]
    assert comp["metric"] == "auc" and comp["A"]["runs"] == a.size == 8
    assert comp["A"]["value"] == pytest.approx(a.mean(), rel=1e-12)
    assert comp["B"]["value"] == pytest.approx(b.mean(), rel=1e-12)
    assert comp["diff"]["value"] == pytest.approx(a.mean() - b.mean(), rel=1e-12)
    for entry in (comp["A"], comp["B"], comp["diff"]):
        assert entry["low"] <= entry["value"] <= entry["high"]
    resampled_a = a[np.random.default_rng(7).integers(0, a.size, size=(800, a.size))].mean(axis=1)
    assert (comp["A"]["low"], comp["A"]["high"]) == pytest.approx(np.percentile(resampled_a, [2.5, 97.5]))
    # run k of both curves shares its doors and seed: the planner's pairs, resampled together
    assert comp["paired"] and comp["pairs"] == 8 and comp["unpaired_because"] == ""
    index = np.random.default_rng(7).integers(0, 8, size=(800, 8))
    low, high = np.percentile(a[index].mean(axis=1) - b[index].mean(axis=1), [2.5, 97.5])
    assert (comp["diff"]["low"], comp["diff"]["high"]) == pytest.approx((low, high), rel=1e-12)
    # rliable's statistics beside the means: IQM (mean of the middle 50%) and P(A > B)
    def hand_iqm(v):
        v = np.sort(v)
        return v[len(v) // 4: len(v) - len(v) // 4].mean()  # 8 runs: the middle 4
    assert comp["iqm_A"]["value"] == pytest.approx(hand_iqm(a)) and comp["iqm_B"]["value"] == pytest.approx(hand_iqm(b))
    iqm_boot = [hand_iqm(a[i]) - hand_iqm(b[i]) for i in index]
    assert (comp["iqm_diff"]["low"], comp["iqm_diff"]["high"]) == pytest.approx(np.percentile(iqm_boot, [2.5, 97.5]))
    hand_poi = np.mean([[1.0 if x > y else 0.5 if x == y else 0.0 for y in b] for x in a])
    assert comp["probability_of_improvement"]["value"] == pytest.approx(hand_poi) == 1.0  # means 200 apart

    wall, steps = conn.execute("SELECT SUM(wall_s), SUM(env_steps) FROM runs").fetchone()
    assert report["total_wall_s"] == pytest.approx(wall) and report["total_env_steps"] == steps
    assert report["code_versions"] == ["v-test"]
    (study,) = report["studies"]
    bumps = conn.execute(
        "SELECT AVG(e.bumps), AVG(e.fallbacks) FROM episodes e JOIN runs r ON r.id = e.run_id WHERE r.curve = ?",
        (WITH,)).fetchone()
    assert study["curves"][WITH]["bumps_per_episode"]["value"] == pytest.approx(bumps[0])
    assert study["curves"][WITH]["fallbacks_per_episode"] == pytest.approx(bumps[1])
    assert study["curves"][WITH]["runs"] == 8
    total = conn.execute("SELECT SUM(correction_fallbacks) FROM episodes").fetchone()[0]
    assert sum(c["correction_fallbacks_total"] for c in study["curves"].values()) == total
    # Five Rooms pays +100 only on the goal step: with 120 steps a return above -69.5 reached it
    reached = conn.execute(
        'SELECT AVG(e."return" > -e.length + 50.5) FROM episodes e JOIN runs r ON r.id = e.run_id WHERE r.curve = ?',
        (WITH,)).fetchone()[0]
    assert study["curves"][WITH]["goal_reached"] == pytest.approx(reached) and 0 < reached < 1
    assert study["backend"] == "tabular" and study["curves"][WITH]["iqm_auc"]["value"] == pytest.approx(
        comp["iqm_A"]["value"])
    # the figures' curves: per-episode means over the runs, smoothed over 2% of the episodes (1)
    plot = study["plots"]["fig9_return.png"]
    returns = np.array([[r[0] for r in conn.execute('SELECT "return" FROM episodes WHERE run_id = ? ORDER BY idx', (i,))]
                        for (i,) in conn.execute("SELECT id FROM runs WHERE curve = ? ORDER BY id", (WITH,))])
    assert plot["window"] == 1 and plot["curves"][WITH]["mean"] == pytest.approx(returns.mean(axis=0).tolist())
    # performance profile: the share of runs whose mean normalised score exceeds each tau
    profile = study["plots"]["fig9_profile.png"]
    family = get_family("five_rooms")
    doors = conn.execute("SELECT member_i, member_j FROM runs WHERE curve = ? ORDER BY id", (WITH,)).fetchall()
    optimal = np.array([family.optimal_return(family.member(d)) for d in doors])
    scores = ((returns + 500.0) / (optimal + 500.0)[:, None]).mean(axis=1)
    taus = np.array(profile["taus"])
    assert profile["curves"][WITH]["scores"] == pytest.approx(scores.tolist())
    assert profile["curves"][WITH]["profile"] == pytest.approx([(scores > t).mean() for t in taus])
    conn.close()


def test_unpaired_runs_fall_back_to_the_independent_bootstrap_and_say_so(tmp_path):
    db = fig9_store(tmp_path / "r.db", -100.0, -300.0, seed_offset=50)  # run k's seeds differ
    md = write_report(db, tmp_path / "out", n_boot=400, seed=3).read_text()
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    (comp,) = claim(report, 5)["results"][0]["comparisons"]
    assert not comp["paired"] and comp["unpaired_because"] == "run 0 of the two curves differs in target or seed"
    conn = sqlite3.connect(db)
    def per_run_auc(label):
        return np.array([conn.execute('SELECT AVG("return") FROM episodes WHERE run_id = ?', (i,)).fetchone()[0]
                         for (i,) in conn.execute("SELECT id FROM runs WHERE curve = ? ORDER BY id", (label,))])
    a, b = per_run_auc(WITH), per_run_auc(WITHOUT)
    conn.close()
    rng = np.random.default_rng(3)  # the runs of a, then those of b, drawn independently
    index_a, index_b = rng.integers(0, a.size, size=(400, a.size)), rng.integers(0, b.size, size=(400, b.size))
    low, high = np.percentile(a[index_a].mean(axis=1) - b[index_b].mean(axis=1), [2.5, 97.5])
    assert (comp["diff"]["low"], comp["diff"]["high"]) == pytest.approx((low, high), rel=1e-12)
    assert "(unpaired: run 0 of the two curves differs in target or seed)" in md


def test_paired_intervals_are_narrower_when_the_targets_dominate(tmp_path):
    """Run k of both curves meets the same target, whose difficulty dominates the return: the
    paired interval of the difference is far narrower than the unpaired one."""
    target = np.linspace(-400.0, 0.0, 10)[:, None] * np.ones((1, N_EPISODES))
    paired_db, unpaired_db = tmp_path / "p.db", tmp_path / "u.db"
    for path, offset in ((paired_db, 0), (unpaired_db, 100)):
        with ResultsStore(path) as store:
            sid = store.ensure_study("fig9", "smoke", "five_rooms", 0, {"episodes": N_EPISODES})
            noise = np.random.default_rng(5).normal(0, 1, size=(10, N_EPISODES))
            add_curve(store, sid, WITH, target + 10.0 + noise)
            add_curve(store, sid, WITHOUT, target + noise[::-1], correction=False, seed_offset=offset)
    widths = {}
    for path in (paired_db, unpaired_db):
        write_report(path, tmp_path / path.stem, n_boot=1000)
        (comp,) = claim(json.loads((tmp_path / path.stem / "report.json").read_text()), 5)["results"][0]["comparisons"]
        widths[path.stem] = (comp["diff"]["high"] - comp["diff"]["low"], comp["outcome"], comp["paired"])
    assert widths["p"][2] and not widths["u"][2]
    assert widths["p"][0] < widths["u"][0] / 10
    assert widths["p"][1] == "holds" and widths["u"][1] == "not shown"


@pytest.mark.parametrize("backend, explained", [("tabular", True), ("neural", False)])
def test_the_stuck_runs_note_keys_on_the_backend(tmp_path, backend, explained):
    db = tmp_path / "r.db"
    with ResultsStore(db) as store:
        sid = store.ensure_study("fig9", "smoke", "five_rooms", 0, {"episodes": N_EPISODES, "backend": backend})
        add_curve(store, sid, WITH, np.full((3, N_EPISODES), -500.0), length=500, backend=backend)  # never the goal
        add_curve(store, sid, WITHOUT, np.full((3, N_EPISODES), -20.0), correction=False, length=20, backend=backend)
    md = write_report(db, tmp_path / "out", n_boot=100).read_text()
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    (study,) = report["studies"]
    assert study["backend"] == backend
    assert study["curves"][WITH]["goal_reached"] == 0.0 and study["curves"][WITHOUT]["goal_reached"] == 0.0
    assert "Curves whose agents never reached the goal" in md
    assert ("A known mechanism does this with tabular advisors" in md) == explained


def test_a_study_without_a_recorded_backend_takes_its_runs(tmp_path):
    db = fig9_store(tmp_path / "r.db", -100.0, -300.0, backend="neural")
    with ResultsStore(db) as store:  # an older store: the definition holds no backend
        store._conn.execute("UPDATE studies SET definition_json = ?", (json.dumps({"episodes": N_EPISODES}),))
    write_report(db, tmp_path / "out", n_boot=100)
    (study,) = json.loads((tmp_path / "out" / "report.json").read_text())["studies"]
    assert study["backend"] == "neural"


def test_a_frozen_lake_study_reports_the_goal_share_of_its_store(tmp_path):
    """FrozenLake pays 1 at the goal and 0 elsewhere; the report's goal-reached share is the
    store's share of episodes with return 1, not Five Rooms' reading of the rewards."""
    from multiadvisor.experiments.runner import StudyRunner

    db = tmp_path / "fl.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False, family="frozen_lake") as runner:
        runner.run("fig5")
    md = write_report(db, tmp_path / "out", n_boot=100).read_text()
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    conn = sqlite3.connect(db)
    shares = dict(conn.execute(
        'SELECT r.curve, AVG(e."return" = 1.0) FROM episodes e JOIN runs r ON r.id = e.run_id GROUP BY r.curve'))
    assert {v for (v,) in conn.execute('SELECT DISTINCT "return" FROM episodes')} <= {0.0, 1.0}
    conn.close()
    reported = {label: c["goal_reached"] for s in report["studies"] for label, c in s["curves"].items()}
    assert reported == pytest.approx(shares)
    assert min(shares.values()) < 1.0
    for study in report["studies"]:
        assert study["family"] == "frozen_lake" and study["backend"] == "tabular"
        assert study["worst_return"] == 0.0
    stuck = [label for label, share in shares.items() if share == 0.0]
    if stuck:  # the smoke scale leaves some curves that never reached the goal
        assert "Curves whose agents never reached the goal" in md


def test_fig3_claims_use_their_own_windows_and_draw_figures(tmp_path):
    rng = np.random.default_rng(1)
    episodes = np.arange(N_EPISODES)
    early, late = episodes < 4, episodes >= N_EPISODES - 4  # 10% windows of 40 episodes
    def curve(start, end):  # start on the jumpstart window, end on the long-run window
        return np.where(early, start, np.where(late, end, -250.0)) + rng.normal(0, 5, (10, N_EPISODES))
    db = tmp_path / "r.db"
    with ResultsStore(db) as store:
        sid = store.ensure_study("fig3", "smoke", "five_rooms", 0, {"episodes": N_EPISODES})
        add_curve(store, sid, curve_label(0, None), curve(-480, -20), n_advisors=0, kind="pool")
        add_curve(store, sid, curve_label(50, 1.0), curve(-100, -60))
        add_curve(store, sid, curve_label(50, 0.8), curve(-200, -30), rho=0.8)
        # rho = 0.7 curve missing: its comparisons are 'not run', claim 2 cannot be checked
    out = tmp_path / "out"
    md = write_report(db, out, n_boot=400, optimal_return=lambda doors: 46.0 - doors[0]).read_text()
    report = json.loads((out / "report.json").read_text())
    c1 = claim(report, 1)["results"][0]
    assert c1["verdict"] == "holds"
    outcomes = {(c["a"], c["b"]): c["outcome"] for c in c1["comparisons"]}
    assert outcomes[(curve_label(50, 0.8), "no advice")] == "holds"
    assert outcomes[(curve_label(50, 1.0), curve_label(50, 0.8))] == "holds"
    assert outcomes[(curve_label(50, 0.7), "no advice")] == "not run"
    c2 = claim(report, 2)["results"][0]
    assert c2["verdict"] == "not run" and curve_label(50, 0.7) in c2["note"]
    assert claim(report, 2)["metric"] == "long_run, jumpstart"
    first = c1["comparisons"][0]
    assert first["A"]["value"] == pytest.approx(-100, abs=5)  # jumpstart window only
    for name in ("fig3_return.png", "fig3_normalised.png", "fig3_bumps.png", "fig3_profile.png"):
        assert (out / name).stat().st_size > 1000
        assert f"]({name})" in md


def test_advised_curves_are_safer_where_they_bump_less_than_no_advice(tmp_path):
    """The paper's "safer": each curve's bumps against the curve without advice, paired by run,
    per episode over all episodes and over the first 10% (4 of 40), and per step, by hand."""
    rng = np.random.default_rng(4)
    runs, early = 8, np.arange(N_EPISODES) < 4
    none = rng.integers(10, 30, size=(runs, N_EPISODES))
    fewer = np.maximum(none - 5 + rng.integers(-1, 2, size=none.shape), 0)  # saves about 5 a episode
    more = none + 40 + rng.integers(0, 3, size=none.shape)
    late_only = np.where(early, none, none - 6)  # the same bumps in the first 4 episodes
    returns = np.full((runs, N_EPISODES), -200.0)  # the same returns: only the bumps differ
    # fewer bumps an episode in episodes of half the steps: more bumps a step; each run's
    # episodes of their own lengths, so the mean of the runs' rates is not the pooled rate
    steps = rng.integers(80, 121, size=(runs, N_EPISODES))
    lengths = {"none": steps, "fewer": steps // 2, "more": steps + 10, "late_only": steps + 20}
    db = tmp_path / "r.db"
    with ResultsStore(db) as store:
        sid = store.ensure_study("fig3", "smoke", "five_rooms", 0, {"episodes": N_EPISODES})
        add_curve(store, sid, curve_label(0, None), returns, n_advisors=0, kind="pool", bumps=none,
                  length=lengths["none"])
        add_curve(store, sid, curve_label(50, 0.8), returns, rho=0.8, bumps=fewer, length=lengths["fewer"])
        add_curve(store, sid, curve_label(50, 1.0), returns, bumps=more, length=lengths["more"])
        add_curve(store, sid, curve_label(50, 0.7), returns, rho=0.7, bumps=late_only, length=lengths["late_only"])
        sid9 = store.ensure_study("fig9", "smoke", "five_rooms", 0, {"episodes": N_EPISODES})
        add_curve(store, sid9, WITH, returns)
    md = write_report(db, tmp_path / "out", n_boot=600, seed=2).read_text()
    fig3, fig9 = json.loads((tmp_path / "out" / "report.json").read_text())["studies"]
    assert "safety" not in fig9  # no curve without advice to set the others against
    safety = fig3["safety"]
    assert list(safety) == [curve_label(50, 0.8), curve_label(50, 1.0), curve_label(50, 0.7)]
    index = np.random.default_rng(2).integers(0, runs, size=(600, runs))  # the pairs, resampled together
    for label, bumps, length in ((curve_label(50, 0.8), fewer, lengths["fewer"]),
                                 (curve_label(50, 1.0), more, lengths["more"])):
        for key, diff in (("auc", none.mean(axis=1) - bumps.mean(axis=1)),
                          ("jumpstart", none[:, :4].mean(axis=1) - bumps[:, :4].mean(axis=1)),
                          ("per_step", none.sum(axis=1) / lengths["none"].sum(axis=1)
                           - bumps.sum(axis=1) / length.sum(axis=1))):
            comp = safety[label][key]
            assert comp["quantity"] == ("bumps per step" if key == "per_step" else "bumps")
            assert comp["paired"] and comp["pairs"] == runs
            assert comp["diff"]["value"] == pytest.approx(diff.mean(), rel=1e-12)
            assert (comp["diff"]["low"], comp["diff"]["high"]) == pytest.approx(
                tuple(np.percentile(diff[index].mean(axis=1), [2.5, 97.5])), rel=1e-12)
            resampled = diff[index].mean(axis=1)  # the p-value: the smaller tail at 0, counted (k + 1) / (n + 1)
            tail = min((resampled <= 0).sum(), (resampled >= 0).sum())
            assert comp["diff"]["p"] == pytest.approx(min(1.0, 2 * (tail + 1) / 601), rel=1e-12)
    assert {m: c["outcome"] for m, c in safety[curve_label(50, 0.8)].items()} == {
        "auc": "holds", "jumpstart": "holds", "per_step": "contradicted"}
    assert {m: c["outcome"] for m, c in safety[curve_label(50, 1.0)].items()} == {
        "auc": "contradicted", "jumpstart": "contradicted", "per_step": "contradicted"}
    late = safety[curve_label(50, 0.7)]
    assert late["auc"]["outcome"] == "holds" and late["auc"]["diff"]["value"] == pytest.approx(6 * 36 / 40)
    assert late["jumpstart"]["outcome"] == "not shown" and late["jumpstart"]["diff"]["value"] == 0.0
    # the report's table: one row a curve, the outcome in its own words
    row = next(line for line in md.splitlines() if line.startswith(f"| {curve_label(50, 1.0)} | -"))
    assert row.count("less safe") == 3 and "(paired, 8 pairs)" in row
    assert f"| {safety[curve_label(50, 1.0)]['per_step']['diff']['value']:.4f} [" in row  # a rate of 4 decimals
    row = next(line for line in md.splitlines() if line.startswith(f"| {curve_label(50, 0.7)} | 5.4 ["))
    assert "| safer † | 0.0 [0.0, 0.0] (paired, 8 pairs) | not shown | " in row
    assert late["per_step"]["outcome"] == "holds" and row.endswith("| safer † |")
    # the table's 9 comparisons as a set: the 8 shown all lie under BH's line at rank 8, 8 x 0.05 / 9, so all are kept
    shown = sorted(c["diff"]["p"] for m in safety.values() for c in m.values() if c["outcome"] != "not shown")
    assert len(shown) == 8 and shown[:7] == [pytest.approx(2 / 601)] * 7 and shown[-1] <= 8 * 0.05 / 9
    assert ("about 0.5 of these 9 comparisons would come out safer or less safe by chance (95 % intervals). "
            "Holding the false discovery rate over the 9 at a nominal 5 % (the Benjamini-Hochberg procedure on "
            "their bootstrap p-values) keeps 4 of those shown safer and 4 of those shown less safe (marked †); "
            "under any dependence between them (the Benjamini-Yekutieli procedure) 4 and 4.") in md


def test_a_study_files_comparison_on_bumps_reads_the_bumps(tmp_path):
    """A [[compare]] table with ``quantity`` "bumps" or "bumps per step" (stored in the study's
    definition, as ``study`` stores a file's tables): A > B where A bumps more, by hand."""
    returns = np.full((6, N_EPISODES), -200.0)
    rng = np.random.default_rng(8)
    bumps_a, bumps_b = rng.integers(20, 40, size=(6, N_EPISODES)), rng.integers(0, 10, size=(6, N_EPISODES))
    steps = rng.integers(90, 130, size=(6, N_EPISODES))
    a, b = curve_label(4, 1.0, correction=True), curve_label(4, 1.0, correction=False)
    tables = [{"a": a, "b": b, "metric": metric, "primary": True, "quantity": quantity}
              for metric, quantity in (("jumpstart", "bumps"), ("auc", "bumps per step"), ("auc", "return"))]
    db = tmp_path / "r.db"
    with ResultsStore(db) as store:
        sid = store.ensure_study("mine", "smoke", "five_rooms", 0, {"episodes": N_EPISODES, "comparisons": tables})
        add_curve(store, sid, a, returns, bumps=bumps_a, length=steps)
        add_curve(store, sid, b, returns, correction=False, bumps=bumps_b, length=steps)
    md = write_report(db, tmp_path / "out", n_boot=400).read_text()
    (study,) = json.loads((tmp_path / "out" / "report.json").read_text())["studies"]
    early, rate, on_returns = study["comparisons"]
    assert early["quantity"] == "bumps" and early["outcome"] == "holds"
    assert early["diff"]["value"] == pytest.approx((bumps_a[:, :4].mean(axis=1) - bumps_b[:, :4].mean(axis=1)).mean())
    per_step = bumps_a.sum(axis=1) / steps.sum(axis=1) - bumps_b.sum(axis=1) / steps.sum(axis=1)
    assert rate["quantity"] == "bumps per step" and rate["diff"]["value"] == pytest.approx(per_step.mean())
    assert "quantity" not in on_returns and on_returns["diff"]["value"] == 0.0  # the returns are equal
    assert f"| {a} > {b} | jumpstart of bumps | {early['A']['value']:.1f} [" in md  # bumps: one decimal
    assert f"| {a} > {b} | auc of bumps per step | {rate['A']['value']:.4f} [" in md


def test_claims_are_data_with_labels_from_one_function():
    assert [c.number for c in CLAIMS] == [1, 2, 3, 4, 5]
    assert {c.study for c in CLAIMS} == {"fig3", "fig5", "fig7", "fig9"}
    assert curve_label(0, None) == "no advice"
    assert curve_label(1, 0.8) == "1 advisor, rho=0.8"
    assert curve_label(50, 1) == "50 advisors, rho=1.0"
    assert curve_label("best", 1.0) == "best advisor, rho=1.0"
    assert curve_label(100, 1.0, correction=False) == "100 advisors, rho=1.0, no correction"
    for bad, message in (((0, 1.0), "no advice has no rho"), ((4, None), "advice needs a rho"),
                         ((4, 1.5), r"rho must lie in \[0, 1\]"), ((-1, 1.0), "n_advisors must be 0"),
                         (("some", 1.0), "n_advisors must be 0")):
        with pytest.raises(ValueError, match=message):
            curve_label(*bad)
    with pytest.raises(TypeError, match="rho must be a number"):  # True is not rho = 1.0
        curve_label(4, True)


def test_command_refuses_missing_and_foreign_databases(tmp_path):
    with pytest.raises(ValueError, match="no such results database"):
        run(Args(db=tmp_path / "missing.db", out=tmp_path / "out"))
    foreign = tmp_path / "foreign.db"
    conn = sqlite3.connect(foreign)
    conn.execute("CREATE TABLE t (x)")
    conn.commit()
    conn.close()
    with pytest.raises(ValueError, match="not a multiadvisor results store"):
        run(Args(db=foreign, out=tmp_path / "out"))
    assert not (tmp_path / "out").exists()


def test_a_bound_within_its_resampling_error_of_0_decides_nothing():
    """A lower bound just above 0 under one resampling seed is 'not shown': another seed could
    put it below; clear of 0 by its resampling error, the comparison holds."""
    from multiadvisor.experiments.claims import HOLDS, NOT_SHOWN, comparison_outcome, within_resampling_error
    from multiadvisor.experiments.comparisons import compare

    boot = {"n_boot": 2000, "ci": 0.95, "seed": 0}
    d = np.random.default_rng(5).normal(0.0, 1.0, size=10)
    zeros, rows = np.zeros(10), list(range(10))
    low = compare(d, zeros, rows, rows, boot)["diff"]["low"]
    marginal = compare(d - low + 1e-3, zeros, rows, rows, boot)["diff"]  # the same resamples, shifted
    assert marginal["low"] == pytest.approx(1e-3) and marginal["low_limit"] < 0.0
    assert comparison_outcome(marginal) == NOT_SHOWN and within_resampling_error(marginal)
    other_seeds = [compare(d - low + 1e-3, zeros, rows, rows, {**boot, "seed": s})["diff"]["low"] for s in range(1, 9)]
    assert min(other_seeds) < 0.0 < max(other_seeds)  # the sign of that bound is the seed's
    clear = compare(d - low + 1e-3 - marginal["low_limit"] + 1e-3, zeros, rows, rows, boot)["diff"]
    assert clear["low_limit"] > 0.0 and comparison_outcome(clear) == HOLDS and not within_resampling_error(clear)


def test_a_growing_pool_is_drawn_one_chain_at_a_time(tmp_path):
    """Each rho's chain (and the agents from scratch) is its own series by k: averaging the
    chains' agents of one k would mix two conditions."""
    db = tmp_path / "g.db"
    with ResultsStore(db) as store:
        sid = store.ensure_study("growing", "smoke", "five_rooms", 0, {"episodes": N_EPISODES})
        chains = {"growing pool: from scratch": (None, [0, 0]), "growing pool, rho=1.0": (1.0, [2, 3]),
                  "growing pool, rho=0.8": (0.8, [2, 3])}
        for c, (label, (rho, ks)) in enumerate(chains.items()):
            for r, k in enumerate(ks):
                level = -400.0 if rho == 1.0 else -100.0
                run = {"run_key": f"g{c}-{r:03d}", "kind": "growing", "curve": label, "backend": "tabular",
                       "config_json": {}, "seed": r, "member_i": r, "member_j": r, "advisor_ids_json": list(range(k)),
                       "rho": rho, "correction": True, "episodes": N_EPISODES, "code_version": "v-test", "wall_s": 1.0}
                store.record_run(sid, run, {"return": np.full(N_EPISODES, level + 10.0 * r),
                                            "length": np.full(N_EPISODES, 100), "env_steps": np.arange(1, N_EPISODES + 1) * 100,
                                            "bumps": np.zeros(N_EPISODES, int), "fallbacks": np.zeros(N_EPISODES, int),
                                            "correction_fallbacks": np.zeros(N_EPISODES, int)})
    out = tmp_path / "out"
    (out / "growing_advice_map_many.png").parent.mkdir(parents=True)
    for stray in ("growing_advice_map_many.png", "offices-pool_advice_map_few.png"):
        (out / stray).write_bytes((tmp_path / "g.db").read_bytes()[:2000])  # any bytes: only embedded
    md = write_report(db, out, n_boot=200).read_text()
    (study,) = json.loads((out / "report.json").read_text())["studies"]
    series = study["growing"]["curves"]
    assert series["growing pool, rho=1.0"]["k"] == [2, 3] and series["growing pool, rho=1.0"]["auc"] == [-400.0, -390.0]
    assert series["growing pool, rho=0.8"]["auc"] == [-100.0, -90.0]
    assert series["growing pool: from scratch"] == {"k": [0], "auc": [-95.0], "low": pytest.approx([-100.0]),
                                                    "high": pytest.approx([-90.0]), "runs": [2]}
    assert "- growing pool, rho=1.0: -400.0 at k = 2, -390.0 at k = 3 (2 runs)" in md
    assert (out / "growing_by_k.png").stat().st_size > 1000
    # advice maps are embedded for this store's studies only, not for whatever else the folder holds
    assert "](growing_advice_map_many.png)" in md and "offices-pool_advice_map_few" not in md


def test_a_figure_of_many_curves_draws_them_unlabelled(tmp_path):
    """A rho map's 91 curves: their legend would not fit beside the axes (matplotlib then
    gives up its layout and cuts the legend off), so past MAX_LABELLED curves none is labelled."""
    import warnings

    from multiadvisor.experiments import figures

    band = {"mean": [-500.0, -100.0], "low": [-500.0, -200.0], "high": [-500.0, 0.0], "runs": 10}
    many = {f"{n} advisors, rho=0.{n:02d}": band for n in range(60)}
    profiles = {label: {"profile": [1.0, 0.5], "low": [1.0, 0.4], "high": [1.0, 0.6], "runs": 10} for label in many}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "constrained_layout not applied": the legend did not fit
        assert figures.plot_curves(many, tmp_path / "c.png", "many").stat().st_size > 1000
        assert figures.plot_profiles([0.0, 1.0], profiles, tmp_path / "p.png", "many").stat().st_size > 1000
        figures.plot_curves(dict(list(many.items())[:figures.MAX_LABELLED]), tmp_path / "few.png", "few")


def test_profiles_of_many_curves_are_all_drawn_thin(tmp_path):
    """rliable's plot_performance_profiles gives a linewidth to its first curve only."""
    from matplotlib.figure import Figure

    from multiadvisor.experiments import figures

    drawn = []
    real = Figure.savefig
    profiles = {f"curve {n}": {"profile": [1.0, 0.5], "low": [1.0, 0.4], "high": [1.0, 0.6], "runs": 10}
                for n in range(25)}
    try:
        Figure.savefig = lambda fig, *a, **k: drawn.append([line.get_linewidth() for line in fig.axes[0].lines])
        figures.plot_profiles([0.0, 1.0], profiles, tmp_path / "p.png", "many")
        figures.plot_profiles([0.0, 1.0], dict(list(profiles.items())[:3]), tmp_path / "q.png", "few")
    finally:
        Figure.savefig = real
    assert drawn[0] == [0.8] * 25 and drawn[1] == [1.6] * 3


def test_a_report_that_fails_while_writing_leaves_the_earlier_one_whole(tmp_path, monkeypatch):
    """Every report file goes through atomic_write: a figure or the markdown failing part way
    leaves that file as the earlier report wrote it, never half written, and no temporary
    file beside it."""
    from matplotlib.figure import Figure

    from multiadvisor.experiments import report

    db = fig9_store(tmp_path / "r.db", -100.0, -300.0)
    out = tmp_path / "out"
    write_report(db, out, n_boot=400)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"report.json", "report.md", "fig9_return.png"} <= set(before)

    def half_a_figure(self, target, **kwargs):  # writes part of the file wherever it is told to, then fails
        if isinstance(target, (str, os.PathLike)):
            with open(target, "wb") as handle:
                handle.write(b"\x89PNG half")
        else:
            target.write(b"\x89PNG half")
        raise RuntimeError("the disk went away")

    monkeypatch.setattr(Figure, "savefig", half_a_figure)
    with pytest.raises(RuntimeError, match="the disk went away"):
        write_report(db, out, n_boot=400, seed=1)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no temporary left either

    def unencodable_markdown(data, out_dir):
        return "# report\n\ud800"  # a lone surrogate: the UTF-8 write fails part way

    monkeypatch.setattr(report, "markdown", unencodable_markdown)
    with pytest.raises(UnicodeEncodeError):
        write_report(db, out, n_boot=400, seed=1)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(after) == set(before) and after["report.md"] == before["report.md"]
    assert after["report.json"] != before["report.json"]  # seed 1's, written whole before the markdown failed
    json.loads(after["report.json"])
    assert all(v.endswith(b"IEND\xaeB`\x82") for k, v in after.items() if k.endswith(".png"))


def test_a_rho_map_sets_every_cell_against_no_advice(tmp_path):
    """A map study (advisor counts x three rho, with and without the correction): each cell's
    AUC minus no advice's over the paired runs, judged as the claims are, in the JSON and in a
    table per half of the map. Runs share their noise by index, so each paired difference is
    exact: +200 holds, -150 is contradicted, 0 is not shown."""
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 20, size=(8, N_EPISODES))
    shift = {(4, 0.9, True): 200.0, (1, 1.0, True): -150.0, (1, 0.8, False): -150.0}
    bumps = {(4, 0.8, True): -5, (1, 1.0, False): 10}  # the bumps of two cells, against 7 + k a run
    curves = [{"n_advisors": 0, "rho": None, "correction": True}] + [
        {"n_advisors": n, "rho": rho, "correction": c} for c in (True, False) for n in (1, 4) for rho in (1.0, 0.9, 0.8)]
    db = tmp_path / "map.db"
    with ResultsStore(db) as store:
        sid = store.ensure_study("my-map", "smoke", "five_rooms", 0, {"episodes": N_EPISODES, "curves": curves})
        for c in curves:
            label = curve_label(c["n_advisors"], c["rho"], c["correction"])
            key = (c["n_advisors"], c["rho"], c["correction"])
            add_curve(store, sid, label, -300.0 + shift.get(key, 0.0) + noise, rho=c["rho"],
                      correction=c["correction"], n_advisors=c["n_advisors"],
                      bumps=np.add.outer(7 + np.arange(8), np.full(N_EPISODES, bumps.get(key, 0))))
    md = write_report(db, tmp_path / "out", n_boot=400).read_text()
    (data,) = json.loads((tmp_path / "out" / "report.json").read_text())["maps"]
    against = data["against_none"]
    assert [p["rho"] for p in against["per_rho"]] == [1.0, 0.9, 0.8]
    found = {(c["a"], p["rho"]): c for p in against["per_rho"] for c in p["comparisons"]}
    assert len(found) == 12 and all(c["b"] == "no advice" and c["paired"] and c["pairs"] == 8 for c in found.values())
    for (n, rho, correction), value in shift.items():
        compared = found[(curve_label(n, rho, correction), rho)]
        assert compared["diff"]["value"] == pytest.approx(value)
        assert compared["outcome"] == ("holds" if value > 0 else "contradicted")
    quiet = [c for key, c in found.items() if key not in {(curve_label(*k), k[1]) for k in shift}]
    assert len(quiet) == 9 and all(c["outcome"] == "not shown" and c["diff"]["value"] == pytest.approx(0.0, abs=1e-9)
                                   for c in quiet)
    section = md[md.index("### Advice against no advice"):md.index("### The claims over the map")]
    assert "higher at 1 of the 12 cells, lower at 2" in section
    assert "about 0.6 of these 12 comparisons would come out higher or lower by chance" in section
    # p = 2 / 401 each (every resample on one side), under BH's 3 x 0.05 / 12 for the third smallest
    assert "keeps 1 of those shown higher and 2 of those shown lower (marked †)" in section
    assert data["advisors_run"] == {}  # every count as run: rows keep their plain labels
    assert "| 4 | 0 [0, 0] | 200 [200, 200] higher † | 0 [0, 0] |" in section
    assert "| 1 | 0 [0, 0] | 0 [0, 0] | -150 [-150, -150] lower † |" in section.split("Without the correction")[1]
    # the safety comparisons over the map: counted by half and measure, the per-episode grid
    bumped = md[md.index("### Bumps against no advice"):md.index("### The claims over the map")]
    assert "about 1.8 of these 36 comparisons would come out safer or less safe by chance" in bumped
    assert "keeps 3 of those shown safer and 3 of those shown less safe (marked †)" in bumped
    for line in ("| with | bumps per episode | 1 | 0 | 5 |", "| with | bumps per step | 1 | 0 | 5 |",
                 "| without | bumps per episode, first 10 % | 0 | 1 | 5 |"):
        assert line in bumped
    assert "| 4 | 0.0 [0.0, 0.0] | 0.0 [0.0, 0.0] | 5.0 [5.0, 5.0] safer † |" in bumped
    assert "| 1 | -10.0 [-10.0, -10.0] less safe † | 0.0 [0.0, 0.0] | 0.0 [0.0, 0.0] |" in bumped.split("without the")[-1]
    claims = md[md.index("### The claims over the map"):]  # the claims' set of 3 comparisons: both shown kept
    assert "| 1 | not run | not run | 150.0 [150.0, 150.0] † |" in claims
    assert "| 0.8 | not run | not run | 0.0 [0.0, 0.0] |" in claims
    # claim 3's 4 > 1 runs, its 100 > 4 does not: judged at no rho, so not said to be checked
    assert [c["number"] for c in data["claims"]] == [3] and "No claim is checked on this study; its figures:" in md


def test_a_map_of_four_advisors_and_the_best_one_checks_claim_4_at_every_rho(tmp_path):
    """A map study of 4 random advisors and the single best advisor, with the correction only:
    claim 4 (4 > best in the long run) is judged at every rho both curves have, and named as
    not run where the best advisor's curve is missing; each claim none of whose curves the map
    runs is named with the curves it lacks, and the map has no half without the correction."""
    rng = np.random.default_rng(5)
    noise = rng.normal(0, 20, size=(8, N_EPISODES))
    curves = [{"n_advisors": 0, "rho": None, "correction": True}]
    curves += [{"n_advisors": 4, "rho": rho, "correction": True} for rho in (1.0, 0.9, 0.8)]
    curves += [{"n_advisors": "best", "rho": rho, "correction": True} for rho in (1.0, 0.9)]
    shift = {(4, 0.9): 200.0}  # 4 advisors end 200 above the best one at rho = 0.9 only
    db = tmp_path / "map.db"
    with ResultsStore(db) as store:
        sid = store.ensure_study("best-map", "smoke", "five_rooms", 0, {"episodes": N_EPISODES, "curves": curves})
        for c in curves:
            label = curve_label(c["n_advisors"], c["rho"], c["correction"])
            add_curve(store, sid, label, -300.0 + shift.get((c["n_advisors"], c["rho"]), 0.0) + noise, rho=c["rho"],
                      n_advisors=1 if c["n_advisors"] == "best" else c["n_advisors"])
    md = write_report(db, tmp_path / "out", n_boot=400).read_text()
    data = json.loads((tmp_path / "out" / "report.json").read_text())
    (rho_map,) = data["maps"]
    (four,) = [c for c in rho_map["claims"] if c["number"] == 4]
    outcomes = {p["rho"]: p["outcome"] for p in four["per_rho"]}
    assert outcomes == {1.0: "not shown", 0.9: "holds", 0.8: "not run"}
    (diff,) = [c["diff"]["value"] for p in four["per_rho"] if p["rho"] == 0.9 for c in p["comparisons"]]
    assert diff == pytest.approx(200.0)
    assert [c["number"] for c in rho_map["claims"]] == [4]
    assert rho_map["not_in_map"] == {"1": "the map has no '50 advisors' curve",
                                     "2": "the map has no '50 advisors, rho=0.7' or '50 advisors' curve",
                                     "3": "the map has no '100 advisors' or '1 advisor' curve",
                                     "5": "the map has no '100 advisors' or '100 advisors, no correction' curve"}
    (over,) = claim(data, 4)["over_map"]
    assert (over["holds_for"], over["not_shown_for"], over["not_run_for"]) == ([0.9], [1.0], [0.8])
    assert "holds at rho in {0.9}, contradicted at none, not shown at {1}, not run at {0.8}." in md
    assert "Over the rho map `best-map`: not evaluated (the map has no '50 advisors' curve)." in md
    section = md[md.index("## The rho map: best-map"):]
    assert "AUC with the correction" in section and "without the correction" not in section.lower()
    assert "Claim 4 of the paper is checked at every rho of this study's map" in md
    assert "holds at rho in {0.9}; contradicted at rho in {none}; not run at rho in {0.8}." in section
    from multiadvisor.experiments.rho_map import claim_over_maps  # as report.json gives the maps back
    assert claim_over_maps(1, [rho_map]) == [{"study": "best-map", "note": "the map has no '50 advisors' curve"}]


def test_a_capped_count_is_labelled_with_the_advisors_its_runs_had():
    from multiadvisor.experiments.rho_map import advisors_label

    data = {"advisors_run": {"100": 30}}
    assert advisors_label(data, 100) == "100 (30 run)" and advisors_label(data, 4) == "4"
    assert advisors_label({}, "best") == "best" and advisors_label({}, "best", noun=True) == "best advisor"
    assert advisors_label(data, 100, noun=True) == "100 advisors (30 run)"  # the AUC figure's legend
    assert advisors_label(data, 1, noun=True) == "1 advisor"


def test_cells_a_pool_caps_alike_are_counted_once_over_the_map():
    """A pool of 30 runs 50 and 100 advisors as 30: the second cell of the same runs at each rho
    and half is left out of the map's counts, not out of its grid."""
    from multiadvisor.experiments.rho_map_render import _against_none_lines, _bumps_lines

    def compared(outcome):
        return {"diff": {"value": 1.0, "low": 0.5, "high": 1.5, "p": 0.001}, "outcome": outcome, "paired": True,
                "pairs": 8}

    counts = (4, 50, 100)
    cells = [{"advisors": n, "rho": rho, "correction": True, "label": curve_label(n, rho), "curve": curve_label(n, rho)}
             for n in counts for rho in (1.0, 0.9)]
    data = {"advisors_run": {"50": 30, "100": 30}, "advisors": list(counts), "rhos": [1.0, 0.9], "ci": 0.95,
            "n_boot": 20_000,
            "cells": cells, "against_none": {"per_rho": [
                {"rho": rho, "comparisons": [dict(compared("holds"), a=curve_label(n, rho)) for n in counts]}
                for rho in (1.0, 0.9)]}}
    safety = {c["curve"]: {key: compared("holds") for key in ("auc", "jumpstart", "per_step")} for c in cells}
    lines = "\n".join(_bumps_lines(data, safety))
    assert "| with | bumps per episode | 4 | 0 | 0 |" in lines  # 4 and 50 advisors at both rho, not 100
    assert "2 cells hold the runs of a cell in another row" in lines and "of these 12 comparisons" in lines
    for row in ("| 4 |", "| 50 (30 run) |", "| 100 (30 run) |"):  # the grid keeps every row, a twin its cell's mark
        assert f"{row} 1.0 [0.5, 1.5] safer † | 1.0 [0.5, 1.5] safer † |" in lines
    assert "keeps 12 of those shown safer and 0 of those shown less safe" in lines
    against = "\n".join(_against_none_lines(data))
    assert "higher at 4 of the 4 cells" in against and "over the 4 at a nominal 5 %" in against
    assert "keeps 4 of those shown higher" in against
    assert "| 100 (30 run) | 1 [0, 2] higher † | 1 [0, 2] higher † |" in against  # a twin its cell's mark


def test_returns_of_a_small_scale_are_written_with_the_decimals_they_need():
    """FrozenLake's returns lie in [0, 1]: at one decimal a difference of -0.25 read -0.2
    beside 0.4 and 0.7. Five Rooms' returns keep the one decimal of the committed reports."""
    from multiadvisor.experiments.report import _comparison_table

    def interval(value, low, high, runs=None):
        return {"value": value, "low": low, "high": high, **({} if runs is None else {"runs": runs})}

    def comparison(a, b, diff):
        return {"a": "A", "b": "B", "primary": True, "outcome": "not shown", "note": "", "metric": "long_run",
                "A": interval(*a, runs=6), "B": interval(*b, runs=6), "diff": interval(*diff), "paired": True,
                "pairs": 6, "iqm_A": interval(*a), "iqm_B": interval(*b), "iqm_diff": interval(*diff),
                "probability_of_improvement": interval(0.4, 0.1, 0.7)}

    small = "\n".join(_comparison_table([comparison((0.4, 0.15, 0.65), (0.65, 0.4, 0.9), (-0.25, -0.6, 0.1))], 95))
    assert "| 0.400 [0.150, 0.650] (6) | 0.650 [0.400, 0.900] (6) | -0.250 [-0.600, 0.100] (paired, 6 pairs) |" in small
    assert "| 0.40 [0.10, 0.70] |" in small  # a probability keeps its two decimals
    large = "\n".join(_comparison_table([comparison((-76.72, -93.9, -60.5), (-64.0, -81.0, -46.3),
                                                    (-12.72, -30.1, 4.4))], 95))
    assert "| -76.7 [-93.9, -60.5] (6) | -64.0 [-81.0, -46.3] (6) | -12.7 [-30.1, 4.4] (paired, 6 pairs) |" in large


def test_a_partial_study_is_reported_as_incomplete_with_its_missing_curves(tmp_path):
    """A study stopped part-way: its curves say how many of their planned runs are done, the
    curves without a run are named, and the study is marked incomplete; a whole one is not."""
    from multiadvisor.experiments.runner import StudyRunner

    db = tmp_path / "partial.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig5")
    write_report(db, tmp_path / "whole", n_boot=100)
    whole = (tmp_path / "whole" / "report.md").read_text()
    assert "incomplete" not in whole and "Not yet run" not in whole
    with sqlite3.connect(db) as conn:
        conn.execute("PRAGMA foreign_keys = ON")
        (study,) = conn.execute("SELECT id FROM studies WHERE name = 'fig5'").fetchone()
        curves = dict(conn.execute("SELECT curve, COUNT(*) FROM runs WHERE study_id = ? GROUP BY curve", (study,)))
        gone, cut = sorted(curves)[:2]
        conn.execute("DELETE FROM runs WHERE study_id = ? AND curve = ?", (study, gone))
        conn.execute("DELETE FROM runs WHERE id = (SELECT MAX(id) FROM runs WHERE study_id = ? AND curve = ?)",
                     (study, cut))
    md = write_report(db, tmp_path / "out", n_boot=100).read_text()
    total = sum(curves.values())
    left = total - curves[gone] - 1
    assert f"**incomplete**, {left} of {total} planned runs done" in md
    assert f"| {cut} | {curves[cut] - 1} of {curves[cut]} |" in md
    assert f"Not yet run: {gone} ({curves[gone]} runs)." in md
    summary = json.loads((tmp_path / "out" / "report.json").read_text())
    (fig5,) = [s for s in summary["studies"] if s["name"] == "fig5"]
    assert fig5["not_yet_run"] == {gone: curves[gone]} and fig5["curves"][cut]["planned"] == curves[cut]


def test_the_planned_runs_are_read_from_each_kind_of_stored_definition():
    """The paper's run counts (the profile sets none), a profile's own count, labels a capped
    pool gave (``curve_roles``), a pool's size; nothing for a growing study or a definition
    written without its profile."""
    from multiadvisor.experiments.analysis import planned_runs

    curves = [{"n_advisors": 0, "rho": None, "correction": True, "paper_runs": 100},
              {"n_advisors": 50, "rho": 1.0, "correction": True, "paper_runs": 25}]
    paper = {"curves": curves, "curve_roles": {}, "profile": {"runs_per_curve": None}}
    assert planned_runs(paper) == {"no advice": 100, "50 advisors, rho=1.0": 25}
    capped = {"curves": curves, "profile": {"runs_per_curve": 3},
              "curve_roles": {"no advice": "no advice", "50 advisors, rho=1.0": "30 advisors, rho=1.0"}}
    assert planned_runs(capped) == {"no advice": 3, "30 advisors, rho=1.0": 3}
    assert planned_runs({"size": 30, "episodes": 100, "config": "{}", "backend": "tabular"}) == {"pool (no advice)": 30}
    assert planned_runs({"curve_roles": {}, "profile": {"runs_per_curve": None}}) == {}  # a growing study's
    assert planned_runs({"curves": curves, "episodes": 40}) == {}
    assert planned_runs(None) == {}


def test_a_set_of_comparisons_is_read_by_bh_and_by_at_its_own_level():
    """By hand, m = 4 at q = 0.05: BH's lines 0.0125, 0.025, 0.0375, 0.05 keep p = 0.001 and
    0.02 (0.045 is above 0.0375, 0.09 above 0.05); BY's, divided by 1 + 1/2 + 1/3 + 1/4,
    keep 0.001 only. At q = 0.1 BH would keep all four. Too few resamples for the set are named."""
    from multiadvisor.experiments.rho_map_render import as_a_family

    def compared(outcome, p):
        return {"outcome": outcome, "diff": {"value": 1.0, "low": 0.5, "high": 1.5, "p": p}}

    family = [compared("holds", 0.001), compared("contradicted", 0.02), compared("holds", 0.045),
              compared("holds", 0.09), {"outcome": "not run"}]
    read, kept = as_a_family(family, 0.95, 20_000)
    assert kept == {id(family[0]), id(family[1])}
    assert ("about 0.2 of these 4 comparisons would come out higher or lower by chance (95 % intervals). Holding "
            "the false discovery rate over the 4 at a nominal 5 % (the Benjamini-Hochberg procedure on their "
            "bootstrap p-values) keeps 1 of those shown higher and 1 of those shown lower (marked †); under any "
            "dependence between them (the Benjamini-Yekutieli procedure) 1 and 0.") in read
    assert "too few resamples" not in read
    read, kept = as_a_family(family, 0.9, 20_000)
    assert len(kept) == 4 and "keeps 3 of those shown higher and 1 of those shown lower" in read
    read, _ = as_a_family(family, 0.95, 100)  # 2 / 101 is above 0.05 / 4
    assert "With 100 resamples no p-value is below 0.02, above the first line q / m = 0.013: too few" in read


def test_a_safety_tables_twins_are_counted_once_and_marked_alike():
    """Rows of the same runs (a capped advisor count's "(as ...)" twins, equal in every number)
    are one comparison of the set each, and take the mark of the row counted; a row whose label
    only looks like a twin's but whose numbers differ is counted as its own."""
    from multiadvisor.experiments.report import _safer_lines

    def compared(value, p):
        return {"outcome": "holds", "paired": True, "pairs": 8,
                "diff": {"value": value, "low": value / 2, "high": value * 1.5, "p": p}}

    def row(value, p):
        return {key: compared(value, p) for key in ("auc", "jumpstart", "per_step")}

    safety = {"30 advisors, rho=1.0 (as 50 advisors, rho=1.0)": row(2.0, 0.001),
              "30 advisors, rho=1.0 (as 100 advisors, rho=1.0)": row(2.0, 0.001),
              "4 advisors, rho=1.0 (as 4 advisors, rho=1.0)": row(3.0, 0.06),
              "4 advisors, rho=1.0 (as 5 advisors, rho=1.0)": row(3.5, 0.06)}
    text = "\n".join(_safer_lines(safety, 0.95, 20_000))
    assert "these 9 comparisons" in text and "counted once: 1 of the rows" in text
    # BH's lines k x 0.05 / 9: the three p = 0.001 under the third, the six p = 0.06 above every line
    assert "keeps 3 of those shown safer and 0 of those shown less safe" in text
    lines = text.splitlines()
    for label in ("30 advisors, rho=1.0 (as 50 advisors, rho=1.0)", "30 advisors, rho=1.0 (as 100 advisors, rho=1.0)"):
        assert next(line for line in lines if line.startswith(f"| {label} |")).count("safer †") == 3
    assert next(line for line in lines if line.startswith("| 4 advisors, rho=1.0 (as 5")).count("†") == 0


def test_a_differences_p_value_is_read_from_the_resampled_means():
    """Paired differences whose mean is below 0 and whose IQM is above it: the p-value is the
    mean's (the interval's), from the same resampled pairs."""
    from multiadvisor.experiments.comparisons import compare
    from multiadvisor.experiments import stats

    a = np.array([-30.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    b = np.zeros(6)
    rows = list(range(6))
    out = compare(a, b, rows, rows, {"n_boot": 500, "seed": 3, "ci": 0.95})
    assert out["diff"]["value"] < 0 < out["iqm_diff"]["value"]
    means = a[stats.bootstrap_indices(6, 500, 3)].mean(axis=1)
    assert out["diff"]["p"] == stats.bootstrap_p_value(means)
