"""Study: where the warm-up's start (:func:`sbi_churn.predictors.nuts_start.mode_start`) spends
its time on the bundled forecast's data, each phase timed in one fresh process.

Phases: NumPyro's ``initialize_model`` with and without its gradient check (``--check``: which
one runs first, so it pays the shared compilations; run the script once each way), compiling the
jitted value-and-gradient, L-BFGS, and the curvature of the globals' dense block by second
differences of values (one batched call, as before session 24) against differences of the
gradient (the compiled program, as now). It also prints how far the two curvatures' Laplace sds
are apart and how asymmetric the gradient's finite-difference Hessian is.

    python benchmarks/studies/start_cost.py --check first   # results:
    python benchmarks/studies/start_cost.py --check none    # benchmarks/results/start_cost.txt
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", choices=("first", "none"), default="none")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import jax
    import jax.numpy as jnp
    import numpy as np
    from bench_grid import bundled_model_kwargs
    from jax.flatten_util import ravel_pytree
    from numpyro.infer import init_to_median
    from numpyro.infer.util import initialize_model
    from scipy.optimize import minimize

    from sbi_churn.population.bayes_model import population_model

    kwargs = bundled_model_kwargs()
    clock = [time.perf_counter()]

    def lap(name: str) -> None:
        now = time.perf_counter()
        print(f"{name:58s} {now - clock[0]:6.1f} s", flush=True)
        clock[0] = now

    def initialise(check: bool):
        return initialize_model(
            jax.random.PRNGKey(0),
            population_model,
            model_kwargs=kwargs,
            init_strategy=init_to_median(num_samples=15),
            validate_grad=check,
        )

    if args.check == "first":
        initialise(True)
        lap("initialize_model, gradient checked (first)")
    info = initialise(False)
    lap("initialize_model, no gradient check")
    x0, unravel = ravel_pytree(info.param_info.z)

    def potential(x):
        return info.potential_fn(unravel(x))

    value_and_grad = jax.jit(jax.value_and_grad(potential))
    jax.block_until_ready(value_and_grad(x0))
    lap("compile the jitted value-and-gradient")

    def objective(x):
        value, grad = value_and_grad(jnp.asarray(x, dtype=x0.dtype))
        return float(value), np.asarray(grad, dtype=float)

    result = minimize(objective, np.asarray(x0, float), jac=True, method="L-BFGS-B")
    lap(f"L-BFGS ({result.nfev} evaluations)")
    mode, n, h = result.x, result.x.size, 0.03
    eye = np.eye(n)
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    e_i, e_j = eye[pairs[:, 0]], eye[pairs[:, 1]]
    shifts = [
        h * eye,
        -h * eye,
        h * (e_i + e_j),
        h * (e_i - e_j),
        -h * (e_i - e_j),
        -h * (e_i + e_j),
    ]
    points = np.concatenate([mode[None], *(mode + shift for shift in shifts)])
    values = np.asarray(
        jax.jit(jax.vmap(potential))(jnp.asarray(points, dtype=x0.dtype)), dtype=float
    )
    by_values = np.diag((values[1 : n + 1] + values[n + 1 : 2 * n + 1] - 2 * values[0]) / h**2)
    pp, pm, mp, mm = values[2 * n + 1 :].reshape(4, len(pairs))
    by_values[pairs[:, 0], pairs[:, 1]] = (pp - pm - mp + mm) / (4 * h * h)
    by_values[pairs[:, 1], pairs[:, 0]] = by_values[pairs[:, 0], pairs[:, 1]]
    lap(f"curvature by values' differences ({len(points)} points, batched)")
    columns = np.array(
        [(objective(mode + e)[1] - objective(mode - e)[1]) / (2 * h) for e in h * eye]
    )
    by_gradient = (columns + columns.T) / 2
    lap(f"curvature by the gradient's differences ({2 * n} gradients)")
    asymmetry = np.abs(columns - columns.T).max() / np.abs(columns).max()
    print(f"gradient-difference Hessian: max |H - H^T| / max |H| = {asymmetry:.1e}")
    names = [""] * n  # each flat coordinate's site (and entry)
    for site, at in unravel(jnp.arange(n, dtype=x0.dtype)).items():
        for k, i in enumerate(np.ravel(np.asarray(at)).round().astype(int)):
            names[i] = site if np.size(at) == 1 else f"{site}[{k}]"
    sd_values = np.sqrt(np.diag(np.linalg.inv(by_values)))
    sd_gradient = np.sqrt(np.diag(np.linalg.inv(by_gradient)))
    print("Laplace sd (unconstrained), values' differences vs the gradient's:")
    for name, a, b in zip(names, sd_values, sd_gradient, strict=True):
        print(f"  {name:24s} {a:7.3f} {b:7.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
