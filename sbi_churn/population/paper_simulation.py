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
        if max_attempts > 256 or n_players >= 2**24 or n_levels >= 2**24:  # the hash's fields
            raise ValueError("the simulation supports <= 256 attempts and < 2^24 players")
        self._seed_hash = _splitmix64(np.array([seed], dtype=np.uint64))[0]
        # Lazily filled level -> noise of the first block; generated once and reused.
        self._cache: dict[int, np.ndarray] | None = {} if cache else None
        self._boredom_cache: dict[int, np.ndarray] | None = {} if cache else None
        self._later_cache: dict[tuple[int, int], tuple] | None = {} if cache else None
        self._gamma_cache: tuple[float, np.ndarray] = (np.nan, np.empty(0))
        self._boredom_brackets: tuple | None = None  # see _boredom

    def block_size(self, block: int) -> int:
        """Attempts in block ``block``: ``first_block`` twice, then doubling (4, 4, 8, 16, ...).

        Blocks after the first only batch the work: the draws do not depend on them.
        """
        return self.first_block * 2 ** max(0, block - 1)

    def _first_block(self, level: int) -> tuple[np.ndarray, np.ndarray]:
        """Noise of every player's first ``first_block`` attempts at a level, ``(K, n_players)``.

        Nearly every player makes these attempts, so they are drawn for the whole cohort at
        once (fast, and cached). Also returns each player's largest noise of attempts
        ``1 .. K-1``, ``(n_players,)``: below the gap, none of them can pass.
        """
        if self._cache is not None and level in self._cache:
            return self._cache[level]
        rng = np.random.default_rng([self.seed, level + 1, 1])
        # Drawn player by player, stored attempt by attempt: attempt 0 is read for everyone.
        noise = rng.standard_normal((self.n_players, self.first_block), np.float32).T.copy()
        top = noise[1:].max(axis=0) if self.first_block > 1 else np.full(self.n_players, -np.inf)
        if self._cache is not None:
            self._cache[level] = (noise, top)
        return noise, top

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

    def _later_candidates(
        self, level: int, first: int, size: int, used: int, who: np.ndarray, gap: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Who may pass in the block of attempts ``first .. first + size - 1``, and their noise.

        ``who`` are the players trying (repeats allowed: the same player in several copies),
        ``gap`` the noise each needs at the block's start; a player whose largest noise in the
        block is at most its gap fails every attempt of it, whatever the learning (the step is
        subtracted). Returns the positions in ``who`` of the others and their noise of the
        block's first ``used`` attempts, ``(n, used)``. Each player is hashed once; with
        ``cache`` the block and its maxima are kept for later runs (``(n_players, size)``
        float32 per level and block, filled for the players who asked).
        """
        if self._later_cache is None:
            unique, where = np.unique(who, return_inverse=True)
            noise = self._later_noise(level, unique, first, used)
            may_pass = np.flatnonzero(noise.max(axis=1)[where] > gap)
            return may_pass, noise[where[may_pass]]
        entry = self._later_cache.get((level, first))
        if entry is None:
            entry = (
                np.zeros(self.n_players, bool),
                np.empty((self.n_players, size), np.float32),
                np.empty(self.n_players, np.float32),
            )
            self._later_cache[level, first] = entry
        filled, noise, top = entry
        missing = who[~filled[who]]
        if missing.size:
            missing = np.unique(missing)
            noise[missing] = self._later_noise(level, missing, first, size)
            top[missing] = noise[missing].max(axis=1)
            filled[missing] = True
        may_pass = np.flatnonzero(top[who] > gap)
        return may_pass, noise[who[may_pass], :used]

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
            skill[c] = p.skill_mean + p.skill_sd * self._skill_z
            # Attempts a player may make at one level before failing out: persistence + 1.
            persistence = p.persistence_mean * self._standard_persistence(p.persistence_shape)
            allowed[c] = 1 + np.minimum(np.floor(persistence), self.max_attempts - 1)
            a = p.boredom_mean * p.boredom_concentration
            b = (1 - p.boredom_mean) * p.boredom_concentration
            boredom[c] = self._boredom(a, b)
        return skill.T.copy(), allowed.T.copy(), boredom.T.copy()

    def _boredom(self, a: float, b: float) -> np.ndarray:
        """Boredom ``(n_players,)``: float32 Beta(a, b) quantiles of the players' uniforms.

        Boredom only meets the players' boredom draws, in ``draw < b_i``. With ``cache`` (a
        simulator run many times) the quantile, slow to compute, is computed exactly only at
        every 16th player in order of uniform (the knots) and for the players who have a draw
        between the quantiles of the knots around them; the others get the lower knot's, which
        gives every comparison the same result.
        """
        if self._cache is None:
            return special.betaincinv(a, b, self._boredom_u).astype(np.float32)
        if self._boredom_brackets is None:
            self._boredom_brackets = self._bracket_boredom_draws()
        knots, below, above, offset, draws = self._boredom_brackets
        at_knots = special.betaincinv(a, b, self._boredom_u[knots]).astype(np.float32)
        lo, hi = at_knots[below], at_knots[above]
        # Players with a draw in [lo, hi): the comparison depends on where b_i lies in it.
        unsure = np.searchsorted(draws, hi + offset) > np.searchsorted(draws, lo + offset)
        unsure &= below != above
        boredom = lo
        boredom[unsure] = special.betaincinv(a, b, self._boredom_u[unsure])
        return boredom

    def _bracket_boredom_draws(self):
        """Knots and every player's sorted boredom draws for :meth:`_boredom`.

        Returns the knots (players), each player's knots below and above (indices into the
        knots; equal at a knot), the offsets ``2 * player`` and the draws of all levels sorted
        per player and shifted by the offsets, so that one sorted array serves every player.
        """
        N, stride = self.n_players, 16
        order = np.argsort(self._boredom_u, kind="stable")
        rank = np.empty(N, np.int64)
        rank[order] = np.arange(N)
        knot_ranks = np.unique(np.r_[np.arange(0, N, stride), N - 1])
        above = np.searchsorted(knot_ranks, rank)
        below = np.where(knot_ranks[above] == rank, above, above - 1)
        draws = np.stack([self._boredom_draw(level) for level in range(self.n_levels)], axis=1)
        offset = 2.0 * np.arange(N)  # draws lie in [0, 1): player rows do not overlap
        draws = (np.sort(draws, axis=1) + offset[:, None]).ravel()
        return order[knot_ranks], below, above, offset, draws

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
            first_block = self._first_block(level)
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
            churned = alive & (~passed | (self._boredom_draw(level)[rows, None] < boredom))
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

        ``first_block`` is :meth:`_first_block` of the level, ``who`` the players (whose dice),
        ``gap`` the noise they need to pass before any failure, ``g`` their learning rate and
        ``allowed`` their attempts allowed. Attempt ``k`` of the block starting at attempt
        ``k_b`` passes when ``noise_k - g (k - k_b) > gap_b``, with ``gap_0 = gap`` and
        ``gap_b = gap_{b-1} - g * size_{b-1}`` rounded to float32 at each block's start.
        Returns whether each passed and its attempts (the passing attempt's number, or
        ``allowed`` for a player who failed out).
        """
        K = min(self.first_block, int(allowed.max()))
        noise, top = first_block
        first_pass = np.full(who.size, K)  # attempt index of the first pass in block 0 (K: none)
        may = np.flatnonzero(top[who] > gap)  # the others fail attempts 1 .. K-1
        may_who, may_g, may_gap, may_allowed = who[may], g[may], gap[may], allowed[may]
        for k in range(K - 1, 0, -1):
            ok = noise[k, may_who] - may_g * np.float32(k) > may_gap
            if may.size and k >= may_allowed.min():
                ok &= k < may_allowed
            first_pass[may[ok]] = k
        passed = first_pass < K
        attempts = np.where(passed, first_pass + 1, np.minimum(K, allowed))
        # Later blocks, for those who failed the first block with attempts left (few).
        idx = np.flatnonzero(~passed & (allowed > K))
        who, g, left = who[idx], g[idx], allowed[idx] - K
        gap = (gap[idx] - g.astype(float) * K).astype(np.float32)
        block, first = 1, K
        while idx.size:
            size = min(self.block_size(block), self.max_attempts - first)
            K = min(size, int(left.max()))  # attempts no one may make are not drawn
            may, noise = self._later_candidates(level, first, size, K, who, gap)
            used = np.minimum(K, left)  # for who fails every attempt of the block
            any_success = np.zeros(idx.size, dtype=bool)
            if may.size:
                success = noise - g[may, None] * np.arange(K, dtype=np.float32) > gap[may, None]
                first_success = np.argmax(success, axis=1)
                # A first success past the attempts allowed is a fail-out.
                hit = success[np.arange(may.size), first_success] & (first_success < left[may])
                any_success[may[hit]] = True
                used[may[hit]] = first_success[hit] + 1
            attempts[idx] += used
            passed[idx[any_success]] = True
            left = left - used
            go_on = ~any_success & (left > 0)
            # Failures in this block raise the skill for the next block's attempts.
            gap = (gap - g * used)[go_on].astype(np.float32)
            idx, who, g, left = idx[go_on], who[go_on], g[go_on], left[go_on]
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
