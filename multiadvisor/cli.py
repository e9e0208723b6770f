"""The ``multiadvisor`` command line: a thin dispatcher over ``multiadvisor.commands``.

Each sub-command lives in its own module, which defines a frozen dataclass ``Args`` (its
field docstrings become ``--help`` through tyro) and a function ``run(args) -> int``.
Modules are imported lazily so ``multiadvisor --help`` does not pay for importing JAX.
``main`` sets the XLA flags of the project's fast paths (``_xla.configure_xla_flags``: one
CPU device per core) before a command imports JAX, for the console script and
``python -m multiadvisor`` alike; a library user opts in with ``multiadvisor.use_all_cores()``.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import pathlib
import sqlite3
import sys
import typing

# name -> (module, one-line summary)
COMMANDS: dict[str, tuple[str, str]] = {
    "main": ("multiadvisor.commands.main", "the README's main job on embedded defaults"),
    "render": ("multiadvisor.commands.render", "draw a door configuration or a sheet of them"),
    "train": ("multiadvisor.commands.train", "train one (advised) BDPI agent"),
    "evaluate": ("multiadvisor.commands.evaluate", "execute an agent, advice or both on one task, learning nothing"),
    "pool": ("multiadvisor.commands.pool", "train a pool of advisors from scratch"),
    "study": ("multiadvisor.commands.study", "run a study: one of the paper's, or a study file of your own"),
    "report": ("multiadvisor.commands.report", "write the claims report from a results database"),
    "export": ("multiadvisor.commands.export", "write every episode of a results database to a CSV file"),
    "horizon": ("multiadvisor.commands.horizon", "learning curves of the paper's neural configuration"),
    "entropy": ("multiadvisor.commands.entropy", "advisor entropy of the pools in results stores"),
    "zero-shot": ("multiadvisor.commands.zero_shot", "each run's advice executed alone, learning nothing"),
}


#: the commands that pick up an interrupted run where it stopped (studies, pools, training runs)
RESUMING = ("main", "train", "pool", "study", "horizon")


def _usage() -> str:
    lines = ["usage: multiadvisor COMMAND [ARGS...]", "", "commands:"]
    for name, (_, summary) in COMMANDS.items():
        lines.append(f"  {name:<9} {summary}")
    lines.append("")
    lines.append("Run 'multiadvisor COMMAND --help' for the arguments of one command, 'multiadvisor --version' for")
    lines.append("the version (with the git commit of a checkout, as every run records it).")
    return "\n".join(lines)


def _names_a_path(hint) -> bool:
    """Whether a type hint is ``Path`` or holds one (``Path | None``, ``tuple[Path, ...]``)."""
    return hint is pathlib.Path or any(_names_a_path(inner) for inner in typing.get_args(hint))


def _path_values(module, rest: list[str]):
    """(option, value, names a file) for each value given to a path-valued option in ``rest``;
    options named in the module's ``FOLDERS`` (``--out`` of the commands that write several
    files) take folders. Nothing when the help is asked for, whatever else is given."""
    if "-h" in rest or "--help" in rest:
        return
    hints = typing.get_type_hints(module.Args)
    takes_many = {"--" + field.name.replace("_", "-"): typing.get_origin(hints[field.name]) is tuple
                  for field in dataclasses.fields(module.Args) if _names_a_path(hints[field.name])}
    folders = {"--" + name.replace("_", "-") for name in getattr(module, "FOLDERS", ())}
    option, values = None, 0  # the path option whose values follow, and how many more it takes
    for token in rest:
        if token.startswith("--"):
            option, equals, value = token.partition("=")
            option = option.replace("_", "-")  # tyro takes --log_file for --log-file
            values = 0
            if option not in takes_many:
                continue
            if not equals:  # its values follow: all up to the next option for a tuple
                values = len(rest) if takes_many[option] else 1
                continue
        elif values:
            value, values = token, values - 1
        else:
            continue
        yield option, value, option not in folders


def folder_as_file(module, rest: list[str]) -> tuple[str, str] | None:
    """(option, value) of the first file-valued option in ``rest`` whose value ends with a
    path separator, as "--out agentdir/" does: tyro's ``Path`` drops the separator, and the
    file would be written at the folder's name."""
    separators = tuple({"/", os.sep})
    return next(((option, value) for option, value, is_file in _path_values(module, rest)
                 if is_file and value.endswith(separators)), None)


def empty_path(module, rest: list[str]) -> str | None:
    """The first path-valued option in ``rest`` given an empty value: tyro's ``Path`` reads
    "" as ".", the current folder, where a command would write."""
    return next((option for option, value, _ in _path_values(module, rest) if value == ""), None)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    if argv == ["--version"]:
        from multiadvisor.experiments.runner import code_version

        print(f"multiadvisor {code_version()}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"multiadvisor: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    from multiadvisor._xla import configure_xla_flags

    configure_xla_flags()  # before the command imports JAX (no-op if JAX runs already: in-process callers)
    module = importlib.import_module(COMMANDS[name][0])
    import tyro

    folder = folder_as_file(module, rest)
    if folder is not None:
        option, value = folder
        print(f"multiadvisor {name}: error: {option} {value} ends with a separator and so names a folder; "
              f"{option} takes a file: give its name too, as in {value}NAME", file=sys.stderr)
        return 2
    empty = empty_path(module, rest)
    if empty is not None:
        print(f"multiadvisor {name}: error: {empty} was given an empty path; give a name", file=sys.stderr)
        return 2
    args = tyro.cli(module.Args, args=rest, prog=f"multiadvisor {name}")
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:  # Ctrl-C: what was recorded stays (every write is atomic), no traceback
        from multiadvisor.experiments.executors import Terminated  # SIGTERM, where the Ray executor made it one

        terminated, Terminated.received = Terminated.received, False  # read once: a later Ctrl-C is its own
        then = ("the same command resumes from there" if name in RESUMING else
                "each file it wrote is whole, the earlier one or the new: run it again for a complete set")
        print(f"\nmultiadvisor {name}: interrupted; what was written stays, and {then}", file=sys.stderr)
        return Terminated.exit_status if terminated else 130
    except (ValueError, OSError, sqlite3.DatabaseError) as error:
        # bad input, or a file that cannot be read or written: a clear message, no traceback;
        # an OSError naming no file or a misused database is a defect: its traceback stays
        if isinstance(error, OSError) and error.filename is None:
            raise
        if isinstance(error, (sqlite3.IntegrityError, sqlite3.ProgrammingError, sqlite3.InterfaceError)):
            raise
        message = str(error)
        store = getattr(args, "db", None)  # a database error of a command's one store: name the store
        if isinstance(error, sqlite3.DatabaseError) and isinstance(store, (str, pathlib.Path)):  # not entropy's several
            if not any(str(p) in message for p in (store, pathlib.Path(store).resolve())):
                message = f"{store}: {message}"
        print(f"multiadvisor {name}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
