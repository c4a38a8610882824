"""Time `diagnose` on a posterior the size of a full fit, against ArviZ's own calls.

A posterior shaped like `sbi-churn fit` on 168 levels with 4 chains x 1000 draws (12 global
parameters, 3 features, per-level difficulty residuals, pointwise log-likelihoods of two
observed sites on 134 levels) is built from random draws; `diagnose` (summary, divergences,
E-BFMI, PSIS-LOO per site and joint) is timed against the baseline of ArviZ's `summary` plus
one `loo` per site on the same object. Run on each stack:

    /work/venv311/bin/python benchmarks/bench_diagnostics.py
    /work/venv312/bin/python benchmarks/bench_diagnostics.py

Timings are taken on a shared, loaded machine: read the ratio, not the seconds.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from sbi_churn.inference import arviz_compat as azc
from sbi_churn.inference.diagnostics import diagnose
from sbi_churn.population.bayes_model import GLOBAL_SITES

N_CHAINS, N_DRAWS, N_LEVELS, N_OBS, N_FEATURES = 4, 1000, 168, 134, 3
# The model's scalar globals (difficulty_coef, one per feature, is drawn apart below).
SCALARS = tuple(name for name in GLOBAL_SITES if name != "difficulty_coef")


def posterior():
    rng = np.random.default_rng(0)
    shape = (N_CHAINS, N_DRAWS)
    draws = {name: rng.standard_normal(shape) for name in SCALARS}
    draws["difficulty_coef"] = rng.standard_normal((*shape, N_FEATURES))
    draws["difficulty_eps"] = rng.standard_normal((*shape, N_LEVELS))
    ll = {
        s: -1 + 0.05 * rng.standard_normal((*shape, N_OBS))
        for s in ("pass_rate_obs", "churn_rate_obs")
    }
    return azc.from_draws(
        draws,
        sample_stats={"diverging": np.zeros(shape, bool), "energy": rng.standard_normal(shape)},
        log_likelihood=ll,
        coords={"level": np.arange(1, N_LEVELS + 1), "observed_level": np.arange(1, N_OBS + 1)},
        dims={
            "difficulty_eps": ["level"],
            "pass_rate_obs": ["observed_level"],
            "churn_rate_obs": ["observed_level"],
        },
    )


def best_of(fn, repeats=3):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main():
    obj = posterior()
    az = azc.az

    def baseline():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            az.summary(obj)
            for site in ("pass_rate_obs", "churn_rate_obs"):
                az.loo(obj, var_name=site, pointwise=True)

    ours = best_of(lambda: diagnose(obj))
    theirs = best_of(baseline)
    print(
        f"ArviZ {az.__version__}: diagnose {ours:.2f} s, ArviZ summary + 2 loo "
        f"{theirs:.2f} s, ratio {ours / theirs:.2f} (diagnose also runs the joint LOO)"
    )


if __name__ == "__main__":
    main()
