"""Environments for PPO: which game to build, and a vector of them stepped in subprocesses.

:class:`EnvSpec` is a small picklable description ("the blast game, compact view, 4 x the human
moves") that any process can turn into an environment for a given level. :class:`VecEnv` steps
``n_envs`` such environments, split over ``n_workers`` subprocesses (0 = in this process), and
resets each one when its episode ends with a level sampled from the training levels, so one
policy trains across the ladder (the default) or on one level (the paper's per-level policies).

The subprocesses are a :class:`~sbi_churn.parallel.WorkerGroup`, each stepping its slice of the
environments one after the other. Gymnasium's ``AsyncVectorEnv`` would not do: it starts one
process per environment (PPO's 10 environments on a 2-core machine), wants a ``gymnasium.Env``
with declared spaces (a game registered in :mod:`~sbi_churn.agents.games`, like the tests' toy
game, need not have them).

Each step returns stacked arrays: ``obs`` (dict of ``(n_envs, ...)``), ``reward (n_envs,)``,
``done (n_envs,)`` (the episode ended with this step; the returned observation then already
belongs to the next episode), ``mask (n_envs, n_actions)`` and a list of finished-episode
records ``{"level", "return", "passed", "moves_used", "move_budget", "length"}``.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from sbi_churn.parallel import WorkerGroup

__all__ = ["EnvSpec", "VecEnv"]


@dataclass(frozen=True)
class EnvSpec:
    """What environment to build. ``game`` names an entry of
    :data:`~sbi_churn.agents.games.GAMES` (``"blast"``: the real game); a ``levels_folder`` of
    ``level_NNN.json`` files replaces the committed ladder."""

    game: str = "blast"
    obs_mode: str = "compact"
    move_budget_multiplier: float = 4.0  # Sec. 4.1: the agent gets 4 x the human move limit
    fidelity: str = "full"
    levels_folder: str | None = None  # level_NNN.json files instead of the committed ladder

    def make(self, level: Any, seed: int) -> Any:
        """A Gymnasium-style environment for ``level`` (a 1-based ladder index, or for the real
        game also a ``Level`` or a level file); reset it with ``seed``."""
        from .games import game_named

        return game_named(self.game).make_env(
            level, self.obs_mode, self.fidelity, self.move_budget_multiplier, self.levels_folder
        )

    def to_dict(self) -> dict:
        return asdict(self)


class _EnvSlot:
    """One environment that restarts itself on a freshly sampled level when it ends."""

    def __init__(self, spec: EnvSpec, levels: list[int], seed: int) -> None:
        self.spec = spec
        self.levels = levels
        self.rng = np.random.default_rng(seed)
        self.envs: dict[int, Any] = {}  # one cached environment per level
        self.episode_return = 0.0
        self.length = 0

    def reset(self) -> tuple[dict, np.ndarray]:
        k = int(self.rng.integers(len(self.levels)))
        if k not in self.envs:
            self.envs[k] = self.spec.make(self.levels[k], 0)
        self.env = self.envs[k]
        level = self.levels[k]
        self.level = int(level) if isinstance(level, int | np.integer) else str(level.name)
        obs, info = self.env.reset(seed=int(self.rng.integers(2**31)))
        self.episode_return, self.length = 0.0, 0
        return obs, np.asarray(info["action_mask"], dtype=bool)

    def step(self, action: int) -> tuple[dict, float, bool, np.ndarray, dict | None]:
        obs, reward, terminated, truncated, info = self.env.step(int(action))
        self.episode_return += float(reward)
        self.length += 1
        done = bool(terminated or truncated)
        finished = None
        if done:
            record = self.env.game.run_record()
            finished = {
                "level": self.level,
                "return": self.episode_return,
                "length": self.length,
                "passed": record["passed"],
                "moves_used": record["moves_used"],
                "move_budget": record["move_budget"],
                "goals_cleared_pct": record["goals_cleared"] / max(1, record["goals_required"]),
            }
            obs, mask = self.reset()
        else:
            mask = np.asarray(info["action_mask"], dtype=bool)
        return obs, float(reward), done, mask, finished


def _stack(obs: list[dict]) -> dict[str, np.ndarray]:
    return {k: np.stack([o[k] for o in obs]) for k in obs[0]}


class _Group:
    """A slice of the environments, stepped one after the other."""

    def __init__(self, spec: EnvSpec, levels: list[int], seeds: list[int]) -> None:
        self.slots = [_EnvSlot(spec, levels, s) for s in seeds]

    def reset(self):
        out = [s.reset() for s in self.slots]
        return [o for o, _ in out], [m for _, m in out]

    def step(self, actions):
        out = [s.step(a) for s, a in zip(self.slots, actions, strict=True)]
        return tuple(list(x) for x in zip(*out, strict=True))


class VecEnv:
    """``n_envs`` environments in ``n_workers`` subprocesses (0: all in this process).

    Parameters
    ----------
    spec:
        What to build.
    levels:
        Levels sampled (uniformly, per episode) for each new episode: ladder indices, or
        anything else :meth:`EnvSpec.make` accepts.
    n_envs, n_workers:
        Environments, and processes they are spread over.
    seed:
        Seeds every environment's level sampling and game seeds.
    """

    def __init__(
        self, spec: EnvSpec, levels: list[int], n_envs: int, n_workers: int = 0, seed: int = 0
    ) -> None:
        self.n_envs = n_envs
        seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(n_envs)]
        self.local: _Group | None = None
        self.workers: WorkerGroup | None = None
        self.slices = np.array_split(np.arange(n_envs), max(1, min(n_workers, n_envs)))
        if n_workers <= 0:
            self.local = _Group(spec, list(levels), seeds)
        else:
            self.workers = WorkerGroup(
                _Group, [(spec, list(levels), [seeds[i] for i in part]) for part in self.slices]
            )

    def _call(self, method: str, per_slice: list[tuple]) -> list[list]:
        """``method`` of every slice's group, the lists it answers joined in environment order."""
        if self.local is not None:
            parts = [getattr(self.local, method)(*args) for args in per_slice]
        else:
            parts = self.workers.call(method, per_slice)
        return [list(itertools.chain.from_iterable(c)) for c in zip(*parts, strict=True)]

    def reset(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        obs, masks = self._call("reset", [()] * len(self.slices))
        return _stack(obs), np.stack(masks)

    def step(self, actions: np.ndarray):
        """Step every environment; see the module docstring for what comes back."""
        per_slice = [(actions[part],) for part in self.slices]
        obs, rewards, dones, masks, finished = self._call("step", per_slice)
        return (
            _stack(obs),
            np.asarray(rewards, dtype=np.float32),
            np.asarray(dones, dtype=bool),
            np.stack(masks),
            [f for f in finished if f is not None],
        )

    def close(self) -> None:
        if self.workers is not None:
            self.workers.close()
