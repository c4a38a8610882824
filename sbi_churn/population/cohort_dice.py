"""The dice of the paper's player-population simulation: every random draw of one cohort.

Every draw is a fixed function of ``(seed, player, level, attempt)``, so a player's dice depend
neither on the population parameters simulated nor on who else is still playing (common random
numbers: an optimiser comparing two parameter vectors sees differences of the model, not of
the dice):

* traits, per player: a standard normal ``z`` (skill) and two uniforms (persistence,
  boredom), from a generator keyed by ``(seed, 0, 0)``;
* the first ``first_block`` attempts at a level: standard normals for the whole cohort, from a
  generator keyed by ``(seed, level + 1, 1)``;
* later attempts (few players make them): ``Phi^-1(u)``, ``u`` from a counter-based hash
  (SplitMix64) of ``(seed, level, player, attempt)``, drawn for those players only;
* the boredom draw after a pass at a level: uniforms for the whole cohort, from a generator
  keyed by ``(seed, level + 1, 0)``.

With ``cache`` the draws are kept for later runs of the same cohort (CMA-ES simulates it a few
hundred times); values are the same with or without it.
"""

from __future__ import annotations

import numpy as np
from scipy import special

__all__ = ["CohortDice"]


class CohortDice:
    """The draws of ``n_players`` through ``n_levels`` levels, seeded by ``seed``.

    ``max_attempts`` (<= 256) caps the attempts per level; ``first_block`` attempts per level
    are drawn for the whole cohort at once.
    """

    def __init__(
        self,
        n_levels: int,
        n_players: int,
        seed: int,
        *,
        max_attempts: int = 100,
        first_block: int = 4,
        cache: bool = True,
    ) -> None:
        if max_attempts > 256 or n_players >= 2**24 or n_levels >= 2**24:  # the hash's fields
            raise ValueError("the simulation supports <= 256 attempts and < 2^24 players")
        self.n_levels, self.n_players, self.seed = n_levels, n_players, seed
        self.max_attempts, self.first_block, self.cache = max_attempts, first_block, cache
        traits = np.random.default_rng([seed, 0, 0])
        self.skill_z = traits.standard_normal(n_players)
        self.persistence_u = traits.random(n_players)
        self.boredom_u = traits.random(n_players)
        self._seed_hash = _splitmix64(np.array([seed], dtype=np.uint64))[0]
        self._first: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._later: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._boredom: dict[int, np.ndarray] = {}
        self._gamma: tuple[float, np.ndarray] = (np.nan, np.empty(0))
        self._brackets: tuple | None = None

    def first_attempts(self, level: int) -> tuple[np.ndarray, np.ndarray]:
        """Noise of every player's first ``first_block`` attempts at a level, ``(K, n_players)``.

        Also returns each player's largest noise of attempts ``1 .. K-1``, ``(n_players,)``:
        a player needing more than that fails them all.
        """
        if level in self._first:
            return self._first[level]
        rng = np.random.default_rng([self.seed, level + 1, 1])
        # Drawn player by player, stored attempt by attempt: attempt 0 is read for everyone.
        noise = rng.standard_normal((self.n_players, self.first_block), np.float32).T.copy()
        top = noise[1:].max(axis=0) if self.first_block > 1 else np.full(self.n_players, -np.inf)
        if self.cache:
            self._first[level] = (noise, top)
        return noise, top

    def later_noise(self, level: int, players: np.ndarray, first: int, size: int) -> np.ndarray:
        """Noise of attempts ``first .. first + size - 1`` of the given players, ``(n, size)``.

        Drawn for these players only, from the hash of ``(seed, level, player, attempt)``.
        """
        key = (
            (np.uint64(level) << np.uint64(40))
            | (players.astype(np.uint64)[:, None] << np.uint64(8))
            | np.arange(first, first + size, dtype=np.uint64)[None, :]
        )
        z = _splitmix64(key ^ self._seed_hash)
        u = ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
        return special.ndtri(u).astype(np.float32)

    def later_candidates(
        self,
        level: int,
        first: int,
        size: int,
        used: int,
        who: np.ndarray,
        gap: np.ndarray,
        g: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Who may pass in the block of attempts ``first .. first + size - 1``, and their noise.

        ``who`` are the players trying (repeats allowed: the same player in several copies of
        the cohort), ``gap`` the noise each needs before any failure at the level and ``g >= 0``
        its learning rate, all float32 ``(n,)``; attempt ``k`` passes when
        ``noise_k + g * float32(k) > gap``. Only the block's first ``used`` attempts are made,
        so a player with ``top + g * float32(first + used - 1) <= gap``, ``top`` its largest
        noise of the block, fails all of them (float32 rounding is monotone, so the bound is at
        least each attempt's ``noise_k + g k``). Returns the positions in ``who`` of the
        others and their noise of the block's first ``used`` attempts, ``(n, used)``. Each
        player is hashed once; with ``cache`` the block and its maxima are kept
        (``(n_players, size)`` float32 per level and block, filled for the players who asked).
        """
        lift = g * np.float32(first + used - 1)  # the largest learning within the block
        if not self.cache:
            unique, where = np.unique(who, return_inverse=True)
            noise = self.later_noise(level, unique, first, used)
            may_pass = np.flatnonzero(noise.max(axis=1)[where] + lift > gap)
            return may_pass, noise[where[may_pass]]
        entry = self._later.get((level, first))
        if entry is None:
            entry = (
                np.zeros(self.n_players, bool),
                np.empty((self.n_players, size), np.float32),
                np.empty(self.n_players, np.float32),
            )
            self._later[level, first] = entry
        filled, noise, top = entry
        missing = who[~filled[who]]
        if missing.size:
            missing = np.unique(missing)
            noise[missing] = self.later_noise(level, missing, first, size)
            top[missing] = noise[missing].max(axis=1)
            filled[missing] = True
        # top spans the whole block, used attempts or more: a looser bound, as safe.
        may_pass = np.flatnonzero(top[who] + lift > gap)
        return may_pass, noise[who[may_pass], :used]

    def boredom_draw(self, level: int) -> np.ndarray:
        """Uniform draws ``(n_players,)`` deciding boredom churn after a pass at ``level``."""
        if level in self._boredom:
            return self._boredom[level]
        draw = np.random.default_rng([self.seed, level + 1, 0]).random(self.n_players, np.float32)
        if self.cache:
            self._boredom[level] = draw
        return draw

    def standard_persistence(self, shape: float) -> np.ndarray:
        """Gamma(shape) / shape quantiles of the players' persistence uniforms (mean 1)."""
        if self._gamma[0] != shape:
            self._gamma = (shape, special.gammaincinv(shape, self.persistence_u) / shape)
        return self._gamma[1]

    def boredom(self, a: float, b: float) -> np.ndarray:
        """Boredom ``(n_players,)``: float32 Beta(a, b) quantiles of the players' uniforms.

        Boredom only meets the players' boredom draws, in ``draw < b_i``. With ``cache`` the
        quantile, slow to compute, is computed exactly only at every 16th player in order of
        uniform (the knots) and for the players who have a draw between the quantiles of the
        knots around them; the others get the lower knot's, which decides every comparison
        the same way.
        """
        if not self.cache:
            return special.betaincinv(a, b, self.boredom_u).astype(np.float32)
        if self._brackets is None:
            self._brackets = self._bracket_boredom_draws()
        knots, below, above, offset, draws = self._brackets
        at_knots = special.betaincinv(a, b, self.boredom_u[knots]).astype(np.float32)
        lo, hi = at_knots[below], at_knots[above]
        # Players with a draw in [lo, hi): the comparison depends on where b_i lies in it.
        unsure = np.searchsorted(draws, hi + offset) > np.searchsorted(draws, lo + offset)
        unsure &= below != above
        boredom = lo
        boredom[unsure] = special.betaincinv(a, b, self.boredom_u[unsure])
        return boredom

    def _bracket_boredom_draws(self):
        """Knots and every player's sorted boredom draws, for :meth:`boredom`.

        Returns the knots (players), each player's knots below and above (indices into the
        knots; equal at a knot), the offsets ``2 * player`` and the draws of all levels sorted
        per player and shifted by the offsets, so that one sorted array serves every player.
        """
        N, stride = self.n_players, 16
        order = np.argsort(self.boredom_u, kind="stable")
        rank = np.empty(N, np.int64)
        rank[order] = np.arange(N)
        knot_ranks = np.unique(np.r_[np.arange(0, N, stride), N - 1])
        above = np.searchsorted(knot_ranks, rank)
        below = np.where(knot_ranks[above] == rank, above, above - 1)
        draws = np.stack([self.boredom_draw(level) for level in range(self.n_levels)], axis=1)
        offset = 2.0 * np.arange(N)  # draws lie in [0, 1): player rows do not overlap
        draws = (np.sort(draws, axis=1) + offset[:, None]).ravel()
        return order[knot_ranks], below, above, offset, draws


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
