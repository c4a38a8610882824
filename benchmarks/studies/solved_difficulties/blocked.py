"""Study code: a blocked attempt axis for the mean field (``benchmarks/studies/
blocked_attempts.py`` gives the math and measures it): exact for the first attempts, then blocks
whose sizes double, so long persistence costs a few grid points."""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr

__all__ = ["BlockedGrid", "block_edges", "edge_pmf", "edge_split"]


def block_edges(exact: int, last: int, per_size: int = 2) -> np.ndarray:
    """``e_j``: 1, 2, ..., ``exact``, then edges whose gaps double every ``per_size`` blocks,
    up to at least ``last`` attempts."""
    edges = list(range(1, exact + 1))
    size, count = 2, 0
    while edges[-1] < last:
        edges.append(edges[-1] + size)
        count += 1
        if count == per_size:
            size, count = size * 2, 0
    return np.asarray(edges, dtype=float)


def edge_split(edges: np.ndarray) -> np.ndarray:
    """The constant ``(J, N)`` matrix taking ``P(n = 1..N attempts allowed)`` to the edges'
    persistence mass: ``n`` within ``(e_{j-1}, e_j]`` goes to edge ``j`` with weight
    ``(n - e_{j-1}) / b_j`` and to edge ``j - 1`` with the rest (all of it to the first edge
    for ``n = 1``), ``N = e_{J-1}``."""
    lower = np.concatenate([[0.0], edges[:-1]])
    allowed = np.arange(1, int(edges[-1]) + 1, dtype=float)
    block = np.searchsorted(edges, allowed, side="left")
    up = (allowed - lower[block]) / (edges[block] - lower[block])
    split = np.zeros((len(edges), len(allowed)))
    split[block, np.arange(len(allowed))] += up
    split[np.maximum(block - 1, 0), np.arange(len(allowed))] += 1.0 - up
    return split


def edge_pmf(median, sd, edges: np.ndarray, split: np.ndarray):
    """Persistence mass on each edge ``(J,)`` (``split`` from :func:`edge_split`), the mass
    beyond the last edge lumped on it."""
    allowed = np.arange(1, int(edges[-1]) + 1, dtype=float)
    # attempts allowed n = m + 1 = floor(P) + 1; P(n <= x) = Phi((log x - log median) / sd)
    cdf = ndtr((jnp.log(allowed) - jnp.log(median)) / sd)
    mass = jnp.diff(jnp.concatenate([jnp.zeros(1), cdf]))
    mass = mass.at[-1].add(1.0 - cdf[-1])
    return jnp.asarray(split, dtype=mass.dtype) @ mass


@dataclass(frozen=True)
class BlockedGrid:
    """``n_skill`` Gauss-Hermite skill nodes x a blocked attempt axis: one attempt an entry up
    to ``exact``, then blocks doubling every ``per_size`` blocks up to ``last`` attempts."""

    n_skill: int = 8
    exact: int = 24
    last: int = 400
    per_size: int = 3

    def edges(self) -> np.ndarray:
        """``e_j``, the last attempt of each entry."""
        return block_edges(self.exact, self.last, self.per_size)

    @property
    def n_attempts(self) -> int:
        """Entries of the attempt axis."""
        return len(self.edges())

    def sizes_and_middles(self) -> tuple[np.ndarray, np.ndarray]:
        """Each entry's number of attempts ``b_j`` and middle attempt ``m_j``."""
        edges = self.edges()
        lower = np.concatenate([[0.0], edges[:-1]])
        return edges - lower, (lower + 1.0 + edges) / 2.0

    def skill_nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Standard-normal nodes and weights (sum 1)."""
        z, w = np.polynomial.hermite_e.hermegauss(self.n_skill)
        return z, w / w.sum()

    def persistence(self, median, sd):
        """Persistence mass on each entry's edge, ``(J,)``."""
        edges = self.edges()
        return edge_pmf(median, sd, edges, edge_split(edges))
