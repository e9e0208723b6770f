"""``python -m multiadvisor`` is the console script: run in a subprocess, it prints the same
usage, runs a command, and exits with the command's code (0, or 2 for bad input)."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import multiadvisor
from multiadvisor.cli import COMMANDS

REPO = pathlib.Path(multiadvisor.__file__).resolve().parents[1]


def _python_m(*args: str, cwd: pathlib.Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.run([sys.executable, "-m", "multiadvisor", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_help_lists_every_command(tmp_path):
    done = _python_m("--help", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: multiadvisor COMMAND [ARGS...]")
    for name in COMMANDS:
        assert f"\n  {name} " in done.stdout


def test_a_command_runs_and_writes_its_file(tmp_path):
    done = _python_m("render", "--doors", "3,20", "--path", "--out", "doors.png", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "doors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "doors.png" in done.stdout


def test_bad_input_exits_2_with_the_commands_message(tmp_path):
    done = _python_m("render", "--doors", "26,0", "--out", "x.png", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.startswith("multiadvisor render: error: doors must be a pair")
    assert "Traceback" not in done.stderr and not (tmp_path / "x.png").exists()
    unknown = _python_m("nosuch", cwd=tmp_path)
    assert unknown.returncode == 2 and "unknown command 'nosuch'" in unknown.stderr


def test_version_names_the_package_and_its_commit(tmp_path):
    """As every run records it (``code_version``): 0.1.0, then the checkout's commit."""
    import re

    from multiadvisor import __version__

    done = _python_m("--version", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert re.fullmatch(rf"multiadvisor {re.escape(__version__)}(\+[0-9a-f]+(\.dirty)?)?\n", done.stdout), done.stdout
    assert _python_m("--version", "x", cwd=tmp_path).returncode == 2  # not a command


def test_ctrl_c_ends_a_command_with_one_line_and_status_130(tmp_path, monkeypatch, capsys):
    """Ctrl-C once printed KeyboardInterrupt's traceback, 25 to 83 lines of it."""
    from multiadvisor.cli import main
    from multiadvisor.commands import render

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "run", interrupted)
    assert main(["render", "--out", str(tmp_path / "x.png")]) == 130
    err = capsys.readouterr().err  # a command that resumes nothing says what its files are instead
    assert err.strip() == ("multiadvisor render: interrupted; what was written stays, and each file it wrote is "
                           "whole, the earlier one or the new: run it again for a complete set")
    from multiadvisor.commands import train

    monkeypatch.setattr(train, "run", interrupted)
    assert main(["train", "--doors", "3,20", "--out", str(tmp_path / "a.npz")]) == 130
    assert capsys.readouterr().err.strip() == ("multiadvisor train: interrupted; what was written stays, and the "
                                               "same command resumes from there")


def test_sigterm_made_an_interrupt_ends_a_command_with_status_143(tmp_path, monkeypatch, capsys):
    """Under Ray, SIGTERM is raised as an interrupt (``executors.raise_terminated``, where Ray's own
    handler exited 1, the status of failed runs, after a crash report); Ray's wait hands it on as
    a plain KeyboardInterrupt, so the handler's mark decides the status: 143, as the signal's."""
    import signal

    from multiadvisor.cli import main
    from multiadvisor.commands import render
    from multiadvisor.experiments.executors import Terminated, raise_terminated

    def terminated_in_a_wait(args):
        try:
            raise_terminated(signal.SIGTERM, None)
        except Terminated:
            raise KeyboardInterrupt from None

    monkeypatch.setattr(Terminated, "received", False)
    monkeypatch.setattr(render, "run", terminated_in_a_wait)
    assert main(["render", "--out", str(tmp_path / "x.png")]) == 143
    assert "multiadvisor render: interrupted; what was written stays" in capsys.readouterr().err
    monkeypatch.setattr(render, "run", lambda args: raise_terminated(signal.SIGTERM, None))
    assert main(["render", "--out", str(tmp_path / "x.png")]) == 143
    assert not Terminated.received  # read once: a later Ctrl-C of the same process is its own, 130

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "run", interrupted)
    assert main(["render", "--out", str(tmp_path / "x.png")]) == 130


def test_no_option_help_is_broken_mid_sentence():
    """tyro keeps the line breaks of a field docstring written over several lines, which then
    cut an option's --help mid-sentence: every command's field docstrings are one string of
    one line (long ones as implicit concatenations in parentheses)."""
    import ast

    broken, paths = [], sorted((REPO / "multiadvisor" / "commands").glob("*.py"))
    assert len(paths) > 5
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                for field, doc in zip(node.body, node.body[1:]):
                    if (isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr)
                            and isinstance(doc.value, ast.Constant) and "\n" in str(doc.value.value)):
                        broken.append(f"{path.name}: {field.target.id}")
    assert not broken, broken


def test_no_option_states_its_default_twice(capsys):
    """An option whose help says its default (``OWN_DEFAULT``) gets no "(default: None)" from tyro."""
    import re

    import pytest

    from multiadvisor.cli import main

    doubled = []
    for name in COMMANDS:
        with pytest.raises(SystemExit):
            main([name, "--help"])
        text = " ".join(capsys.readouterr().out.replace("│", " ").split())
        options = re.split(r" (?=--[a-z])", text)  # one option's flags and help each
        doubled += [f"{name}: {o}" for o in options if o.count("(default") > 1]
    assert not doubled, doubled


def test_the_failed_runs_line_ends_an_error_of_one_sentence_once(capsys):
    """An error line that ends in a period was followed by another ("...information.. --retry")."""
    from multiadvisor.commands._common import report_failed

    assert report_failed([("fig3", "fig3-x-000", "RayTaskError: see the log for more information.")]) == 1
    assert capsys.readouterr().err.strip().endswith("see the log for more information. --retry-failed computes "
                                                    "them again")
    assert report_failed([]) == 0
