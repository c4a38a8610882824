"""Study: why one chain of a misspecified world's fit settled in a corner, and what the pass
rate's density does there.

A fit of world misspecified-3 (``bench_worlds.py``, levels 1-138, 4 x (250 + 250), seed 0, on
the model with the change-of-variables pass density and a sampled learning rate, commit
6810f38) had one chain at skill sd 64, learning rate 26 and persistence sd 0.005 (R-hat 1.6 on
every global); its last draw is ``CORNER`` below, a draw of another chain ``BULK``. The model
has since lost its learning rate (``g = 0``): scored now, the points' ``learning_rate`` is
ignored, and the results file keeps the table measured with it (commit 927285d). This script
scores both points under the population model, with its pass-rate density (the residual
integrated out of the mean field linearised at the solved residual) and with the change of
variables alone (the former form, ``log N(r*; 0, sqrt(sd^2 + s^2)) + log |dr/dp|``), and
prints the largest gap between a level's solved mean-field pass rate and its observed one.

    python benchmarks/studies/flat_corner.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# The two points: last kept draws of chains 2 and 0 of that fit.
CORNER = {
    "difficulty_intercept": 1.9671,
    "difficulty_coef": [1.5962, -1.3049, -1.7151, -1.6123, 1.712, 0.7905],
    "difficulty_sd": 0.2757,
    "skill_sd": 63.9794,
    "learning_rate": 25.9231,
    "persistence_median": 32.5473,
    "persistence_sd": 0.0055,
    "boredom_mean": 0.0104,
    "boredom_concentration": 16928.2188,
    "churn_precision": 104.2992,
}
BULK = {
    "difficulty_intercept": -0.596,
    "difficulty_coef": [0.1485, -0.1639, -0.5636, -0.9262, -0.3421, -0.2308],
    "difficulty_sd": 0.4796,
    "skill_sd": 0.9718,
    "learning_rate": 0.0207,
    "persistence_median": 47.3863,
    "persistence_sd": 0.2854,
    "boredom_mean": 0.0099,
    "boredom_concentration": 745.4659,
    "churn_precision": 724.7052,
}


def model_arguments():
    """The model's arguments of the fit: world misspecified-3, its levels 1-138."""
    import bench_worlds

    from sbi_churn.predictors.bayesian import BayesianPopulationPredictor

    args = bench_worlds.parse_args(["--worlds", "misspecified-3"])
    features, human, cut, _ = bench_worlds.build_world("misspecified-3", args)
    fitted = human[human["level"] <= cut].reset_index(drop=True)
    predictor = BayesianPopulationPredictor(position_trend=True)
    predictor._prepare(*predictor._start_fit(features, fitted))
    return predictor.model_kwargs_


def score(point: dict, kwargs: dict) -> dict[str, float]:
    """Log joint, its pass and churn terms, the change-of-variables pass term, the worst gap."""
    import jax.numpy as jnp
    from numpyro import handlers

    from sbi_churn.population.bayes_model import (
        pass_sampling_sd,
        population_model,
        population_params,
        skill_scale,
    )
    from sbi_churn.population.difficulty_solve import cascade_terms

    values = {k: jnp.asarray(v, dtype=jnp.float32) for k, v in point.items()}
    trace = handlers.trace(handlers.substitute(population_model, data=values)).get_trace(**kwargs)
    sites = [s for s in trace.values() if s["type"] == "sample"]
    joint = sum(float(jnp.sum(s["fn"].log_prob(s["value"]))) for s in sites)
    at = np.asarray(kwargs["observed_levels"])
    through = int(at.max()) + 1
    difficulty = trace["difficulty"]["value"][:through]
    scale = skill_scale(values["skill_sd"])
    mean_d = (
        values["difficulty_intercept"]
        + jnp.asarray(kwargs["features"])[:through] @ values["difficulty_coef"]
    )
    resid = difficulty[at] / scale - mean_d[at]
    population = population_params(values)
    slope = cascade_terms(difficulty, population, kwargs["grid"])["slope"][at] * scale
    latent = trace["pass_rate_latent"]["value"][at]
    sigma = pass_sampling_sd(
        latent, trace["pass_rate_sq_latent"]["value"][at], jnp.asarray(kwargs["players"])
    )
    dr_dp = 1.0 / jnp.abs(slope)
    spread = jnp.sqrt(values["difficulty_sd"] ** 2 + (sigma * dr_dp) ** 2)
    change = -0.5 * (resid / spread) ** 2 - jnp.log(spread * jnp.sqrt(2 * jnp.pi)) + jnp.log(dr_dp)
    return {
        "log joint": joint,  # the pass factor is a sample site of its own
        "pass term": float(jnp.sum(trace["pass_rate_log_density"]["value"])),
        "churn term": float(
            jnp.sum(trace["churn_rate_obs"]["fn"].log_prob(trace["churn_rate_obs"]["value"]))
        ),
        "change-of-variables pass term": float(jnp.sum(change)),
        "largest |mean-field - observed| pass rate": float(
            jnp.max(jnp.abs(latent - jnp.asarray(kwargs["pass_rate"])))
        ),
    }


def main() -> None:
    kwargs = model_arguments()
    rows = {name: score(point, kwargs) for name, point in (("bulk", BULK), ("corner", CORNER))}
    print("misspecified-3, levels 1-138: the two points under the population model")
    print(f"{'':44s}{'bulk':>16s}{'corner':>16s}")
    for key in rows["bulk"]:
        print(f"{key:44s}{rows['bulk'][key]:16.4g}{rows['corner'][key]:16.4g}")


if __name__ == "__main__":
    main()
