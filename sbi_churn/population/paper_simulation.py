"""The paper's player-population simulation (Roohi et al. 2020, the "extended model").

Each simulated player ``i`` has three traits, drawn once:

* skill ``s_i ~ Normal(skill_mean, skill_sd)``, in units of the per-attempt noise;
* persistence ``m_i = floor(G_i)``, ``G_i ~ Gamma`` with mean ``persistence_mean`` and shape
  ``persistence_shape``: how many failed attempts of one level the player tolerates;
* boredom ``b_i ~ Beta`` with mean ``boredom_mean`` and concentration ``boredom_concentration``:
  the probability of quitting right after passing a level.

Players go through the levels in order. At level ``l`` with normalised difficulty ``d_l`` an
attempt passes when ``s_i + eps > difficulty_scale * d_l``, ``eps ~ Normal(0, 1)``, fresh per
attempt. After each failure the skill grows by ``learning_rate`` (for good: the player learns).
When a player's failures at a level exceed ``m_i`` the player churns (quits at that level);
after a pass the player churns with probability ``b_i``; otherwise the player goes on to the
next level. So the population drifts level by level toward skilled, persistent players.

Per level, over the players who tried it:

* ``pass_rate`` = mean of ``1 / attempts`` over players (0 for a player who never passed);
* ``churn_rate`` = share of players who quit at that level.

The simulation is vectorised over players (numpy); the loop over levels is inherent (who is
left depends on every earlier level). Random numbers are common across parameter values: every
draw is a fixed function of ``(seed, player, level, attempt)``, so an optimiser comparing two
parameter vectors sees differences of the model, not of the dice.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
from scipy import special

__all__ = ["PopulationParams", "PopulationSimulator", "SimulationResult", "simulate_population"]


@dataclass(frozen=True)
class PopulationParams:
    """Population parameters of the paper's simulation (see the module docstring).

    ``boredom_concentration`` (``alpha + beta`` of the boredom Beta) and ``persistence_shape``
    (the Gamma shape of persistence) are held fixed by the CMA-ES fit: with one pass and one
    churn rate per level they are barely identified.
    """

    skill_mean: float = 0.3
    skill_sd: float = 0.8
    difficulty_scale: float = 0.9
    learning_rate: float = 0.1
    persistence_mean: float = 12.0
    boredom_mean: float = 0.01
    boredom_concentration: float = 20.0
    persistence_shape: float = 3.0

    #: Fields the optimiser searches, in the order of :meth:`to_vector`.
    FITTED = (
        "skill_mean",
        "skill_sd",
        "difficulty_scale",
        "learning_rate",
        "persistence_mean",
        "boredom_mean",
    )

    def to_vector(self) -> np.ndarray:
        """Unconstrained coordinates for CMA-ES, shape ``(6,)``.

        ``[skill_mean, log skill_sd, log difficulty_scale, log learning_rate,
        log persistence_mean, logit boredom_mean]``.
        """
        return np.array(
            [
                self.skill_mean,
                np.log(self.skill_sd),
                np.log(self.difficulty_scale),
                np.log(self.learning_rate),
                np.log(self.persistence_mean),
                special.logit(self.boredom_mean),
            ]
        )

    @classmethod
    def from_vector(
        cls, x: np.ndarray, boredom_concentration: float = 20.0, persistence_shape: float = 3.0
    ) -> PopulationParams:
        """Inverse of :meth:`to_vector`; the fixed fields are passed separately."""
        x = np.asarray(x, dtype=float)
        return cls(
            skill_mean=float(x[0]),
            skill_sd=float(np.exp(x[1])),
            difficulty_scale=float(np.exp(x[2])),
            learning_rate=float(np.exp(x[3])),
            persistence_mean=float(np.exp(x[4])),
            boredom_mean=float(special.expit(x[5])),
            boredom_concentration=boredom_concentration,
            persistence_shape=persistence_shape,
        )

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class SimulationResult:
    """Per-level outcome of one simulation, arrays of shape ``(n_levels,)``.

    ``players`` is how many tried the level; ``pass_rate_se`` and ``churn_rate_se`` are the
    Monte-Carlo standard errors of the two rates given who tried (``sd / sqrt(players)``), NaN
    where nobody is left.
    """

    pass_rate: np.ndarray
    churn_rate: np.ndarray
    players: np.ndarray
    pass_rate_se: np.ndarray
    churn_rate_se: np.ndarray


class PopulationSimulator:
    """Simulates one population (fixed ``n_players`` and ``seed``) for any parameters.

    Every draw is a fixed function of ``(seed, player, level, attempt)``, so a player's dice do
    not depend on the parameters or on who else is still playing: the first ``first_block``
    attempts of a level come from a generator keyed by ``(seed, level)`` for the whole cohort,
    later attempts (few players make them) from a counter-based hash for those players only.
    With ``cache`` the first blocks are kept for later runs (``4 * n_players * first_block``
    bytes per level); results are the same with or without it.

    Parameters
    ----------
    n_levels:
        Length of the level sequence.
    n_players:
        Size of the simulated cohort at level 1.
    seed:
        Seed of every random draw.
    max_attempts:
        Cap on attempts per level (persistence is capped at ``max_attempts - 1`` failures).
    first_block:
        Attempts drawn for the whole cohort at each level; later attempts are drawn in
        doubling blocks for the players still trying.
    cache:
        Keep generated blocks in memory (for repeated runs, e.g. by CMA-ES).
    """

    def __init__(
        self,
        n_levels: int,
        n_players: int = 10_000,
        seed: int = 0,
        *,
        max_attempts: int = 100,
        first_block: int = 4,
        cache: bool = True,
    ) -> None:
        if n_levels < 1 or n_players < 1:
            raise ValueError("n_levels and n_players must be positive")
        self.n_levels = n_levels
        self.n_players = n_players
        self.seed = seed
        self.max_attempts = max_attempts
        self.first_block = first_block
        traits = np.random.default_rng([seed, 0, 0])
        self._skill_z = traits.standard_normal(n_players)
        self._persistence_u = traits.random(n_players)
        self._boredom_u = traits.random(n_players)
        if max_attempts > 256 or n_players >= 2**32 or n_levels >= 2**24:  # the hash's fields
            raise ValueError("the attempt-noise hash supports <= 256 attempts, < 2^32 players")
        self._seed_hash = _splitmix64(np.array([seed], dtype=np.uint64))[0]
        # Lazily filled level -> noise of the first block; generated once and reused.
        self._cache: dict[int, np.ndarray] | None = {} if cache else None
        self._boredom_cache: dict[int, np.ndarray] | None = {} if cache else None
        self._gamma_cache: tuple[float, np.ndarray] = (np.nan, np.empty(0))

    def block_size(self, block: int) -> int:
        """Attempts in block ``block``: ``first_block`` twice, then doubling (4, 4, 8, 16, ...).

        Blocks after the first only batch the work: the draws do not depend on them.
        """
        return self.first_block * 2 ** max(0, block - 1)

    def _first_block(self, level: int) -> np.ndarray:
        """Noise of every player's first ``first_block`` attempts at a level, ``(n_players, K)``.

        Nearly every player makes these attempts, so they are drawn for the whole cohort at
        once (fast, and cached).
        """
        if self._cache is not None and level in self._cache:
            return self._cache[level]
        rng = np.random.default_rng([self.seed, level + 1, 1])
        noise = rng.standard_normal((self.n_players, self.first_block), np.float32)
        if self._cache is not None:
            self._cache[level] = noise
        return noise

    def _later_noise(self, level: int, players: np.ndarray, first: int, size: int) -> np.ndarray:
        """Noise of attempts ``first .. first + size - 1`` of the given players, ``(n, size)``.

        Few players get this far, so the draws are made for them only, from a counter-based
        hash (SplitMix64) of ``(seed, level, player, attempt)``: a player's dice do not depend
        on who else is still trying.
        """
        key = (
            (np.uint64(level) << np.uint64(40))
            | (players.astype(np.uint64)[:, None] << np.uint64(8))
            | np.arange(first, first + size, dtype=np.uint64)[None, :]
        )
        z = _splitmix64(key ^ self._seed_hash)
        u = ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
        return special.ndtri(u).astype(np.float32)

    def _standard_persistence(self, shape: float) -> np.ndarray:
        """Gamma(shape) / shape quantiles of the players' persistence uniforms (mean 1)."""
        if self._gamma_cache[0] != shape:
            self._gamma_cache = (shape, special.gammaincinv(shape, self._persistence_u) / shape)
        return self._gamma_cache[1]

    def _boredom_draw(self, level: int) -> np.ndarray:
        """Uniform draws ``(n_players,)`` deciding boredom churn after a pass at ``level``."""
        if self._boredom_cache is not None and level in self._boredom_cache:
            return self._boredom_cache[level]
        draw = np.random.default_rng([self.seed, level + 1, 0]).random(self.n_players, np.float32)
        if self._boredom_cache is not None:
            self._boredom_cache[level] = draw
        return draw

    def run(self, difficulty: np.ndarray, params: PopulationParams) -> SimulationResult:
        """Simulate the cohort through levels with normalised difficulty ``(n_levels,)``."""
        return self.run_many(difficulty, [params])[0]

    def _traits(self, params: list[PopulationParams]):
        """Flattened traits of ``C`` copies of the cohort, one per parameter vector, ``(C*N,)``."""
        skill, allowed, boredom = [], [], []
        for p in params:
            skill.append(p.skill_mean + p.skill_sd * self._skill_z)
            # Attempts a player may make at one level before failing out: persistence + 1.
            persistence = p.persistence_mean * self._standard_persistence(p.persistence_shape)
            allowed.append(1 + np.minimum(np.floor(persistence), self.max_attempts - 1))
            a = p.boredom_mean * p.boredom_concentration
            b = (1 - p.boredom_mean) * p.boredom_concentration
            boredom.append(special.betaincinv(a, b, self._boredom_u))
        return (
            np.concatenate(skill).astype(np.float32),
            np.concatenate(allowed).astype(np.int64),
            np.concatenate(boredom).astype(np.float32),
        )

    def run_many(
        self, difficulty: np.ndarray, params: list[PopulationParams]
    ) -> list[SimulationResult]:
        """Simulate the cohort once per parameter vector, all in one vectorised pass.

        Copy ``c`` of the cohort plays with ``params[c]`` and the same dice as every other
        copy, so the results equal separate :meth:`run` calls; batching the candidates of one
        CMA-ES generation shares numpy's per-call overhead among them.
        """
        difficulty = np.asarray(difficulty, dtype=float)
        if difficulty.shape != (self.n_levels,):
            raise ValueError(f"difficulty has shape {difficulty.shape}, not ({self.n_levels},)")
        C, N, n = len(params), self.n_players, self.n_levels
        skill, allowed, boredom = self._traits(params)
        learning = np.array([p.learning_rate for p in params], dtype=np.float32)
        scale = np.array([p.difficulty_scale for p in params])
        copy_of = np.repeat(np.arange(C), N)  # flat index -> parameter vector
        player_of = np.tile(np.arange(N), C)  # flat index -> player (whose dice)
        active = np.arange(C * N)
        stats = {k: np.full((C, n), np.nan) for k in ("pass", "churn", "pass_se", "churn_se")}
        players = np.zeros((C, n), dtype=np.int64)
        for level in range(n):
            if active.size == 0:
                break
            copy, who = copy_of[active], player_of[active]
            count = np.bincount(copy, minlength=C)
            players[:, level] = count
            g = learning[copy]
            # gap: how far the noise must exceed the player's current skill to pass.
            gap = (scale[copy] * difficulty[level]).astype(np.float32) - skill[active]
            left = allowed[active]  # attempts still allowed at this level (a copy)
            attempts = np.zeros(active.size, dtype=np.int64)
            passed = np.zeros(active.size, dtype=bool)
            open_ = np.arange(active.size)
            block, first = 0, 0
            while open_.size:
                K = self.block_size(block)
                if block == 0:
                    noise = self._first_block(level)[who[open_]]
                else:
                    noise = self._later_noise(level, who[open_], first, K)
                first += K
                steps = g[open_, None] * np.arange(K, dtype=np.float32)
                success = noise - steps > gap[open_, None]
                if left[open_].min() < K:  # some players fail out inside this block
                    success &= np.arange(K) < left[open_, None]
                first_success = np.argmax(success, axis=1)
                any_success = success[np.arange(open_.size), first_success]
                used = np.minimum(np.where(any_success, first_success + 1, K), left[open_])
                attempts[open_] += used
                left[open_] -= used
                passed[open_[any_success]] = True
                # Failures in this block raise the skill for the next block's attempts.
                gap[open_] -= g[open_] * used
                open_ = open_[~any_success & (left[open_] > 0)]
                block += 1
            bored = passed & (self._boredom_draw(level)[who] < boredom[active])
            churned = ~passed | bored
            rate = np.where(passed, 1.0 / np.maximum(attempts, 1), 0.0)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean_rate = np.bincount(copy, rate, C) / count
                mean_churn = np.bincount(copy, churned, C) / count
                var_rate = np.maximum(np.bincount(copy, rate * rate, C) / count - mean_rate**2, 0)
                stats["pass"][:, level] = mean_rate
                stats["churn"][:, level] = mean_churn
                stats["pass_se"][:, level] = np.sqrt(var_rate / count)
                stats["churn_se"][:, level] = np.sqrt(mean_churn * (1 - mean_churn) / count)
            active = active[~churned]
        return [
            SimulationResult(
                pass_rate=stats["pass"][c],
                churn_rate=stats["churn"][c],
                players=players[c],
                pass_rate_se=stats["pass_se"][c],
                churn_rate_se=stats["churn_se"][c],
            )
            for c in range(C)
        ]


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser, elementwise on uint64 (wrapping arithmetic is intended)."""
    with np.errstate(over="ignore"):
        z = x + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * _MIX1
        z = (z ^ (z >> np.uint64(27))) * _MIX2
        return z ^ (z >> np.uint64(31))


def simulate_population(
    difficulty: np.ndarray,
    params: PopulationParams,
    n_players: int = 10_000,
    seed: int = 0,
    **kwargs,
) -> SimulationResult:
    """One simulation of ``n_players`` through levels of difficulty ``(n_levels,)``.

    See the module docstring; ``kwargs`` go to :class:`PopulationSimulator`.
    """
    difficulty = np.asarray(difficulty, dtype=float)
    simulator = PopulationSimulator(len(difficulty), n_players, seed, cache=False, **kwargs)
    return simulator.run(difficulty, params)
