"""The AI players of the Runs table, each playing one run of one level from a seed.

Agent names (the Runs table's ``agent`` column)::

    ppo               the trained PPO policy, sampling its actions (4 x the human moves)
    mcts-vanilla      MCTS, uniform rollouts, gamma 1                (human moves)
    mcts-drl          MCTS, rollouts sampled from the PPO policy, gamma 1
    mcts-myopic       MCTS, uniform rollouts, gamma 0.9
    mcts-drl-myopic   MCTS, PPO rollouts, gamma 0.9
    random            a uniformly random valid tap                   (human moves)
    greedy            the game's goal-greedy policy                  (human moves)

:func:`play_run` plays one run and returns its Runs-table row: the keys of the contract plus
``reward`` (sum of game rewards), ``wall_s``, ``fidelity`` (of the real game),
``budget_multiplier`` (move budget / human move limit) and, for MCTS,
``planning_fidelity`` and ``iterations``. Everything random in a run comes from its ``seed``:
the real game's spawns, the agent's choices and the planner's own generator.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import lru_cache, partial
from typing import Any

import numpy as np

from sbi_churn.tables.errors import SbiChurnError

from .games import game_named
from .mcts import MCTS, VARIANTS, MCTSConfig

__all__ = ["AGENTS", "Agent", "AgentSpec", "drl_rollout_policy", "one_blas_thread", "play_run"]

#: A player's choice of tap: ``(game, rng) -> tap``.
Choose = Callable[[Any, np.random.Generator], int]


@dataclass(frozen=True)
class Agent:
    """An entry of :data:`AGENTS`: what a named agent needs and how it plays.

    A planner (``mcts`` set: MCTS with these settings) or a policy (``policy(spec)`` gives the
    ``(game, rng) -> tap`` it plays). ``budget_multiplier`` is its default move budget over the
    human move limit; ``needs_checkpoint`` says it reads a PPO checkpoint.
    """

    needs_checkpoint: bool = False
    budget_multiplier: float = 1.0
    mcts: MCTSConfig | None = None
    policy: Callable[[AgentSpec], Choose] | None = None


class AgentError(SbiChurnError):
    """An agent was asked for with settings it cannot play with."""


@dataclass(frozen=True)
class AgentSpec:
    """Which player, and how it plays. Picklable, so workers and Ray tasks receive it.

    ``move_budget_multiplier`` defaults to 4 for PPO (the paper's Sec. 4.1) and 1 (the human
    move limit) for everyone else. ``fidelity`` is the real game's; ``planning_fidelity`` the
    MCTS simulator's. ``mcts`` overrides :class:`~sbi_churn.agents.mcts.MCTSConfig` fields
    (e.g. ``{"iterations": 50}``). ``game`` names an entry of
    :data:`~sbi_churn.agents.games.GAMES`; a ``levels_folder`` of ``level_NNN.json`` files
    replaces the committed ladder.
    """

    name: str
    checkpoint: str | None = None
    move_budget_multiplier: float | None = None
    fidelity: str = "full"
    planning_fidelity: str = "planning"
    mcts: dict = field(default_factory=dict)
    game: str = "blast"
    levels_folder: str | None = None

    def __post_init__(self) -> None:
        if self.name not in AGENTS:
            raise AgentError(f"unknown agent {self.name!r}; choose one of {', '.join(AGENTS)}")
        if self.agent.needs_checkpoint and not self.checkpoint:
            raise AgentError(
                f"agent {self.name!r} needs a PPO checkpoint (--checkpoint FOLDER); train one "
                "with `sbi-churn train-ppo`"
            )

    @property
    def agent(self) -> Agent:
        """This agent's entry of :data:`AGENTS`."""
        return AGENTS[self.name]

    @property
    def multiplier(self) -> float:
        if self.move_budget_multiplier is not None:
            return float(self.move_budget_multiplier)
        return self.agent.budget_multiplier

    @property
    def mcts_config(self):
        return replace(self.agent.mcts, **self.mcts)

    def extras(self) -> dict:
        """Columns stating how the runs were made (fidelity, search budget)."""
        out: dict[str, Any] = {"fidelity": self.fidelity, "budget_multiplier": self.multiplier}
        if self.agent.mcts is not None:
            out["planning_fidelity"] = self.planning_fidelity
            out["iterations"] = self.mcts_config.iterations
        return out


