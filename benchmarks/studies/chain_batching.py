"""Study: what batching NUTS chains buys on CPU. Milliseconds of one log-density gradient of
the population model on the bundled forecast's data, for one chain and for 2 and 4 chains
batched with ``jax.vmap`` (what NumPyro's ``"vectorized"`` runs each leapfrog step), best of 3
rounds of 40 calls, in one process.

    python benchmarks/studies/chain_batching.py               # every core
    taskset -c 0 python benchmarks/studies/chain_batching.py  # one core

Results: ``benchmarks/results/chain_batching.txt``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path


def main() -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import jax
    import jax.numpy as jnp
    from bench_grid import bundled_model_kwargs
    from numpyro.infer.util import initialize_model

    from sbi_churn.population.bayes_model import population_model
    from sbi_churn.population.typegrid import DEFAULT_GRID
    from sbi_churn.predictors.nuts import usable_cores

    kwargs = {**bundled_model_kwargs(), "grid": DEFAULT_GRID}
    info = initialize_model(jax.random.PRNGKey(0), population_model, model_kwargs=kwargs)
    point = info.param_info.z

    def best_ms(fn, *args, calls: int = 40) -> float:
        jax.block_until_ready(fn(*args))
        best = float("inf")
        for _ in range(3):
            start = time.perf_counter()
            for _ in range(calls):
                jax.block_until_ready(fn(*args))
            best = min(best, (time.perf_counter() - start) / calls * 1e3)
        return best

    one = best_ms(jax.jit(jax.value_and_grad(info.potential_fn)), point)
    print(f"{len(usable_cores())} usable core(s); gradient, one chain: {one:.2f} ms")
    batched = jax.jit(jax.vmap(jax.value_and_grad(info.potential_fn)))
    for chains in (2, 4):
        points = jax.tree.map(lambda a, n=chains: jnp.stack([a] * n), point)
        ms = best_ms(batched, points)
        print(
            f"{chains} chains batched: {ms:.2f} ms ({ms / chains:.2f} a chain, {ms / one:.2f}x one)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
