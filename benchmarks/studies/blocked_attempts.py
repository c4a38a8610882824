"""Study: how exact the mean field's blocked attempt axis is, and what it costs.

The package's type grid (:class:`~sbi_churn.population.typegrid.TypeGrid`) represents up to
``max_failures + 1`` attempts (400 by default) on an attempt axis that is exact for the first
``exact_attempts`` attempts and *blocked* after, so persistence of hundreds of attempts costs a
few more grid points, not hundreds. The axis (the typegrid module's docstring): entries ``j``
cover attempts ``(e_{j-1}, e_j]``, one attempt each up to ``exact_attempts``, then blocks whose
sizes double every 3 blocks (the last one cut at ``max_failures + 1``). Within a block of ``b_j``
attempts the pass probability is held at its middle attempt ``c_j``'s, ``p_j = sigmoid(s + g
(c_j - 1) - d)``, so

    log Q_j = sum_{i <= j} b_i log(1 - p_i),

and a pass in block ``i`` counts ``1 / c_i`` towards the mean of ``1/attempts``. A player
allowed ``n = m + 1`` attempts with ``e_{j-1} < n <= e_j`` is split between the block's two
edges in proportion to where ``n`` falls in it, so the mean number of attempts allowed is kept.

Why (the question that led to the axis): on misspecified world 1 (persistence Pareto from 13
failures, tail index 1.9, up to 200 attempts) the posterior of ``persistence_median`` sat at the
old uniform grid's cap of 40 failures, where the likelihood is flat, and a longer uniform axis
costs time in proportion to its length.

Printed: for persistence medians 5-150 and log-sds 0.5-1.2 on 168 levels, the largest absolute
pass-rate and relative churn-rate error against an exact 8 x 400 axis (``TypeGrid(8, 399,
exact_attempts=400)``) of the old uniform 8 x 40 grid (``TypeGrid(8, 40, exact_attempts=41)``)
and of blocked axes to 400 attempts exact to 20, 24 (the default) and 30 attempts, all by the
package's :func:`~sbi_churn.population.typegrid.level_rates`; then (``--timing``, float32, in a
fresh process) each axis's length and the forward and gradient time of its mean field.

    python benchmarks/studies/blocked_attempts.py
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from sbi_churn.population.typegrid import PopulationParams, TypeGrid, level_rates


def difficulties() -> jnp.ndarray:
    """Bundled-like difficulties: a rising trend with noise and 8 spikes, 168 levels."""
    rng = np.random.default_rng(0)
    d = -1.0 + 2.5 * np.linspace(0, 1, 168) + rng.normal(0, 0.9, 168)
    d[rng.choice(168, 8, replace=False)] += 2.0
    return jnp.asarray(d)


CANDIDATES = {
    "uniform 8 x 40 (the old grid)": TypeGrid(8, 40, exact_attempts=41),
    "blocked exact 16, to 400 (default)": TypeGrid(8, 399, exact_attempts=16),
    "blocked exact 20, to 400": TypeGrid(8, 399, exact_attempts=20),
    "blocked exact 24, to 400": TypeGrid(8, 399, exact_attempts=24),
    "blocked exact 30, to 400": TypeGrid(8, 399, exact_attempts=30),
}
"""The attempt axes compared (the package's ``level_rates`` on each)."""

TRUTH = TypeGrid(8, 399, exact_attempts=400)
"""An exact 8 x 400 axis: one entry an attempt."""


def accuracy() -> None:
    """The error table (float64: the errors are the approximations', not rounding's)."""
    d = difficulties()
    print("largest |pass error| / largest relative churn error against an 8 x 400 grid, 168 levels")
    header = "persistence median, sd".ljust(26) + "".join(f"{k:>38}" for k in CANDIDATES)
    print(header)
    for median in (5.0, 15.0, 44.0, 100.0, 150.0):
        for sd in (0.5, 0.8, 1.2):
            params = PopulationParams(1.0, 0.1, median, sd, 0.02, 30.0)
            truth = level_rates(d, params, TRUTH)
            row = f"{median:6.0f}, {sd:.1f}".ljust(26)
            for grid in CANDIDATES.values():
                got = level_rates(d, params, grid)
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
        churn = lambda x, g=grid: level_rates(x, params, g)["churn_rate"]  # noqa: E731
        length = grid.n_entries
        funcs[name] = (length, jax.jit(churn), jax.jit(jax.grad(lambda x, f=churn: f(x).sum())))
    for _ in range(2):
        figures = {n: (k, _ms(f, d32), _ms(g, d32)) for n, (k, f, g) in funcs.items()}
    for name, (length, forward, gradient) in figures.items():
        print(
            f"{name}: attempt axis {length} entries, forward {forward:.2f} ms, "
            f"gradient {gradient:.2f} ms"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--timing", action="store_true", help="only the timing (float32), no accuracy table"
    )
    args = parser.parse_args()
    if args.timing:
        timing()
    else:
        jax.config.update("jax_enable_x64", True)
        accuracy()
        # The timing in float32, as the fits run, in a process that never enabled x64.
        subprocess.run([sys.executable, __file__, "--timing"], check=True)


if __name__ == "__main__":
    main()
