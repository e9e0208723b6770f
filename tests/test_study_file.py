"""Study files: the format's expansion rules, its checks (each names the field and the file,
and nothing is created), the built-in figures as files, and a file study run for real."""

import json
import pathlib
import shutil
import sqlite3
import subprocess
import sys

import pytest

from multiadvisor.cli import main
from multiadvisor.experiments.definitions import FIGURES
from multiadvisor.experiments.runner import plan_figure, plan_pool
from multiadvisor.experiments.study_file import StudyFileError, load_study_file

TINY = """
name = "tiny"
episodes = 3
seed = 2
[pool]
size = 5
episodes = 3
[config]
num_critics = 2
critic_iterations = 1
batch_size = 32
buffer_size = 2000
[[curve]]
advisors = 0
runs = 2
[[curve]]
rho = [1.0, 0.9]
advisors = [1, 5]
correction = [true, false]
runs = 2
"""


def _write(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_lists_expand_to_their_product_first_field_outermost(tmp_path):
    study = load_study_file(_write(tmp_path, TINY))
    labels = [c.role for c in study.curves]
    assert labels == [
        "no advice",
        "1 advisor, rho=1.0", "1 advisor, rho=1.0, no correction",
        "5 advisors, rho=1.0", "5 advisors, rho=1.0, no correction",
        "1 advisor, rho=0.9", "1 advisor, rho=0.9, no correction",
        "5 advisors, rho=0.9", "5 advisors, rho=0.9, no correction",
    ]
    assert study.profile.pool_size == 5 and study.profile.episodes == 3 and study.seed == 2
    assert dict(study.profile.config_overrides) == {"num_critics": 2, "critic_iterations": 1, "batch_size": 32,
                                                    "buffer_size": 2000}
    assert study.profile.name == "tiny"  # the store key of its pool, by default its name


def test_builtin_figures_are_the_papers_curves():
    assert [c.role for c in FIGURES["fig5"]] == [
        f"{n} advisor{'s' if n > 1 else ''}, rho={rho}" for n in (100, 4, 1) for rho in (1.0, 0.8)]
    assert [(c.role, c.paper_runs) for c in FIGURES["fig3"]] == [
        ("no advice", 100), ("50 advisors, rho=1.0", 25), ("50 advisors, rho=0.8", 25), ("50 advisors, rho=0.7", 25)]
    assert [c.role for c in FIGURES["fig9"]] == [
        "100 advisors, rho=1.0", "100 advisors, rho=1.0, no correction",
        "100 advisors, rho=0.8", "100 advisors, rho=0.8, no correction"]
    rho_map = FIGURES["rho-map"]
    assert len(rho_map) == 1 + 9 * 5 * 2 and all(c.paper_runs == 10 for c in rho_map)
    assert {c.rho for c in rho_map if c.rho is not None} == {1.0, 0.9999, 0.999, 0.99, 0.95, 0.9, 0.8, 0.7, 0.5}


def test_curves_of_a_file_study_are_paired(tmp_path):
    study = load_study_file(_write(tmp_path, TINY))
    pool = plan_pool(study.profile, study.seed)
    specs = plan_figure(study.name, study.profile, study.seed, pool, curves=study.curves)
    by_run = {}
    for spec in specs:
        by_run.setdefault(spec.run_key[-3:], set()).add((spec.member, spec.seed))
    assert all(len(v) == 1 for v in by_run.values())  # run r: one target and one key on every curve
    five = {s.advisors for s in specs if len(s.advisors) == 5}
    assert five == {tuple(p.run_key for p in pool)}


BAD = [
    ("colour = 1\n", "colour"),
    ("[[curve]]\nadvisors = 1\nrho = 1.5\nruns = 2\n", "curve[2].rho"),
    ("[[curve]]\nadvisors = [1, 4]\nrho = [0.9, -0.1]\nruns = 2\n", "curve[2].rho"),
    ("[[curve]]\nadvisors = 6\nrho = 0.9\nruns = 2\n", "curve[2].advisors"),
    ("[[curve]]\nadvisors = 1\nrho = 0.9\nruns = 0\n", "curve[2].runs"),
    ("[[curve]]\nadvisors = 1\nrho = 0.9\nruns = 100000000000\n", "curve[2].runs"),  # planning it would take 745 GiB
    ("[[curve]]\nadvisors = 1\nrho = 0.9\nruns = 2\nshade = 3\n", "curve[2].shade"),
    ("[[curve]]\nadvisors = 1\nruns = 2\n", "curve[2].rho"),
    ("[[curve]]\nadvisors = 1\nrho = nan\nruns = 2\n", "curve[2].rho"),
    ("[[curve]]\nadvisors = 1\nrho = true\nruns = 2\n", "curve[2].rho"),
    ("[[curve]]\nadvisors = 1\nrho = \"0.9\"\nruns = 2\n", "curve[2].rho"),
    ("[[curve]]\nadvisors = 0\nrho = 0.9\nruns = 2\n", "curve[2].rho"),
    ("[[curve]]\nadvisors = 0\nruns = 2\n", "curve[2]"),  # repeats curve[1]
    ("[[curve]]\nadvisors = 1\nrho = 0.9\nruns = [2, 3]\n", "curve[2].runs"),
    ("[[curve]]\nadvisors = [1, 1]\nrho = 0.9\nruns = 2\n", "curve[2]"),  # the same curve twice
]


@pytest.mark.parametrize("extra, field", BAD)
def test_bad_curves_are_refused_naming_the_field_and_the_file(tmp_path, extra, field):
    base = 'name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n'
    text = extra + base if not extra.startswith("[[") else base + extra
    path = _write(tmp_path, text)
    with pytest.raises(StudyFileError) as error:
        load_study_file(path)
    assert error.value.field == field
    assert str(path) in str(error.value) and field in str(error.value)


@pytest.mark.parametrize("text, field", [
    ('name = "s"\nepisodes = 3\nfamily = "no_such_family"\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n',
     "family"),
    ('name = "s"\nepisodes = 3\n[config]\ncritics = 2\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n',
     "config.critics"),
    ('name = "s"\nepisodes = 3\n[config]\ndiscount = 2.0\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n',
     "config.discount"),
    ('name = "s"\nepisodes = 3\n[config]\ncritic_lr = "0.5"\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n',
     "config.critic_lr"),
    ('name = "s"\nepisodes = 3\n[config]\ncritic_lr = true\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n',
     "config.critic_lr"),
    ('name = "pool"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n', "name"),
    ('name = "s"\nepisodes = 3\n[growing]\nstart = 2\ntotal = 4\nrho = [0.5, 0.9, 0.50]\n', "growing.rho"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[growing]\nstart = 2\ntotal = 4\nrho = 0.9\n', "pool"),
    ('name = "s"\nepisodes = 0\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n', "episodes"),
    # a name that begins with '.' would make its figures hidden files ("._return.png")
    ('name = "."\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n', "name"),
    ('name = "s"\nprofile = ".p"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n', "profile"),
    # an int32 count on the device: the runs once failed one by one, and the store kept the definition
    ('name = "s"\nepisodes = 10000000000000\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n', "episodes"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\nepisodes = 2147483648\n[[curve]]\nadvisors = 0\nruns = 1\n',
     "pool.episodes"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 676\n[[curve]]\nadvisors = 0\nruns = 1\n', "pool.size"),
    ('name = "s"\nseed = 4294967296\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n', "seed"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[config]\nbuffer_size = 100000000000\n[[curve]]\nadvisors = 0\n'
     'runs = 1\n', "config.buffer_size"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\ncolour = 2\n[[curve]]\nadvisors = 0\nruns = 1\n', "pool.colour"),
    ('name = "s"\nepisodes = 3\n[[curve]]\nadvisors = 0\nruns = 1\n', "pool"),
    ('name = "s"\nepisodes = 3\n[growing]\nstart = 2\ntotal = 2\nrho = 0.9\n', "growing.total"),
    ('name = "s"\nepisodes = 3\nbackend = "lookup"\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n',
     "backend"),
    ('name = "s"\nepisodes = [\n', "file"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n[[curve]]\nadvisors = 2\nrho = 1.0\n'
     'runs = 1\n[[compare]]\na = { advisors = 4, rho = 1.0 }\nb = { advisors = 0 }\n', "compare[1].a"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n[[curve]]\nadvisors = 2\nrho = 1.0\n'
     'runs = 1\n[[compare]]\na = { advisors = 2, rho = 1.0 }\nb = { advisors = 0 }\nmetric = "median"\n', "compare[1].metric"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n[[curve]]\nadvisors = 2\nrho = 1.0\n'
     'runs = 1\n[[compare]]\na = { advisors = 2, rho = 1.0 }\nb = { advisors = 0 }\nquantity = "length"\n',
     "compare[1].quantity"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n[[curve]]\nadvisors = 2\nrho = 1.0\n'
     'runs = 1\n[[compare]]\na = { advisors = 2, rho = 1.0 }\nb = { advisors = 0 }\nquantity = "bumps per step"\n'
     'metric = "jumpstart"\n', "compare[1].metric"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 2\nrho = 1.0\nruns = 1\n[[compare]]\n'
     'a = { advisors = 2, rho = 1.0 }\nb = { advisors = 2, rho = 1.0 }\n', "compare[1].b"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 2\nrho = 1.0\nruns = 1\n[[compare]]\n'
     'a = 2\nb = { advisors = 0 }\n', "compare[1].a"),
    ('name = "s"\nepisodes = 3\n[growing]\nstart = 2\ntotal = 4\nrho = 0.9\n[[compare]]\na = { advisors = 0 }\n', "compare"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n[[curve]]\nadvisors = 2\nrho = 1.0\n'
     'runs = 1\n[[compare]]\na = { advisors = 2, rho = 1.0 }\nb = { advisors = 0, rho = 0.5 }\n', "compare[1].b.rho"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n[[curve]]\nadvisors = 2\nrho = 1.0\n'
     'runs = 1\n[[compare]]\na = { advisors = 2 }\nb = { advisors = 0 }\n', "compare[1].a.rho"),
    ('name = "s"\nepisodes = 3\n[pool]\nsize = 5\n[[curve]]\nadvisors = 0\nruns = 1\n[[curve]]\nadvisors = 2\nrho = 1.0\n'
     'runs = 1\n[[compare]]\na = { advisors = 2, rho = 1.0 }\nb = { advisors = 0 }\n[[compare]]\n'
     'a = { advisors = 2, rho = 1.0 }\nb = { advisors = 0 }\n', "compare[2]"),
])
def test_bad_study_fields_are_refused(tmp_path, text, field):
    path = _write(tmp_path, text)
    with pytest.raises(StudyFileError) as error:
        load_study_file(path)
    assert error.value.field == field and str(path) in str(error.value)


def test_parallel_agents_and_its_old_spelling(tmp_path, capsys):
    """``parallel_agents`` sets the agents trained side by side; the old top-level
    ``batch_size`` still does, with a deprecation message; [config] batch_size stays the
    learner's batch of transitions."""
    study = load_study_file(_write(tmp_path, "parallel_agents = 5\n" + TINY))
    assert study.profile.parallel_agents == 5 and dict(study.profile.config_overrides)["batch_size"] == 32
    assert "Deprecation" not in capsys.readouterr().err
    old = load_study_file(_write(tmp_path, "batch_size = 5\n" + TINY, "old.toml"))
    assert old.profile == study.profile
    err = capsys.readouterr().err
    assert "DeprecationWarning" in err and "old.toml" in err and "parallel_agents" in err
    assert load_study_file(_write(tmp_path, TINY, "default.toml")).profile.parallel_agents == 64
    with pytest.raises(StudyFileError) as error:
        load_study_file(_write(tmp_path, "batch_size = 5\nparallel_agents = 4\n" + TINY, "both.toml"))
    assert error.value.field == "batch_size"


def test_stored_definitions_keep_the_key_studies_were_recorded_with():
    """A study's definition stores the profile's parallel agents under ``batch_size``, as the
    committed stores hold it, so that they resume."""
    import json
    import pathlib

    from multiadvisor.experiments.definitions import get_profile

    stored = sqlite3.connect(pathlib.Path(__file__).resolve().parents[1] / "docs/results/paper.sqlite")
    try:
        rows = stored.execute("SELECT definition_json FROM studies WHERE name = 'fig3' AND profile = 'paper'").fetchall()
    finally:
        stored.close()
    assert rows and json.loads(rows[0][0])["profile"] == json.loads(json.dumps(get_profile("paper").definition()))
    assert "parallel_agents" not in get_profile("paper").definition()


def test_the_old_batch_size_option_still_runs_with_a_deprecation_message(tmp_path, capsys):
    db = tmp_path / "results.sqlite"
    args = ["study", "fig3", "--profile", "smoke", "--db", str(db), "--no-progress", "--no-report"]
    assert main([*args, "--batch-size", "0"]) == 2
    err = capsys.readouterr().err
    assert "DeprecationWarning" in err and "--parallel-agents" in err and "at least 1" in err
    assert main([*args, "--batch-size", "4", "--parallel-agents", "5"]) == 2
    assert "disagree" in capsys.readouterr().err
    assert not db.exists()


def test_a_bad_file_runs_nothing_and_creates_no_store(tmp_path, capsys):
    path = _write(tmp_path, TINY.replace("rho = [1.0, 0.9]", "rho = [1.0, 1.2]"))
    db = tmp_path / "results.sqlite"
    assert main(["study", "--file", str(path), "--db", str(db), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert "rho" in capsys.readouterr().err
    assert not db.exists() and not (tmp_path / "out").exists()
    # options that a study file sets itself are refused beside it, even at their defaults
    good = _write(tmp_path, TINY.replace("seed = 2", 'seed = 2\nfamily = "offices"'), "offices.toml")
    for option, problem in ((["--profile", "quick"], "--profile applies to built-in studies"),
                            (["--family", "five_rooms"], "--family five_rooms disagrees with the study file")):
        assert main(["study", "--file", str(good), "--db", str(db), "--no-progress", *option]) == 2
        assert problem in capsys.readouterr().err
    assert not db.exists()


def test_a_file_study_runs_every_expanded_curve(tmp_path, capsys):
    path = _write(tmp_path, TINY.replace("advisors = [1, 5]", "advisors = [1, 5]").replace("[true, false]", "false"))
    db = tmp_path / "results.sqlite"
    args = ["study", "--file", str(path), "--db", str(db), "--out", str(tmp_path / "out"), "--no-progress"]
    assert main(args) == 0
    with sqlite3.connect(db) as conn:
        rows = conn.execute("SELECT s.name, s.profile, r.curve, r.rho, r.correction, COUNT(*), SUM(r.episodes) "
                            "FROM runs r JOIN studies s ON s.id = r.study_id GROUP BY 1, 2, 3 ORDER BY 1, 3").fetchall()
        episodes = conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0]
    assert rows[0] == ("pool", "tiny", "pool (no advice)", None, 1, 5, 15)
    advised = {r[2]: r[3:] for r in rows[1:]}
    assert advised == {
        "no advice": (None, 1, 2, 6),
        "1 advisor, rho=1.0, no correction": (1.0, 0, 2, 6),
        "1 advisor, rho=0.9, no correction": (0.9, 0, 2, 6),
        "5 advisors, rho=1.0, no correction": (1.0, 0, 2, 6),
        "5 advisors, rho=0.9, no correction": (0.9, 0, 2, 6),
    }
    assert episodes == 15 + 5 * 2 * 3
    assert (tmp_path / "out" / "report.md").exists()
    assert main(args) == 0  # run again: everything is recorded, nothing runs twice
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 5 + 10
    # [[compare]] tables added afterwards: the runs stand (what is compared is not what is
    # computed), and the report checks each as a claim's comparison
    path.write_text(path.read_text() + '[[compare]]\na = { advisors = 5, rho = 0.9, correction = false }\n'
                    'b = { advisors = 0 }\nmetric = "long_run"\n')
    assert load_study_file(path).comparisons[0].a == "5 advisors, rho=0.9, no correction"
    assert main(args) == 0
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 5 + 10
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    (study,) = [s for s in report["studies"] if s["name"] == "tiny"]
    (compared,) = study["comparisons"]
    assert (compared["a"], compared["b"], compared["metric"]) == ("5 advisors, rho=0.9, no correction", "no advice",
                                                                  "long_run")
    assert compared["outcome"] in ("holds", "contradicted", "not shown") and compared["paired"]
    md = (tmp_path / "out" / "report.md").read_text()
    assert compared["A"]["runs"] == 2 and "| 5 advisors, rho=0.9, no correction > no advice | long_run |" in md
    # none of the paper's figure studies in the store: one line for its claims, not five empty ones
    assert "Not run: none of their studies (fig3, fig5, fig7, fig9) is in this results store; its own " \
           "comparisons follow." in md
    assert "## Claim" not in md and "**Not run**" not in md
    assert [c["verdict"] for c in report["claims"]] == ["not run"] * 5  # the JSON keeps every claim
    # the store without its agents (as committed): the report is written, the advice maps skipped
    shutil.rmtree(tmp_path / "results-agents")
    capsys.readouterr()
    assert main(args) == 0
    assert "advice map 'many' not drawn" in capsys.readouterr().err
    assert (tmp_path / "out" / "report.md").exists()


def test_a_comparison_names_its_quantity_and_is_stored_with_it(tmp_path):
    """``quantity`` defaults to the return; "bumps" is kept on the comparison and in its
    ``dataclasses.asdict``, the form the runner stores in the study's definition for the report."""
    import dataclasses

    study = load_study_file(_write(tmp_path, TINY + '[[compare]]\na = { advisors = 1, rho = 1.0 }\nb = { advisors = 0 }\n'
                                   'quantity = "bumps"\n[[compare]]\na = { advisors = 5, rho = 1.0 }\n'
                                   'b = { advisors = 0 }\n'))
    assert [(c.quantity, c.metric) for c in study.comparisons] == [("bumps", "auc"), ("return", "auc")]
    assert dataclasses.asdict(study.comparisons[0])["quantity"] == "bumps"


def test_each_process_reports_its_own_comparisons(tmp_path):
    """[[compare]] tables do not identify a study: two files that differ only there share it,
    and each runner stores its own set again before its report (store_comparisons)."""
    from multiadvisor.experiments.runner import StudyRunner
    from multiadvisor.experiments.store import ResultsStore

    first = load_study_file(_write(tmp_path, TINY + '[[compare]]\na = { advisors = 1, rho = 1.0 }\nb = { advisors = 0 }\n'))
    second = load_study_file(_write(tmp_path, TINY + '[[compare]]\na = { advisors = 5, rho = 1.0 }\nb = { advisors = 0 }\n',
                                    "other.toml"))
    db = tmp_path / "s.sqlite"

    def runner(study):
        return StudyRunner(db, study.profile, study.seed, study.backend, progress=False, studies=study.studies,
                           comparisons={study.name: study.comparisons})

    def stored():
        with ResultsStore.open_existing(db) as store:
            (row,) = [s for s in store.studies() if s["name"] == "tiny"]
            return row["id"], [c["a"] for c in row["definition_json"]["comparisons"]]

    with runner(first) as a, runner(second) as b:
        a.store_comparisons("tiny")
        assert stored()[1] == ["1 advisor, rho=1.0"]
        b.store_comparisons("tiny")  # another process, the same study
        study_id, _ = stored()
        assert stored()[1] == ["5 advisors, rho=1.0"]
        a.store_comparisons("tiny")  # what write_study_report does before the first one's report
        assert stored() == (study_id, ["1 advisor, rho=1.0"])


def test_study_files_and_claims_are_read_without_jax():
    """Checking a study file (rho included) starts no JAX: study_file, claims and the
    configuration share ``config.check_rho`` with the equations."""
    script = ("import sys\n"
              "import multiadvisor.experiments.study_file, multiadvisor.experiments.claims\n"
              "from multiadvisor.learner.config import check_rho\n"
              "assert check_rho(0.5) == 0.5\n"
              "print(sorted(m for m in sys.modules if m == 'jax' or m.startswith('jax.')))\n")
    found = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert found.stdout.strip() == "[]"


def test_a_file_resumes_with_another_parallel_agents(tmp_path, capsys):
    """How many agents are vmapped together changes no number: a file run again with another
    ``parallel_agents`` computes nothing new; another episode count is still refused."""
    db = tmp_path / "results.sqlite"
    args = ["study", "--file", str(_write(tmp_path, TINY)), "--db", str(db), "--no-report", "--no-progress"]
    assert main(args) == 0
    with sqlite3.connect(db) as conn:
        before = conn.execute("SELECT COUNT(*), MAX(id) FROM runs").fetchone()
    wider = _write(tmp_path, "parallel_agents = 3\n" + TINY, "wider.toml")
    assert main(["study", "--file", str(wider), "--db", str(db), "--no-report", "--no-progress"]) == 0
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT COUNT(*), MAX(id) FROM runs").fetchone() == before
        (definition,) = conn.execute("SELECT definition_json FROM studies WHERE name = 'tiny'").fetchone()
    assert json.loads(definition)["profile"]["batch_size"] == 3  # the latest is kept
    longer = _write(tmp_path, TINY.replace("episodes = 3\nseed", "episodes = 4\nseed"), "longer.toml")
    capsys.readouterr()
    assert main(["study", "--file", str(longer), "--db", str(db), "--no-report", "--no-progress"]) == 2
    assert "profile.episodes: stored 3, given 4" in capsys.readouterr().err


@pytest.mark.parametrize("path", sorted((pathlib.Path(__file__).resolve().parents[1] / "docs" / "results").glob("*/*.toml")),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_the_committed_study_files_still_parse(path):
    """Each study file under docs/results/ is the exact input of a committed result: it must
    still be read as it was, every curve and comparison in it."""
    study, text = load_study_file(path), path.read_text()
    # a [[curve]] table of lists is several curves; a growing pool has none
    assert (len(study.curves) if study.curves else 0) >= text.count("[[curve]]")
    assert (study.curves is None) == ("[growing]" in text) and study.profile.episodes >= 1
    assert len(study.comparisons) == text.count("[[compare]]")


def test_a_family_of_one_member_is_told_its_pool_would_leave_no_target(tmp_path, monkeypatch):
    """Not "pool.size: must be at most 0": the family's size is the reason."""
    (tmp_path / "single_family.py").write_text(
        "from multiadvisor.families.frozen_lake import FrozenLakeFamily\n\n"
        "class Single(FrozenLakeFamily):\n"
        "    def __init__(self):\n"
        "        super().__init__(num_members=1)\n"
        "        self.name = 'single_lake'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    path = tmp_path / "s.toml"
    path.write_text('name = "s"\nfamily = "single_family:Single"\nepisodes = 3\n[pool]\nsize = 1\n'
                    '[[curve]]\nadvisors = 0\nruns = 1\n')
    with pytest.raises(StudyFileError, match=r"s\.toml: pool: the single_lake family has 1 member: a pool of "
                                             r"advisors leaves no target to advise"):
        load_study_file(path)
