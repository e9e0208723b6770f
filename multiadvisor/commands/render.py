"""``multiadvisor render``: draw one door configuration, a sheet of them, or an office, to a PNG.

    multiadvisor render --doors 12,12 --out five_rooms.png --path
    multiadvisor render --sheet 9 --out sheet.png
    multiadvisor render --office 24 --out office.png --path
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Annotated

from multiadvisor.commands._common import OWN_DEFAULT


@dataclasses.dataclass(frozen=True)
class Args:
    out: pathlib.Path
    """where to write the PNG (folders are created)"""
    doors: Annotated[str | None, OWN_DEFAULT] = None
    """one configuration 'i,j', each in 0..25 (default without --sheet: the original 12,12)"""
    sheet: int | None = None
    """draw this many configurations side by side with their shortest paths: (12,12), then short to long"""
    office: int | None = None
    """draw this member (0..999) of the Offices family instead"""
    path: bool = False
    """with --doors or --office: also draw the shortest path"""
    seed: Annotated[int | None, OWN_DEFAULT] = None
    """with --sheet: the seed that picks among configurations of equal path length (default 0)"""


def run(args: Args) -> int:
    from multiadvisor.envs import ORIGINAL_DOORS, parse_doors, render

    if sum(a is not None for a in (args.doors, args.sheet, args.office)) > 1:
        raise ValueError("give one of --doors, --sheet and --office")
    if args.sheet is not None and args.path:
        raise ValueError("--path is for --doors or --office: a sheet always draws its shortest paths")
    if args.seed is not None and args.sheet is None:
        raise ValueError("--seed is for --sheet (it picks among its configurations of equal path length)")
    if args.seed is not None and args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    from multiadvisor._paths import check_output_file

    if args.out.name and args.out.is_dir():  # png_path would give the folder's name a suffix and write beside it
        raise ValueError(f"--out {args.out} is a directory; give a file name")
    check_output_file(render.png_path(args.out), "--out")
    if args.office is not None:
        from multiadvisor.envs import grid
        from multiadvisor.envs.offices import N_MEMBERS
        from multiadvisor.envs.offices_render import plot_office

        grid.as_index(args.office, "--office", N_MEMBERS)  # named by its flag, before anything is drawn
        out = plot_office(args.office, args.out, show_path=args.path)
    elif args.sheet is not None:
        out = render.plot_sheet(args.sheet, args.out, seed=args.seed or 0)
    else:
        doors = ORIGINAL_DOORS if args.doors is None else parse_doors(args.doors)
        out = render.plot_configuration(doors, args.out, show_path=args.path)
    print(f"wrote {out}")
    return 0
