"""Where NUTS starts and how its chains share the cores: time, leapfrog steps, convergence and
peak memory of one 4-chain fit of the bundled forecast's data (levels 1-134 with telemetry,
F3P features), in one process.

    python benchmarks/studies/sampler_start.py --warmup 150 --draws 250 --mass diagonal
    python benchmarks/studies/sampler_start.py --warmup 250 --draws 250 --mass globals
    python benchmarks/studies/sampler_start.py --warmup 150 --draws 250 --mass diagonal \
        --chains-on two-devices

``--adapt step`` keeps the mode start's Laplace covariance as the mass matrix and adapts only
the step size in the warm-up. ``--start mode`` (default) starts from
:func:`sbi_churn.predictors.nuts_start.mode_start`,
``--start prior`` from NumPyro's prior medians with an identity mass. ``--chains-on``:
``vectorized`` (the package's default), ``devices`` (one XLA host device a chain, ``pmap``) or
``two-devices`` (two devices of two vectorized chains). One line of results is printed (append
it to ``benchmarks/results/sampler_start.txt``).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

CHAINS = 4


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--warmup", type=int, default=250)
    parser.add_argument("--draws", type=int, default=250)
    parser.add_argument("--mass", choices=("diagonal", "globals"), default="globals")
    parser.add_argument("--start", choices=("mode", "prior"), default="mode")
    parser.add_argument(
        "--adapt",
        choices=("mass", "step"),
        default="mass",
        help="warm-up adapts the mass matrix and the step size, or the step size alone "
        "(the mass stays the mode start's Laplace covariance)",
    )
    parser.add_argument(
        "--chains-on", choices=("vectorized", "devices", "two-devices"), default="vectorized"
    )
    parser.add_argument("--seed", type=int, default=0)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    devices = {"vectorized": 1, "devices": CHAINS, "two-devices": 2}[args.chains_on]
    if devices > 1:  # before JAX starts its backend
        os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import arviz as az
    import jax
    import numpy as np
    from bench_grid import bundled_model_kwargs
    from numpyro.infer import MCMC, NUTS, init_to_median

    from sbi_churn.population.bayes_model import GLOBAL_SITES, population_model
    from sbi_churn.predictors.nuts import mass_structure
    from sbi_churn.predictors.nuts_start import mode_start

    kwargs = bundled_model_kwargs()
    blocks = mass_structure("globals" if args.mass == "globals" else False)
    start_s = time.perf_counter()
    inverse_mass, init_params = None, None
    if args.start == "mode":
        start = mode_start(population_model, kwargs, seed=args.seed, dense_blocks=blocks)
        inverse_mass, init_params = start.inverse_mass, start.starts(CHAINS, args.seed)
    mode_s = time.perf_counter() - start_s
    kernel = NUTS(
        population_model,
        dense_mass=blocks,
        inverse_mass_matrix=inverse_mass,
        adapt_mass_matrix=args.adapt == "mass",
        target_accept_prob=0.85,
        max_tree_depth=8,
        init_strategy=init_to_median(num_samples=15),
    )

    def two_devices(fn):
        def run(map_args):
            split = jax.tree.map(lambda a: a.reshape(2, CHAINS // 2, *a.shape[1:]), map_args)
            out = jax.pmap(jax.vmap(fn))(split)
            return jax.tree.map(lambda a: a.reshape(CHAINS, *a.shape[2:]), out)

        return run

    method = {"vectorized": "vectorized", "devices": "parallel", "two-devices": two_devices}
    mcmc = MCMC(
        kernel,
        num_warmup=args.warmup,
        num_samples=args.draws,
        num_chains=CHAINS,
        chain_method=method[args.chains_on],
        progress_bar=False,
    )
    fields = ("num_steps", "diverging")
    mcmc.warmup(
        jax.random.PRNGKey(args.seed + 1),
        init_params=init_params,
        extra_fields=fields,
        collect_warmup=True,
        **kwargs,
    )
    warmup_steps = np.asarray(mcmc.get_extra_fields()["num_steps"]).mean()
    total_steps = float(np.asarray(mcmc.get_extra_fields()["num_steps"]).sum())
    warmup_s = time.perf_counter() - start_s
    mcmc.run(mcmc.post_warmup_state.rng_key, extra_fields=fields, **kwargs)
    draws = jax.block_until_ready(mcmc.get_samples(group_by_chain=True))  # async dispatch
    stats = mcmc.get_extra_fields(group_by_chain=True)
    total_steps += float(np.asarray(stats["num_steps"]).sum())  # every chain's, warm-up too
    fit_s = time.perf_counter() - start_s
    rhat, bulk, tail, worst = 0.0, np.inf, np.inf, ""
    for site in GLOBAL_SITES:
        values = np.asarray(draws[site])
        values = values[..., None] if values.ndim == 2 else values
        for j in range(values.shape[-1]):
            rhat = max(rhat, float(az.rhat(values[..., j])))
            ess = float(az.ess(values[..., j], method="bulk"))
            worst = site if ess < bulk else worst
            bulk = min(bulk, ess)
            tail = min(tail, float(az.ess(values[..., j], method="tail")))
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    print(
        f"start {args.start}, mass {args.mass}, adapt {args.adapt}, chains on {args.chains_on}, "
        f"{args.warmup}+{args.draws}: fit {fit_s:.0f} s (start {mode_s:.0f} s, "
        f"to the end of warm-up {warmup_s:.0f} s), steps a warm-up iteration "
        f"{warmup_steps:.1f}, a draw {np.asarray(stats['num_steps']).mean():.1f}, "
        f"divergences {int(np.asarray(stats['diverging']).sum())}, max R-hat {rhat:.3f}, "
        f"min bulk / tail ESS {bulk:.0f} ({worst}) / {tail:.0f}, ESS/s {bulk / fit_s:.2f}, "
        f"bulk ESS a 1000 leapfrog steps {bulk / total_steps * 1e3:.1f}, "
        f"peak RSS {peak_gb:.1f} GB"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
