"""Pictures of Five Rooms: the render modes of the Gymnasium class, the figures, and the
``multiadvisor render`` command."""

from __future__ import annotations

import os

import numpy as np
import pytest

from multiadvisor import cli
from multiadvisor.envs import DOWN, RIGHT, FiveRooms, render, shortest_path_length, wall_mask

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def pixel(image: np.ndarray, y: int, x: int, cell_px: int = 8) -> tuple[int, ...]:
    """The colour of cell (y, x), read at its top-left pixel (outside the agent's square)."""
    return tuple(int(v) for v in image[y * cell_px, x * cell_px])


def test_rgb_array():
    env = FiveRooms(doors=(12, 12), render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.shape == (29 * 8, 28 * 8, 3) and image.dtype == np.uint8
    wall, floor = pixel(image, 9, 0), pixel(image, 4, 4)
    moving_door, fixed_door = pixel(image, 9, 13), pixel(image, 14, 9)
    start, goal = pixel(image, 0, 0), pixel(image, 28, 27)
    assert len({wall, floor, moving_door, fixed_door, start, goal}) == 6
    assert pixel(image, 19, 5) == wall and pixel(image, 12, 18) == wall and pixel(image, 20, 20) == floor
    # the agent is drawn over the start, then moves with the steps
    agent = tuple(int(v) for v in image[4, 4])
    assert agent not in {wall, floor, moving_door, fixed_door, start, goal}
    env.step(DOWN)
    env.step(RIGHT)
    moved = env.render()
    assert tuple(int(v) for v in moved[4, 4]) == start
    assert tuple(int(v) for v in moved[8 + 4, 8 + 4]) == agent


def test_ansi():
    env = FiveRooms(doors=(25, 0), render_mode="ansi")
    env.reset(seed=0)
    text = env.render()
    rows = text.splitlines()
    assert len(rows) == 29 and all(len(r) == 28 for r in rows)
    assert text.count("#") == wall_mask((25, 0)).sum() == 70
    assert rows[0][0] == "A" and rows[28][27] == "G" and "S" not in text  # agent on the start
    assert rows[9] == "#" * 27 + "." and rows[19] == "." + "#" * 27
    assert rows[14][9] == "." and rows[13][9] == "#"
    env.step(DOWN)
    rows = env.render().splitlines()
    assert rows[0][0] == "S" and rows[1][0] == "A"


def test_render_modes():
    assert FiveRooms().render() is None
    with pytest.raises(ValueError, match="render_mode"):
        FiveRooms(render_mode="human")


def test_sheet_configurations_spread_the_path_lengths():
    picks = render.sheet_configurations(9, seed=0)
    lengths = [shortest_path_length(d) for d in picks]
    assert picks[0] == (12, 12) and len(set(picks)) == 9
    assert min(lengths) == 55 and max(lengths) == 109
    assert lengths[1:] == sorted(lengths[1:])
    assert render.sheet_configurations(9, seed=0) == picks  # deterministic
    assert render.sheet_configurations(1) == [(12, 12)]
    with pytest.raises(ValueError, match="sheet"):
        render.sheet_configurations(0)


def test_plot_sheet_with_explicit_configurations(tmp_path):
    out = render.plot_sheet(None, tmp_path / "two.png", configurations=[(0, 0), (25, 0)])
    assert out.read_bytes().startswith(PNG_MAGIC)


def test_cli_writes_a_configuration(tmp_path, capsys):
    out = tmp_path / "deep" / "single.png"
    assert cli.main(["render", "--doors", "12,12", "--out", str(out), "--path"]) == 0
    assert out.read_bytes().startswith(PNG_MAGIC) and out.stat().st_size > 5_000
    assert str(out) in capsys.readouterr().out


def test_cli_writes_a_sheet(tmp_path):
    out = tmp_path / "sheet.png"
    assert cli.main(["render", "--sheet", "4", "--out", str(out)]) == 0
    assert out.read_bytes().startswith(PNG_MAGIC) and out.stat().st_size > 5_000


@pytest.mark.parametrize("doors", ["12,26", "12", "a,b", "-1,3"])
def test_cli_rejects_bad_doors(tmp_path, capsys, doors):
    out = tmp_path / "bad.png"
    assert cli.main(["render", f"--doors={doors}", "--out", str(out)]) == 2
    error = capsys.readouterr().err
    assert "doors" in error and "0..25" in error
    assert not out.exists()


def test_cli_rejects_doors_with_sheet(tmp_path, capsys):
    assert cli.main(["render", "--doors", "1,2", "--sheet", "4", "--out", str(tmp_path / "x.png")]) == 2
    assert "one of --doors, --sheet and --office" in capsys.readouterr().err
    # options that would do nothing were once taken in silence
    assert cli.main(["render", "--sheet", "4", "--path", "--out", str(tmp_path / "x.png")]) == 2
    assert "--path is for --doors or --office" in capsys.readouterr().err
    assert cli.main(["render", "--doors", "1,2", "--seed", "3", "--out", str(tmp_path / "x.png")]) == 2
    assert "--seed is for --sheet" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_cli_writes_an_office_and_rejects_a_bad_one(tmp_path, capsys):
    out = tmp_path / "office.png"
    assert cli.main(["render", "--office", "24", "--path", "--out", str(out)]) == 0
    assert out.read_bytes().startswith(PNG_MAGIC) and out.stat().st_size > 5_000
    assert cli.main(["render", "--office", "1000", "--out", str(tmp_path / "bad.png")]) == 2
    assert "--office must be an integer in 0..999" in capsys.readouterr().err
    assert not (tmp_path / "bad.png").exists()


def broken_savefig(self, fname, *args, **kwargs):
    """``Figure.savefig`` failing halfway, as on a full disk: part of a PNG written, then an OSError."""
    if hasattr(fname, "write"):
        fname.write(PNG_MAGIC)
    else:
        with open(fname, "wb") as handle:
            handle.write(PNG_MAGIC)
    raise OSError(28, "No space left on device")


def test_cli_a_failed_write_leaves_the_earlier_picture_whole(tmp_path, capsys, monkeypatch):
    import matplotlib.figure

    out = tmp_path / "picture.png"
    assert cli.main(["render", "--out", str(out)]) == 0
    before = out.read_bytes()
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken_savefig)
    assert cli.main(["render", "--sheet", "3", "--out", str(out)]) == 2
    assert f"No space left on device: '{out}'" in capsys.readouterr().err  # the file asked for is named
    assert out.read_bytes() == before
    assert os.listdir(tmp_path) == ["picture.png"]  # no temporary file left
