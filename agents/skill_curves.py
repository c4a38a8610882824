"""Per-level pass probability as a function of skill, by Monte-Carlo play of human-like players.

For each level ``l`` and each skill ``s_j`` of a grid, ``episodes`` games are played by
:class:`~sbi_churn.agents.human_like.HumanLikePlayer` at the human move limit. The estimate

.. math::

    \\hat P_l(s_j) = \\frac{\\text{passes}_{lj} + 1/2}{\\text{episodes} + 1}

(a Jeffreys-smoothed share, so no level is exactly impossible or certain) is then made
non-decreasing in skill by weighted isotonic regression (scikit-learn), as is the mean share of
moves left when passing. Plays are written one CSV per level, atomically, into an output
folder: an interrupted estimation resumes with the levels it has not finished, and the seeds
come from ``(seed, level, skill index, episode)`` so results do not depend on worker count.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from sbi_churn.env import BlastGame, Level
from sklearn.isotonic import IsotonicRegression
from tqdm.auto import tqdm

from ..parallel import run_tasks
from ..tables.errors import SbiChurnError
from ..tables.io import write_table
from ..virtual_humans.cohort import SkillCurves
from .human_like import HumanLikePlayer, HumanLikeSettings

__all__ = ["CurveSettings", "curves_from_plays", "estimate_skill_curves", "play_level"]

PLAY_COLUMNS = [
    "level",
    "skill_index",
    "skill",
    "episode",
    "seed",
    "passed",
    "moves_used",
    "move_budget",
    "moves_left_ratio",
]


@dataclass(frozen=True)
class CurveSettings:
    """The Monte-Carlo budget: skills, episodes per skill, game fidelity and the base seed."""

    skills: tuple[float, ...] = tuple(np.round(np.linspace(-3.0, 3.0, 9), 6).tolist())
    episodes: int = 24
    fidelity: str = "full"
    seed: int = 20211018
    player: HumanLikeSettings = field(default_factory=HumanLikeSettings)

    def to_dict(self) -> dict:
        return asdict(self)


def _episode_seed(base: int, level: int, skill_index: int, episode: int) -> int:
    return int(np.random.SeedSequence([base, level, skill_index, episode]).generate_state(1)[0])


def play_level(level: Level, number: int, settings: CurveSettings) -> pd.DataFrame:
    """Play one level at every skill of the grid; one row per episode (see PLAY_COLUMNS)."""
    rows = []
    for j, skill in enumerate(settings.skills):
        player = HumanLikePlayer(skill, settings.player)
        for episode in range(settings.episodes):
            seed = _episode_seed(settings.seed, number, j, episode)
            game = BlastGame(level, seed=seed, fidelity=settings.fidelity)
            rng = np.random.default_rng(seed)
            while not game.done:
                game.step(player(game, rng))
            left = game.move_budget - game.moves_used if game.passed else 0
            rows.append(
                (
                    number,
                    j,
                    skill,
                    episode,
                    seed,
                    bool(game.passed),
                    game.moves_used,
                    game.move_budget,
                    left / game.move_budget,
                )
            )
    return pd.DataFrame(rows, columns=PLAY_COLUMNS)


def _play_to_file(level: Level, number: int, settings: CurveSettings, path: Path) -> int:
    write_table(play_level(level, number, settings), path)
    return number


def estimate_skill_curves(
    levels: Sequence[Level],
    out_dir: str | Path,
    settings: CurveSettings = CurveSettings(),
    *,
    workers: int = 1,
    progress: bool = True,
) -> pd.DataFrame:
    """Play every level (resuming finished ones from ``out_dir``); return all plays."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {n: out_dir / f"plays_level_{n:03d}.csv" for n in range(1, len(levels) + 1)}
    todo = [n for n, path in paths.items() if not path.exists()]
    bar = tqdm(
        total=len(levels),
        initial=len(levels) - len(todo),
        desc="skill curves",
        unit="level",
        disable=not progress,
    )
    tasks = [(levels[n - 1], n, settings, paths[n]) for n in todo]
    try:
        run_tasks(_play_to_file, tasks, min(workers, os.cpu_count() or 1), lambda _: bar.update())
    finally:
        bar.close()
    return pd.concat([pd.read_csv(paths[n]) for n in sorted(paths)], ignore_index=True)


def curves_from_plays(plays: pd.DataFrame, n_levels: int | None = None) -> SkillCurves:
    """Monotone per-level curves from the plays of :func:`estimate_skill_curves`."""
    missing = [c for c in PLAY_COLUMNS if c not in plays.columns]
    if missing:
        raise SbiChurnError(f"plays table lacks column(s) {', '.join(missing)}.")
    grid = np.sort(plays["skill"].unique())
    n_levels = int(n_levels or plays["level"].max())
    counts = plays.groupby(["level", "skill"])["passed"].agg(["sum", "count"])
    passing = plays[plays["passed"]].groupby(["level", "skill"])["moves_left_ratio"].mean()
    p = np.zeros((n_levels, grid.size))
    m = np.zeros((n_levels, grid.size))
    iso = IsotonicRegression(increasing=True, y_min=0.0, y_max=1.0)
    for level in range(1, n_levels + 1):
        if level not in counts.index.get_level_values(0):
            raise SbiChurnError(f"plays table has no episodes of level {level}.")
        c = counts.loc[level].reindex(grid)
        if c["count"].isna().any():
            raise SbiChurnError(f"level {level} was not played at every skill of the grid.")
        share = (c["sum"].to_numpy() + 0.5) / (c["count"].to_numpy() + 1.0)
        p[level - 1] = iso.fit_transform(grid, share, sample_weight=c["count"].to_numpy())
        left = passing.reindex(pd.MultiIndex.from_product([[level], grid])).to_numpy()
        weight = c["sum"].to_numpy().astype(float)
        if weight.sum() > 0:
            left = np.where(np.isnan(left), 0.0, left)
            m[level - 1] = iso.fit_transform(grid, left, sample_weight=weight + 1e-9)
    return SkillCurves(grid, p, m)
