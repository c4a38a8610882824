"""Study (issue 21): NumPyro's NUTS against nutpie's NUTS (diagonal and low-rank mass matrix)
on the same population model and data.

The model is the package's ``population_model`` with the arguments the Bayesian predictor
builds for a world's forecast fit (position trend on, F3P features; the observed levels'
difficulties solved from their pass rates, so the samplers move in the global parameters and
the residuals of the levels without telemetry); the worlds are those of
``benchmarks/bench_worlds.py`` (``bundled``, ``model``, ``misspecified-<seed>``).
Every sampler gets the same log density: NumPyro's potential on the unconstrained space, which
nutpie calls through one jitted ``value_and_grad``. The figure is the min bulk ESS over the
global sites per wall second, warm-up and compilation included; beside it max R-hat, min bulk
and tail ESS, divergences and gradient evaluations.

    python benchmarks/studies/bench_samplers.py --worlds bundled --warmup 250 --draws 250

nutpie is not a dependency of the package: ``pip install nutpie==0.16.8`` (the last release
for Python 3.11) before running its rows; ``--samplers numpyro`` runs without it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from numpyro.infer import init_to_median
from numpyro.infer.util import initialize_model

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_worlds import build_world  # noqa: E402

from sbi_churn.population.bayes_model import GLOBAL_SITES, population_model  # noqa: E402
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor  # noqa: E402


def prepared(name: str, levels: int, players: int, data_seed: int):
    """The predictor of a world's forecast fit, prepared up to sampling, and the seconds the
    preparation took."""
    args = argparse.Namespace(levels=levels, players=players, data_seed=data_seed)
    features, human, cut, _ = build_world(name, args)
    human = human[human["level"] <= cut].reset_index(drop=True)
    predictor = BayesianPopulationPredictor(position_trend=True)
    features, human = predictor._start_fit(features, human)
    start = time.perf_counter()
    predictor._prepare(features, human)
    return predictor, time.perf_counter() - start


def global_draws(samples: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    return {k: np.asarray(samples[k]) for k in GLOBAL_SITES if k in samples}


def summarise(label: str, draws: dict[str, np.ndarray], wall: float, div: int, grads: int):
    ess_bulk = az.ess(draws, method="bulk")
    ess_tail = az.ess(draws, method="tail")
    rhat = az.rhat(draws)
    bulk = min(float(np.min(ess_bulk[k].values)) for k in draws)
    tail = min(float(np.min(ess_tail[k].values)) for k in draws)
    r = max(float(np.max(rhat[k].values)) for k in draws)
    worst = min(draws, key=lambda k: float(np.min(ess_bulk[k].values)))
    print(
        f"{label:<22} wall {wall:7.1f} s  R-hat {r:6.3f}  bulk {bulk:6.0f} ({worst})  "
        f"tail {tail:6.0f}  div {div:4d}  grads {grads:7d}  ESS/s {bulk / wall:6.2f}",
        flush=True,
    )


def run_numpyro(predictor, chains, warmup, draws, seed, prepare_s=0.0):
    start = time.perf_counter() - prepare_s
    mcmc = predictor._sampler(warmup, draws, chains, predictor.chain_method_)
    mcmc.run(
        jax.random.PRNGKey(seed), extra_fields=("diverging", "num_steps"), **predictor.model_kwargs_
    )
    # To host before the clock stops: JAX dispatches asynchronously, so the arrays that run()
    # leaves may still be computing.
    samples = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
    extra = {k: np.asarray(v) for k, v in mcmc.get_extra_fields(group_by_chain=True).items()}
    wall = time.perf_counter() - start
    div = int(np.sum(extra["diverging"]))
    grads = int(np.sum(extra["num_steps"]))
    label = f"numpyro ({predictor.chain_method_})"
    summarise(label, global_draws(samples), wall, div, grads)


def run_nutpie(predictor, chains, warmup, draws, seed, low_rank, cores):
    import nutpie
    from nutpie.compiled_pyfunc import from_pyfunc

    start = time.perf_counter()
    info = initialize_model(
        jax.random.PRNGKey(seed),
        population_model,
        model_kwargs=predictor.model_kwargs_,
        init_strategy=init_to_median(num_samples=15),
    )
    z0 = info.param_info.z
    flat0, unravel = ravel_pytree(z0)
    potential = info.potential_fn
    postprocess = info.postprocess_fn

    value_and_grad = jax.jit(jax.value_and_grad(lambda x: -potential(unravel(x))))
    value_and_grad(flat0)[0].block_until_ready()
    calls = [0]

    def make_logp():
        def logp(x):
            calls[0] += 1
            value, grad = value_and_grad(jnp.asarray(x))
            return float(value), np.asarray(grad, dtype="float64", order="C")

        return logp

    names = [k for k in GLOBAL_SITES]
    constrained = jax.jit(lambda x: {k: postprocess(unravel(x))[k] for k in names})
    example = constrained(flat0)
    shapes = [tuple(np.shape(example[k])) for k in names]

    def make_expand(seed1, seed2, chain):
        def expand(x):
            out = constrained(jnp.asarray(x))
            pairs = zip(names, shapes, strict=True)
            return {k: np.asarray(out[k], dtype="float64").reshape(s) for k, s in pairs}

        return expand

    rng = np.random.default_rng(seed)

    def initial(seed_):
        return np.asarray(flat0, dtype="float64") + rng.uniform(-0.1, 0.1, size=flat0.shape)

    model = from_pyfunc(
        int(flat0.size),
        make_logp,
        make_expand,
        [np.dtype("float64")] * len(names),
        shapes,
        names,
        make_initial_point_fn=initial,
    )
    trace = nutpie.sample(
        model,
        draws=draws,
        tune=warmup,
        chains=chains,
        cores=cores,
        seed=seed,
        progress_bar=False,
        low_rank_modified_mass_matrix=low_rank,
        save_warmup=False,
    )
    wall = time.perf_counter() - start
    post = {k: trace.posterior[k].values for k in names}
    stats = trace.sample_stats
    div = int(stats["diverging"].values.sum())
    grads = int(stats["n_steps"].values.sum()) if "n_steps" in stats else calls[0]
    label = f"nutpie {'low-rank' if low_rank else 'diag'} x{cores}"
    summarise(label, post, wall, div, grads)
    print(f"    logp+grad calls incl. warm-up {calls[0]}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", default="bundled")
    parser.add_argument("--samplers", default="nutpie-lowrank,nutpie-diag,numpyro")
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=250)
    parser.add_argument("--draws", type=int, default=250)
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--levels", type=int, default=168)
    parser.add_argument("--players", type=int, default=100_000)
    parser.add_argument("--data-seed", type=int, default=2026)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print("command: python benchmarks/studies/bench_samplers.py " + " ".join(sys.argv[1:]))
    for world in args.worlds.split(","):
        predictor, prepare_s = prepared(world, args.levels, args.players, args.data_seed)
        ndim = len(predictor.observed_levels_)
        print(
            f"world {world}: {ndim} observed levels, chains {args.chains} x "
            f"({args.warmup} + {args.draws}), preparation {prepare_s:.1f} s",
            flush=True,
        )
        for sampler in args.samplers.split(","):
            if sampler == "numpyro":
                run_numpyro(predictor, args.chains, args.warmup, args.draws, args.seed, prepare_s)
            else:
                low_rank = sampler == "nutpie-lowrank"
                run_nutpie(
                    predictor,
                    args.chains,
                    args.warmup,
                    args.draws,
                    args.seed,
                    low_rank,
                    args.cores,
                )


if __name__ == "__main__":
    main()
