"""Fit the Bayesian population model from a script and print the ArviZ summary.

The tables are simulated (:mod:`sbi_churn.worlds.synthetic`): a ladder of levels, PPO runs on each
and human telemetry on all of them from the paper's player-population simulation. The script
computes F3 features, fits the model with NUTS, and prints the posterior summary of the
population parameters through :func:`sbi_churn.inference.arviz_compat.summary`, which gives the same
table on ArviZ 0.x (``InferenceData``) and 1.x (``DataTree``).

    python examples/fit_posterior.py                   # a real fit (minutes)
    python examples/fit_posterior.py --levels 12 --quick  # a rough look (seconds once compiled)
"""

from __future__ import annotations

from _settings import fit_simulated_study, sampler_arguments

from sbi_churn.inference import arviz_compat as azc
from sbi_churn.inference.model_store import predictor_to_arviz
from sbi_churn.population.bayes_model import GLOBAL_SITES


def main() -> None:
    parser = sampler_arguments(__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, default=40, help="levels in the ladder")
    parser.add_argument("--runs", type=int, default=100, help="PPO runs per level")
    args = parser.parse_args()

    features, model = fit_simulated_study(args)

    posterior = predictor_to_arviz(model)
    table = azc.summary(posterior, var_names=list(GLOBAL_SITES), prob=0.9)
    columns = ["mean", "sd", "lo", "hi", "ess_bulk", "ess_tail", "r_hat"]
    print(f"Posterior of the population model, {len(features)} levels, 90 % intervals:")
    print(table[columns].round(3).to_string())


if __name__ == "__main__":
    main()
