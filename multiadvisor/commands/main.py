"""``multiadvisor main``: the README's main job on embedded defaults.

Renders the original configuration and a sheet of configurations with their shortest
paths, then runs every study of the ``quick`` profile (advisor pool -> advised agents ->
growing pool) and writes the figures and the claims report, all under ``out/``.
A second run resumes (or, when everything is done, only redraws the figures).
"""

from __future__ import annotations

import dataclasses
import pathlib

from multiadvisor.learner.config import check_seed  # light: no JAX


#: the path options that take a folder (cli.folder_as_file: the others take files)
FOLDERS = ("out",)


@dataclasses.dataclass(frozen=True)
class Args:
    out: pathlib.Path = pathlib.Path("out")
    """Folder for everything the job writes."""
    profile: str = "quick"
    """Study profile: smoke, quick, paper or neural."""
    seed: int = 0
    """Study seed."""
    progress: bool = True
    """Show progress bars (--no-progress to hide)."""


def run(args: Args) -> int:
    from multiadvisor._paths import check_output_folder
    from multiadvisor.commands import study
    from multiadvisor.envs.five_rooms import ORIGINAL_DOORS
    from multiadvisor.envs.render import plot_configuration, plot_sheet
    from multiadvisor.experiments.definitions import get_profile

    get_profile(args.profile)  # an unknown profile fails before anything is drawn
    check_seed(args.seed, "--seed")
    check_output_folder(args.out, "--out")
    args.out.mkdir(parents=True, exist_ok=True)
    plot_configuration(ORIGINAL_DOORS, args.out / "original.png", show_path=True)
    plot_sheet(9, args.out / "sheet.png")
    print(f"rendered {args.out / 'original.png'} and {args.out / 'sheet.png'}")
    return study.run(study.Args(
        name="all", profile=args.profile, db=args.out / "results.sqlite", out=args.out / args.profile,
        seed=args.seed, progress=args.progress,
    ))
