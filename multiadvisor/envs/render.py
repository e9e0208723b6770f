"""Pictures of Five Rooms: an RGB array and a text grid (for ``FiveRooms.render``), and
matplotlib figures of one configuration or of a sheet of them (the paper's Figures 1 and 2).
The drawing of any grid from its cell colours (``upscale``, ``text_grid``, ``draw_cells``,
``draw_overlay``, ``legend_handles``) is shared with Offices' pictures.

Matplotlib is imported inside the figure functions only, so the environment does not pay for
it, and figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas: no pyplot
global state, no display needed.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from multiadvisor.envs.five_rooms import (
    DOOR_COLUMNS,
    FIXED_DOOR_ROW,
    GOAL,
    N_COLS,
    N_CONFIGURATIONS,
    N_ROWS,
    ORIGINAL_DOORS,
    START,
    WALL_COLUMNS,
    WALL_ROWS,
    door_configurations,
    door_id,
    validate_doors,
    wall_mask,
)
from multiadvisor.envs.paths import shortest_path, shortest_path_length

# RGB colours, uint8. Moving doors are green as in the paper's Figure 1.
FLOOR = (240, 240, 234)
WALL = (48, 48, 56)
MOVING_DOOR = (46, 170, 70)
FIXED_DOOR = (160, 212, 168)
START_COLOUR = (50, 105, 225)
GOAL_COLOUR = (240, 165, 20)
AGENT = (220, 35, 35)
PATH_COLOUR = "#d62728"


# ---------------------------------------------------------------------------------------------
# Any grid, from its cell colours or its blocked mask (Offices' pictures use these too)


def upscale(cells: np.ndarray, cell_px: int, agent_cell: int | None) -> np.ndarray:
    """Uint8 (rows * cell_px, cols * cell_px, 3) image of (rows, cols, 3) ``cells``; the agent
    is a red square in its cell."""
    image = np.repeat(np.repeat(cells, cell_px, axis=0), cell_px, axis=1)
    if cell_px >= 4:  # a faint grid line on the bottom/right edge of each cell
        for edge in (np.s_[cell_px - 1 :: cell_px], np.s_[:, cell_px - 1 :: cell_px]):
            image[edge] = (image[edge] * 0.88).astype(np.uint8)
    if agent_cell is not None:
        y, x = divmod(int(agent_cell), cells.shape[1])
        inset = max(1, cell_px // 8)  # large enough to see at 8 px a cell
        image[y * cell_px + inset : (y + 1) * cell_px - inset, x * cell_px + inset : (x + 1) * cell_px - inset] = AGENT
    return image


def text_grid(blocked: np.ndarray, marks: Sequence[tuple[tuple[int, int], str]], agent_cell: int | None) -> str:
    """Text grid: '#' blocked, '.' free, each ((y, x), letter) of ``marks``, then 'A' the agent
    on top."""
    rows = [["#" if cell else "." for cell in row] for row in blocked]
    for (y, x), letter in marks:
        rows[y][x] = letter
    if agent_cell is not None:
        y, x = divmod(int(agent_cell), blocked.shape[1])
        rows[y][x] = "A"
    return "\n".join("".join(row) for row in rows) + "\n"


def draw_cells(ax: Any, cells: np.ndarray) -> None:
    """Draw (rows, cols, 3) ``cells`` on a matplotlib Axes, with a thin line between cells and
    no ticks; cell (y, x) is centred at (x, y)."""
    ax.imshow(cells, interpolation="nearest")
    ax.set_xticks(np.arange(-0.5, cells.shape[1], 1), minor=True)
    ax.set_yticks(np.arange(-0.5, cells.shape[0], 1), minor=True)
    ax.grid(which="minor", color="#b8b8b0", linewidth=0.3)
    ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)
    ax.set_xticks([])
    ax.set_yticks([])


def draw_overlay(
    ax: Any,
    n_cols: int,
    path: Sequence[int] | None,
    marks: Sequence[tuple[tuple[int, int], str]],
    title: str | None,
) -> None:
    """On top of ``draw_cells``: ``path`` (cells) as a line, each ((y, x), letter) of
    ``marks`` in white, and the title."""
    if path is not None and len(path) > 1:
        ys, xs = np.divmod(np.asarray(path), n_cols)
        ax.plot(xs, ys, color=PATH_COLOUR, linewidth=2.0, solid_capstyle="round", solid_joinstyle="round")
    for (y, x), label in marks:
        ax.text(x, y, label, ha="center", va="center", fontsize=7, fontweight="bold", color="white")
    if title is not None:
        ax.set_title(title, fontsize=10)


def legend_handles(patches: Sequence[tuple[tuple[int, int, int], str]], with_path: bool) -> list[Any]:
    """Legend entries: a patch per (colour, label), then the path's line if ``with_path``."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Patch(color=np.divide(colour, 255), label=label) for colour, label in patches]
    if with_path:
        handles.append(Line2D([], [], color=PATH_COLOUR, linewidth=2.0, label="shortest path"))
    return handles


def _new_figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def png_path(out: str | pathlib.Path) -> pathlib.Path:
    """Where a figure asked for at ``out`` is written: a name without a suffix gets ".png"."""
    from multiadvisor._paths import figure_path

    return figure_path(out)


def _save(figure: Any, out: str | pathlib.Path) -> pathlib.Path:
    """Writes the figure to ``out`` (a name without a suffix gets ".png", as matplotlib
    saves it) atomically, so a failed write leaves an earlier file whole, and returns the path written."""
    from multiadvisor._paths import save_figure

    return save_figure(figure, out, dpi=110, bbox_inches="tight", pad_inches=0.08)


