"""The exact mean-field player-population model on a type grid (JAX, differentiable).

A player is a type ``(s, m, b)``: skill ``s ~ N(0, skill_sd^2)``, persistence ``m`` (the number
of failed attempts it tolerates on one level, ``m = floor(P)`` with ``P ~ LogNormal(log
persistence_median, persistence_sd^2)``, the mass above ``max_failures`` lumped at
``max_failures``) and boredom ``b ~ Beta(alpha, beta)`` (the probability of quitting right after
a pass), all independent at level 1. On level ``l`` of difficulty ``d_l`` the ``k``-th attempt
(``k = 1, 2, ...``) passes with

    p_k = sigmoid((s + g (k - 1) - d_l) / t),

``g`` the within-level learning per failed attempt and ``t`` the attempt noise (fixed to 1: it
sets the unit of skill and difficulty, which are only identified up to that scale). A type that
tolerates ``m`` failures makes at most ``m + 1`` attempts, so with ``Q_k = prod_{j<=k} (1 - p_j)``

    P(pass)             = 1 - Q_{m+1}
    E[1/attempts 1{pass}] = sum_{k<=m+1} p_k Q_{k-1} / k
    P(fail out)         = Q_{m+1}
    P(churn)            = P(fail out) + P(pass) b,      survival  S = P(pass) (1 - b).

The sums over ``k`` are cumulative sums along the attempt axis, and the persistence axis *is* the
attempt axis (``m`` failures tolerated reads entry ``m``), so one pass over a
``(attempt, skill, level)`` array gives every type.

**The attempt axis is blocked.** Casual players retry a level tens to hundreds of times, and a
cap on persistence misstates churn wherever the population's persistence reaches it, so the axis
runs to ``max_failures + 1`` attempts (400 by default) at the cost of a few dozen entries:
entry ``j`` covers attempts ``(e_{j-1}, e_j]``, one attempt an entry up to ``exact_attempts``
(16), then blocks whose sizes double every 3 blocks (the last one cut at ``max_failures + 1``).
Within a block of ``b_j`` attempts the pass probability is held at that of its middle attempt
``c_j``, so

    log Q_j = sum_{i <= j} b_i log(1 - p(c_i)),   a pass in block i counts 1 / c_i,

and a player allowed ``n = m + 1`` attempts with ``e_{j-1} < n <= e_j`` is split between the
block's two edges in proportion to where ``n`` falls in it (the mean number of attempts allowed
is kept). With ``exact_attempts > max_failures`` every block is one attempt and all of this is
the exact per-attempt sum. The default (8 skill nodes, 35 entries) misstates churn by at most
2.2 % and pass rates by 4e-4 against an exact 8 x 400 grid for persistence medians 5-150
(``benchmarks/results/blocked_attempts.txt``).

Who plays level ``l``: the share of type ``(s, m, b)`` is ``w0 * prod_{j<l} S_j``. Because ``b``
enters every survival factor as ``(1 - b)``, the share factorises into a ``(s, m)`` part
``w0(s, m) prod_{j<l} P_j(pass | s, m)`` and a boredom part ``pi(b) (1 - b)^(l-1)``: survivors at
level ``l`` have boredom ``Beta(alpha, beta + l - 1)`` whatever their skill and persistence, with
mean ``alpha / (alpha + beta + l - 1)``. So the grid is skill x persistence only, the churn rate is

    churn_l = F_l + (1 - F_l) alpha / (alpha + beta + l - 1),   F_l = E_l[P(fail out)],

and the survivor shares are an exclusive cumulative sum of ``log P(pass)`` along the level axis,
normalised per level with a softmax: no Python loop and no scan over levels. Skill is
integrated by Gauss-Hermite quadrature (``n_skill`` nodes, probabilists' form).

Precision: float32 (JAX's default) is enough: rates and gradients agree with a float64
evaluation to about 2e-7 (relative), far below any likelihood's resolution.

Rates are the telemetry definitions: ``pass_rate`` the mean over players who tried the level of
``1/attempts`` (0 if never passed), ``churn_rate`` the share of those players who then stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr

__all__ = [
    "DEFAULT_GRID",
    "PopulationParams",
    "TypeGrid",
    "boredom_params",
    "churn_rates",
    "level_rates",
    "per_type_rates",
    "persistence_pmf",
    "survivor_shares",
]

_BLOCKS_PER_SIZE = 3  # blocks of one size before the size doubles


class PopulationParams(NamedTuple):
    """Global population parameters (scalars, or arrays of draws under ``jax.vmap``).

    Attributes
    ----------
    skill_sd:
        Standard deviation of skill at level 1, in difficulty units.
    learning_rate:
        ``g``: skill gained per failed attempt within a level; ``None`` for none at all (the
        Bayesian model), which the mean field computes in fewer operations: with ``g = 0``
        every attempt of a level passes with the same ``p`` and ``log Q_j = e_j log(1 - p)``.
    persistence_median:
        Median of the latent persistence ``P``; ``m = floor(P)`` failures are tolerated.
    persistence_sd:
        Log-scale standard deviation of ``P`` (its dispersion).
    boredom_mean:
        ``alpha / (alpha + beta)``: mean probability of quitting after a pass, at level 1.
    boredom_concentration:
        ``alpha + beta``: how alike players are in boredom; small values mean the easily bored
        leave early and boredom among survivors falls fast with the level index.
    temperature:
        ``t``: attempt noise; fixed to 1 by the Bayesian model (scale identification).
    """

    skill_sd: float
    learning_rate: float | None
    persistence_median: float
    persistence_sd: float
    boredom_mean: float
    boredom_concentration: float
    temperature: float = 1.0


@dataclass(frozen=True)
class TypeGrid:
    """The quadrature grid of player types: ``n_skill`` skill nodes x a blocked attempt axis.

    Attributes
    ----------
    n_skill:
        Gauss-Hermite nodes for the standard-normal skill integral.
    max_failures:
        Largest persistence represented; players with more tolerance are lumped here
        (they make at most ``max_failures + 1`` attempts on one level).
    exact_attempts:
        Attempts represented one entry each; later ones in blocks (module docstring). With
        ``exact_attempts > max_failures`` the axis is exact.
    """

    n_skill: int = 8
    max_failures: int = 399
    exact_attempts: int = 16

    def __post_init__(self) -> None:
        if self.n_skill < 2 or self.max_failures < 1 or self.exact_attempts < 1:
            raise ValueError("TypeGrid needs n_skill >= 2, max_failures >= 1, exact_attempts >= 1")

    @property
    def n_attempts(self) -> int:
        """The most attempts a player makes on one level, ``max_failures + 1``."""
        return self.max_failures + 1

    @property
    def n_entries(self) -> int:
        """Entries of the (blocked) attempt axis."""
        return len(self.attempt_edges())

    def attempt_edges(self) -> np.ndarray:
        """``e_j``, the last attempt of each entry of the attempt axis (module docstring)."""
        last = self.n_attempts
        edges = list(range(1, min(self.exact_attempts, last) + 1))
        size, count = 2, 0
        while edges[-1] < last:
            edges.append(min(edges[-1] + size, last))
            count += 1
            if count == _BLOCKS_PER_SIZE:
                size, count = size * 2, 0
        return np.asarray(edges, dtype=float)

    def block_sizes_and_middles(self) -> tuple[np.ndarray, np.ndarray]:
        """Each entry's number of attempts ``b_j`` and middle attempt ``c_j``."""
        edges = self.attempt_edges()
        lower = np.concatenate([[0.0], edges[:-1]])
        return edges - lower, (lower + 1.0 + edges) / 2.0

    def edge_split(self) -> np.ndarray:
        """The constant ``(J, N)`` matrix taking ``P(n = 1..N attempts allowed)`` to the
        entries' persistence mass: ``n`` in ``(e_{j-1}, e_j]`` goes to entry ``j`` with weight
        ``(n - e_{j-1}) / b_j`` and to entry ``j - 1`` with the rest (all of it to the first
        entry for ``n = 1``); the identity on an exact axis."""
        edges = self.attempt_edges()
        lower = np.concatenate([[0.0], edges[:-1]])
        allowed = np.arange(1, self.n_attempts + 1, dtype=float)
        block = np.searchsorted(edges, allowed, side="left")
        up = (allowed - lower[block]) / (edges[block] - lower[block])
        split = np.zeros((len(edges), len(allowed)))
        columns = np.arange(len(allowed))
        split[block, columns] += up
        split[np.maximum(block - 1, 0), columns] += 1.0 - up
        return split

    def persistence(self, median, sd):
        """Persistence mass on each entry of the attempt axis, ``(J,)`` (sums to 1)."""
        pmf = persistence_pmf(median, sd, self.max_failures)
        if self.exact_attempts > self.max_failures:
            return pmf
        return jnp.asarray(self.edge_split(), dtype=pmf.dtype) @ pmf

    def describe(self) -> str:
        """One line for a report, e.g. ``8 skills x 400 attempts (35 entries)``."""
        return f"{self.n_skill} skills x {self.n_attempts} attempts ({self.n_entries} entries)"

    def skill_nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Standard-normal nodes ``z`` and weights ``w`` (sum 1), shapes ``(n_skill,)``."""
        z, w = np.polynomial.hermite_e.hermegauss(self.n_skill)
        return z, w / w.sum()


DEFAULT_GRID = TypeGrid()
"""The default grid: 8 skill nodes x 400 attempts in 35 entries."""


def boredom_params(mean, concentration):
    """``(alpha, beta)`` of the level-1 boredom Beta from its mean and concentration."""
    return mean * concentration, (1.0 - mean) * concentration


def persistence_pmf(median, sd, max_failures: int, xp=jnp):
    """Probabilities of ``m = 0..max_failures`` tolerated failures, shape ``(max_failures+1,)``.

    ``P(m = j) = Phi((log(j+1) - log median)/sd) - Phi((log j - log median)/sd)`` for
    ``j < max_failures``; the tail ``P(P >= max_failures)`` is lumped at ``max_failures``.
    ``xp`` is ``jax.numpy`` (default) or ``numpy`` for the player-by-player simulation.
    """
    if xp is np:
        from scipy.special import ndtr as cdf
    else:
        cdf = ndtr
    edges = xp.arange(1, max_failures + 1) * 1.0
    inner = cdf((xp.log(edges) - xp.log(median)) / sd)
    cum = xp.concatenate([xp.zeros(1), inner, xp.ones(1)])
    return cum[1:] - cum[:-1]


def per_type_rates(difficulty, params: PopulationParams, grid: TypeGrid = DEFAULT_GRID):
    """Per type and level, ``(J, S, L)`` (attempt-axis entry = persistence, skill node, level):
    ``h`` (``E[1/A 1{pass}]``), ``E[1/A^2 1{pass}]``, ``log P(pass)`` and ``Q`` (the fail-out
    probability), on the grid's blocked attempt axis (module docstring).

    The attempt axis leads, so each sum over earlier attempts is one plain ``(J, J) @ (J, S L)``
    matrix product (1.5x faster here than a ``(S, J, L)`` layout with ``einsum``). Without
    learning (``params.learning_rate is None``) one softplus a skill node and level gives
    ``log Q_j = -e_j softplus(s - d)``, with no sum over entries.
    """
    d = jnp.asarray(difficulty)
    dtype = d.dtype
    z_nodes, _ = grid.skill_nodes()
    n_entries, n_skill, n_levels = grid.n_entries, grid.n_skill, d.shape[0]
    size, middle = (
        jnp.asarray(a, dtype=dtype)[:, None, None] for a in grid.block_sizes_and_middles()
    )
    skill = params.skill_sd * jnp.asarray(z_nodes, dtype=dtype)
    upto = jnp.asarray(np.tril(np.ones((n_entries, n_entries))), dtype=dtype)

    def through(x):  # sum over the entries up to each entry
        return (upto @ x.reshape(n_entries, -1)).reshape(n_entries, n_skill, n_levels)

    if params.learning_rate is None:  # one pass probability per (skill, level)
        edges = jnp.asarray(grid.attempt_edges(), dtype=dtype)[:, None, None]
        q = jnp.exp(-edges * jax.nn.softplus((skill[:, None] - d[None]) / params.temperature))
    else:
        logits = (skill[None, :, None] + params.learning_rate * (middle - 1.0) - d[None, None]) / (
            params.temperature
        )
        q = jnp.exp(through(-jax.nn.softplus(logits) * size))
    q_before = jnp.concatenate([jnp.ones_like(q[:1]), q[:-1]], axis=0)
    passed_at = q_before - q
    h = through(passed_at / middle)
    h_sq = through(passed_at / middle**2)
    log_pass = jnp.log1p(-jnp.minimum(q, 1.0 - 1e-7))
    return h, h_sq, log_pass, q


def _sum_before(x, block: int = 16):
    """``y_l = sum_{j<l} x_j`` along the last axis: within blocks of ``block`` entries by one
    small triangular matrix, then the blocks' totals carried over (a product with an ``L x L``
    triangular matrix costs ``L / block`` times as much)."""
    n = x.shape[-1]
    n_blocks = -(-n // block)
    padded = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, n_blocks * block - n)])
    padded = padded.reshape(*x.shape[:-1], n_blocks, block)
    within = padded @ jnp.asarray(np.triu(np.ones((block, block)), 1), dtype=x.dtype)
    offsets = padded.sum(-1) @ jnp.asarray(np.triu(np.ones((n_blocks, n_blocks)), 1), dtype=x.dtype)
    return (within + offsets[..., None]).reshape(*x.shape[:-1], -1)[..., :n]


def survivor_shares(log_pass, params: PopulationParams, grid: TypeGrid = DEFAULT_GRID):
    """``w_l(t)``, ``(J, S, L)``: each type's share of level ``l``'s players, from the types'
    ``log P(pass)`` at every level (an exclusive sum over earlier levels, normalised)."""
    dtype = log_pass.dtype
    _, w_nodes = grid.skill_nodes()
    log_surv = _sum_before(log_pass)
    pmf = grid.persistence(params.persistence_median, params.persistence_sd)
    log_w0 = (
        jnp.log(jnp.maximum(pmf, 1e-30)).astype(dtype)[:, None]
        + jnp.log(jnp.asarray(w_nodes, dtype=dtype))[None, :]
    )
    return jax.nn.softmax(log_w0[:, :, None] + log_surv, axis=(0, 1))


def churn_rates(p_fail_out, params: PopulationParams):
    """``(churn_l, boredom_l)``: ``churn_l = F_l + (1 - F_l) alpha / (alpha + beta + l - 1)``."""
    alpha, beta = boredom_params(params.boredom_mean, params.boredom_concentration)
    boredom = alpha / (alpha + beta + jnp.arange(p_fail_out.shape[0], dtype=p_fail_out.dtype))
    return p_fail_out + (1.0 - p_fail_out) * boredom, boredom


@partial(jax.jit, static_argnames="grid")
def level_rates(difficulty, params: PopulationParams, grid: TypeGrid = DEFAULT_GRID) -> dict:
    """Mean-field pass and churn rates of a level sequence.

    Parameters
    ----------
    difficulty:
        ``d_l`` for the levels in play order, shape ``(n_levels,)``.
    params:
        The population parameters (scalars; ``jax.vmap`` this function over draws).
    grid:
        The type grid.

    Returns
    -------
    dict of arrays of shape ``(n_levels,)``:
        ``pass_rate`` (mean ``1/attempts``, 0 if never passed), ``pass_rate_sq`` (mean
        ``1/attempts^2``, for the sampling variance of a pass rate), ``churn_rate``, ``p_pass``
        (share of players who pass), ``p_fail_out`` (share who exhaust their persistence),
        ``boredom`` (mean boredom of the level's players), ``retention`` (share of starting
        players still playing after the level, ``prod_{j<=l} (1 - churn_j)``).
    """
    h, h_sq, log_pass, q = per_type_rates(difficulty, params, grid)
    w = survivor_shares(log_pass, params, grid)
    p_fail_out = jnp.sum(w * q, axis=(0, 1))
    churn_rate, boredom = churn_rates(p_fail_out, params)
    return {
        "pass_rate": jnp.sum(w * h, axis=(0, 1)),
        "pass_rate_sq": jnp.sum(w * h_sq, axis=(0, 1)),
        "churn_rate": churn_rate,
        "p_pass": 1.0 - p_fail_out,
        "p_fail_out": p_fail_out,
        "boredom": boredom,
        "retention": jnp.cumprod(1.0 - churn_rate),
    }
