"""Commands refuse output paths they cannot write, and other bad input, before they compute
or write anything: exit code 2, a message naming the problem, nothing written."""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re
import sqlite3
import types

import pytest

from multiadvisor import _paths
from multiadvisor.cli import main

HORIZON_STORE = pathlib.Path(__file__).resolve().parents[1] / "docs" / "results" / "neural-horizon" / "neural-horizon.sqlite"
#: a folder where no file can be created, even by root
NEEDS_PROC = pytest.mark.skipif(not pathlib.Path("/proc/self").is_dir(), reason="needs Linux's /proc")


@pytest.fixture
def place(tmp_path, monkeypatch):
    """A working folder holding a plain file ``afile``, empty folders ``dir`` and ``dir.png`` and
    a symbolic link to nothing, ``dangling``."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("not a folder\n")
    (tmp_path / "dangling").symlink_to("nowhere/at/all")
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir.png").mkdir()
    return tmp_path


def _listing(folder: pathlib.Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--doors", "12,12", "--out", "afile/x.npz"], r"--out afile/x.npz: .*afile is a file, not a folder"),
        (["train", "--doors", "12,12", "--out", "dir"], "--out dir is a directory"),
        (["train", "--doors", "12,12", "--out", "a.npz", "--log", "afile/e.csv"], "--log afile/e.csv: .*is a file"),
        (["train", "--doors", "12,12", "--out", "s.npz", "--log", "s.npz"], "--out and --log name the same file"),
        (["train", "--doors", "12,12", "--out", "s.npz", "--checkpoint", "./s.npz"], "--out and --checkpoint name the same file"),
        (["train", "--doors", "12,12", "--out", "a.npz", "--seed", str(2**64)], r"--seed must be an integer in 0 \.\. 2\*\*32 - 1"),
        (["study", "fig3", "--profile", "smoke", "--db", "s.sqlite", "--seed", "-3"], r"--seed must be an integer in 0 \.\. 2\*\*32 - 1, got -3"),
        (["pool", "--size", "2", "--profile", "smoke", "--db", "s.sqlite", "--seed", str(10**20)], r"--seed must be an integer in 0 \.\. 2\*\*32 - 1"),
        (["main", "--out", "m", "--seed", "-1"], r"--seed must be an integer in 0 \.\. 2\*\*32 - 1"),
        (["train", "--doors", "12,12", "--out", "a.npz", "--advisors", "dir"], "advisor dir is a directory"),
        (["train", "--doors", "12,12", "--out", "a.npz", "--actor-adam-scale", "inf"], "actor_adam_scale must be positive and finite"),
        (["train", "--family", "multiadvisor.families.base:TaskFamily", "--member", "1", "--out", "a.npz"],
         "cannot make task family .*abstract"),
        (["train", "--family", ":", "--member", "1", "--out", "a.npz"], "written package.module:ClassName"),
        (["pool", "--db", "afile/r.sqlite", "--size", "2"], "afile/r.sqlite: .*afile is a file, not a folder"),
        (["pool", "--db", "p.sqlite", "--size", "0"], "--size must be at least 1"),
        (["study", "growing", "--pool-size", "3", "--profile", "smoke", "--db", "g.sqlite"],
         "--pool-size sets the pool that advises the figures' runs; the growing pool"),
        (["pool", "--db", "p.sqlite", "--size", "677"], r"--size must be at most 676 \(the five_rooms family's members\)"),
        pytest.param(["pool", "--db", "/proc/x.sqlite", "--size", "2"], r"/proc/x\.sqlite: cannot create a file in /proc",
                     marks=NEEDS_PROC),
        pytest.param(["train", "--doors", "12,12", "--episodes", "1", "--out", "/proc/agent.npz"],
                     r"--out /proc/agent\.npz: cannot create a file in /proc", marks=NEEDS_PROC),
        (["study", "fig3", "--profile", "smoke", "--db", "s.sqlite", "--out", "afile"], "--out afile is a file; give a folder"),
        pytest.param(["study", "fig3", "--profile", "smoke", "--db", "s.sqlite", "--out", "/proc/self"],
                     r"--out /proc/self: cannot create a file in /proc/self", marks=NEEDS_PROC),
        pytest.param(["report", "--db", str(HORIZON_STORE), "--out", "/proc/new"],
                     r"--out /proc/new: cannot create a file in /proc", marks=NEEDS_PROC),
        (["study", "fig3", "--profile", "smoke", "--db", "s.sqlite", "--out", "dangling"],
         r"--out dangling is a symbolic link to nothing \(nowhere/at/all\)"),
        (["report", "--db", str(HORIZON_STORE), "--out", "afile"], "--out afile is a file; give a folder"),
        (["report", "--db", str(HORIZON_STORE), "--out", "afile/r"], "--out afile/r: .*afile is a file"),
        (["export", "--db", str(HORIZON_STORE), "--out", "dir", "--overwrite"], "--out dir is a directory"),
        (["entropy", "--db"], "--db names no results store"),
        (["entropy", "--db", str(HORIZON_STORE), "--no-backfill", "--out", "afile"], "--out afile is a file"),
        (["render", "--out", "dir.png"], "--out dir.png is a directory"),
        (["render", "--out", ""], "--out was given an empty path"),
        (["render", "--out", "dir"], "--out dir is a directory; give a file name"),  # not dir.png beside it
        (["render", "--office", "1000", "--out", "o.png"], r"--office must be an integer in 0\.\.999; got 1000"),
        (["pool", "--db", "p.sqlite", "--size", "1", "--profile", "neural", "--backend", "tabular"],
         "the neural profile is made for the neural backend, not tabular"),
        (["study", "fig5", "--profile", "smoke", "--db", "s.sqlite", "--num-cpus", "2", "--max-retries", "1"],
         "--max-retries, --num-cpus are for --executor ray; the local executor takes no options"),
        (["zero-shot", "--db", "dir"], "dir: is a directory, not a results database"),
        (["entropy", "--db", "dir"], "dir: is a directory, not a results database"),
        (["render", "--sheet", "3", "--seed", "-1", "--out", "s.png"], "--seed must be >= 0"),
        (["main", "--profile", "bogus", "--out", "m"], "unknown profile 'bogus'"),
        (["main", "--out", "afile"], "--out afile is a file"),
        (["horizon", "--runs", "", "--db", "h.sqlite"], "unknown horizon run\\(s\\) ''"),
        (["horizon", "--estimate", "--estimate-steps", "-5"], "--estimate-steps must be at least 1"),
        (["study", "--db", "s.sqlite"], r"no study given: name a built-in study \(fig3, .*\) or give --file PATH\.toml"),
        (["study", "fig3", "--file", "x.toml", "--db", "s.sqlite"], r"or give --file, not both"),
        # a file option's value ending with "/" names a folder (tyro's Path would drop the "/")
        (["train", "--doors", "12,12", "--out", "agents/"], "--out agents/ ends with a separator and so names a "
         "folder; --out takes a file: give its name too, as in agents/NAME"),
        (["train", "--doors", "12,12", "--out", "a.npz", "--log=logs/"], "--log logs/ ends with a separator"),
        (["render", "--sheet", "2", "--out", "pics/"], "--out pics/ ends with a separator"),
        (["pool", "--db", "stores/", "--size", "2"], "--db stores/ ends with a separator"),
        (["entropy", "--db", str(HORIZON_STORE), "more/"], "--db more/ ends with a separator"),
        # an empty path would be read as ".", the current folder, and written into
        (["study", "fig3", "--profile", "smoke", "--db", "s.sqlite", "--out", ""], "--out was given an empty path"),
        (["train", "--doors", "12,12", "--out="], "--out was given an empty path; give a name"),
        (["entropy", "--db", str(HORIZON_STORE), ""], "--db was given an empty path"),
    ],
)
def test_refused_before_anything_is_written(place, capsys, argv, message):
    before = _listing(place)
    assert main([*argv, *(["--no-progress"] if argv[0] in ("train", "pool", "study", "main", "horizon") else [])]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"multiadvisor {argv[0]}: error: "), err
    assert re.search(message, err), err
    assert _listing(place) == before  # nothing created, nothing replaced
    assert (place / "afile").read_text() == "not a folder\n"


def test_folder_options_take_a_separator_and_values_are_told_from_options():
    """--out of the commands that write several files is a folder, and "/" is no more than its
    end; only the values of a file option are read (a positional study name, another option's)."""
    from multiadvisor.cli import folder_as_file
    from multiadvisor.commands import entropy, report, study, train

    assert folder_as_file(study, ["fig3", "--out", "figures/", "--db", "s.sqlite"]) is None
    assert folder_as_file(report, ["--db", "s.sqlite", "--out=r/"]) is None
    assert folder_as_file(study, ["--db", "s.sqlite", "fig3/"]) is None  # one value: fig3/ is the study's
    assert folder_as_file(study, ["--file=a/", "fig3"]) == ("--file", "a/")
    assert folder_as_file(entropy, ["--db", "a.sqlite", "b.sqlite", "c/", "--out", "e/"]) == ("--db", "c/")
    assert folder_as_file(train, ["--advisors", "pool/", "--out", "x.npz"]) is None  # --advisors is not a Path
    assert folder_as_file(train, ["--checkpoint", "c.npz", "--out", "x.npz", "--log", "l/"]) == ("--log", "l/")
    @dataclasses.dataclass(frozen=True)
    class Args:
        log_file: pathlib.Path
        seed: int = 0

    command = types.SimpleNamespace(Args=Args)  # tyro takes --log_file for --log-file
    assert folder_as_file(command, ["--seed", "3/", "--log_file", "l/"]) == ("--log-file", "l/")
    assert folder_as_file(train, ["--out", "agents/", "--help"]) is None  # the help is shown


def test_episode_logs_larger_than_the_device_are_refused_before_compiling(place, capsys, monkeypatch):
    from multiadvisor.learner import drive

    have = drive.memory_bytes()  # this machine's, read (None only where nothing tells it)
    assert have is None or have > 2**28
    monkeypatch.setattr(drive, "memory_bytes", lambda: 2**20)  # 1 MiB; 24 bytes an episode
    drive.check_log_fits(1, 1, 2**20 // 48)  # half the memory exactly: allowed
    with pytest.raises(ValueError, match=r"^2 agent\(s\) x 21846 episodes: .* of a device's 0\.0 GiB, more than half"):
        drive.check_log_fits(2, 2, 2**20 // 48 + 1)
    with pytest.raises(ValueError, match=r"^1 agent\(s\) \(padded to 8 for the devices\) x 3000 episodes"):
        drive.check_log_fits(1, 8, 3000)
    assert main(["train", "--doors", "12,12", "--episodes", "30000", "--out", "a.npz", "--no-progress"]) == 2
    assert "1 agent(s) x 30000 episodes: their episode logs alone take" in capsys.readouterr().err
    assert _listing(place) == ["afile", "dangling", "dir", "dir.png"]


def test_the_memory_is_the_smaller_of_the_machine_and_the_container(tmp_path, monkeypatch):
    from multiadvisor.learner import drive

    limit, unlimited = tmp_path / "memory.max", tmp_path / "limit_in_bytes"
    limit.write_text("1048576\n")
    unlimited.write_text("9223372036854771712\n")  # cgroup v1's "no limit"
    monkeypatch.setattr(drive, "CGROUP_LIMITS", (str(limit), str(unlimited), str(tmp_path / "absent")))
    assert drive.memory_bytes() == 2**20
    limit.write_text("max\n")  # cgroup v2's "no limit"
    machine = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert drive.memory_bytes() == machine


def test_a_study_file_that_is_not_utf8_is_named(place, capsys):
    (place / "bad.toml").write_bytes(b"name = \"x\"\n\xff\xfe\n")
    assert main(["study", "--file", "bad.toml", "--db", "s.sqlite", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "is not UTF-8 text" in err
    assert not (place / "s.sqlite").exists()


def test_render_writes_where_it_says(place, capsys):
    """A name without a suffix gets ".png", as matplotlib saves it, and the message says so."""
    assert main(["render", "--out", "picture"]) == 0
    assert "wrote picture.png" in capsys.readouterr().out
    assert (place / "picture.png").stat().st_size > 1000 and not (place / "picture").exists()
    assert main(["render", "--out", "shot."]) == 0 and (place / "shot.png").is_file()


def test_the_checks_by_hand(tmp_path):
    (tmp_path / "f").write_text("x")
    _paths.check_output_file(tmp_path / "new" / "deeper" / "a.npz", "--out")  # folders to be made: fine
    _paths.check_output_folder(tmp_path / "new", "--out")
    with pytest.raises(ValueError, match=r"^--out .*f/g/a\.npz: .*f is a file, not a folder$"):
        _paths.check_output_file(tmp_path / "f" / "g" / "a.npz", "--out")
    with pytest.raises(ValueError, match="is a file; give a folder"):
        _paths.check_output_folder(tmp_path / "f")
    _paths.check_output_files({"--out": tmp_path / "a", "--log": None, "--checkpoint": tmp_path / "b"})
    with pytest.raises(ValueError, match="--out and --log name the same file"):
        _paths.check_output_files({"--out": tmp_path / "a", "--log": tmp_path / "x" / ".." / "a"})


def test_output_files_are_probed_and_written_under_short_temporary_names(tmp_path, monkeypatch):
    long = tmp_path / ("a" * 250 + ".npz")  # 254 bytes: valid, but not with a suffix of 22 characters
    _paths.check_output_file(long, "--out")
    assert os.listdir(tmp_path) == []  # the probe leaves nothing
    with _paths.atomic_write(long) as handle:
        handle.write(b"x")
    assert long.read_bytes() == b"x" and os.listdir(tmp_path) == [long.name]

    def fail(descriptor):
        raise OSError(5, "Input/output error")  # as os.fsync raises it: naming no file

    monkeypatch.setattr(os, "fsync", fail)
    target = tmp_path / "b.npz"
    with pytest.raises(OSError, match="Input/output error") as raised:
        with _paths.atomic_write(target) as handle:
            handle.write(b"x")
    assert raised.value.filename == str(target)  # the file asked for, not the temporary
    assert os.listdir(tmp_path) == [long.name]


@NEEDS_PROC
def test_a_folder_where_no_file_can_be_made_is_found_by_the_check():
    with pytest.raises(ValueError, match=r"^--out /proc/x\.npz: cannot create a file in /proc \("):
        _paths.check_output_file(pathlib.Path("/proc/x.npz"), "--out")
    with pytest.raises(ValueError, match=r"^--out /proc/new/x\.npz: cannot create a file in /proc \("):
        _paths.check_output_file(pathlib.Path("/proc/new/x.npz"), "--out")  # the nearest folder that exists


@pytest.mark.parametrize("error, shown", [
    (OSError(28, "No space left on device", "out/x.csv"), True),  # names its file: the user's to fix
    (sqlite3.DatabaseError("file is not a database"), True),
    (OSError("a failure naming no file"), False),  # a defect: its traceback stays
    (sqlite3.IntegrityError("UNIQUE constraint failed"), False),
])
def test_the_cli_shows_file_errors_and_keeps_defects_tracebacks(monkeypatch, capsys, error, shown):
    import multiadvisor.commands.export as export

    def fail(args):
        raise error

    monkeypatch.setattr(export, "run", fail)
    argv = ["export", "--db", "x.sqlite", "--out", "y.csv"]
    if shown:
        assert main(argv) == 2
        named = "x.sqlite: " if isinstance(error, sqlite3.DatabaseError) else ""  # the command's store
        assert capsys.readouterr().err == f"multiadvisor export: error: {named}{error}\n"
    else:
        with pytest.raises(type(error)):
            main(argv)


@pytest.mark.parametrize("damage, message", [
    ("UPDATE runs SET curve_json = '[1' WHERE id = (SELECT MIN(id) FROM runs)",
     r"column curve_json of the row with id \d+ is not valid JSON .*the store is damaged"),
    ("DROP TABLE episodes", "no such table: episodes"),
])
def test_a_damaged_store_is_named_with_what_is_wrong(place, capsys, damage, message):
    import shutil
    import sqlite3

    shutil.copy(HORIZON_STORE, place / "h.sqlite")
    with sqlite3.connect(place / "h.sqlite") as conn:
        conn.execute(damage)
    conn.close()
    assert main(["export", "--db", "h.sqlite", "--out", "e.csv"]) == 2
    err = capsys.readouterr().err
    assert re.search(r"^multiadvisor export: error: h\.sqlite: " + message, err), err
    assert not (place / "e.csv").exists()


def test_a_temporary_file_left_by_a_killed_write_is_removed_by_a_later_write(tmp_path, monkeypatch):
    """kill -9 during a write leaves its temporary beside the file; nothing removed them."""
    import time

    monkeypatch.setattr(_paths, "_SWEPT", set())
    stale, fresh, other = tmp_path / ".0123abcd.tmp", tmp_path / ".89abcdef.tmp", tmp_path / ".notes.tmp"
    for path in (stale, fresh, other):
        path.write_bytes(b"half a checkpoint")
    old = time.time() - _paths.STALE_TEMPORARY_S - 60
    for path in (stale, other):
        os.utime(path, (old, old))
    _paths.write_text(tmp_path / "report.md", "one")
    assert not stale.exists() and fresh.exists() and other.exists()  # another's write, and a name not ours, stay
    os.utime(fresh, (old, old))
    _paths.write_text(tmp_path / "report.md", "two")  # once a folder per process
    assert fresh.exists() and (tmp_path / "report.md").read_text() == "two"
    assert _paths.remove_stale_temporaries(tmp_path / "elsewhere") == 0
