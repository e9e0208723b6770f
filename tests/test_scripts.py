"""The helpers of scripts/ that docs/results/ quote figures from."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest


SCRIPTS = pathlib.Path(__file__).parents[1] / "scripts"


def _script(name):
    path = SCRIPTS / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_pool_sweep_counts_agents_that_hold_the_goal():
    sweep = _script("neural_pool_sweep")
    holds = np.array([-500.0] * 80 + [30.0] * 11 + [-500.0] * 9)  # last 20: median 30, exactly the bar
    misses = np.array([-500.0] * 80 + [29.0] * 11 + [-500.0] * 9)  # median 29
    never = np.full(100, -500.0)
    got = sweep.summary([holds, misses, never], [71, 72, 30])  # near, far, near
    assert got["agents"] == 3 and got["hold"] == 1
    assert got["episodes_at_goal"] == pytest.approx(22 / 300)
    assert got["median_last20"] == 29.0
    assert (got["near"], got["near_reaching"], got["far"], got["far_reaching"]) == (2, 1, 1, 1)
    assert got["far_episodes_at_goal"] == pytest.approx(11 / 100)
    assert sweep.summary([never], [30])["far_episodes_at_goal"] is None


def test_every_variant_of_the_pool_sweep_changes_the_learner():
    """The tables in docs/results/neural/README.md: one baseline, each other row a real change
    of a field the profile sets, or of the networks' biases (a variant equal to the baseline
    would measure nothing), or tables, at the profile's settings or the paper's, from their
    usual start or from -1 / (1 - discount) (at the paper's, also with wider initial noise)."""
    import dataclasses

    from multiadvisor.learner.config import BDPIConfig

    sweep = _script("neural_pool_sweep")
    assert sweep.VARIANTS["base"] == {}
    for name, change in sweep.VARIANTS.items():
        if name == "base":
            continue
        if "backend" in change:  # the same settings (or the paper's) with tables
            allowed = {"backend", "tabular_init_offset", "tabular_init_scale"}
            assert change["backend"] == "tabular" and set(change) <= allowed, name
            continue
        assert change and set(change) <= set(sweep.PROFILE) | {"network_biases"}, name
        learner = dict(dataclasses.asdict(BDPIConfig()), **sweep.PROFILE)  # the profile's, every field
        assert all(learner[field] != value for field, value in change.items()), name
    # the low starts are -1 / (1 - discount), the value of the step cost paid for ever
    assert sweep.VARIANTS["tabular-low"]["tabular_init_offset"] == pytest.approx(-1 / (1 - sweep.PROFILE["discount"]))
    assert sweep.PAPER_VARIANTS["paper-tabular-low"]["tabular_init_offset"] == pytest.approx(
        -1 / (1 - BDPIConfig().discount))
    # the wide start: the same low start with noise of +-0.1 in place of the default +-1e-4
    wide, low = sweep.PAPER_VARIANTS["paper-tabular-low-wide"], sweep.PAPER_VARIANTS["paper-tabular-low"]
    assert wide == dict(low, tabular_init_scale=0.1) and BDPIConfig().tabular_init_scale == 1e-4


def test_compare_stores_pairs_runs_by_key_and_refuses_other_targets():
    compare = _script("compare_stores").compare
    a = {"c": {"r0": ((1, 2, 7), np.array([-500.0, 10.0])), "r1": ((3, 4, 8), np.array([-500.0, -500.0]))},
         "only in a": {"r0": ((1, 2, 7), np.array([0.0, 0.0]))}}
    b = {"c": {"r0": ((1, 2, 7), np.array([-500.0, -500.0])), "r1": ((3, 4, 8), np.array([-500.0, -500.0]))}}
    (got,) = compare(a, b, "auc", -500.0, n_boot=200).values()
    # per-run AUC: A -245, -500; B -500, -500: the mean difference (255 + 0) / 2; r1 the same returns
    assert got["pairs"] == 2 and got["same_returns"] == 1
    assert got["a"] == -372.5 and got["b"] == -500.0 and got["difference"][0] == 127.5
    assert 0.0 <= got["difference"][1] <= 127.5 <= got["difference"][2] <= 255.0
    assert got["goal_a"] == 0.25 and got["goal_b"] == 0.0
    b["c"]["r1"] = ((3, 5, 8), b["c"]["r1"][1])  # another target: not a pair
    with pytest.raises(SystemExit, match="r1 have other targets"):
        compare(a, b, "auc", -500.0, n_boot=200)


def test_compare_stores_on_the_committed_neural_claims_stores():
    """docs/results/neural-claims-300/README.md's table: the study run from the 100- and the
    300-episode pool, paired by run; the runs without advice are the same in both."""
    script = _script("compare_stores")
    results = pathlib.Path(__file__).parents[1] / "docs/results"
    longer, family = script.load(str(results / "neural-claims-300/claims.sqlite"), "neural-claims")
    shorter, _ = script.load(str(results / "neural-claims/claims.sqlite"), "neural-claims")
    assert family == "five_rooms" and len(longer) == 6 and all(len(runs) == 20 for runs in longer.values())
    got = script.compare(longer, shorter, "auc", -500.0, n_boot=2_000)
    assert got["no advice"]["same_returns"] == 20 and got["no advice"]["difference"] == [0.0, 0.0, 0.0]
    assert got["30 advisors, rho=1.0"]["difference"][0] == pytest.approx(25.255, abs=1e-3)
    assert got["30 advisors, rho=1.0"]["goal_a"] == pytest.approx(0.148, abs=1e-3)
    with pytest.raises(SystemExit, match="0 studies named 'fig3'"):
        script.load(str(results / "neural-claims/claims.sqlite"), "fig3")


def test_growing_baseline_on_the_committed_paper_store(capsys):
    """docs/results/neural-growing/README.md's comparison, on the tabular store: each curve's
    AUC is the report's mean return over its 60 episodes, the baseline the pool's first 60."""
    import sqlite3

    script = _script("growing_baseline")
    store = pathlib.Path(__file__).parents[1] / "docs/results/paper.sqlite"
    assert script.main([str(store), "--baseline", str(store), "--n-boot", "2000"]) == 0
    out = capsys.readouterr().out.splitlines()
    with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as conn:
        pool = conn.execute('SELECT AVG(e."return") FROM episodes e JOIN runs r ON r.id = e.run_id JOIN studies s '
                            "ON s.id = r.study_id WHERE s.name = 'pool' AND e.idx < 60").fetchone()[0]
    assert out[0].startswith(f"baseline (pool: pool (no advice), first 60 episodes): 100 runs, AUC over 60 "
                             f"episodes {pool:.1f} [")
    assert any(line.startswith("growing pool, rho=0.8: 25 runs, AUC over 60 episodes -58.5 [") for line in out)
    assert any(line.startswith("growing pool, rho=1.0 minus growing pool, rho=0.8 (paired by agent: the same "
                               "target): -38.0 [") and line.endswith("25 pairs") for line in out)
    with pytest.raises(SystemExit, match="several curves"):
        script.main([str(store), "--baseline", str(store), "--baseline-study", "fig3"])
    # one curve of a study of several: fig3's agents without advice, whose mean is read by hand
    assert script.main([str(store), "--baseline", str(store), "--baseline-study", "fig3", "--baseline-curve",
                        "no advice", "--n-boot", "2000"]) == 0
    out = capsys.readouterr().out.splitlines()
    with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as conn:
        runs, none = conn.execute('SELECT COUNT(DISTINCT r.id), AVG(e."return") FROM episodes e JOIN runs r ON '
                                  "r.id = e.run_id JOIN studies s ON s.id = r.study_id WHERE s.name = 'fig3' AND "
                                  "r.curve = 'no advice' AND e.idx < 60").fetchone()
    assert out[0].startswith(f"baseline (fig3: no advice, first 60 episodes): {runs} runs, AUC over 60 episodes "
                             f"{none:.1f} [")
    with pytest.raises(SystemExit, match="is advised"):
        script.main([str(store), "--baseline", str(store), "--baseline-study", "fig3", "--baseline-curve",
                     "50 advisors, rho=0.8"])
    # a baseline of the same targets and seeds is paired: the study's own agents from scratch
    # against themselves, and none of the chains' agents (other targets) has a pair
    assert script.main([str(store), "--baseline", str(store), "--baseline-study", "growing", "--baseline-curve",
                        "growing pool: from scratch", "--n-boot", "200"]) == 0
    paired = [line for line in capsys.readouterr().out.splitlines() if "(paired)" in line]
    assert paired == ["  minus the baseline's agents of the same target and seed (paired): 0.0 [0.0, 0.0], 5 pairs"]
    with pytest.raises(SystemExit, match="has no curve 'none'"):
        script.main([str(store), "--baseline", str(store), "--baseline-study", "fig3", "--baseline-curve", "none"])


def test_growing_baseline_compares_bumps_and_their_rate(capsys):
    """``--quantity bumps`` and ``bump-rate`` on the committed paper store: each run's mean bumps
    over its first 60 episodes and its bumps over its steps in them, read by hand, for the pool
    (the baseline) and the rho = 0.8 chain, and the chain minus the pool (unpaired)."""
    import re
    import sqlite3

    script = _script("growing_baseline")
    store = pathlib.Path(__file__).parents[1] / "docs/results/paper.sqlite"
    query = ("SELECT AVG(e.bumps), 1.0 * SUM(e.bumps) / SUM(e.length) FROM episodes e JOIN runs r ON r.id = e.run_id "
             "JOIN studies s ON s.id = r.study_id WHERE s.name = ? AND r.curve = ? AND e.idx < 60 GROUP BY r.id")
    with sqlite3.connect(f"file:{store}?mode=ro", uri=True) as conn:
        pool = np.array(conn.execute(query, ("pool", "pool (no advice)")).fetchall())
        chain = np.array(conn.execute(query, ("growing", "growing pool, rho=0.8")).fetchall())
    assert pool.shape == (100, 2) and chain.shape == (25, 2)
    for quantity, words, column, digits in (("bumps", "bumps per episode", 0, 1), ("bump-rate", "bumps per step", 1, 4)):
        assert script.main([str(store), "--baseline", str(store), "--quantity", quantity, "--n-boot", "2000"]) == 0
        out = capsys.readouterr().out.splitlines()
        assert out[0].startswith(f"baseline (pool: pool (no advice), first 60 episodes): 100 runs, {words} over 60 "
                                 f"episodes {pool[:, column].mean():.{digits}f} ["), quantity
        at = next(i for i, line in enumerate(out) if line.startswith("growing pool, rho=0.8: "))
        assert out[at].startswith(f"growing pool, rho=0.8: 25 runs, {words} over 60 episodes "
                                  f"{chain[:, column].mean():.{digits}f} ["), quantity
        difference = re.match(r"  minus the baseline \(unpaired\): (-?[\d.]+) \[", out[at + 1]).group(1)
        assert difference == f"{chain[:, column].mean() - pool[:, column].mean():.{digits}f}", quantity
        assert f"(the baseline's slope of {words} on path length)" in out[at + 2]
    # paired with the agents from scratch of the same targets, a chain's halves differ in bumps, not in gain
    folder = store.parent / "growing"
    assert script.main([str(folder / "growing.sqlite"), "--seed", "0", "--baseline", str(folder / "scratch.sqlite"),
                        "--baseline-study", "growing", "--baseline-seed", "0", "--baseline-curve",
                        "growing pool: from scratch", "--quantity", "bumps", "--n-boot", "200"]) == 0
    halves = [line for line in capsys.readouterr().out.splitlines() if "minus the first's" in line]
    assert len(halves) == 2 and all(line.startswith("    second half's difference minus") for line in halves)


def test_growing_baseline_adjusts_for_the_targets_paths():
    """A baseline losing exactly 4 of AUC a step of path, and a chain 90 above it on targets 10
    steps shorter: 50 above it at equal paths (90 - 4 x 10), in every resample; a baseline of one
    path length has no slope."""
    script = _script("growing_baseline")
    base_paths = np.array([60.0, 70.0, 80.0] * 4)
    base = -60.0 - 4.0 * base_paths
    diff, low, high = script.path_adjusted_difference([-250.0] * 5, [60.0] * 5, base, base_paths, n_boot=500)
    assert diff == pytest.approx(90.0 - 40.0)
    assert low == pytest.approx(50.0) and high == pytest.approx(50.0)  # exactly linear: 50 in every resample
    assert script.path_adjusted_difference([-250.0] * 5, [60.0] * 5, base, [70.0] * 12, n_boot=50) is None

    # noisy: every resample of both samples refits the baseline's slope (by hand, np.polyfit)
    from multiadvisor.experiments import stats

    rng = np.random.default_rng(3)
    chain, chain_paths = rng.normal(-300.0, 60.0, 9), rng.choice([55.0, 61.0, 75.0], 9)
    noisy = base + rng.normal(0.0, 40.0, base.size)
    got = script.path_adjusted_difference(chain, chain_paths, noisy, base_paths, n_boot=300, seed=0)
    ia, ib = stats.independent_indices(chain.size, noisy.size, 300, 0)
    by_hand = []
    for a_rows, b_rows in zip(ia, ib):
        if np.ptp(base_paths[b_rows]) == 0:
            continue
        slope = np.polyfit(base_paths[b_rows], noisy[b_rows], 1)[0]
        by_hand.append(chain[a_rows].mean() - noisy[b_rows].mean()
                       - slope * (chain_paths[a_rows].mean() - base_paths[b_rows].mean()))
    slope = np.polyfit(base_paths, noisy, 1)[0]
    assert got[0] == pytest.approx(chain.mean() - noisy.mean() - slope * (chain_paths.mean() - base_paths.mean()))
    assert got[1:] == pytest.approx(tuple(np.percentile(by_hand, [2.5, 97.5])))


def test_growing_baseline_pairs_a_run_only_with_its_own_task():
    """A baseline run pairs with a chain's run of the same target, seed, episodes and learner,
    and with no other: a run of the same seed on another target, or of another learner, does not."""
    script = _script("growing_baseline")

    def run(k, doors=(3, 7), seed=11, config=None):
        return {"run_key": f"growing-pool--rho=1.0-{k:03d}", "member_i": doors[0], "member_j": doors[1], "seed": seed,
                "episodes": 60, "config_json": config or {"hidden_units": 64}}

    chain = [run(5), run(6, seed=12), run(7, seed=13)]
    base = [run(5), run(6, doors=(4, 7), seed=12), run(7, seed=13, config={"hidden_units": 16})]
    assert script._same_task(chain, [1.0, 2.0, 3.0], base, [10.0, 20.0, 30.0]) == [(5, 1.0, 10.0)]


def test_growing_baseline_pools_the_seeds_of_the_committed_neural_store(capsys):
    """docs/results/neural-growing/README.md's pooled row: the 50 runs of a chain over seeds 0
    and 1, whose AUC is the mean of the two seeds' 25-run means; a seed the store lacks stops."""
    import re

    script = _script("growing_baseline")
    results = pathlib.Path(__file__).parents[1] / "docs/results"
    args = [str(results / "neural-growing/neural-growing.sqlite"), "--baseline",
            str(results / "neural-rho-map/neural-rho-map.sqlite"), "--n-boot", "2000"]
    means = {}
    for seeds in (["0"], ["1"], ["0", "1"]):
        assert script.main(args + [x for s in seeds for x in ("--seed", s)]) == 0
        out = capsys.readouterr().out
        (line,) = [x for x in out.splitlines() if x.startswith("growing pool, rho=0.8: ")]
        runs, mean = re.match(r"growing pool, rho=0.8: (\d+) runs, AUC over 60 episodes (-?[\d.]+) ", line).groups()
        means[tuple(seeds)] = (int(runs), float(mean))
    assert means[("0", "1")][0] == 50 and means[("0",)][0] == means[("1",)][0] == 25
    assert means[("0", "1")][1] == pytest.approx((means[("0",)][1] + means[("1",)][1]) / 2, abs=0.06)
    assert "50 pairs" in out
    with pytest.raises(SystemExit, match="1 studies named 'growing' of seed 0, 7"):
        script.main(args + ["--seed", "0", "--seed", "7"])


def test_growing_baseline_gives_the_committed_unpaired_rows_of_all_four_seeds(capsys):
    """The "all four" rows of the unpaired tables of docs/results/neural-growing/README.md and
    neural-no-biases-growing/README.md: each chain's 100 agents against its profile's pool of 30."""
    script = _script("growing_baseline")
    results = pathlib.Path(__file__).parents[1] / "docs/results"
    seeds = [x for seed in range(4) for x in ("--seed", str(seed))]
    for store, baseline, expected in (
            ("neural-growing/neural-growing.sqlite", "neural-rho-map/neural-rho-map.sqlite",
             ("3.1 [-41.6, 45.4]", "19.3 [-26.9, 62.5]")),
            ("neural-no-biases-growing/neural-no-biases-growing.sqlite", "neural-no-biases/neural-no-biases.sqlite",
             ("68.4 [28.2, 108.1]", "60.4 [18.9, 100.9]"))):
        assert script.main([str(results / store), *seeds, "--baseline", str(results / baseline)]) == 0
        lines = capsys.readouterr().out.splitlines()
        unpaired = [lines[i + 1] for i, x in enumerate(lines) if x.startswith(("growing pool, rho=1.0: 100 runs",
                                                                               "growing pool, rho=0.8: 100 runs"))]
        assert [x.split("(unpaired): ")[1] for x in unpaired] == list(expected), store


def _paired_with_scratch(folder: pathlib.Path, store: str, seeds) -> list[str]:
    """growing_baseline.py's arguments for a committed growing store's chains at ``seeds``
    against its folder's scratch.sqlite, agents from scratch of the same seeds."""
    picks = [x for seed in seeds for x in ("--seed", str(seed))]
    return [str(folder / store), *picks, "--baseline", str(folder / "scratch.sqlite"), "--baseline-study", "growing",
            *[x.replace("--seed", "--baseline-seed") for x in picks], "--baseline-curve", "growing pool: from scratch",
            "--n-boot", "20000"]


def test_growing_baseline_pairs_the_committed_chains_with_agents_from_scratch(capsys):
    """The paired tables of docs/results/neural-no-biases-growing/README.md (the chains of seeds 0
    and 1, 2 and 3, and all four) and of docs/results/neural-growing/README.md (seed 3, all four)
    against scratch.toml's agents of the same targets and keys; the growing study's own agents
    from scratch pair with their copies there at a difference of exactly 0."""
    script = _script("growing_baseline")
    results = pathlib.Path(__file__).parents[1] / "docs/results"
    expected = {
        ("neural-no-biases-growing", (0, 1)): ["0.0 [0.0, 0.0], 10 pairs", "37.7 [14.3, 61.7], 48 pairs",
                                               "26.6 [-4.1, 56.8], 48 pairs"],
        ("neural-no-biases-growing", (2, 3)): ["0.0 [0.0, 0.0], 10 pairs", "43.1 [10.1, 74.4], 48 pairs",
                                               "43.5 [19.5, 68.9], 48 pairs"],
        ("neural-no-biases-growing", (0, 1, 2, 3)): ["0.0 [0.0, 0.0], 20 pairs", "40.4 [20.0, 60.2], 96 pairs",
                                                     "35.0 [15.6, 54.9], 96 pairs"],
        ("neural-growing", (3,)): ["0.0 [0.0, 0.0], 5 pairs", "22.9 [-2.6, 55.1], 24 pairs", "21.7 [2.9, 47.0], 24 pairs"],
        ("neural-growing", (0, 1, 2, 3)): ["0.0 [0.0, 0.0], 20 pairs", "6.3 [-12.9, 25.6], 96 pairs",
                                           "26.3 [3.9, 48.7], 96 pairs"],
    }
    for (folder, seeds), lines in expected.items():
        assert script.main(_paired_with_scratch(results / folder, f"{folder}.sqlite", seeds)) == 0
        paired = [line.split(": ", 1)[1] for line in capsys.readouterr().out.splitlines() if "(paired)" in line]
        assert paired == lines, (folder, seeds)


def test_growing_baseline_splits_the_committed_tabular_chains_by_half(capsys):
    """docs/results/growing/README.md's tables: five seeds' chains against scratch.toml's agents
    of the same targets and keys, over all pairs and by half of the chain; the second half's
    gain less the first's is the difference of the two halves' mean paired gains."""
    import re

    script = _script("growing_baseline")
    folder = pathlib.Path(__file__).parents[1] / "docs/results/growing"
    assert script.main(_paired_with_scratch(folder, "growing.sqlite", range(5))) == 0
    lines = capsys.readouterr().out.splitlines()
    paired = [line.split(": ", 1)[1] for line in lines if "(paired)" in line]
    assert paired == ["0.0 [0.0, 0.0], 25 pairs", "-3.5 [-23.0, 13.9], 120 pairs", "20.1 [14.2, 26.1], 120 pairs"]
    halves = [line.strip() for line in lines if "half" in line]
    assert halves == ["agents 5-16 (first half): -26.5 [-62.8, 4.9], 60 pairs",
                      "agents 17-28 (second half): 19.5 [7.9, 31.3], 60 pairs",
                      "second half's gain minus the first's: 46.1 [12.4, 83.9]",
                      "agents 5-16 (first half): 14.4 [6.9, 22.0], 60 pairs",
                      "agents 17-28 (second half): 25.7 [17.0, 34.6], 60 pairs",
                      "second half's gain minus the first's: 11.3 [-0.1, 22.8]"]
    for chain in (halves[:3], halves[3:]):
        first, second, difference = (float(re.search(r": (-?[\d.]+) ", line).group(1)) for line in chain)
        assert difference == pytest.approx(second - first, abs=0.15)  # three roundings to 0.1


GROWING_TINY = """
name = "g"
episodes = 2
seed = 0
[growing]
start = 2
total = 4
rho = 1.0
[config]
num_critics = 2
critic_iterations = 1
batch_size = 32
buffer_size = 2000
"""


def test_growing_ablation_trains_the_chain_again_with_advisors_left_out(tmp_path, capsys, monkeypatch):
    """scripts/growing_ablation.py on a chain of 2 agents from scratch and 2 advised ones: the
    trapped runs are those that never reach the goal; each variant's advisors (scratch-001 taken
    as trapped); trained again, a variant with the stored advisors gives the stored rows and one
    with others does not; and a store whose rows the agents do not give again stops it, field
    by field."""
    import re
    import sqlite3

    from multiadvisor.cli import main
    from multiadvisor.learner.agent import load_agent

    script = _script("growing_ablation")
    study, db = tmp_path / "g.toml", tmp_path / "g.sqlite"
    study.write_text(GROWING_TINY)
    assert main(["study", "--file", str(study), "--db", str(db), "--out", str(tmp_path), "--no-report",
                 "--no-progress"]) == 0
    capsys.readouterr()
    chain_keys = ["growing-pool--rho=1.0-002", "growing-pool--rho=1.0-003"]
    free = tmp_path / "free.sqlite"
    with sqlite3.connect(db) as source, sqlite3.connect(free) as conn:
        source.backup(conn)
        never = {key for key, top in conn.execute('SELECT r.run_key, MAX(e."return") FROM runs r JOIN episodes e '
                                                  "ON e.run_id = r.id GROUP BY r.id") if top <= -500}
        conn.execute("UPDATE episodes SET \"return\" = -400 WHERE idx = 0 AND run_id = "
                     "(SELECT id FROM runs WHERE run_key = 'scratch-000')")  # it reaches the goal
    with script.ResultsStore.open_existing(db) as store:
        assert script._chain(store, db, "g", 0, "growing pool, rho=1.0")["trapped"] == never
    with script.ResultsStore.open_existing(free) as store:
        assert script._chain(store, free, "g", 0, "growing pool, rho=1.0")["trapped"] == never - {"scratch-000"}
    chain = script._chain
    monkeypatch.setattr(script, "_chain", lambda *args: {**chain(*args), "trapped": {"scratch-001"}})
    with script.ResultsStore.open_existing(db) as store:
        found = script._chain(store, db, "g", 0, "growing pool, rho=1.0")
        stored = store.episode_table([int(found["runs"][k]["id"]) for k in chain_keys])
    sets = {k: script._advisor_sets(found, found["runs"][k]) for k in chain_keys}
    assert sets[chain_keys[0]] == {"as stored": ("scratch-000", "scratch-001"),
                                   "without the trapped": ("scratch-000",),
                                   "from scratch and trapped only": ("scratch-000", "scratch-001")}
    assert sets[chain_keys[1]] == {"as stored": ("scratch-000", "scratch-001", chain_keys[0]),
                                   "without the trapped": ("scratch-000", chain_keys[0]),
                                   "from scratch and trapped only": ("scratch-000", "scratch-001")}
    tables = {k: load_agent(found["checkpoints"][k]).advice_table() for k in ("scratch-000", "scratch-001")}
    logs = script._train(found, chain_keys, "from scratch and trapped only", tables)
    assert all(np.array_equal(logs[0][f], stored[f][0]) for f in stored)  # agent 2's advisors as stored
    assert not all(np.array_equal(logs[1][f], stored[f][1]) for f in stored)  # agent 3 without its agent 2
    args = ["--study", "g", "--seed", "0", "--curve", "growing pool, rho=1.0", "--from-k", "2", "--n-boot", "200"]
    assert script.main([str(db), *args]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "seed 0: agents 002-003, trapped advisors: scratch-001"
    stuck = sum(key in never for key in chain_keys)
    assert re.fullmatch(rf"as stored: 2 agents, AUC {stored['return'].mean():.1f} \[-?[\d.]+, -?[\d.]+\], "
                        rf"{stuck} reach no goal", lines[1]), lines[1]
    assert [line.split(":")[0] for line in lines[2:]] == ["without the trapped", "from scratch and trapped only"]
    for field, change in (("bumps", "bumps = bumps + 1"), ("length", "length = length - 1"),
                          ("return", '"return" = "return" + 1')):
        other = tmp_path / f"other-{field}.sqlite"
        with sqlite3.connect(db) as source, sqlite3.connect(other) as conn:
            source.backup(conn)
            conn.execute(f"UPDATE episodes SET {change} WHERE idx = 1 AND run_id = "
                         f"(SELECT id FROM runs WHERE run_key = '{chain_keys[1]}')")
        with pytest.raises(SystemExit, match=f"do not give the store's '{field}' rows"):
            script.main([str(other), *args])


def test_same_rows_tells_apart_studies_of_one_name(tmp_path, capsys):
    """A store of two seeds' "growing" and a copy of one of them: matched by name alone the
    runs of both seeds interleaved, and 55 equal runs came out as 55 that differ."""
    from multiadvisor.experiments.store import ResultsStore

    def episodes(offset):
        length = np.arange(3) + 100
        return {"return": -np.arange(3, dtype=float) - offset, "length": length, "env_steps": np.cumsum(length),
                "bumps": np.zeros(3, int), "fallbacks": np.zeros(3, int), "correction_fallbacks": np.zeros(3, int)}

    run = {"run_key": "growing-000", "kind": "growing", "curve": "c", "curve_json": {}, "backend": "tabular",
           "config_json": {}, "seed": 1, "member_i": 1, "member_j": 2, "advisor_ids_json": [], "rho": None,
           "correction": True, "episodes": 3, "code_version": "x", "wall_s": 0.1}
    both, one = tmp_path / "both.sqlite", tmp_path / "one.sqlite"
    with ResultsStore(both) as store:
        for seed in (0, 1):
            store.record_run(store.ensure_study("growing", "p", "five_rooms", seed, {"d": 1}), run, episodes(seed))
    with ResultsStore(one) as store:
        store.record_run(store.ensure_study("growing", "p", "five_rooms", 0, {"d": 1}), run, episodes(0))
    same_rows = _script("same_rows")
    assert same_rows.main([str(one), str(both)]) == 0
    out = capsys.readouterr().out
    assert "growing (p, five_rooms, seed 0): 1 runs equal in every row, 0 differ" in out
    assert f"runs only in {one}: 0; only in {both}: 1" in out


def test_correction_effect_measures_the_actions_into_walls():
    """A uniform policy gives the walled moves their share of each cell's four; a policy on the
    optimal actions gives them nothing (it is uniform at the goal, where no action is taken,
    which is left out); the start cell (top left) has two walled moves."""
    from multiadvisor.envs import five_rooms
    from multiadvisor.envs.paths import optimal_policy

    correction_effect = _script("correction_effect")
    doors = (3, 17)
    moves = five_rooms.transition_table(doors)
    free = ~five_rooms.wall_mask(doors).reshape(-1)
    stays = (moves == np.arange(len(moves))[:, None]).sum(axis=1)
    assert stays[five_rooms.START_CELL] == 2 and stays[five_rooms.GOAL_CELL] > 0
    counted = free & (stays > 0) & (np.arange(len(moves)) != five_rooms.GOAL_CELL)  # no action at the goal
    uniform = np.full(moves.shape, 0.25, dtype=np.float32)
    assert correction_effect.into_walls(uniform, doors) == pytest.approx(stays[counted].mean() / 4)
    assert correction_effect.into_walls(np.asarray(optimal_policy(doors)), doors) == 0.0  # uniform at the goal


def test_correction_effect_counts_the_episodes_executed_alone():
    """Goal share over episodes; bumps over steps, not a mean of the episodes' rates."""
    correction_effect = _script("correction_effect")
    episodes = {"terminated": np.array([True, False, False, True]), "length": np.array([100, 500, 500, 50]),
                "bumps": np.array([10, 200, 100, 5]), "return": np.zeros(4)}
    goal, rate = correction_effect.executed_alone(episodes)
    assert goal == 0.5 and rate == pytest.approx(315 / 1150)


def test_correction_effect_pairs_the_two_curves_and_reads_their_agents(tmp_path, capsys):
    """On a smoke Figure 9: every pair shares its advice (the difference exactly 0), shares lie
    in [0, 1], and a curve without its twin is refused by name."""
    from multiadvisor.experiments import stats
    from multiadvisor.experiments.runner import StudyRunner
    from multiadvisor.experiments.store import ResultsStore
    from multiadvisor.families import get_family

    correction_effect = _script("correction_effect")
    db = tmp_path / "fig9.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig9")
    with ResultsStore.open_existing(db) as store:
        advisors = {r["curve_json"]["n_advisors"] for r in store.runs(kind="advised")}
    assert len(advisors) == 1
    assert correction_effect.main([str(db), "--study", "fig9", "--advisors", str(advisors.pop()), "--n-boot", "200"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["pairs"] == 2 and summary["measures"]["advice on the path"]["difference"] == [0.0, 0.0, 0.0]
    assert summary["measures"]["advice into walls"]["difference"] == [0.0, 0.0, 0.0]
    for name, measure in summary["measures"].items():
        if measure["pairs"]:  # a split without such cells in any run has none
            assert 0.0 <= measure["with"] <= 1.0 and 0.0 <= measure["without"] <= 1.0, name
    with pytest.raises(SystemExit, match="no pair of runs with 4 advisors at rho = 1.0"):
        correction_effect.main([str(db), "--study", "fig9", "--advisors", "4"])

    # --windows: the episode rows only, each window's bumps a step against the rows by hand
    advisors_of_fig9 = summary["advisors"]
    n = str(advisors_of_fig9)
    assert correction_effect.main([str(db), "--study", "fig9", "--advisors", n, "--windows", "2", "--n-boot", "200"]) == 0
    windows = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["windows"]
    with ResultsStore.open_existing(db) as store:
        runs = [r for r in store.runs(kind="advised") if r["curve_json"]["n_advisors"] == advisors_of_fig9
                and r["rho"] == 1.0]
        ep = {flag: store.episode_table([r["id"] for r in sorted(runs, key=lambda r: r["run_key"].rsplit("-", 1)[-1])
                                         if bool(r["correction"]) == flag]) for flag in (True, False)}
    width = ep[True]["return"].shape[1]
    half = round(width / 2)
    assert [w["episodes"] for w in windows["bumps a step"]] == [[1, half], [half + 1, width]]
    family = get_family("five_rooms")
    for w, (lo, hi) in enumerate(((0, half), (half, width))):
        by_hand = {
            "bumps a step": {flag: ep[flag]["bumps"][:, lo:hi].sum(1) / np.maximum(1, ep[flag]["length"][:, lo:hi].sum(1))
                             for flag in (True, False)},
            "goal reached": {flag: np.asarray(family.episode_success(ep[flag]["return"], ep[flag]["length"]),
                                              dtype=float)[:, lo:hi].mean(1) for flag in (True, False)},
            "mean return": {flag: ep[flag]["return"][:, lo:hi].mean(1) for flag in (True, False)},
        }
        for name, values in by_hand.items():
            got = windows[name][w]
            assert got["with"] == pytest.approx(values[True].mean()), name
            assert got["without"] == pytest.approx(values[False].mean()), name
            # the interval is that of run r with the correction against run r without it
            assert got["difference"] == pytest.approx(list(stats.paired_bootstrap_difference(
                values[True], values[False], n_boot=200))), name
    with pytest.raises(SystemExit, match="cannot make"):
        correction_effect.main([str(db), "--study", "fig9", "--advisors", n, "--windows", str(width + 1)])


@pytest.fixture
def early(monkeypatch):
    """scripts/correction_early.py, which imports its sibling correction_effect.py."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    return _script("correction_early")


def test_correction_early_measures_a_step_by_hand(early):
    """At a corner (two actions into walls): the executed, actor and advice mass on both, the
    critics' greedy actions, Eq. 6's weight of each and Gamma's mass as each curve learns it,
    against a hand computation; where pi_L . pi_E = 0 the weight is the fallback's 1."""
    from multiadvisor.envs import five_rooms

    doors = (3, 7)
    moves = five_rooms.transition_table(doors)
    stays = moves == np.arange(moves.shape[0])[:, None]
    cell, other = (int(c) for c in np.flatnonzero(stays.sum(1) == 2)[:2])  # two corners
    walls, frees = np.flatnonzero(stays[cell]), np.flatnonzero(~stays[cell])
    advice = np.full((moves.shape[0], 4), 0.25, np.float32)
    advice[cell] = 0.4
    advice[cell, walls] = 0.1
    advice[other] = [0.0, 0.5, 0.5, 0.0]
    actor = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
    q = np.zeros((2, 4), np.float32)
    q[0, walls[1]] = 1.0  # critic 0's greedy action bumps, critic 1's moves
    q[1, frees[0]] = 2.0
    probes = {"obs": np.array([[cell]]), "actor": actor[None, None], "q": q[None, None], "episode": np.array([[0]]),
              "action": np.array([[walls[0]]])}
    got = early.step_measures(probes, 0, advice, doors, eps=1e-6, correction=True, episodes=1)
    plain = early.step_measures(probes, 0, advice, doors, eps=1e-6, correction=False, episodes=1)
    product = actor * advice[cell]
    agreement = product.sum()
    w_wall, w_free = agreement / (0.1 + 1e-6), agreement / (0.4 + 1e-6)
    by_hand = {
        "expected bumps a step": product[walls].sum() / agreement,
        "actor into walls": actor[walls].sum(),
        "advice into walls": 0.2,
        "greedy into walls": 0.5,
        "greedy into walls, tried there": 0.0,  # the first step: nothing tried before it
        "greedy into walls, never tried there": 0.5,
        "actions into walls tried there": 0.0,
        "times taken there, actions into walls": 0.0,
        "Q^A into walls less moves": ((1.0 - 0.0) / 2 + (0.0 - 2.0 / 2)) / 2,  # critic 0, critic 1
        "corrected Gamma into walls": w_wall / 2,
        "Gamma into walls, as learned": w_wall / 2,
        "advice of the greedy action": 0.25,
        "Eq. 6 weight of the greedy action": (w_wall + w_free) / 2,
        "Eq. 6 weight, greedy bumps": w_wall,
        "Eq. 6 weight, greedy moves": w_free,
    }
    # no greedy action into a wall taken there before: the mean of its times over no entries
    assert got["times taken there, greedy into walls tried"][1].tolist() == [0]
    assert set(by_hand) | {"times taken there, greedy into walls tried"} == set(early.MEASURES[1:])
    for name, value in by_hand.items():
        total, count = got[name]
        assert total[0] / count[0] == pytest.approx(value, rel=1e-5), name
        total, count = plain[name]  # without the correction its Gamma is the plain one
        assert total[0] / count[0] == pytest.approx(0.5 if name == "Gamma into walls, as learned" else value,
                                                    rel=1e-5), name
    probes.update(obs=np.array([[other]]), actor=np.array([[[0.5, 0.0, 0.0, 0.5]]], np.float32))
    total, count = early.step_measures(probes, 0, advice, doors, eps=1e-6, correction=True, episodes=1)[
        "Eq. 6 weight of the greedy action"]
    assert total[0] / count[0] == 1.0  # the actor and the advice share no action


def test_correction_early_counts_the_actions_tried_before_each_step(early):
    """At a corner visited four times: an action counts as tried at a step once the run took it
    there at an earlier step of its episodes; the critics' greedy actions into walls are split
    by it, and the share of the corner's two wall actions tried follows it."""
    from multiadvisor.envs import five_rooms

    doors = (3, 7)
    moves = five_rooms.transition_table(doors)
    stays = moves == np.arange(moves.shape[0])[:, None]
    cell = int(np.flatnonzero(stays.sum(1) == 2)[0])
    walls, frees = np.flatnonzero(stays[cell]), np.flatnonzero(~stays[cell])
    q = np.zeros((4, 2, 4), np.float32)
    q[:, 0, walls[0]] = 1.0  # critic 0's greedy action: the first wall, critic 1's: the second
    q[:, 1, walls[1]] = 1.0
    probes = {"obs": np.full((4, 1), cell), "actor": np.full((4, 1, 4), 0.25, np.float32), "q": q[:, None],
              "episode": np.array([[0], [0], [1], [2]]), "action": np.array([[walls[0]], [frees[0]], [walls[1]], [frees[1]]])}
    advice = np.full((moves.shape[0], 4), 0.25, np.float32)
    got = early.step_measures(probes, 0, advice, doors, eps=1e-6, correction=True, episodes=2)
    share = {name: got[name][0] / got[name][1] for name in
             ("greedy into walls, tried there", "greedy into walls, never tried there", "actions into walls tried there")}
    np.testing.assert_allclose(share["greedy into walls, tried there"], [0.0, 0.5, 0.5, 1.0])
    np.testing.assert_allclose(share["greedy into walls, never tried there"], [1.0, 0.5, 0.5, 0.0])
    np.testing.assert_allclose(share["actions into walls tried there"], [0.0, 0.5, 0.5, 1.0])
    free = int(np.flatnonzero(stays.sum(1) == 0)[0])  # a cell with no wall: no Q^A gap to read
    open_cell = dict(probes, obs=np.full((4, 1), free))
    assert early.step_measures(open_cell, 0, advice, doors, eps=1e-6, correction=True,
                               episodes=2)["Q^A into walls less moves"][1].sum() == 0
    # step 2 (episode 1) is past the run's 1 episode: its action is not counted as tried
    one = early.step_measures(probes, 0, advice, doors, eps=1e-6, correction=True, episodes=1)
    np.testing.assert_allclose(one["actions into walls tried there"][0] / one["actions into walls tried there"][1],
                               [0.0, 0.5, 0.5, 0.5])
    # how many times: at step 3 the corner's first wall was taken once (step 0), the second
    # once (step 2); the critic choosing the first at step 1 reads 1, as both at step 3
    times = {name: got[name][0] / np.maximum(got[name][1], 1) for name in
             ("times taken there, greedy into walls tried", "times taken there, actions into walls")}
    np.testing.assert_allclose(times["times taken there, actions into walls"], [0.0, 0.5, 0.5, 1.0])
    np.testing.assert_allclose(times["times taken there, greedy into walls tried"], [0.0, 1.0, 1.0, 1.0])
    assert got["times taken there, greedy into walls tried"][1].tolist() == [0, 1, 1, 2]
    # a state taken again: counts of earlier takes, not whether; the steps past the run's end not at all
    obs, action = np.array([5, 5, 6, 5, 5, 5]), np.array([1, 1, 1, 3, 1, 2])
    np.testing.assert_array_equal(early.taken_before(obs, action, np.ones(6, bool), 4),
                                  [[0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 2, 0, 0], [0, 2, 0, 1], [0, 3, 0, 1]])
    np.testing.assert_array_equal(early.taken_before(obs, action, np.array([1, 1, 1, 1, 0, 0], bool), 4)[5],
                                  [0, 2, 0, 1])


def test_correction_early_reads_the_agent_before_each_step(early):
    """Step t's reading is the agent and state before step t: its critics' Q^A (not Q^B) and its
    actor at its state, at steps 0 and 1, and each episode's steps read are its length."""
    import jax
    import jax.numpy as jnp

    from multiadvisor.envs import five_rooms
    from multiadvisor.experiments.executors import trainer_for
    from multiadvisor.families import get_family
    from multiadvisor.learner.config import BDPIConfig
    from multiadvisor.learner.train import uniform_advice

    family = get_family("five_rooms")
    trainer = trainer_for(family, BDPIConfig(num_critics=2, critic_iterations=2, batch_size=32, buffer_size=600),
                          2, True)  # a ring of 600 slots wraps within the run's up to 1 000 steps
    keys = jnp.stack([jax.random.key(3)])
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[None], family.params(family.member_from_columns(3, 7)))
    advice = uniform_advice(family.num_observations, family.num_actions)[None]
    probes, log = early.traced_training(trainer, keys, params, advice)
    carry = jax.vmap(trainer.init)(keys, params, advice)
    learner = trainer.learner
    for t in (0, 1):
        obs = carry.obs[0]
        q_a = [learner.critic.apply(jax.tree_util.tree_map(lambda x: x[0, c], carry.agent.critics.q_a), obs[None])[0]
               for c in range(2)]
        assert probes["obs"][t, 0] == obs
        np.testing.assert_array_equal(probes["q"][t, 0], np.stack(q_a))
        actor = learner.actor_probabilities(jax.tree_util.tree_map(lambda x: x[0], carry.agent), obs[None])[0]
        np.testing.assert_array_equal(probes["actor"][t, 0], actor)
        carry = jax.vmap(trainer.step)(carry)
    early.check_steps(probes["episode"][:, 0], log, 0)
    assert np.bincount(probes["episode"][:, 0])[:2].tolist() == log["length"][0].tolist()
    # the action read at each step is the one taken: it moves the agent from its state to the next
    obs, action, episode = probes["obs"][:, 0], probes["action"][:, 0], probes["episode"][:, 0]
    within = np.flatnonzero((episode[:-1] == episode[1:]) & (episode[1:] < 2))  # the next step in the same episode
    assert within.size > 500 and np.unique(action[within]).size == 4
    moves = five_rooms.transition_table((3, 7))
    np.testing.assert_array_equal(moves[obs[within], action[within]], obs[within + 1])
    assert log["length"][0].sum() > 600  # the actions were read past the ring's first pass
    small = trainer_for(family, BDPIConfig(num_critics=2, critic_iterations=2, batch_size=32, buffer_size=400), 2, True)
    with pytest.raises(SystemExit, match="chunks of 500 steps outrun the replay buffer's 400 slots"):
        early.traced_training(small, keys, params, advice)
    with pytest.raises(SystemExit, match="steps read an episode"):
        early.check_steps(probes["episode"][:, 0] + 1, log, 0)  # each step put in the next episode


def test_correction_early_trains_the_stored_runs_again(tmp_path, capsys, early):
    """On a smoke Figure 9 (tables: numbers that do not depend on the batch): the runs trained
    again give the store's episodes and bumps in every window, the shares lie in [0, 1], and a
    missing advisor is named."""
    from multiadvisor.experiments.runner import StudyRunner
    from multiadvisor.experiments.store import ResultsStore

    db = tmp_path / "fig9.sqlite"
    with StudyRunner(db, "smoke", seed=0, progress=False) as runner:
        runner.run("fig9")
    with ResultsStore.open_existing(db) as store:
        runs = [r for r in store.runs(kind="advised") if r["rho"] == 1.0]
        (n,) = {r["curve_json"]["n_advisors"] for r in runs}
        ordered = sorted(runs, key=lambda r: (r["run_key"].rsplit("-", 1)[-1], not r["correction"]))
        ep = store.episode_table([r["id"] for r in ordered])
    args = [str(db), "--study", "fig9", "--advisors", str(n), "--n-boot", "200"]
    assert early.main(args + ["--windows", "2", "--windows", "4"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["pairs"] == 2 and summary["episodes"] == ep["bumps"].shape[1] == 4
    assert summary["leading episodes equal to the store's"] == [4, 4, 4, 4]  # tables: the stored runs
    bumps = summary["measures"]["bumps a step"]
    assert [w["episodes"] for w in bumps] == [[1, 2], [3, 4], [1, 1], [2, 2], [3, 3], [4, 4]]
    for window in bumps:
        lo, hi = window["episodes"][0] - 1, window["episodes"][1]
        rate = ep["bumps"][:, lo:hi].sum(1) / np.maximum(1, ep["length"][:, lo:hi].sum(1))
        assert window["with"] == pytest.approx(rate[0::2].mean()) and window["without"] == pytest.approx(rate[1::2].mean())
    for name in early.MEASURES[1:8] + ("advice of the greedy action",):
        for window in summary["measures"][name]:
            assert 0.0 <= window["with"] <= 1.0 and 0.0 <= window["without"] <= 1.0, name
    with pytest.raises(SystemExit, match="cannot make 5 windows"):
        early.main(args + ["--windows", "5"])
    with ResultsStore.open_existing(db) as store:
        advisor = runs[0]["advisor_ids_json"][0]
        (path,) = [pathlib.Path(a["path"]) for a in store.agents() if a["run_id"] == advisor]
    (path if path.is_absolute() else db.parent / path).unlink()
    with pytest.raises(SystemExit, match=f"advisor run {advisor} is missing"):
        early.main(args)


def test_correction_early_pools_each_window_over_its_steps(early):
    """A window's measure is its steps' sum over their count (finished steps, episode past the
    last, left out); its bumps a step are the log's bumps over its steps."""
    episode = np.array([0, 0, 1, 1, 1, 2])  # the last step is after the run's 2 episodes
    per_step = {name: (np.arange(6.0), np.ones(6)) for name in early.MEASURES[1:]}
    per_step["episode"] = episode
    per_step["Eq. 6 weight, greedy bumps"] = (np.array([2.0, 0.0, 0.0, 3.0, 1.0, 9.0]), np.array([1, 0, 0, 2, 1, 1]))
    log = {"bumps": np.array([[3, 1]]), "length": np.array([[2, 3]])}
    got = early.windowed(per_step, log, 0, np.array([0, 1, 2]))
    assert got["advice into walls"] == [0.5, 3.0]
    assert got["Eq. 6 weight, greedy bumps"] == [2.0, 4.0 / 3.0]
    assert got["bumps a step"] == [1.5, 1.0 / 3.0]
    per_step["Eq. 6 weight, greedy bumps"] = (np.zeros(6), np.zeros(6))
    assert np.isnan(early.windowed(per_step, log, 0, np.array([0, 2]))["Eq. 6 weight, greedy bumps"][0])


def test_correction_early_counts_the_leading_episodes_equal_to_the_store(early):
    """Episodes equal in every field, counted up to the first that differs in any."""
    log = {"return": np.array([[-500.0, -500.0, 20.0], [1.0, 2.0, 3.0]], np.float32),
           "bumps": np.array([[4, 5, 6], [0, 0, 0]], np.int32)}
    stored = {"return": np.array([-500.0, -500.0, 20.0]), "bumps": np.array([4, 7, 6])}
    assert early.leading_equal(log, 0, stored) == 1  # the bumps of episode 2 differ
    assert early.leading_equal(log, 0, {"return": stored["return"]}) == 3
    assert early.leading_equal(log, 1, {"return": np.array([1.0, 2.0, 3.5])}) == 2


def test_interval_check_judges_with_students_t_by_hand():
    """Paired: the differences 1, 2, 3, 4 have mean 2.5 and sd 1.2910, t(0.975, 3) = 3.1824:
    2.5 -/+ 2.0543. Welch's for two samples of equal size and variance is the pooled t: 4
    degrees of freedom, t(0.975, 4) = 2.7764, half width 2.7764 sqrt(2/3)."""
    check = _script("interval_check")
    diff, low, high = check.t_interval(np.array([1.0, 2.0, 3.0, 4.0]), np.zeros(4), True, 0.95)
    assert (diff, low, high) == pytest.approx((2.5, 2.5 - 2.05426, 2.5 + 2.05426), abs=1e-4)
    diff, low, high = check.t_interval(np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 4.0]), False, 0.95)
    assert (diff, low, high) == pytest.approx((-1.0, -1.0 - 2.26696, -1.0 + 2.26696), abs=1e-4)
    assert np.isnan(check.t_interval(np.array([1.0]), np.array([0.0]), True, 0.95)[1])  # one pair: no interval
    assert check.t_outcome(0.1, 2.0) == "holds" and check.t_outcome(-2.0, -0.1) == "contradicted"
    assert check.t_outcome(-1.0, 1.0) == "not shown" and check.t_outcome(np.nan, np.nan) == "not shown"


def test_interval_check_judges_every_comparison_of_a_report_again(tmp_path, capsys):
    """Claim 5 of a store whose runs differ by 200 with noise of 10: shown by both rules; the
    same runs with equal means: by neither."""
    from test_report import fig9_store

    check = _script("interval_check")
    for means, shown in (((-100.0, -300.0), 1), ((-200.0, -200.0), 0)):
        db = fig9_store(tmp_path / f"r{shown}.db", *means, same_noise=not shown)
        assert check.main([str(db)]) == 0
        summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert summary["counts"]["claims"] == {"judged": 1, "shown by the report": shown, "shown by t": shown,
                                               "shown by both": shown}
        assert summary["differ"] == []
