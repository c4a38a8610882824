"""The blast puzzle as a Gymnasium environment: :class:`BlastPuzzleEnv`."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .game import BlastGame
from .levels import Level, load_level
from .moves import RewardWeights
from .render import compact_grid, frame, observation_shapes, vector
from .targets import N_ACTIONS

__all__ = ["ENV_ID", "BlastPuzzleEnv"]

ENV_ID = "sbi_churn/BlastPuzzle-v0"


def resolve_level(level) -> Level:
    """A level from a 1-based ladder index, a :class:`Level`, a dict or a JSON path."""
    if isinstance(level, bool):
        raise TypeError("level is a bool; expected a ladder index, a Level or a path")
    if isinstance(level, int | np.integer):
        from .ladder import ladder

        levels = ladder()
        if not 1 <= int(level) <= len(levels):
            raise ValueError(f"level is {level}; the ladder has levels 1..{len(levels)}")
        return levels[int(level) - 1]
    if isinstance(level, Level | dict | str | Path):
        return load_level(level)
    raise TypeError(f"level is {type(level).__name__}; expected a ladder index, Level or path")


class BlastPuzzleEnv(gym.Env):
    """A physics-based blast puzzle level (Roohi et al. 2021, Section 4.1, open stand-in).

    ## Action space
    ``Discrete(1024)``: a tap on a 32 x 32 grid over the playfield (``row * 32 + col``, row 0
    at the top). The tap acts on the nearest group or booster; ``info["action_mask"]`` and
    :meth:`action_masks` mark the taps whose nearest item is one (MaskablePPO's convention).
    Every tap is one move.

    ## Observation space
    ``Dict(image, vector)``. ``obs_mode="rgb"``: ``image`` is ``Box(0, 255, (84, 84, 3),
    uint8)``, the board as drawn. ``obs_mode="compact"``: ``image`` is ``Box(0, 1, (12, 16,
    16), float32)``, occupancy channels first (6 colours, rocket, bomb, colour bomb, crate hit
    points / 3, balloon, and the items the open goals still want; see
    :func:`~sbi_churn.env.render.compact_grid`). ``vector`` is ``Box(0, 1, (20,), float32)``:
    moves left, goals left, ..., and what the goal panel shows: bubbles wanted per colour, crate
    and balloon goals open (:func:`~sbi_churn.env.render.vector`).

    ## Rewards
    :class:`~sbi_churn.env.moves.RewardWeights`: a small penalty per move, goal progress,
    obstacles hit, a win bonus (more with moves left) or a loss penalty.

    ## Starting state
    The level's starting board (fixed by the level); the spawn generator is seeded from
    ``reset(seed=...)`` through ``self.np_random``.

    ## Episode end
    Terminated when every goal is met (passed) or the move budget, ``move_budget_multiplier``
    times the level's human ``move_limit`` (rounded, at least 1), is spent. Never truncated.
    The final ``info`` holds ``passed, moves_used, move_budget, goals_required,
    goals_cleared`` (every step's ``info`` does).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        level=1,
        obs_mode: str = "rgb",
        move_budget_multiplier: float = 1.0,
        fidelity: str = "full",
        render_mode: str | None = None,
        reward_weights: RewardWeights | None = None,
        render_size: int = 480,
    ) -> None:
        if obs_mode not in ("rgb", "compact"):
            raise ValueError(f"obs_mode is {obs_mode!r}; expected 'rgb' or 'compact'")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode is {render_mode!r}; expected None or 'rgb_array'")
        if move_budget_multiplier <= 0:
            raise ValueError(f"move_budget_multiplier is {move_budget_multiplier}; expected > 0")
        self.level = resolve_level(level)
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        self.render_size = render_size
        budget = max(1, round(self.level.move_limit * move_budget_multiplier))
        self.game = BlastGame(
            self.level, seed=0, move_budget=budget, fidelity=fidelity, reward_weights=reward_weights
        )
        image_shape, vector_size = observation_shapes(obs_mode)
        if obs_mode == "rgb":
            image = spaces.Box(0, 255, image_shape, np.uint8)
        else:
            image = spaces.Box(0.0, 1.0, image_shape, np.float32)
        self.observation_space = spaces.Dict(
            {"image": image, "vector": spaces.Box(0.0, 1.0, (vector_size,), np.float32)}
        )
        self.action_space = spaces.Discrete(N_ACTIONS)

    def _obs(self) -> dict:
        image = frame(self.game) if self.obs_mode == "rgb" else compact_grid(self.game)
        return {"image": image, "vector": vector(self.game)}

    def _info(self, info: dict | None = None) -> dict:
        out = dict(info) if info else self.game.run_record()
        out["action_mask"] = self.game.action_mask()
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.game.reset(int(self.np_random.integers(2**63 - 1)))
        return self._obs(), self._info()

    def step(self, action):
        reward, done, info = self.game.step(int(action))
        return self._obs(), reward, done, False, self._info(info)

    def action_masks(self) -> np.ndarray:
        """``(1024,)`` bool: the taps whose nearest item is a valid group or booster."""
        return self.game.action_mask()

    def render(self):
        if self.render_mode == "rgb_array":
            return frame(self.game, self.render_size)
        return None
