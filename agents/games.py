"""The games the agents play, by name: how to build one, observe it and check its levels.

:data:`GAMES` maps a name (:class:`~sbi_churn.agents.players.AgentSpec`'s and
:class:`~sbi_churn.agents.vec_env.EnvSpec`'s ``game``) to a :class:`Game`, a few functions over
a game with :class:`sbi_churn.env.BlastGame`'s protocol. It holds ``"blast"``, the blast puzzle
of :mod:`sbi_churn.env`. Another game (a studio's, or the tests' toy game) is added with
:func:`register_game`, or named ``"package.module:NAME"``: :func:`game_named` imports it on first
use, so worker processes (started with ``spawn``) find it too.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from sbi_churn.tables.errors import SbiChurnError

__all__ = ["BLAST", "GAMES", "Game", "game_named", "register_game"]


@dataclass(frozen=True)
class Game:
    """How the agents use one game.

    ``make(level, seed, move_budget_multiplier, fidelity, levels_folder)`` builds the game of a
    1-based level; ``observe(game, obs_mode)`` is the policy's observation (``{"image",
    "vector"}``); ``make_env(level, obs_mode, fidelity, move_budget_multiplier, levels_folder)``
    a Gymnasium-style environment for PPO; ``check_levels(levels, levels_folder)`` raises
    :class:`SbiChurnError` for levels that do not exist; ``baseline_policy(name)`` is the
    ``(game, rng) -> tap`` of the agents ``"random"`` and ``"greedy"``. ``observation_shapes
    (obs_mode) -> (image shape, vector size)`` lets a PPO checkpoint be checked against the
    game (``None``: not checked); ``spatial_head`` says whether PPO's ``"auto"`` head is the
    spatial one on the compact view.
    """

    make: Callable[[int, int, float, str, str | None], Any]
    observe: Callable[[Any, str], dict]
    make_env: Callable[[Any, str, str, float, str | None], Any]
    check_levels: Callable[[list[int], str | None], None]
    baseline_policy: Callable[[str], Callable]
    observation_shapes: Callable[[str], tuple] | None = None
    spatial_head: bool = False


@lru_cache(maxsize=4)
def _ladder() -> list:
    from sbi_churn.env import ladder

    return ladder()


def _blast_level(level: int, levels_folder: str | None):
    from sbi_churn.env import load_level

    if levels_folder is not None:
        return load_level(f"{levels_folder}/level_{int(level):03d}.json")
    return _ladder()[level - 1]


def _blast_make(level: int, seed: int, multiplier: float, fidelity: str, levels_folder):
    from sbi_churn.env import BlastGame

    lvl = _blast_level(level, levels_folder)
    budget = max(1, round(lvl.move_limit * multiplier))
    return BlastGame(lvl, seed=seed, move_budget=budget, fidelity=fidelity)


def _blast_observe(game: Any, obs_mode: str) -> dict:
    from sbi_churn.env.render import compact_grid, frame, vector

    image = frame(game) if obs_mode == "rgb" else compact_grid(game)
    return {"image": image, "vector": vector(game)}


def _blast_env(level: Any, obs_mode: str, fidelity: str, multiplier: float, levels_folder):
    import numpy as np
    from sbi_churn.env import BlastPuzzleEnv

    if levels_folder is not None and isinstance(level, int | np.integer):
        level = f"{levels_folder}/level_{int(level):03d}.json"
    return BlastPuzzleEnv(
        level=level, obs_mode=obs_mode, fidelity=fidelity, move_budget_multiplier=multiplier
    )


def _blast_check_levels(levels: list[int], levels_folder: str | None) -> None:
    if levels_folder is not None:
        folder = Path(levels_folder)
        missing = [lv for lv in levels if not (folder / f"level_{int(lv):03d}.json").is_file()]
        where = f"{folder} has no level_NNN.json for"
    else:
        n = len(_ladder())
        missing = [lv for lv in levels if not 1 <= lv <= n]
        where = f"the committed ladder has levels 1-{n}, not"
    if missing:
        shown = ", ".join(str(lv) for lv in missing[:5]) + (" ..." if len(missing) > 5 else "")
        raise SbiChurnError(f"levels: {where} {shown} ({len(missing)} of {len(levels)} asked for)")


def _blast_baseline(name: str) -> Callable:
    from sbi_churn.env.policies import goal_greedy_policy, random_policy

    return random_policy if name == "random" else goal_greedy_policy


def _blast_shapes(obs_mode: str) -> tuple:
    from sbi_churn.env.render import observation_shapes

    return observation_shapes(obs_mode)


#: The blast puzzle of :mod:`sbi_churn.env` (the committed ladder, or a folder of levels).
BLAST = Game(
    make=_blast_make,
    observe=_blast_observe,
    make_env=_blast_env,
    check_levels=_blast_check_levels,
    baseline_policy=_blast_baseline,
    observation_shapes=_blast_shapes,
    spatial_head=True,
)

GAMES: dict[str, Game] = {"blast": BLAST}


def register_game(name: str, game: Game) -> None:
    """Make ``game`` playable as ``AgentSpec(..., game=name)`` in this process."""
    GAMES[name] = game


def game_named(name: str) -> Game:
    """The registered game ``name``, or the :class:`Game` that ``"package.module:NAME"`` names."""
    if name not in GAMES and ":" in name:
        module, _, attribute = name.partition(":")
        GAMES[name] = getattr(importlib.import_module(module), attribute)
    if name not in GAMES:
        raise SbiChurnError(
            f"unknown game {name!r}; choose one of {', '.join(GAMES)} or name a Game as "
            "'package.module:NAME'"
        )
    return GAMES[name]