# -- games and observations -------------------------------------------------------------------


def check_levels(spec: AgentSpec, levels: list[int]) -> None:
    """Raise one :class:`SbiChurnError` naming the requested levels that do not exist.

    The committed ladder has levels ``1 .. len(ladder)``; a ``levels_folder`` must hold
    ``level_NNN.json`` for every level asked for. Checked before any run is played, so a typo
    in ``--levels`` does not surface as a traceback from a worker.
    """
    game_named(spec.game).check_levels(levels, spec.levels_folder)


def make_game(spec: AgentSpec, level: int, seed: int, fidelity: str) -> Any:
    """The game of ``level`` with this agent's move budget."""
    return game_named(spec.game).make(level, seed, spec.multiplier, fidelity, spec.levels_folder)


def observe(spec: AgentSpec, game: Any, obs_mode: str) -> dict:
    """The policy's observation of ``game`` (the same one the environment gives PPO)."""
    return game_named(spec.game).observe(game, obs_mode)


@lru_cache(maxsize=4)
def _policy(folder: str, game: str = "blast"):
    from sbi_churn.tables.errors import require

    require("torch", "agents", "The PPO policy")  # names the extra, not just the module
    from .checkpoint import CheckpointError, PPOPolicy

    policy = PPOPolicy(folder)
    observation_shapes = game_named(game).observation_shapes
    if observation_shapes is not None:
        meta = policy.meta
        image, vector_size = observation_shapes(policy.obs_mode)
        wanted = (list(image), vector_size)
        if (meta["image_shape"], meta["vector_dim"]) != wanted:
            # A policy of an older observation layout would read the board wrongly, or fail
            # deep inside torch with a shape error.
            raise CheckpointError(
                f"{folder}: the policy was trained on observations of shape "
                f"{tuple(meta['image_shape'])} + vector {meta['vector_dim']}; the game now "
                f"gives {tuple(wanted[0])} + vector {wanted[1]} (an older layout). Retrain it "
                "with `sbi-churn train-ppo` or use agents/checkpoints/ppo_ladder"
            )
    return policy


