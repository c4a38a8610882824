"""Simulated Runs and Human tables, seeded, for tests, examples and benchmarks.

Not a benchmark of predictors against each other (the Human table comes from the paper's own
population simulation, which favours the extended predictor); the virtual-human benchmark
under ``data/`` is the fair one. The generative story, per level ``l`` of ``n_levels``:

* latent difficulty ``z_l``: a slow upward trend, level noise and a few hard spikes,
  standardised to mean 0 and sd 1 over the sequence;
* a human move limit ``H_l ~ U{15..40}`` and goal units ``G_l ~ U{10..80}``;
* an AI agent with skill ``a`` and its move budget (``budget_factor * H_l``) passes a run with
  probability ``sigmoid(a - 1.6 * z_l + u_l)``, ``u_l ~ N(0, ai_noise)`` shared by the agents
  (what AI play cannot see of a level). A passed run keeps a share of its budget, Beta with
  mean ``0.45 * sigmoid(a - z_l + u_l - 0.5)``; a failed run clears a share of the goal units,
  Beta with mean ``0.95 * sigmoid(a - z_l + u_l + 0.8)``, strictly below all of them;
* humans: :func:`sbi_churn.population.paper_simulation.simulate_population` on ``z_l``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import special

from ..population.paper_simulation import PopulationParams, simulate_population
from ..tables import validate_human, validate_runs

__all__ = [
    "DEFAULT_AGENTS",
    "AgentSpec",
    "SyntheticStudy",
    "simulate_difficulty",
    "simulate_human",
    "simulate_runs",
    "simulate_study",
]


@dataclass(frozen=True)
class AgentSpec:
    """A simulated AI player: skill (logit scale), runs per level, budget as a multiple of H_l."""

    skill: float
    runs: int
    budget_factor: float = 1.0


#: The paper's two agents: PPO with 1 000 runs and 4x the human move limit, DRL-Myopic MCTS
#: with 20 runs and the human limit (stronger per run: it plans).
DEFAULT_AGENTS: dict[str, AgentSpec] = {
    "ppo": AgentSpec(skill=0.5, runs=1000, budget_factor=4.0),
    "mcts-drl-myopic": AgentSpec(skill=1.5, runs=20, budget_factor=1.0),
}


@dataclass
class SyntheticStudy:
    """A simulated study: ``runs``, ``human`` and the truth behind them."""

    runs: pd.DataFrame
    human: pd.DataFrame
    difficulty: np.ndarray
    population: PopulationParams
    level_info: pd.DataFrame = field(repr=False)


def simulate_difficulty(n_levels: int, seed: int = 0, *, spike_share: float = 0.06) -> np.ndarray:
    """Latent level difficulty ``(n_levels,)``, standardised (mean 0, sd 1 over the levels)."""
    rng = np.random.default_rng([seed, 101])
    position = np.linspace(0, 1, n_levels)
    z = 1.2 * position + 0.8 * rng.standard_normal(n_levels)
    spikes = rng.random(n_levels) < spike_share
    z[spikes] += rng.uniform(1.0, 2.0, spikes.sum())
    if n_levels == 1:
        return np.zeros(1)
    return (z - z.mean()) / z.std()


def _level_info(n_levels: int, seed: int, ai_noise: float) -> pd.DataFrame:
    rng = np.random.default_rng([seed, 202])
    return pd.DataFrame(
        {
            "level": np.arange(1, n_levels + 1),
            "human_move_limit": rng.integers(15, 41, n_levels),
            "goals_required": rng.integers(10, 81, n_levels),
            "ai_level_noise": ai_noise * rng.standard_normal(n_levels),
        }
    )


def _beta(rng: np.random.Generator, mean: np.ndarray, concentration: float) -> np.ndarray:
    mean = np.clip(mean, 1e-3, 1 - 1e-3)
    return rng.beta(mean * concentration, (1 - mean) * concentration)


def simulate_runs(
    difficulty: np.ndarray,
    agents: Mapping[str, AgentSpec] | None = None,
    seed: int = 0,
    *,
    ai_noise: float = 0.35,
    level_info: pd.DataFrame | None = None,
) -> pd.DataFrame:
    """A validated Runs table of every agent on every level (see the module docstring)."""
    difficulty = np.asarray(difficulty, dtype=float)
    n_levels = len(difficulty)
    agents = DEFAULT_AGENTS if agents is None else agents
    info = _level_info(n_levels, seed, ai_noise) if level_info is None else level_info
    tables = []
    for k, (name, spec) in enumerate(sorted(agents.items())):
        rng = np.random.default_rng([seed, 303, k])
        level = np.repeat(np.arange(n_levels), spec.runs)
        strength = spec.skill - difficulty[level] + info["ai_level_noise"].to_numpy()[level]
        passed = rng.random(level.size) < special.expit(strength - 0.6 * difficulty[level])
        budget = np.maximum(
            1, np.round(spec.budget_factor * info["human_move_limit"].to_numpy()[level])
        ).astype(np.int64)
        goals = info["goals_required"].to_numpy()[level]
        tables.append(agent_runs(rng, name, level, strength, passed, budget, goals, spec.runs))
    return validate_runs(pd.concat(tables, ignore_index=True), source="simulated runs")


def agent_runs(
    rng: np.random.Generator,
    name: str,
    level: np.ndarray,
    strength: np.ndarray,
    passed: np.ndarray,
    budget: np.ndarray,
    goals: np.ndarray,
    n_runs: int,
) -> pd.DataFrame:
    """One agent's Runs rows: ``n_runs`` runs of each level, row ``i`` a run of level index
    ``level[i]`` with pass indicator ``passed[i]``, move budget and goal units.

    A run's share of moves left, when it passes, is Beta with mean
    ``0.45 expit(strength - 0.5)`` (concentration 8), and the share of goal units a failed run
    clears is Beta with mean ``0.95 expit(strength + 0.8)`` (concentration 6), so stronger
    play passes with more moves left and fails closer to the goals.
    """
    left_share = _beta(rng, 0.45 * special.expit(strength - 0.5), 8.0)
    moves_left = np.floor(left_share * budget).astype(np.int64)
    moves_used = np.where(passed, np.maximum(budget - moves_left, 1), budget)
    cleared_share = _beta(rng, 0.95 * special.expit(strength + 0.8), 6.0)
    # A failed run stays strictly below the goal units: that is what saturates best-run
    # goal features at 1 once a few runs pass.
    goals_cleared = np.where(
        passed, goals, np.minimum(np.floor(cleared_share * goals), goals - 1)
    ).astype(np.int64)
    return pd.DataFrame(
        {
            "level": level + 1,
            "agent": name,
            "run": np.tile(np.arange(n_runs), level.size // n_runs),
            "seed": rng.integers(0, 2**31 - 1, level.size),
            "passed": passed,
            "moves_used": moves_used,
            "move_budget": budget,
            "goals_required": goals,
            "goals_cleared": goals_cleared,
        }
    )


def simulate_human(
    difficulty: np.ndarray,
    population: PopulationParams | None = None,
    n_players: int = 20_000,
    seed: int = 0,
    *,
    telemetry_levels: Sequence[int] | None = None,
) -> pd.DataFrame:
    """A validated Human table from the paper's population simulation on ``difficulty``.

    ``telemetry_levels`` (1-based) keeps only those rows; levels nobody reached are dropped.
    """
    population = PopulationParams() if population is None else population
    result = simulate_population(np.asarray(difficulty, dtype=float), population, n_players, seed)
    human = pd.DataFrame(
        {
            "level": np.arange(1, len(difficulty) + 1),
            "pass_rate": result.pass_rate,
            "churn_rate": result.churn_rate,
            "players": result.players,
        }
    )
    human = human[human["players"] > 0]
    if telemetry_levels is not None:
        human = human[human["level"].isin(list(telemetry_levels))]
    return validate_human(human.reset_index(drop=True), source="simulated human")


def simulate_study(
    n_levels: int = 168,
    *,
    agents: Mapping[str, AgentSpec] | None = None,
    population: PopulationParams | None = None,
    n_players: int = 20_000,
    seed: int = 0,
    ai_noise: float = 0.35,
) -> SyntheticStudy:
    """Difficulty, AI runs and human telemetry for a ladder of ``n_levels``, all seeded."""
    population = PopulationParams() if population is None else population
    difficulty = simulate_difficulty(n_levels, seed)
    info = _level_info(n_levels, seed, ai_noise)
    runs = simulate_runs(difficulty, agents, seed, level_info=info)
    human = simulate_human(difficulty, population, n_players, seed)
    return SyntheticStudy(
        runs=runs, human=human, difficulty=difficulty, population=population, level_info=info
    )
