"""Study: a mean field whose attempt axis is exact for the first attempts and *blocked* after,
so persistence far beyond today's cap (40 failures) costs a few more grid points, not hundreds.

Why: on misspecified world 1 (persistence Pareto from 13 failures, tail index 1.9, up to 200
attempts) the posterior of ``persistence_median`` sits at the type grid's cap, where the
likelihood is flat, and that is where the population model's ESS is lowest
(``benchmarks/results/solved_difficulties.txt``). A longer uniform attempt axis costs time in
proportion to its length.

The candidate: entries ``j = 0..J-1`` of the attempt axis cover attempts ``(e_{j-1}, e_j]``
(``e_{-1} = 0``), one attempt each up to ``exact`` attempts, then blocks whose sizes double
every ``per_size`` blocks. Within a block the pass probability is held at its value at the
block's middle attempt ``m_j``, ``p_j = sigmoid(s + g (m_j - 1) - d)``, so

    log Q_j = sum_{i <= j} b_i log(1 - p_i),    b_i = e_i - e_{i-1},

and a pass in block ``i`` counts ``1 / m_i`` towards the mean of ``1/attempts``. Persistence:
a player who tolerates ``m`` failures (makes at most ``m + 1`` attempts) with ``e_{j-1} < m + 1
<= e_j`` is placed on the block's two edges, in proportion to where ``m + 1`` falls in it
(linearly), so the mean number of attempts allowed is kept; the mass beyond the last edge is
lumped there, as today's grid lumps it at its cap.

Printed: for persistence medians 5-150 and log-sds 0.5-1.2 on 168 levels, the largest absolute
pass-rate and relative churn-rate error against an exact 8 x 400 grid, of today's 8 x 40 grid
and of blocked axes, with each axis's length and the forward time of its mean field.

    python benchmarks/studies/blocked_attempts.py
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax
import jax.numpy as jnp
import numpy as np
from solved_difficulties.blocked import block_edges, edge_pmf, edge_split

from sbi_churn.population.typegrid import PopulationParams, TypeGrid, boredom_params, level_rates


def blocked_rates(difficulty, params: PopulationParams, n_skill: int, edges: np.ndarray):
    """Pass and churn rates of the blocked mean field (module docstring), ``(L,)`` each."""
    z, w = np.polynomial.hermite_e.hermegauss(n_skill)
    w = w / w.sum()
    dtype = difficulty.dtype
    lower = np.concatenate([[0.0], edges[:-1]])
    size = jnp.asarray(edges - lower, dtype=dtype)
    middle = jnp.asarray((lower + 1.0 + edges) / 2.0, dtype=dtype)
    skill = params.skill_sd * jnp.asarray(z, dtype=dtype)
    logits = (
        skill[None, :, None] + params.learning_rate * (middle - 1.0)[:, None, None] - difficulty
    )
    log_fail = -jax.nn.softplus(logits) * size[:, None, None]  # (J, S, L)
    n = len(edges)
    upto = jnp.asarray(np.tril(np.ones((n, n))), dtype=dtype)
    q = jnp.exp((upto @ log_fail.reshape(n, -1)).reshape(log_fail.shape))
    q_before = jnp.concatenate([jnp.ones_like(q[:1]), q[:-1]], axis=0)
    inv_pass = (upto @ ((q_before - q) / middle[:, None, None]).reshape(n, -1)).reshape(q.shape)
    log_pass = jnp.log1p(-jnp.minimum(q, 1.0 - 1e-7))
    n_levels = difficulty.shape[0]
    earlier = jnp.asarray(np.triu(np.ones((n_levels, n_levels)), 1), dtype=dtype)
    log_surv = log_pass @ earlier
    pmf = edge_pmf(params.persistence_median, params.persistence_sd, edges, edge_split(edges))
    log_w0 = (
        jnp.log(jnp.maximum(pmf, 1e-30)).astype(dtype)[:, None]
        + jnp.log(jnp.asarray(w, dtype=dtype))[None, :]
    )
    weights = jax.nn.softmax(log_w0[:, :, None] + log_surv, axis=(0, 1))
    pass_rate = jnp.sum(weights * inv_pass, axis=(0, 1))
    fail_out = jnp.sum(weights * q, axis=(0, 1))
    alpha, beta = boredom_params(params.boredom_mean, params.boredom_concentration)
    boredom = alpha / (alpha + beta + jnp.arange(n_levels, dtype=dtype))
    return pass_rate, fail_out + (1.0 - fail_out) * boredom


def difficulties() -> jnp.ndarray:
    """Bundled-like difficulties: a rising trend with noise and 8 spikes, 168 levels."""
    rng = np.random.default_rng(0)
    # bundled-like difficulties: a rising trend with spikes, 168 levels
    d = -1.0 + 2.5 * np.linspace(0, 1, 168) + rng.normal(0, 0.9, 168)
    d[rng.choice(168, 8, replace=False)] += 2.0
    return jnp.asarray(d)


CANDIDATES = {
    "uniform 8 x 40 (today)": None,
    "blocked exact 20, to 400": block_edges(20, 400),
    "blocked exact 24, to 400, 3 a size": block_edges(24, 400, per_size=3),
    "blocked exact 30, to 400, 3 a size": block_edges(30, 400, per_size=3),
}


def accuracy() -> None:
    """The error table (float64: the errors are the approximations', not rounding's)."""
    d = difficulties()
    exact = TypeGrid(8, 400)
    candidates = CANDIDATES
    print("largest |pass error| / largest relative churn error against an 8 x 400 grid, 168 levels")
    header = "persistence median, sd".ljust(26) + "".join(f"{k:>38}" for k in candidates)
    print(header)
    for median in (5.0, 15.0, 44.0, 100.0, 150.0):
        for sd in (0.5, 0.8, 1.2):
            params = PopulationParams(1.0, 0.1, median, sd, 0.02, 30.0)
            truth = level_rates(d, params, exact)
            row = f"{median:6.0f}, {sd:.1f}".ljust(26)
            for edges in candidates.values():
                if edges is None:
                    got = level_rates(d, params, TypeGrid(8, 40))
                    p, c = got["pass_rate"], got["churn_rate"]
                else:
                    p, c = blocked_rates(d, params, 8, edges)
                pe = float(jnp.max(jnp.abs(p - truth["pass_rate"])))
                ce = float(jnp.max(jnp.abs(c / truth["churn_rate"] - 1.0)))
                row += f"{pe:>24.4f} / {ce:.3f}     "
            print(row)


def _ms(f, x, repeats: int = 100) -> float:
    jax.block_until_ready(f(x))
    start = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(f(x))
    return (time.perf_counter() - start) / repeats * 1e3


def timing() -> None:
    """Forward and gradient time of each mean field in float32 (the fits' precision), one
    process, each candidate timed twice in turn (the second figures are printed)."""
    params = PopulationParams(1.0, 0.1, 44.0, 0.8, 0.02, 30.0)
    d32 = difficulties().astype(jnp.float32)
    funcs = {}
    for name, edges in CANDIDATES.items():
        if edges is None:
            churn = lambda x: level_rates(x, params, TypeGrid(8, 40))["churn_rate"]  # noqa: E731
        else:
            churn = lambda x, e=edges: blocked_rates(x, params, 8, e)[1]  # noqa: E731
        length = 41 if edges is None else len(edges)
        funcs[name] = (length, jax.jit(churn), jax.jit(jax.grad(lambda x, f=churn: f(x).sum())))
    for _ in range(2):
        figures = {n: (k, _ms(f, d32), _ms(g, d32)) for n, (k, f, g) in funcs.items()}
    for name, (length, forward, gradient) in figures.items():
        print(
            f"{name}: attempt axis {length} entries, forward {forward:.2f} ms, "
            f"gradient {gradient:.2f} ms"
        )


if __name__ == "__main__":
    if sys.argv[1:] == ["--timing"]:
        timing()
    else:
        jax.config.update("jax_enable_x64", True)
        accuracy()
        subprocess.run([sys.executable, __file__, "--timing"], check=True)
