"""Pictures of an office: an RGB array and a text grid (for ``Offices.render``) and a
matplotlib figure of one member, drawn by Five Rooms' helpers (``render``: Figure API with the
Agg canvas, matplotlib imported inside the figure functions only).
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from multiadvisor.envs.offices import (
    EXIT,
    FURNITURE_CELLS,
    N_COLS,
    N_ROWS,
    START,
    furniture_mask,
    shortest_path,
    shortest_path_length,
    validate_member,
)
from multiadvisor.envs.render import (
    FLOOR,
    START_COLOUR,
    _new_figure,
    _save,
    draw_cells,
    draw_overlay,
    legend_handles,
    text_grid,
    upscale,
)
from multiadvisor.envs.render import GOAL_COLOUR as EXIT_COLOUR

FURNITURE_COLOUR = (150, 105, 60)  # wood brown, apart from Five Rooms' dark walls
_MARKS = ((START, "S"), (EXIT, "E"))  # the letters drawn over the cells


def cell_colours(member: Any) -> np.ndarray:
    """Uint8 (16, 16, 3): one colour per cell (floor, furniture, start, exit)."""
    image = np.empty((N_ROWS, N_COLS, 3), dtype=np.uint8)
    image[:] = FLOOR
    image[furniture_mask(member)] = FURNITURE_COLOUR
    image[START] = START_COLOUR
    image[EXIT] = EXIT_COLOUR
    return image


def rgb_array(member: Any, agent_cell: int | None = None, cell_px: int = 12) -> np.ndarray:
    """Uint8 (16 * cell_px, 16 * cell_px, 3) image; the agent is a red square in its cell."""
    return upscale(cell_colours(member), cell_px, agent_cell)


def ansi(member: Any, agent_cell: int | None = None) -> str:
    """Text grid: '#' furniture, '.' floor, 'S' start, 'E' exit, 'A' the agent (on top)."""
    return text_grid(furniture_mask(member), _MARKS, agent_cell)


def draw_office(ax: Any, member: Any, path: Sequence[int] | None = None, title: str | None = None) -> None:
    """Draw one office on a matplotlib Axes, the exit door as a gap in the bottom wall and
    ``path`` (cells) as a line."""
    draw_cells(ax, cell_colours(member))
    # The room's outer wall, broken at the door below the exit cell.
    low, high = -0.5, N_ROWS - 0.5
    wall = {"color": "#303038", "linewidth": 3.0, "solid_capstyle": "butt"}
    ax.plot([low, low, N_COLS - 0.5, N_COLS - 0.5], [high, low, low, high], **wall)
    ax.plot([low, EXIT[1] - 0.5], [high, high], **wall)
    ax.plot([EXIT[1] + 0.5, N_COLS - 0.5], [high, high], **wall)
    draw_overlay(ax, N_COLS, path, _MARKS, title)  # after the wall: the path is drawn over it


def plot_office(member: Any, out_png: str | pathlib.Path, show_path: bool = False) -> pathlib.Path:
    """Write office ``member`` to ``out_png`` (PNG), with a shortest path if ``show_path``."""
    value = validate_member(member)
    figure = _new_figure(4.2, 4.9)
    ax = figure.add_subplot()
    title = f"office {value}: {FURNITURE_CELLS} cells of furniture\nshortest path {shortest_path_length(value)} steps"
    draw_office(ax, value, path=shortest_path(value) if show_path else None, title=title)
    patches = [(FURNITURE_COLOUR, "furniture"), (START_COLOUR, "start S"), (EXIT_COLOUR, "exit E")]
    handles = legend_handles(patches, show_path)
    figure.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    return _save(figure, out_png)