# ---------------------------------------------------------------------------------------------
# Five Rooms


_MARKS = ((START, "S"), (GOAL, "G"))  # the letters drawn over the cells


def cell_colours(doors: Any) -> np.ndarray:
    """Uint8 (29, 28, 3): one colour per cell (walls, floor, doors, start, goal)."""
    i, j = validate_doors(doors)
    image = np.empty((N_ROWS, N_COLS, 3), dtype=np.uint8)
    image[:] = FLOOR
    image[wall_mask((i, j))] = WALL
    image[WALL_ROWS[0], DOOR_COLUMNS[i]] = MOVING_DOOR
    image[WALL_ROWS[1], DOOR_COLUMNS[j]] = MOVING_DOOR
    for x in WALL_COLUMNS:
        image[FIXED_DOOR_ROW, x] = FIXED_DOOR
    image[START] = START_COLOUR
    image[GOAL] = GOAL_COLOUR
    return image


def rgb_array(doors: Any, agent_cell: int | None = None, cell_px: int = 8) -> np.ndarray:
    """Uint8 (29 * cell_px, 28 * cell_px, 3) image; the agent is a red square in its cell."""
    return upscale(cell_colours(doors), cell_px, agent_cell)


def ansi(doors: Any, agent_cell: int | None = None) -> str:
    """Text grid: '#' wall, '.' floor, 'S' start, 'G' goal, 'A' the agent (drawn on top)."""
    return text_grid(wall_mask(doors), _MARKS, agent_cell)


def draw_configuration(ax: Any, doors: Any, path: Sequence[int] | None = None, title: str | None = None) -> None:
    """Draw one configuration on a matplotlib Axes, with ``path`` (cells) as a line."""
    draw_cells(ax, cell_colours(doors))
    draw_overlay(ax, N_COLS, path, _MARKS, title)


def _legend_handles(with_path: bool) -> list[Any]:
    patches = [
        (WALL, "wall"),
        (MOVING_DOOR, "moving door"),
        (FIXED_DOOR, "fixed door"),
        (START_COLOUR, "start S"),
        (GOAL_COLOUR, "goal G"),
    ]
    return legend_handles(patches, with_path)


def configuration_title(doors: Any, with_length: bool = True) -> str:
    i, j = validate_doors(doors)
    title = f"doors ({i}, {j}): top door x = {DOOR_COLUMNS[i]}, bottom door x = {DOOR_COLUMNS[j]}"
    if with_length:
        title += f"\nshortest path {shortest_path_length((i, j))} steps"
    return title


def plot_configuration(doors: Any, out: str | pathlib.Path, show_path: bool = False) -> pathlib.Path:
    """Write one configuration to ``out`` (PNG), with its shortest path if ``show_path``."""
    pair = validate_doors(doors)
    figure = _new_figure(4.6, 5.6)
    ax = figure.add_subplot()
    path = shortest_path(pair) if show_path else None
    draw_configuration(ax, pair, path=path, title=configuration_title(pair, with_length=True))
    figure.legend(handles=_legend_handles(show_path), loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    return _save(figure, out)


def sheet_configurations(n: int, seed: int = 0) -> list[tuple[int, int]]:
    """``n`` configurations for a sheet: the original (12, 12) first, then a seeded pick
    spread evenly over the range of shortest-path lengths (shortest and longest included),
    in increasing length."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= N_CONFIGURATIONS:
        raise ValueError(f"sheet must be a number of configurations in 1..{N_CONFIGURATIONS}; got {n!r}")
    rng = np.random.default_rng(seed)
    configurations = door_configurations()
    lengths = np.array([shortest_path_length(d) for d in configurations])
    chosen = [ORIGINAL_DOORS]
    free = np.ones(N_CONFIGURATIONS, dtype=bool)
    free[door_id(ORIGINAL_DOORS)] = False
    for target in np.linspace(lengths.min(), lengths.max(), n - 1):
        gap = np.where(free, np.abs(lengths - target), np.inf)
        candidates = np.flatnonzero(gap == gap.min())
        pick = int(rng.choice(candidates))
        free[pick] = False
        chosen.append(configurations[pick])
    return chosen[:1] + sorted(chosen[1:], key=lambda d: (shortest_path_length(d), door_id(d)))


def plot_sheet(
    n: int | None,
    out: str | pathlib.Path,
    seed: int = 0,
    configurations: Sequence[Any] | None = None,
) -> pathlib.Path:
    """Write ``n`` configurations side by side (``sheet_configurations(n, seed)``, or the
    explicit ``configurations``), each with its shortest path and its length in the title."""
    if configurations is None:
        if n is None:
            raise ValueError("plot_sheet needs n or configurations")
        configurations = sheet_configurations(n, seed)
    pairs = [validate_doors(d) for d in configurations]
    if not pairs:
        raise ValueError("plot_sheet needs at least one configuration")
    columns = math.ceil(math.sqrt(len(pairs)))
    rows = math.ceil(len(pairs) / columns)
    figure = _new_figure(3.0 * columns, 3.35 * rows + 0.5)
    axes = figure.subplots(rows, columns, squeeze=False).reshape(-1)
    for k, (ax, pair) in enumerate(zip(axes, pairs)):
        letter = chr(ord("a") + k) + ") " if k < 26 else ""
        title = f"{letter}({pair[0]}, {pair[1]}): {shortest_path_length(pair)} steps"
        draw_configuration(ax, pair, path=shortest_path(pair), title=title)
    for ax in axes[len(pairs) :]:
        ax.set_axis_off()
    figure.legend(handles=_legend_handles(True), loc="outside lower center", ncols=6, fontsize=8, frameon=False)
    return _save(figure, out)
