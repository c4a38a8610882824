"""Rendering, reference policies, the ladder CLI and the examples."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")

from click.testing import CliRunner
from sbi_churn.env import BlastGame, ladder, load_level
from sbi_churn.env import effects as fx
from sbi_churn.env.policies import POLICIES
from sbi_churn.env.render import compact_grid, frame, vector

from sbi_churn.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_frames_and_the_compact_grid_show_every_visible_item():
    game = BlastGame(ladder(30)[29], seed=0)
    small, big = frame(game), frame(game, 300)
    assert small.shape == (84, 84, 3) and small.dtype == np.uint8
    assert big.shape == (300, 300, 3)
    assert len(np.unique(small.reshape(-1, 3), axis=0)) >= len(game.level.colors) + 2
    grid = compact_grid(game)
    assert grid.shape == (12, 16, 16) and grid.dtype == np.float32
    assert 0.0 <= grid.min() and grid.max() <= 1.0
    crates = int((game.kind == fx.CRATE).sum())
    assert (grid[9] > 0).sum() <= crates
    v = vector(game)
    assert v.shape == (20,) and v[0] == 1.0 and v[10] == 0.0


def test_the_observation_shows_what_the_goals_still_want():
    # Without it a policy sees the board and how many goal units are left, not which colour
    # or obstacle they are (the goal panel a person reads).
    for level in (5, 30, 100):
        game = BlastGame(ladder()[level - 1], seed=0)
        demand = game.goal_demand()
        grid, v = compact_grid(game), vector(game)
        goal_cells = grid[11] > 0
        assert goal_cells.any() and not (goal_cells & (grid[:11].sum(axis=0) == 0)).any()
        wanted = demand.bubbles_by_color / game.goals_required
        assert np.allclose(v[12 : 12 + len(wanted)], np.minimum(wanted, 1.0))
        assert not v[12 + len(wanted) : 18].any()
        assert v[18] == demand.crates and v[19] == demand.balloons


def test_the_small_frame_paints_each_bubble_in_its_colour_at_its_centre():
    from sbi_churn.env.levels import PALETTE

    game = BlastGame(ladder(100)[99], seed=0)
    img = frame(game)
    scale = 84 / max(game.width, game.height)
    ox, oy = (84 - game.width * scale) / 2, (84 - game.height * scale) / 2
    bubbles = np.flatnonzero((game.kind == fx.BUBBLE) & (game.pos[:, 1] < game.height - 20))
    cx = np.floor(ox + game.pos[bubbles, 0] * scale).astype(int)
    cy = np.floor(oy + (game.height - game.pos[bubbles, 1]) * scale).astype(int)
    expected = np.array([PALETTE[game.level.colors[c]] for c in game.color[bubbles]])
    assert (img[cy, cx] == expected).all(axis=1).mean() > 0.95  # overlaps may cover a few


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_each_reference_policy_returns_a_legal_tap(name):
    game = BlastGame(ladder(20)[19], seed=0, move_budget=6)
    rng = np.random.default_rng(0)
    while not game.done:
        action = POLICIES[name](game, rng)
        assert action in set(game.legal_actions().tolist())
        game.step(action)


def test_ladder_cli_generates_levels_and_renders_a_contact_sheet(tmp_path):
    runner = CliRunner()
    result = runner.invoke(main, ["ladder", "generate", "-n", "1", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert load_level(tmp_path / "level_001.json") == ladder(1)[0]
    png = tmp_path / "sheet.png"
    result = runner.invoke(
        main, ["ladder", "sheet", str(png), "--levels", "1-3,12", "--columns", "2", "--tile", "64"]
    )
    assert result.exit_code == 0, result.output
    from PIL import Image

    assert Image.open(png).size == (128, 2 * (64 + 14))
    result = runner.invoke(main, ["ladder", "sheet", str(png), "--levels", "0-400"])
    assert result.exit_code != 0 and "outside the ladder" in result.output


def test_the_gif_example_writes_an_animation(tmp_path):
    pytest.importorskip("imageio")
    out = tmp_path / "ep.gif"
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "save_episode_gif.py"),
            "2",
            "--size",
            "96",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert out.stat().st_size > 1000


def test_the_mouse_example_runs_headless():
    pytest.importorskip("pygame")
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy")
    done = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "play_level.py"), "1", "--frames", "3"],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert "moves left" in done.stdout
