"""Benchmark: where NUTS's step size goes on the population model (the preconditioned Hessian).

NUTS's leapfrog step is limited by the stiffest direction of the log density *as the adapted
mass matrix sees it*: with ``M^-1 = L L^T`` the inverse mass matrix after warm-up and ``H`` the
Hessian of the potential (minus the log density) in unconstrained coordinates, the integrator
is stable only for ``eps < 2 / sqrt(lambda_max(L^T H L))``, and it needs about
``pi / (eps sqrt(lambda_min))`` steps to cross the posterior. A posterior that the mass matrix
captures has eigenvalues near 1; each eigenvalue far above 1 is a direction the matrix cannot
represent: a correlation outside its dense block, or curvature that changes across the
posterior (no constant matrix fits it).

This fits the package's predictor (one chain) on a Human table simulated from the model, then
prints the spectrum of ``L^T H L`` at a few posterior draws and, for the stiffest directions,
the parameters they are made of (shares of ``|L v|`` summed per site).

    python benchmarks/studies/bench_bayes_stiffness.py   # 168 levels, 400 + 100
    python benchmarks/studies/bench_bayes_stiffness.py --residual-centre pilot --target-accept 0.95
    python benchmarks/studies/bench_bayes_stiffness.py --quick   # 20 levels, to check it runs
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import jax
import numpy as np
from jax.flatten_util import ravel_pytree
from numpyro.infer.hmc_util import euclidean_kinetic_energy
from numpyro.infer.util import initialize_model, unconstrain_fn

from sbi_churn.population.bayes_model import population_model, simulate_dataset
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor


def inverse_mass_matrix(adapt_state, z: dict) -> tuple[np.ndarray, list[str]]:
    """NumPyro's block inverse mass matrix as one matrix in ``ravel_pytree(z)`` order, and the
    site of each coordinate. (A block covers its sites in the order of its key, which is not the
    sorted order of ``ravel_pytree``; a 1-d block is a diagonal.)"""
    positions, names, start = {}, [], 0
    for site in sorted(z):
        size = int(np.size(z[site]))
        positions[site] = np.arange(start, start + size)
        names += [site] * size
        start += size
    matrix = np.zeros((start, start))
    for block, values in adapt_state.inverse_mass_matrix.items():
        index = np.concatenate([positions[site] for site in block])
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            matrix[index, index] = values
        else:
            matrix[np.ix_(index, index)] = values
    return matrix, names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, default=168)
    parser.add_argument("--data-seed", type=int, default=2026)
    parser.add_argument("--warmup", type=int, default=400)
    parser.add_argument("--samples", type=int, default=100)
    parser.add_argument("--points", type=int, default=5, help="posterior draws to evaluate at")
    parser.add_argument("--directions", type=int, default=4, help="stiffest directions to show")
    parser.add_argument("--target-accept", type=float, default=0.85)
    parser.add_argument("--residual-centre", choices=["pilot"], default=None)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    if args.quick:
        args.levels, args.warmup, args.samples, args.points = 20, 60, 20, 2
    if not 1 <= args.points <= args.samples:
        parser.error(
            f"--points must be between 1 and --samples ({args.samples}); got {args.points}"
        )
    if args.directions < 1:
        parser.error(f"--directions must be at least 1; got {args.directions}")

    features, human, _ = simulate_dataset(args.levels, 3, seed=args.data_seed)
    model = BayesianPopulationPredictor(
        num_chains=1,
        num_warmup=args.warmup,
        num_samples=args.samples,
        target_accept=args.target_accept,
        residual_centre=args.residual_centre,
    )
    start = time.perf_counter()
    model.fit(features, human)
    state = model.mcmc_.last_state
    steps = model.sample_stats_["num_steps"]
    print(
        f"bench_bayes_stiffness, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"jax {jax.__version__}\n"
        f"data: {args.levels} levels simulated from the model (seed {args.data_seed}); fit: 1 "
        f"chain x ({args.warmup} + {args.samples}), target_accept {args.target_accept}, "
        f"residuals {'pilot-centred' if args.residual_centre else 'data-scaled'}, "
        f"{time.perf_counter() - start:.0f} s\n"
        f"adapted step size {float(state.adapt_state.step_size):.3f}, leapfrog steps per draw "
        f"{float(np.mean(steps)):.1f}"
    )
    kwargs = model.model_kwargs_
    info = initialize_model(jax.random.PRNGKey(0), population_model, model_kwargs=kwargs)
    _, unravel = ravel_pytree(state.z)
    inverse_mass, names = inverse_mass_matrix(state.adapt_state, state.z)
    # The matrix must be NumPyro's: same kinetic energy for a random momentum.
    momentum = np.random.default_rng(0).normal(size=len(names))
    ours = 0.5 * momentum @ inverse_mass @ momentum
    theirs = euclidean_kinetic_energy(state.adapt_state.inverse_mass_matrix, unravel(momentum))
    if not np.isclose(ours, float(theirs), rtol=1e-4):
        raise RuntimeError(f"inverse mass matrix mismatch: kinetic energy {ours} vs {theirs}")
    root = np.linalg.cholesky(inverse_mass)
    hessian = jax.jit(jax.hessian(lambda flat: info.potential_fn(unravel(flat))))
    sampled = set(state.z)
    draws = {k: v for k, v in model.samples_.items() if k in sampled}
    picks = np.linspace(0, args.samples - 1, args.points).astype(int)
    for i in picks:
        point = unconstrain_fn(population_model, (), kwargs, {k: v[i] for k, v in draws.items()})
        flat, _ = ravel_pytree(point)
        h = np.asarray(hessian(flat), dtype=float)
        scaled = root.T @ h @ root
        values, vectors = np.linalg.eigh((scaled + scaled.T) / 2)
        top = ", ".join(f"{v:.1f}" for v in values[::-1][:8])
        print(f"draw {i}: largest eigenvalues {top}; smallest {values[0]:.3f}")
        for j in range(1, args.directions + 1):
            weight = np.abs(root @ vectors[:, -j])
            weight /= weight.sum()
            shares: dict[str, float] = {}
            for site, w in zip(names, weight, strict=True):
                shares[site] = shares.get(site, 0.0) + float(w)
            parts = sorted(shares.items(), key=lambda item: -item[1])[:5]
            print(f"  {values[-j]:8.1f}: " + ", ".join(f"{s} {w:.2f}" for s, w in parts))


if __name__ == "__main__":
    main()
