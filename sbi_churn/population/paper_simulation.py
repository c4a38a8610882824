"""The paper's player-population simulation (Roohi et al. 2020, the "extended model").

Each simulated player ``i`` has three traits, drawn once:

* skill ``s_i ~ Normal(skill_mean, skill_sd)``, in units of the per-attempt noise;
* persistence ``m_i = floor(G_i)``, ``G_i ~ Gamma`` with mean ``persistence_mean`` and shape
  ``persistence_shape``: how many failed attempts of one level the player tolerates;
* boredom ``b_i ~ Beta`` with mean ``boredom_mean`` and concentration ``boredom_concentration``:
  the probability of quitting right after passing a level.

Players go through the levels in order. At level ``l`` with normalised difficulty ``d_l`` the
player needs the noise ``gap_i = difficulty_scale * d_l - s_i`` to pass, and the skill grows by
``g = learning_rate`` after each failed attempt (for the rest of the level), so attempt
``k = 0, 1, 2, ...`` passes when

    eps_k + g * k > gap_i,    eps_k ~ Normal(0, 1) fresh per attempt,

i.e. ``s_i + g k + eps_k > difficulty_scale * d_l``; the pass probability of attempt ``k`` is
``Phi(s_i + g k - difficulty_scale * d_l)``, rising with ``k``.
When a player's failures at a level exceed ``m_i`` the player churns (quits at that level);
after a pass the player churns with probability ``b_i``; otherwise the player goes on to the
next level. So the population drifts level by level toward skilled, persistent players.

Per level, over the players who tried it:

* ``pass_rate`` = mean of ``1 / attempts`` over players (0 for a player who never passed);
* ``churn_rate`` = share of players who quit at that level.

The simulation is vectorised over players and over parameter vectors (numpy); the loop over
levels is inherent (who is left depends on every earlier level). Random numbers are common
across parameter values (:mod:`sbi_churn.population.cohort_dice`), so an optimiser comparing
two parameter vectors sees differences of the model, not of the dice.

The attempts are simulated in blocks of 4, 4, 8, 16, ... attempts (for the players still trying)
only to batch the work: the rule above is evaluated as written, in float32
(``eps_k + g * float32(k) > gap``), so the blocks do not change any outcome.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np
from scipy import special

from .cohort_dice import CohortDice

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

    Its random draws are those of a :class:`~sbi_churn.population.cohort_dice.CohortDice`
    (``dice``): a fixed function of ``(seed, player, level, attempt)``, so the same for every
    parameter vector. With ``cache`` they are kept for later runs; results are the same with
    or without it.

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
        self.dice = CohortDice(
            n_levels,
            n_players,
            seed,
            max_attempts=max_attempts,
            first_block=first_block,
            cache=cache,
        )

    def block_size(self, block: int) -> int:
        """Attempts in block ``block``: ``first_block`` twice, then doubling (4, 4, 8, 16, ...).

        Blocks batch the work over the players still trying; neither the draws nor the
        outcomes depend on them.
        """
        return self.first_block * 2 ** max(0, block - 1)

    def run(self, difficulty: np.ndarray, params: PopulationParams) -> SimulationResult:
        """Simulate the cohort through levels with normalised difficulty ``(n_levels,)``."""
        return self.run_many(difficulty, [params])[0]

    def _traits(self, params: list[PopulationParams]):
        """Traits of every player in ``C`` copies of the cohort, each ``(n_players, C)``.

        Column ``c`` plays with ``params[c]``: skill ``skill_mean + skill_sd z`` (float32),
        attempts allowed at one level ``1 + min(floor(m), max_attempts - 1)`` and boredom ``b``
        (float32).
        """
        C, N = len(params), self.n_players
        skill = np.empty((C, N), np.float32)
        allowed = np.empty((C, N), np.int64)
        boredom = np.empty((C, N), np.float32)
        for c, p in enumerate(params):
            skill[c] = p.skill_mean + p.skill_sd * self.dice.skill_z
            # Attempts a player may make at one level before failing out: persistence + 1.
            persistence = p.persistence_mean * self.dice.standard_persistence(p.persistence_shape)
            allowed[c] = 1 + np.minimum(np.floor(persistence), self.max_attempts - 1)
            a = p.boredom_mean * p.boredom_concentration
            b = (1 - p.boredom_mean) * p.boredom_concentration
            boredom[c] = self.dice.boredom(a, b)
        return skill.T.copy(), allowed.T.copy(), boredom.T.copy()

    def run_many(
        self, difficulty: np.ndarray, params: list[PopulationParams]
    ) -> list[SimulationResult]:
        """Simulate the cohort once per parameter vector, all in one vectorised pass.

        Copy ``c`` of the cohort plays with ``params[c]`` and the same dice as every other
        copy, so the results equal separate :meth:`run` calls, bit for bit.

        The state is a ``(players, C)`` array of who is still playing. At each level the first
        attempt is decided for every player in every copy at once (the dice broadcast over the
        copies; masking out who left is cheaper than gathering who is left), and only those
        still playing who failed it go on to :meth:`_retries`. Players who left every copy are
        dropped from the arrays. The per-level sums add the players in order.
        """
        difficulty = np.asarray(difficulty, dtype=float)
        if difficulty.shape != (self.n_levels,):
            raise ValueError(f"difficulty has shape {difficulty.shape}, not ({self.n_levels},)")
        C, n = len(params), self.n_levels
        skill, allowed, boredom = self._traits(params)
        learning = np.array([p.learning_rate for p in params], dtype=np.float32)
        scale = np.array([p.difficulty_scale for p in params])
        # Noise needed to pass a level's first attempt: difficulty_scale * d_l - s.
        threshold = (difficulty[:, None] * scale[None, :]).astype(np.float32)  # (n, C)
        rows = np.arange(self.n_players)  # row -> player, for the players left in some copy
        alive = np.ones((self.n_players, C), dtype=bool)  # still playing at this level
        sums = np.zeros((n, 3, C))  # sum of 1 / attempts, of its square, number who churned
        players = np.zeros((n, C), dtype=np.int64)
        count = np.full(C, self.n_players)
        for level in range(n):
            if not count.any():
                break
            players[level] = count
            gap = threshold[level] - skill
            first_block = self.dice.first_attempts(level)
            # Attempt 0: its learning step g * 0 is 0, so the noise meets the gap alone.
            passed = first_block[0][0, rows, None] > gap
            rate = (alive & passed).astype(float)  # 1 / attempts = 1 for a first-attempt pass
            retry = np.flatnonzero(alive & ~passed)
            if retry.size:
                row, copy = np.divmod(retry, C)
                ok, attempts = self._retries(
                    level,
                    first_block,
                    rows[row],
                    gap.ravel()[retry],
                    learning[copy],
                    allowed.ravel()[retry],
                )
                passed.ravel()[retry[ok]] = True
                rate.ravel()[retry[ok]] = 1.0 / attempts[ok]
            churned = alive & (~passed | (self.dice.boredom_draw(level)[rows, None] < boredom))
            sums[level, 0] = _sum_over_players(rate)
            sums[level, 1] = _sum_over_players(rate * rate)
            sums[level, 2] = _count_over_players(churned)
            count -= sums[level, 2].astype(np.int64)
            alive &= ~churned
            if level % 4 == 3:  # drop the players gone from every copy (copying costs a pass)
                keep = alive.any(axis=1)
                if keep.sum() < 0.8 * len(rows):
                    rows, skill, allowed, boredom, alive = (
                        a[keep] for a in (rows, skill, allowed, boredom, alive)
                    )
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_rate = sums[:, 0] / players
            mean_churn = sums[:, 2] / players
            var_rate = np.maximum(sums[:, 1] / players - mean_rate**2, 0)
            pass_se = np.sqrt(var_rate / players)
            churn_se = np.sqrt(mean_churn * (1 - mean_churn) / players)
        return [
            SimulationResult(
                pass_rate=mean_rate[:, c],
                churn_rate=mean_churn[:, c],
                players=players[:, c],
                pass_rate_se=pass_se[:, c],
                churn_rate_se=churn_se[:, c],
            )
            for c in range(C)
        ]

    def _retries(
        self,
        level: int,
        first_block: tuple[np.ndarray, np.ndarray],
        who: np.ndarray,
        gap: np.ndarray,
        g: np.ndarray,
        allowed: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Attempts 1, 2, ... at a level of players who failed attempt 0, all ``(n,)``.

        ``first_block`` is :meth:`CohortDice.first_attempts` of the level, ``who`` the players
        (whose dice), ``gap`` the noise they need to pass before any failure, ``g >= 0`` their
        learning rate and ``allowed`` their attempts allowed. Attempt ``k`` passes when
        ``noise_k + g * float32(k) > gap`` (float32 throughout): the skill has grown by ``g``
        per failure. A block of attempts ``k_b .. k_b + K - 1`` is skipped for players with
        ``top + g * float32(k_b + K - 1) > gap`` false, ``top`` their largest noise in it:
        rounding is monotone, so that bound is at least every attempt's ``noise_k + g k``.
        Returns whether each passed and its attempts (the passing attempt's number, or
        ``allowed`` for a player who failed out).
        """
        K = min(self.first_block, int(allowed.max()))
        noise, top = first_block
        first_pass = np.full(who.size, K)  # attempt index of the first pass in block 0 (K: none)
        # top is the largest noise of attempts 1 .. first_block - 1 >= 1 .. K - 1.
        may = np.flatnonzero(top[who] + g * np.float32(K - 1) > gap)  # the others fail them
        may_who, may_g, may_gap, may_allowed = who[may], g[may], gap[may], allowed[may]
        for k in range(K - 1, 0, -1):
            ok = noise[k, may_who] + may_g * np.float32(k) > may_gap
            if may.size and k >= may_allowed.min():
                ok &= k < may_allowed
            first_pass[may[ok]] = k
        passed = first_pass < K
        attempts = np.where(passed, first_pass + 1, np.minimum(K, allowed))
        # Later blocks, for those who failed the first block with attempts left (few).
        idx = np.flatnonzero(~passed & (allowed > K))
        who, g, gap, left = who[idx], g[idx], gap[idx], allowed[idx] - K
        block, first = 1, K
        while idx.size:
            size = min(self.block_size(block), self.max_attempts - first)
            K = min(size, int(left.max()))  # attempts no one may make are not drawn
            may, noise = self.dice.later_candidates(level, first, size, K, who, gap, g)
            used = np.minimum(K, left)  # for who fails every attempt of the block
            any_success = np.zeros(idx.size, dtype=bool)
            if may.size:
                k = np.arange(first, first + K, dtype=np.float32)
                success = noise + g[may, None] * k > gap[may, None]
                first_success = np.argmax(success, axis=1)
                # A first success past the attempts allowed is a fail-out.
                hit = success[np.arange(may.size), first_success] & (first_success < left[may])
                any_success[may[hit]] = True
                used[may[hit]] = first_success[hit] + 1
            attempts[idx] += used
            passed[idx[any_success]] = True
            left = left - used
            go_on = ~any_success & (left > 0)
            idx, who, g, gap, left = (a[go_on] for a in (idx, who, g, gap, left))
            first += K
            block += 1
        return passed, attempts


def _count_over_players(x: np.ndarray) -> np.ndarray:
    """Column counts ``(C,)`` of a boolean ``(players, C)`` array, as floats (exact < 2^24)."""
    return np.ones(len(x), np.float32) @ x.astype(np.float32)


def _sum_over_players(x: np.ndarray) -> np.ndarray:
    """Column sums ``(C,)`` of ``(players, C)``, adding the players in order.

    numpy adds the rows of a 2-D array one after the other, but a single column pairwise; the
    order is kept the same for every ``C`` so that a copy's rates do not depend on its batch.
    """
    if x.shape[1] > 1:
        return x.sum(axis=0)
    return np.cumsum(x[:, 0])[-1:]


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
