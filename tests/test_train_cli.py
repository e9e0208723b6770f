"""``multiadvisor train`` in-process: short real runs write a loadable checkpoint and the
per-episode CSV; an advised run reads the first run's agent; bad input exits 2 with a
clear message."""

from __future__ import annotations

import csv
import os
import re
import shutil

import numpy as np
import pytest

from multiadvisor.cli import main
from multiadvisor.learner import load_agent

HEADER = ["episode", "return", "length", "env_steps", "bumps", "fallbacks", "correction_fallbacks"]
EPISODES = 3  # an untrained agent's episodes are truncated at 500 steps: 1500 steps


def _train(*extra: str) -> int:
    return main(["train", "--episodes", str(EPISODES), "--no-progress", *extra])


def _read_csv(path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], [dict(zip(rows[0], row)) for row in rows[1:]]


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("train")
    out, log = folder / "agent.npz", folder / "episodes.csv"
    assert _train("--doors", "3,20", "--seed", "0", "--out", str(out), "--log", str(log)) == 0
    return out, log


def test_writes_the_csv_with_the_header_and_one_row_per_episode(first_run):
    _, log = first_run
    header, rows = _read_csv(log)
    assert header == HEADER
    assert [int(r["episode"]) for r in rows] == [1, 2, 3]
    assert [int(r["length"]) for r in rows] == [500, 500, 500]
    assert [float(r["return"]) for r in rows] == [-500.0, -500.0, -500.0]
    assert [int(r["env_steps"]) for r in rows] == [500, 1000, 1500]
    assert all(0 < int(r["bumps"]) < 500 for r in rows)


def test_writes_a_loadable_checkpoint(first_run):
    out, _ = first_run
    agent = load_agent(out)
    assert (agent.doors, agent.episodes, agent.seed, agent.family) == ((3, 20), EPISODES, 0, "five_rooms")
    assert agent.config.backend == "tabular" and not agent.has_critics
    table = agent.advice_table()
    assert table.shape == (812, 4)
    np.testing.assert_allclose(table.sum(axis=1), 1.0, rtol=1e-5)
    assert sorted(p.name for p in out.parent.iterdir()) == ["agent.npz", "episodes.csv"]  # no temporary files


def test_an_advised_run_reads_the_first_agent(first_run, tmp_path, capsys):
    advisor, _ = first_run
    out, log = tmp_path / "advised.npz", tmp_path / "advised.csv"
    assert _train("--doors", "5,5", "--advisors", str(advisor), "--rho", "0.8", "--out", str(out), "--log", str(log)) == 0
    captured = capsys.readouterr()
    assert "warning" not in captured.err and f"wrote {out}" in captured.out
    assert load_agent(out).doors == (5, 5)
    assert len(_read_csv(log)[1]) == EPISODES
    # An advisor trained on the target's own doors is allowed, with a warning.
    assert _train("--doors", "3,20", "--advisors", f"{advisor},{advisor}", "--out", str(tmp_path / "home.npz")) == 0
    err = capsys.readouterr().err
    assert "was trained on the target task" in err
    assert f"warning: advisor {advisor} is given more than once" in err  # the same file twice: weighed twice
    assert _train("--doors", "5,5", "--rho", "0.5", "--out", str(out)) == 0
    assert "warning: --rho 0.5 has no effect without --advisors" in capsys.readouterr().err


def test_the_advice_and_the_correction_reach_the_training(first_run, tmp_path):
    """The same seed and doors: the advisor's table changes what the agent learns, and so does
    --no-correction under that (non-uniform) advice; neither is only read and checked."""
    advisor, _ = first_run
    actors = {}
    for name, extra in (("plain", []), ("advised", ["--advisors", str(advisor), "--rho", "0.8"]),
                        ("uncorrected", ["--advisors", str(advisor), "--rho", "0.8", "--no-correction"])):
        out = tmp_path / f"{name}.npz"
        assert _train("--doors", "5,5", "--seed", "1", "--out", str(out), *extra) == 0
        actors[name] = np.asarray(load_agent(out).actor)
    assert np.abs(actors["advised"] - actors["plain"]).max() > 1e-3
    assert np.abs(actors["uncorrected"] - actors["advised"]).max() > 1e-3