def one_blas_thread() -> None:
    """Limit numpy's BLAS to one thread in this process (a player is one core's work).

    OpenBLAS defaults to one thread per core; on a shared 2-core machine its threads wait on
    each other, and a 256 x 2048 matrix-vector product of the policy took 1.8 ms instead of
    0.08. Per-element results do not depend on the thread count (each output is one dot
    product, computed alike). Without ``threadpoolctl`` (scikit-learn's dependency) nothing
    changes."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - installed with scikit-learn
        return
    threadpool_limits(1, user_api="blas")


def drl_rollout_policy(spec: AgentSpec):
    """``(game, rng) -> tap`` sampled from the PPO policy, for the DRL MCTS variants.

    The distribution of :meth:`~sbi_churn.agents.checkpoint.PPOPolicy.act` (the softmax of the
    logits over the taps of ``action_mask()``), drawn with the caller's generator, but cheaper
    per rollout move: the logits come from
    :class:`~sbi_churn.agents.networks.NumpyPolicyHead` (a spatial head's ``(16, 16)`` cell
    logits, exponentiated before they are repeated to the taps: the same weights), and
    instead of the whole mask (the
    nearest item of all 1 024 taps) a tap is drawn from the unmasked softmax and redrawn until
    its nearest item is a target (rejection sampling: accepted taps follow the masked
    softmax exactly). A trained policy puts ~40 % of its mass on valid taps (15 % at worst
    over 170 ladder states), so ~2.5 draws a move; after ``_MAX_DRAWS`` the mask is built."""
    policy = _policy(spec.checkpoint, spec.game)  # first: it says which extra brings torch
    from .networks import NumpyPolicyHead

    head = NumpyPolicyHead(policy.agent)
    obs_mode = policy.obs_mode
    one_blas_thread()

    def rollout_policy(game: Any, rng: np.random.Generator) -> int:
        obs = observe(spec, game, obs_mode)
        if head.spatial:  # a cell's taps share its logit: exponentiate the cells, then repeat
            cells = head.cells(obs["image"], obs["vector"]).astype(np.float64)
            weights = np.exp(cells - np.maximum.reduce(cells, axis=None))
            (h, w), f = weights.shape, head.factor
            weights = np.broadcast_to(weights[:, None, :, None], (h, f, w, f)).reshape(-1)
        else:
            logits = head(obs["image"], obs["vector"]).astype(np.float64)
            weights = np.exp(logits - np.maximum.reduce(logits))  # no ndarray.max wrapper
        return _masked_draw(game, weights.cumsum(), rng)

    return rollout_policy


_MAX_DRAWS = 64


def _masked_draw(game: Any, cdf: np.ndarray, rng: np.random.Generator) -> int:
    """A tap drawn with probability ``diff(cdf)`` restricted to ``game.action_mask()`` (see
    :func:`drl_rollout_policy`); ``cdf`` ``(n_actions,)`` is the unnormalised cumulative sum."""
    last = len(cdf) - 1
    if hasattr(game, "draw_target_tap"):  # the blast game checks one tap at a time
        tap = game.draw_target_tap(cdf, rng, _MAX_DRAWS)
        if tap >= 0:
            return tap
    mask = game.action_mask()
    if not mask.any():  # every target out of the taps' reach: the taps that snap to one
        mask = np.zeros_like(mask)
        mask[game.legal_actions()] = True
    weights = np.diff(cdf, prepend=0.0) * mask
    return min(
        int(np.searchsorted(np.cumsum(weights), rng.random() * weights.sum(), "right")), last
    )


def _baseline_policy(name: str, spec: AgentSpec) -> Choose:
    return game_named(spec.game).baseline_policy(name)


def _ppo_policy(spec: AgentSpec) -> Choose:
    policy = _policy(spec.checkpoint, spec.game)
    return lambda g, r: policy.act(observe(spec, g, policy.obs_mode), g.action_mask(), r)


#: The Runs table's agents by name (its ``agent`` column); see the module docstring.
AGENTS: dict[str, Agent] = {
    "ppo": Agent(needs_checkpoint=True, budget_multiplier=4.0, policy=_ppo_policy),
    **{
        name: Agent(needs_checkpoint=config.rollout_policy == "drl", mcts=config)
        for name, config in VARIANTS.items()
    },
    "random": Agent(policy=partial(_baseline_policy, "random")),
    "greedy": Agent(policy=partial(_baseline_policy, "greedy")),
}


# -- one run ----------------------------------------------------------------------------------


def play_run(spec: AgentSpec, level: int, seed: int) -> dict:
    """Play one run of ``level`` with ``seed``; return its Runs-table row (without run/agent)."""
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    game_seed, agent_seed = (int(s) for s in rng.integers(2**31, size=2))
    game = make_game(spec, level, game_seed, spec.fidelity)
    total = 0.0
    if spec.agent.mcts is not None:
        one_blas_thread()
        config = spec.mcts_config
        sim = make_game(spec, level, game_seed, spec.planning_fidelity)
        rollout = drl_rollout_policy(spec) if config.rollout_policy == "drl" else None
        planner = MCTS(sim, config, rollout, seed=agent_seed)
        while not game.done:
            action = planner.plan(game)
            total += game.step(action)[0]
            planner.advance(action, game)
    else:
        agent_rng = np.random.default_rng(agent_seed)
        choose = spec.agent.policy(spec)
        while not game.done:
            total += game.step(choose(game, agent_rng))[0]
    return {
        "level": int(level),
        "seed": int(seed),
        **game.run_record(),
        "reward": float(total),
        "wall_s": time.perf_counter() - start,
        **spec.extras(),
    }
