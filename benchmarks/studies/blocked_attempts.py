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

The mean field on a blocked axis is ``solved_difficulties.cascade.mean_field_rates`` with a
``solved_difficulties.blocked.BlockedGrid``. Printed: for persistence medians 5-150 and log-sds
0.5-1.2 on 168 levels, the largest absolute pass-rate and relative churn-rate error against an
exact 8 x 400 grid, of today's 8 x 40 grid and of blocked axes; then (``--timing``, float32)
each axis's length and the forward and gradient time of its mean field.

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
from solved_difficulties.blocked import BlockedGrid
from solved_difficulties.cascade import mean_field_rates

from sbi_churn.population.typegrid import PopulationParams, TypeGrid, level_rates


def difficulties() -> jnp.ndarray:
    """Bundled-like difficulties: a rising trend with noise and 8 spikes, 168 levels."""
    rng = np.random.default_rng(0)
    d = -1.0 + 2.5 * np.linspace(0, 1, 168) + rng.normal(0, 0.9, 168)
    d[rng.choice(168, 8, replace=False)] += 2.0
    return jnp.asarray(d)


CANDIDATES = {
    "uniform 8 x 40 (today)": None,
    "blocked exact 20, to 400": BlockedGrid(8, 20, 400, per_size=2),
    "blocked exact 24, to 400, 3 a size": BlockedGrid(8, 24, 400, per_size=3),
    "blocked exact 30, to 400, 3 a size": BlockedGrid(8, 30, 400, per_size=3),
}
"""Today's mean field (the package's ``level_rates``) and blocked axes (the study's
``mean_field_rates``)."""


def accuracy() -> None:
    """The error table (float64: the errors are the approximations', not rounding's)."""
    d = difficulties()
    exact = TypeGrid(8, 400)
    print("largest |pass error| / largest relative churn error against an 8 x 400 grid, 168 levels")
    header = "persistence median, sd".ljust(26) + "".join(f"{k:>38}" for k in CANDIDATES)
    print(header)
    for median in (5.0, 15.0, 44.0, 100.0, 150.0):
        for sd in (0.5, 0.8, 1.2):
            params = PopulationParams(1.0, 0.1, median, sd, 0.02, 30.0)
            truth = level_rates(d, params, exact)
            row = f"{median:6.0f}, {sd:.1f}".ljust(26)
            for grid in CANDIDATES.values():
                if grid is None:
                    got = level_rates(d, params, TypeGrid(8, 40))
                else:
                    got = mean_field_rates(d, params, grid)
                pe = float(jnp.max(jnp.abs(got["pass_rate"] - truth["pass_rate"])))
                ce = float(jnp.max(jnp.abs(got["churn_rate"] / truth["churn_rate"] - 1.0)))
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
    for name, grid in CANDIDATES.items():
        if grid is None:
            grid, rates = TypeGrid(8, 40), level_rates
        else:
            rates = mean_field_rates
        churn = lambda x, g=grid, r=rates: r(x, params, g)["churn_rate"]  # noqa: E731
        length = grid.n_attempts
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