def test_the_original_bdpis_choices_reach_the_agents_configuration(tmp_path, capsys):
    """--truncation reaches a table's config; the networks' options are refused for a table,
    which would record them and use neither."""
    out = tmp_path / "terminal.npz"
    assert main(["train", "--doors", "3,20", "--episodes", "1", "--truncation", "terminal",
                 "--out", str(out), "--no-progress"]) == 0
    config = load_agent(out).config
    assert (config.truncation, config.actor_adam_scale, config.init) == ("terminal", 1.0, "glorot")
    for flag, value in (("--actor-adam-scale", "0.5"), ("--init", "torch"), ("--no-network-biases", None)):
        assert main(["train", "--doors", "3,20", "--episodes", "1", flag, *([value] if value else []),
                     "--out", str(tmp_path / "n.npz"), "--no-progress"]) == 2
        assert f"{flag} applies to the neural backend only" in capsys.readouterr().err
    assert not (tmp_path / "n.npz").exists()


def test_an_agent_of_another_task_is_not_replaced(first_run, tmp_path, capsys):
    """--out naming another task's agent (an advisor of other runs, say) is refused before
    training; the same task's agent is a run started again, and is replaced."""
    advisor, _ = first_run
    out = tmp_path / "a.npz"
    out.write_bytes(advisor.read_bytes())
    assert _train("--doors", "3,4", "--out", str(out)) == 2
    assert f"--out {out} holds an agent of another task (five_rooms member 98, doors (3, 20))" in capsys.readouterr().err
    assert out.read_bytes() == advisor.read_bytes()
    assert _train("--doors", "3,20", "--seed", "1", "--out", str(out)) == 0
    assert load_agent(out).seed == 1


def test_options_without_effect_are_named(tmp_path, capsys):
    out = tmp_path / "a.npz"
    assert main(["train", "--doors", "3,20", "--episodes", "1", "--checkpoint", str(tmp_path / "s.npz"),
                 "--no-resume", "--out", str(out), "--no-progress"]) == 2
    assert "--checkpoint names the resumable state, which --no-resume turns off" in capsys.readouterr().err
    assert main(["train", "--doors", "3,20", "--episodes", "1", "--no-correction", "--out", str(out),
                 "--no-progress"]) == 0
    assert "warning: --no-correction has no effect without --advisors" in capsys.readouterr().err


def test_help_lists_the_flags(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["train", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for flag in ("--doors", "--advisors", "--rho", "--no-correction", "--out", "--log", "--backend",
                 "--init", "--truncation", "--actor-adam-scale", "--no-network-biases"):
        assert flag in text


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--doors", "3,40"], "doors must be a pair"),
        (["--doors", "three"], "doors must be written 'i,j'"),
        (["--rho", "1.5"], r"--rho must lie in \[0, 1\]"),
        (["--episodes", "0"], "--episodes must be a positive integer"),
        (["--backend", "forest"], "backend must be one of"),
        (["--truncation", "end"], "truncation must be one of"),
        (["--init", "zeros"], "init must be one of"),
        (["--actor-adam-scale", "0"], "actor_adam_scale must be positive"),
        (["--advisors", "MISSING"], "advisor file not found: .*missing.npz"),
        (["--advisors", "GARBAGE"], "garbage.npz: not a multiadvisor checkpoint"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(extra, message, tmp_path, capsys):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a checkpoint")
    replace = {"MISSING": str(tmp_path / "missing.npz"), "GARBAGE": str(garbage)}
    extra = [replace.get(x, x) for x in extra]
    args = {"--doors": "1,2", "--episodes": str(EPISODES), "--out": str(tmp_path / "agent.npz")}
    args.update(zip(extra[::2], extra[1::2]))
    code = main(["train", "--no-progress", *(x for pair in args.items() for x in pair)])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("multiadvisor train: error: ")
    assert re.search(message, err), err
    assert not (tmp_path / "agent.npz").exists()


def test_train_takes_a_member_of_another_family(tmp_path, capsys):
    """--family offices --member K trains an office with the fused loop; its checkpoint
    records the family and member, and Five Rooms agents are refused as its advisors."""
    out = tmp_path / "office.npz"
    assert main(["train", "--family", "offices", "--member", "24", "--episodes", "3", "--out", str(out),
                 "--no-progress"]) == 0
    agent = load_agent(out)
    assert (agent.family, agent.member, agent.doors, agent.num_observations) == ("offices", 24, None, 256)
    five = tmp_path / "five.npz"
    assert main(["train", "--doors", "3,20", "--episodes", "1", "--out", str(five), "--no-progress"]) == 0
    assert load_agent(five).member == 3 * 26 + 20
    capsys.readouterr()
    assert main(["train", "--family", "offices", "--member", "25", "--advisors", str(five), "--episodes", "1",
                 "--out", str(tmp_path / "x.npz"), "--no-progress"]) == 2
    assert "not an agent of the offices family" in capsys.readouterr().err
    assert main(["train", "--family", "offices", "--doors", "1,2", "--out", str(tmp_path / "y.npz")]) == 2
    assert "--doors is for Five Rooms" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "z.npz")]) == 2
    assert "give the target task" in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--out", "--log", "--checkpoint"])
def test_an_output_naming_an_advisor_is_refused_before_training(first_run, tmp_path, capsys, flag):
    advisor = tmp_path / "advisor.npz"
    shutil.copy(first_run[0], advisor)
    before = advisor.read_bytes()
    args = {"--doors": "5,5", "--advisors": str(advisor), "--out": str(tmp_path / "b.npz"), flag: str(advisor)}
    assert _train(*(x for pair in args.items() for x in pair)) == 2
    assert f"{flag} and advisor {advisor} name the same file" in capsys.readouterr().err
    assert advisor.read_bytes() == before  # the advisor is neither overwritten nor turned into a CSV
    assert os.listdir(tmp_path) == ["advisor.npz"]


@pytest.mark.parametrize("bad", [np.nan, np.inf, -0.25])
def test_an_advisor_whose_actor_is_not_probabilities_is_named(first_run, tmp_path, capsys, bad):
    saved = dict(np.load(first_run[0], allow_pickle=False))
    actor = saved["actor"].copy()
    actor[7, 1] = bad
    path = tmp_path / "broken.npz"
    np.savez(path, **{**saved, "actor": actor})  # a damaged file: Agent.save refuses to write it
    assert _train("--doors", "5,5", "--advisors", f"{first_run[0]},{path}", "--out", str(tmp_path / "b.npz")) == 2
    err = capsys.readouterr().err
    assert f"{path}: its actor must hold finite, non-negative probabilities" in err, err
    assert not (tmp_path / "b.npz").exists()


@pytest.mark.parametrize("flag", ["--out", "--log"])
def test_an_existing_file_of_another_kind_is_not_replaced(tmp_path, capsys, flag):
    """A results store (or any file train did not write) named as an output is refused before
    training, unchanged; train's own files of an earlier start are replaced."""
    store = tmp_path / "results.sqlite"
    store.write_bytes(b"SQLite format 3\x00" + bytes(100))
    before = store.read_bytes()
    args = {"--doors": "5,5", "--out": str(tmp_path / "a.npz"), "--log": str(tmp_path / "a.csv"), flag: str(store)}
    assert _train(*(x for pair in args.items() for x in pair)) == 2
    err = capsys.readouterr().err
    what = "cannot be read as an agent checkpoint (not a multiadvisor checkpoint" if flag == "--out" else "is not an episode CSV"
    assert f"{flag} {store} exists and {what}" in err and "give another" in err and err.count(str(store)) == 1
    assert store.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["results.sqlite"]


def test_a_run_started_again_replaces_its_own_files(first_run, tmp_path):
    out, log = tmp_path / "agent.npz", tmp_path / "episodes.csv"
    shutil.copy(first_run[0], out)
    shutil.copy(first_run[1], log)
    assert main(["train", "--episodes", "1", "--no-progress", "--doors", "3,20", "--out", str(out),
                 "--log", str(log)]) == 0
    assert load_agent(out).episodes == 1 and len(_read_csv(log)[1]) == 1
    (tmp_path / "made.npz").touch()  # empty files made beforehand (mktemp) hold nothing to lose
    (tmp_path / "made.csv").touch()
    assert main(["train", "--episodes", "1", "--no-progress", "--doors", "3,20", "--out", str(tmp_path / "made.npz"),
                 "--log", str(tmp_path / "made.csv")]) == 0
    assert load_agent(tmp_path / "made.npz").episodes == 1


def test_the_progress_bar_shows_the_steps_of_every_chunk(tmp_path, capsys):
    """Before its first chunk the bar says it compiles; after each chunk (500 steps) it shows the
    steps taken, so a neural run whose episodes take minutes still shows it is working."""
    out = tmp_path / "p.npz"
    assert main(["train", "--doors", "3,20", "--episodes", "2", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "compiling" in err and "steps=500" in err and "steps=1000" in err
